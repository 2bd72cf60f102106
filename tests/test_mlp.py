"""The Rust MLP (gimbal_gym.policies.MLP): the same network in numpy within float rounding,
banks, save/load, rollouts (plain and as a residual over PID), bitwise identical for any
thread count, and bad input refused with the documented errors."""

import itertools

import numpy as np
import pytest

import gimbal_gym
from gimbal_gym.policies import MLP, mlp_param_count, rollout

OBS = 15


def numpy_mlp(weights, biases, mean, scale, obs):
    """The network of the MLP docstring, in float64 numpy."""
    x = (obs.astype(np.float64) - mean) * scale
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        x = x @ w.astype(np.float64) + b
        if i + 1 < len(weights):
            x = np.tanh(x)
    return np.clip(x, -1.0, 1.0)


def random_net(sizes, rng, count=None, gain=1.0):
    lead = () if count is None else (count,)
    weights = [
        (rng.standard_normal((*lead, i, o)) * gain / np.sqrt(i)).astype(np.float32)
        for i, o in itertools.pairwise(sizes)
    ]
    biases = [(rng.standard_normal((*lead, o)) * 0.1).astype(np.float32) for o in sizes[1:]]
    return weights, biases


@pytest.mark.parametrize("hidden", [(), (64,), (64, 64), (8, 16, 32, 64)])
def test_matches_numpy_within_float_rounding(hidden):
    rng = np.random.default_rng(len(hidden))
    sizes = [OBS, *hidden, 2]
    weights, biases = random_net(sizes, rng, gain=0.5)
    mean = rng.standard_normal(OBS).astype(np.float32)
    scale = rng.uniform(0.5, 2.0, OBS).astype(np.float32)
    obs = (rng.standard_normal((500, OBS)) * 0.5).astype(np.float32)
    policy = MLP(weights, biases, mean, scale)
    got = policy(obs)
    expect = numpy_mlp(weights, biases, mean.astype(np.float64), scale.astype(np.float64), obs)
    assert got.shape == (500, 2) and got.dtype == np.float64
    # float32 arithmetic: a few roundings of each of up to 64-term sums of O(1) terms.
    np.testing.assert_allclose(got, expect, rtol=0, atol=2e-5)
    assert np.any(np.abs(expect) < 0.99), "the test must exercise the unclipped range"
    np.testing.assert_array_equal(policy(obs[3]), got[3])
    assert policy.sizes == sizes and policy.count == 1
    assert len(policy.vector()) == mlp_param_count(sizes)


def test_bank_runs_network_i_on_block_i_and_vectors_round_trip():
    rng = np.random.default_rng(1)
    sizes = [OBS, 8, 2]
    theta = rng.standard_normal((3, mlp_param_count(sizes))) * 0.3
    bank = MLP.from_vectors(sizes, theta)
    np.testing.assert_array_equal(bank.vector(), theta.astype(np.float32).astype(np.float64))
    obs = rng.standard_normal((6, OBS)).astype(np.float32)
    actions = bank(obs)
    for k in range(3):
        one = MLP.from_vectors(sizes, theta[k])
        np.testing.assert_array_equal(one(obs[2 * k : 2 * k + 2]), actions[2 * k : 2 * k + 2])
    with pytest.raises(gimbal_gym.OutOfRangeError, match="multiple"):
        bank(obs[:4])


def test_save_and_load_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    weights, biases = random_net([OBS, 16, 2], rng)
    policy = MLP(weights, biases, np.ones(OBS), np.full(OBS, 0.5))
    policy.save(tmp_path / "p.npz")
    back = MLP.load(tmp_path / "p.npz")
    obs = rng.standard_normal((4, OBS)).astype(np.float32)
    np.testing.assert_array_equal(back(obs), policy(obs))
    assert (tmp_path / "p.npz").stat().st_size < 10_000
    np.savez(tmp_path / "bad.npz", w0=weights[0])
    with pytest.raises(gimbal_gym.ShapeError, match="not an MLP file"):
        MLP.load(tmp_path / "bad.npz")


def test_rollout_is_the_policy_on_the_observations_and_thread_independent():
    rng = np.random.default_rng(3)
    weights, biases = random_net([OBS, 32, 2], rng, gain=0.3)
    policy = MLP(weights, biases)
    kwargs = dict(num_envs=600, seed=5, episode_seconds=0.05)
    one = rollout(policy, "sine-random", num_threads=1, **kwargs)
    two = rollout(policy, "sine-random", num_threads=2, **kwargs)
    for name in ("rate", "voltage", "action"):
        np.testing.assert_array_equal(one.signals[name], two.signals[name])
    np.testing.assert_array_equal(one.episode_return, two.episode_return)
    # The Python rollout of the same callable gives the same actions bit for bit.
    py = rollout(lambda obs: policy(obs), "sine-random", num_envs=3, seed=5, episode_seconds=0.05)
    rust = rollout(policy, "sine-random", num_envs=3, seed=5, episode_seconds=0.05)
    np.testing.assert_array_equal(py.action, rust.action)
    np.testing.assert_array_equal(py.rate, rust.rate)


def test_as_a_residual_over_pid():
    # A zero network on residual = "pid" is the PID alone; a nonzero one changes it.
    sizes = [OBS, 2]
    zero = MLP.from_vectors(sizes, np.zeros(mlp_param_count(sizes)))
    res = dict(num_envs=2, seed=0, episode_seconds=0.05, residual="pid", residual_scale=1.0)
    pid = rollout(
        gimbal_gym.policies.PID(), "sine-random", num_envs=2, seed=0, episode_seconds=0.05
    )
    under = rollout(zero, "sine-random", **res)
    np.testing.assert_allclose(under.voltage, pid.voltage, rtol=0, atol=1e-12)
    bias = np.zeros(mlp_param_count(sizes))
    bias[-2:] = 0.05
    moved = rollout(MLP.from_vectors(sizes, bias), "sine-random", **res)
    assert not np.array_equal(moved.voltage, pid.voltage)


def test_bad_input_is_refused_before_anything_runs():
    w, b = [np.zeros((OBS, 2))], [np.zeros(2)]
    with pytest.raises(gimbal_gym.OutOfRangeError, match="64"):
        MLP([np.zeros((OBS, 65)), np.zeros((65, 2))], [np.zeros(65), b[0]])
    with pytest.raises(gimbal_gym.OutOfRangeError, match="output"):
        MLP([np.zeros((OBS, 3))], [np.zeros(3)])
    with pytest.raises(gimbal_gym.ShapeError):
        MLP([np.zeros((OBS, 8)), np.zeros((9, 2))], [np.zeros(8), b[0]])
    with pytest.raises(gimbal_gym.ShapeError):
        MLP(w, [np.zeros(3)])
    with pytest.raises(gimbal_gym.NonFiniteError):
        MLP([np.full((OBS, 2), np.nan)], b)
    with pytest.raises(gimbal_gym.NonFiniteError):
        MLP(w, [np.array([0.0, np.inf])])
    with pytest.raises(gimbal_gym.ShapeError):
        MLP(w, b, input_mean=np.zeros(3))
    with pytest.raises(gimbal_gym.DTypeError):
        MLP([np.array([["a", "b"]] * OBS)], b)
    with pytest.raises(gimbal_gym.OutOfRangeError, match="at least one layer"):
        MLP([], [])
    with pytest.raises(gimbal_gym.ShapeError):
        MLP.from_vectors([OBS, 2], np.zeros(5))
    policy = MLP(w, b)
    with pytest.raises(gimbal_gym.ShapeError):
        policy(np.zeros((2, 14), np.float32))
    bad = np.zeros((2, OBS), np.float32)
    bad[1, 3] = np.nan
    with pytest.raises(gimbal_gym.NonFiniteError):
        policy(bad)
    # A network of another input size than the scenario's observation, in a rollout.
    privileged = MLP([np.zeros((OBS + 2, 2))], b)
    with pytest.raises(gimbal_gym.OutOfRangeError, match="obs_dim"):
        rollout(privileged, "sine-random", episode_seconds=0.01)
    with pytest.raises(gimbal_gym.OutOfRangeError, match="params"):
        rollout(policy, "sine-random", params={"kp": np.ones(1)}, episode_seconds=0.01)
