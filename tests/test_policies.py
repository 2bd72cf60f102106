"""Tests of gimbal_gym.policies (PPC, PID, rollout) through the public Python API."""

import math

import numpy as np
import pytest

from conftest import OBS_DIM, TIME, assert_bad_gain_refused, assert_policy_equals_rollout
from gimbal_gym import GimbalError, OutOfRangeError, ShapeError, UnknownNameError
from gimbal_gym.policies import (
    PID,
    PID_PARAM_NAMES,
    PPC,
    PPC_PARAM_NAMES,
    default_gains,
    rollout,
)


def rate_error_index(axis):
    return 7 * axis


def torque_index(axis):
    return 7 * axis + 3


def observation(e1, x2, t):
    """One observation with rate error e1 and torque x2 on both axes at time t."""
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    for axis in range(2):
        obs[rate_error_index(axis)] = e1[axis]
        obs[torque_index(axis)] = x2[axis]
    obs[TIME] = t
    return obs


def ppc_by_hand(p, e1, x2, t):
    """docs/design.md section 2, written out in float64 from the float32 observation values."""
    e1, x2, t = float(np.float32(e1)), float(np.float32(x2)), float(np.float32(t))
    h1 = 1.0 / math.sinh(p["kappa1"] * t + p["theta1"]) + p["h_inf1"]
    mu1 = e1 / h1
    eps1 = math.log((mu1 + p["delta1"]) / (p["delta1"] - mu1))
    a2 = -p["k1"] * eps1
    h2 = 1.0 / math.sinh(p["kappa2"] * t + p["theta2"]) + p["h_inf2"]
    mu2 = (x2 - a2) / h2
    eps2 = math.log((mu2 + p["delta2"]) / (p["delta2"] - mu2))
    u = -p["k2"] * eps2
    return max(-p["u_max"], min(p["u_max"], u)) / p["u_max"]


# Hand-chosen gains that keep these points inside both envelopes.
HAND = {"k1": 0.05, "k2": 0.5, "kappa2": 8.0, "theta2": 0.2, "h_inf2": 0.5, "delta2": 1.5}


@pytest.mark.parametrize(
    ("e1", "x2", "t"),
    [(-0.02, 0.1, 0.7), (0.01, -0.05, 2.0), (0.5, 0.3, 0.05), (-0.004, 0.21, 4.9)],
)
def test_ppc_law_matches_design_by_hand(e1, x2, t):
    ppc = PPC(**HAND)
    p = ppc.params
    action = ppc(observation([e1, -e1 / 2], [x2, 0.0], t))
    assert action.shape == (2,) and action.dtype == np.float64
    for axis, (ea, xa) in enumerate([(e1, x2), (-e1 / 2, 0.0)]):
        expected = ppc_by_hand(p, ea, xa, t)
        assert abs(expected) < 1.0  # inside both envelopes, unsaturated
        assert action[axis] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_ppc_breach_gives_full_voltage_never_nan():
    ppc = PPC()
    p = ppc.params
    t = 2.0
    bound = p["delta1"] * (1.0 / math.sinh(p["kappa1"] * t + p["theta1"]) + p["h_inf1"])
    for k in (1.001, 3.0, 1e6):  # past the bound even after rounding to float32
        for x2 in (-5.0, 0.0, 5.0):
            a = ppc(observation([k * bound, -k * bound], [x2, x2], t))
            assert np.all(np.isfinite(a))
            assert a[0] == -1.0 and a[1] == 1.0
    # Torque far outside its envelope, extreme times, extreme but finite values.
    for e1, x2, t in [(0.0, 1e30, 0.0), (0.0, -1e30, 1e9), (3e38, -3e38, 0.0)]:
        a = ppc(observation([e1, -e1], [x2, -x2], t))
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)


def test_ppc_in_closed_loop_never_nan_past_breaches():
    run = rollout(PPC(), "paper-step-dr", num_envs=8, seed=3, episode_seconds=1.0)
    assert run.breach.any(), "PPC at 1 ms breaches the paper-step envelope"
    for name in ("rate", "torque", "voltage", "action", "normalized_error"):
        assert np.all(np.isfinite(run.signals[name])), name
    assert np.all(np.abs(run.voltage) <= 10.0)


def test_params_names_defaults_and_overrides():
    ppc = PPC()
    assert tuple(ppc.params) == PPC_PARAM_NAMES
    assert tuple(PID().params) == PID_PARAM_NAMES
    gains = default_gains()
    for name, value in gains["ppc"].items():
        assert ppc.params[name] == value
    for name, value in gains["pid"].items():
        assert PID().params[name] == value
    # The tuned file covers the gains; the rate envelope stays the paper scenarios'.
    assert {"k1", "k2", "kappa2", "theta2", "h_inf2", "delta2"} <= set(gains["ppc"])
    assert {"kp", "ki", "kd", "derivative_filter"} <= set(gains["pid"])
    assert (ppc.params["kappa1"], ppc.params["h_inf1"], ppc.params["u_max"]) == (10, 0.03, 10)
    assert PPC(k1=0.3).params["k1"] == 0.3
    assert PID(kp=1.5).params["kp"] == 1.5
    pid = PID()
    pid.set_params(ki=10.0)
    assert pid.params["ki"] == 10.0


@pytest.mark.parametrize(
    ("cls", "name", "value"),
    [
        (PPC, "k1", 0.0),
        (PPC, "k2", -1.0),
        (PPC, "delta1", 0.0),
        (PPC, "delta2", -0.5),
        (PPC, "kappa1", 0.0),
        (PPC, "kappa2", -2.0),
        (PPC, "h_inf1", 0.0),
        (PPC, "h_inf2", -1.0),
        (PPC, "u_max", 0.0),
        (PPC, "theta1", math.nan),
        (PID, "u_max", 0.0),
        (PID, "kp", -1.0),
        (PID, "derivative_filter", -1e-3),
        (PID, "ki", math.inf),
    ],
)
def test_bad_gains_raise_value_error_before_any_step(cls, name, value):
    assert_bad_gain_refused(cls, name, value)


def test_unknown_parameter_names():
    with pytest.raises(UnknownNameError, match="k1"):
        PPC(k3=1.0)
    with pytest.raises(UnknownNameError, match="kp"):
        PID(kf=1.0)


def test_batch_size_is_fixed_and_checked():
    obs = np.zeros((4, OBS_DIM), dtype=np.float32)
    for cls in (PPC, PID):
        policy = cls(num_envs=4)
        assert policy(obs).shape == (4, 2)
        with pytest.raises(ShapeError, match="built for 4") as info:
            policy(obs[:3])
        assert isinstance(info.value, ValueError)
        with pytest.raises(ShapeError, match="single observation"):
            policy(obs[0])
        lazy = cls()
        assert lazy(obs[0]).shape == (2,)
        assert lazy.num_envs == 1
        with pytest.raises(ShapeError):
            lazy(obs)
        with pytest.raises(ShapeError):
            cls()(np.zeros((2, 3, OBS_DIM)))
        with pytest.raises(ShapeError):
            cls()(np.zeros((2, 9)))


def test_vector_observations_equal_single_ones():
    rng = np.random.default_rng(0)
    obs = np.zeros((6, OBS_DIM), dtype=np.float32)
    obs[:, [0, 7]] = rng.uniform(-0.05, 0.05, (6, 2))
    obs[:, [3, 10]] = rng.uniform(-0.3, 0.3, (6, 2))
    obs[:, TIME] = rng.uniform(0.01, 5.0, 6)
    batch = PPC(num_envs=6)(obs)
    singles = np.array([PPC()(o) for o in obs])
    np.testing.assert_array_equal(batch, singles)
    pid_batch = PID(num_envs=6)
    pid_singles = [PID() for _ in range(6)]
    for _ in range(5):
        a = pid_batch(obs)
        b = np.array([p(o) for p, o in zip(pid_singles, obs, strict=True)])
        np.testing.assert_array_equal(a, b)


def test_pid_integrator_bounded_under_saturation_and_unwinds():
    pid = PID(num_envs=2)
    obs = np.zeros((2, OBS_DIM), dtype=np.float32)
    obs[:, [0, 7]] = [[-50.0, 50.0], [-0.5, 1e6]]  # e1 = x1 - x_d: r = -e1
    obs[:, TIME] = 1.0
    for _ in range(20000):
        a = pid(obs)
        integral = pid.integral
        assert np.all(np.abs(integral) <= pid.params["u_max"])
    np.testing.assert_array_equal(a[:, 1], [-1.0, -1.0])
    assert a[0, 0] == 1.0
    # A small error saturates through the integral alone, which stops at the limit.
    assert 0.99 < a[1, 0] <= 1.0
    held = pid.integral.copy()
    obs[:, [0, 7]] = [[0.2, -0.2], [0.2, -0.2]]
    for _ in range(200):
        pid(obs)
    assert pid.integral[0, 0] < held[0, 0] and pid.integral[0, 1] > held[0, 1]


def test_pid_resets_on_episode_start_and_mask():
    obs = np.zeros((2, OBS_DIM), dtype=np.float32)
    obs[:, [0, 7]] = -0.3
    obs[:, TIME] = 0.0
    fresh = PID(num_envs=2)(obs)
    pid = PID(num_envs=2)
    running = obs.copy()
    for k in range(1, 50):
        running[:, TIME] = k * 1e-3
        pid(running)
    assert np.any(pid.integral != 0)
    # The time field back at 0: a new episode, state cleared first.
    np.testing.assert_array_equal(pid(obs), fresh)
    # reset_mask clears only the marked environment.
    for k in range(1, 50):
        running[:, TIME] = k * 1e-3
        pid(running)
    running[:, TIME] = 0.5
    a = pid(running, reset_mask=np.array([True, False]))
    expect = PID(num_envs=2)(running)
    assert a[0, 0] == expect[0, 0]
    assert a[1, 0] != expect[1, 0]
    # Detection can be turned off.
    quiet = PID(num_envs=2, detect_episode_starts=False)
    quiet(running)
    assert not np.array_equal(quiet(obs), fresh)
    with pytest.raises(ShapeError):
        pid(running, reset_mask=[True])


def test_bad_observations_change_nothing():
    pid = PID(num_envs=1)
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    obs[0] = -0.5
    obs[TIME] = 0.3
    pid(obs)
    before = pid.integral.copy()
    bad = obs.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        pid(bad)
    np.testing.assert_array_equal(pid.integral, before)
    with pytest.raises(ValueError, match="not finite"):
        PPC()(bad)


@pytest.mark.parametrize("policy_class", [PPC, PID])
def test_policies_on_observations_equal_the_rust_rollout(policy_class):
    assert_policy_equals_rollout(policy_class, "paper-step-dr", OBS_DIM)


def test_rollout_per_instance_params_and_thread_count():
    ppc = PPC()
    k1 = np.array([0.01, 0.1, 1.0])
    many = rollout(
        ppc, "paper-step", num_envs=3, params={"k1": k1}, episode_seconds=0.3, num_threads=2
    )
    for i in range(3):
        alone = rollout(
            PPC(k1=k1[i]), "paper-step", num_envs=1, seed=i, episode_seconds=0.3, num_threads=1
        )
        np.testing.assert_array_equal(alone.rate[:, 0], many.rate[:, i])
    with pytest.raises(ShapeError):
        rollout(ppc, "paper-step", num_envs=3, params={"k1": k1[:2]})
    with pytest.raises(OutOfRangeError):
        rollout(ppc, "paper-step", num_envs=3, params={"k1": -k1})
    with pytest.raises(GimbalError, match="paper-stp"):
        rollout(ppc, "paper-stp")


def test_rollout_adopts_the_scenario_envelope():
    # A wider task envelope: PPC follows it (the rollout equals a PPC built with it).
    wide = rollout(PPC(), "paper-step", num_envs=1, h_inf1=0.3, episode_seconds=0.3)
    assert wide.envelope["h_inf1"] == 0.3
    own = rollout(PPC(h_inf1=0.3), "paper-step", num_envs=1, h_inf1=0.3, episode_seconds=0.3)
    np.testing.assert_array_equal(wide.action, own.action)
    narrow = rollout(PPC(h_inf1=0.3), "paper-step", num_envs=1, episode_seconds=0.3)
    assert not np.array_equal(narrow.action, own.action)
