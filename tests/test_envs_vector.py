"""Tests of the native vector env (gimbal_gym.envs.GimbalVectorEnv): equal to SyncVectorEnv of
single envs bit for bit in every autoreset mode, reset masks, copies, views and bad input."""

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gimbal_gym
from conftest import bits
from env_cases import (
    CASES,
    FAST,
    RELATIVE_SENSOR,
    REPO_ENVS,
    STAGGERED,
    make_vec,
    random_actions,
    run_both,
)
from gimbal_gym import (
    ClosedEnvironmentError,
    DTypeError,
    GimbalVectorEnv,
    NonFiniteError,
    OutOfRangeError,
    ResetNeededError,
    ShapeError,
)
from gimbal_gym.envs import SCALE_NAMES

# --- make_vec ---------------------------------------------------------------------------


def test_vector_env_through_make_vec_does_not_warn(strict_warnings):
    venv = make_vec(4, "paper-step-dr", **FAST)
    venv.reset(seed=0)
    for _ in range(60):
        venv.step(venv.action_space.sample())
    venv.close()


# --- vector env == N single envs ----------------------------------------------------------


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize(("scenario", "overrides"), CASES)
def test_vector_env_equals_single_envs_bitwise(scenario, overrides, mode):
    masks = np.array([True, False, True, False, False])
    extra = {
        37: {"seed": [11, None, 12, None, 13]},
        61: {"options": {"reset_mask": masks}},
        90: {"seed": 4, "options": {"reset_mask": ~masks}},
    }
    ended = run_both(5, scenario, overrides, mode, 130, seed=21, extra_resets=extra)
    assert ended >= 5  # episodes ended (and autoreset) inside the comparison


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    num_envs=st.integers(1, 6),
    seed=st.integers(0, 2**40),
    mode=st.sampled_from(list(AutoresetMode)),
)
def test_vector_env_equals_single_envs_for_any_seed(num_envs, seed, mode):
    run_both(num_envs, "paper-sine-dr", STAGGERED, mode, 70, seed=seed)


@pytest.mark.parametrize(
    "overrides",
    [
        STAGGERED,
        {**STAGGERED, **RELATIVE_SENSOR, "adrc_states": True, "history": 3},
        {**STAGGERED, "residual": "adrc", "adrc_states": True, "history": 2},
    ],
    ids=["staggered", "observation-options", "residual-adrc-observation-options"],
)
def test_thread_count_does_not_change_results(overrides):
    outs = []
    for threads in (1, 2, 3):
        venv = GimbalVectorEnv(37, "paper-sine-dr", num_threads=threads, **overrides)
        rng = np.random.default_rng(0)
        trace = [bits(venv.reset(seed=9)[0])]
        for _ in range(80):
            obs, reward, *_ = venv.step(random_actions(rng, 37))
            trace.append((bits(obs), bits(reward)))
        outs.append(trace)
    assert outs[0] == outs[1] == outs[2]


def test_one_seed_reproduces_a_run_and_unseeded_runs_differ():
    def run(venv, seed):
        rng = np.random.default_rng(1)
        trace = [bits(venv.reset(seed=seed)[0])]
        for _ in range(120):
            obs, reward, term, _, info = venv.step(random_actions(rng, 8))
            trace.append((bits(obs), bits(reward), bits(term), bits(info["inv_inertia"])))
        return trace

    venv = GimbalVectorEnv(8, "paper-sine-dr", **STAGGERED)
    first = run(venv, 123)
    assert run(venv, 123) == first
    assert run(GimbalVectorEnv(8, "paper-sine-dr", **STAGGERED), 123) == first
    assert run(venv, 124) != first
    fresh = [GimbalVectorEnv(4, "paper-step-dr").reset()[1]["back_emf"] for _ in range(2)]
    assert bits(fresh[0]) != bits(fresh[1])


# --- reset_mask, copies, views, sim ------------------------------------------------------------


def test_reset_mask():
    venv = GimbalVectorEnv(4, "paper-step-dr", **FAST)
    venv.reset(seed=0)
    for _ in range(10):
        venv.step(np.full((4, 2), 0.1))
    mask = np.array([True, False, False, True])
    time_before = venv.sim.time.copy()
    _, info = venv.reset(options={"reset_mask": mask})
    assert (venv.sim.time[mask] == 0).all()
    assert (venv.sim.time[~mask] == time_before[~mask]).all()
    assert (info["_inv_inertia"] == mask).all()
    assert not info["inv_inertia"][~mask].any()
    assert (venv.batch.episode == [1, 0, 0, 1]).all()
    for bad, error in [
        ([True] * 4, TypeError),
        (np.ones(3, bool), ValueError),
        (np.ones(4, int), TypeError),
        (np.zeros(4, bool), ValueError),
    ]:
        with pytest.raises(error):
            venv.reset(options={"reset_mask": bad})


def test_copy_semantics():
    venv = GimbalVectorEnv(3, "paper-step", **FAST)
    obs0, _ = venv.reset(seed=0)
    obs1, *_ = venv.step(np.full((3, 2), 0.5))
    assert obs0.flags.writeable and obs1.flags.writeable
    snapshot = obs1.copy()
    obs1[:] = 99.0
    venv.step(np.full((3, 2), 0.5))
    assert bits(venv.batch.obs) != bits(obs1)
    assert not np.shares_memory(obs1, venv.batch.obs)
    assert bits(snapshot) != bits(venv.batch.obs)
    # Every info array is the caller's own: writing one changes no other, now or later.
    _, _, _, _, infos = venv.step(np.full((3, 2), 0.5))
    _, _, _, _, later = venv.step(np.full((3, 2), 0.5))
    arrays = [a for info in (infos, later) for a in info.values()]
    assert all(a.flags.writeable for a in arrays)
    assert not any(np.shares_memory(a, b) for i, a in enumerate(arrays) for b in arrays[:i])
    live = GimbalVectorEnv(3, "paper-step", copy=False, **FAST)
    obs, _ = live.reset(seed=0)
    out = live.step(np.full((3, 2), 0.5))
    for a in (obs, *out[:4]):
        assert not a.flags.writeable
    assert np.shares_memory(out[0], live.batch.obs) and obs is not None
    first = out[0].copy()
    live.step(np.full((3, 2), 0.5))
    assert bits(out[0]) != bits(first)  # the view changed in place
    with pytest.raises(ValueError, match="read-only"):
        out[0][0, 0] = 1.0


STEP_COPY_NAMES = {
    "obs",
    "reward",
    "cost",
    "terminated",
    "truncated",
    "numerical_fault",
    "normalized_error",
    "breach",
    *SCALE_NAMES,
}


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    num_envs=st.integers(1, 700),
    threads=st.integers(1, 3),
    autoreset=st.sampled_from(["next_step", "same_step"]),
    seed=st.integers(0, 2**32),
)
def test_step_copy_returns_new_arrays_of_every_output(num_envs, threads, autoreset, seed):
    text = (REPO_ENVS / "paper-sine-dr.toml").read_text()
    batch = gimbal_gym._core.EnvBatch(text, STAGGERED, num_envs, threads, autoreset, seed)
    batch.reset()
    rng = np.random.default_rng(seed)
    kept = []
    for _ in range(120):  # past two time limits, with breaches ending episodes between
        out = batch.step_copy(random_actions(rng, num_envs))
        assert set(out) == STEP_COPY_NAMES
        for name, a in out.items():
            live = getattr(batch, name)
            assert bits(a) == bits(live), name
            assert a.flags.writeable and a.flags.owndata and not np.shares_memory(a, live)
        assert batch.num_ended == np.count_nonzero(batch.ended)
        kept.append((out, {name: a.copy() for name, a in out.items()}))
    for out, snapshot in kept:  # no later step wrote into an earlier step's arrays
        for name, a in out.items():
            assert bits(a) == bits(snapshot[name]), name


def test_sim_view_reads_the_plant():
    venv = make_vec(5, "paper-step-dr")
    sim = venv.unwrapped.sim
    assert isinstance(sim, gimbal_gym.SimulatorView)
    assert (sim.num_envs, sim.dt, sim.u_max) == (5, 1e-3, 10.0)
    venv.reset(seed=0)
    names = venv.unwrapped.field_names
    for _ in range(20):
        obs, *_, info = venv.step(np.full((5, 2), 0.3))
    assert sim.rate.shape == sim.torque.shape == sim.relative_rate.shape == (5, 2)
    assert sim.friction_mode.dtype == np.int8
    rate = obs[:, [names.index("pitch.rate"), names.index("yaw.rate")]]
    assert bits(rate) == bits(sim.rate.astype(np.float32))  # no gyro noise here
    torque = obs[:, [names.index("pitch.torque"), names.index("yaw.torque")]]
    assert bits(torque) == bits(sim.torque.astype(np.float32))
    assert bits(obs[:, names.index("time")]) == bits(sim.time.astype(np.float32))
    for name in SCALE_NAMES:
        assert bits(sim.param_scale(name)) == bits(info[name])
    for view in (sim.rate, sim.torque, sim.time):
        assert not view.flags.writeable
    assert not hasattr(sim, "step") and not hasattr(sim, "set_param_scale")
    assert sim.plant_params(1)["R_a"] == 5.1


def test_vector_env_bad_input():
    venv = GimbalVectorEnv(3, "paper-step", **FAST)
    with pytest.raises(ResetNeededError):
        venv.step(np.zeros((3, 2)))
    venv.reset(seed=0)
    venv.step(np.zeros((3, 2)))
    before = (venv.sim.time.copy(), venv.batch.obs.copy())
    for bad, error in [
        (np.zeros((3, 3)), ShapeError),
        (np.zeros(6), ShapeError),
        (np.zeros((2, 2), np.float32), ShapeError),
        (np.array([["a", "b"]] * 3), DTypeError),
        (np.full((3, 2), np.nan), NonFiniteError),
        (np.array([[0, 0], [0, np.inf], [0, 0]]), NonFiniteError),
    ]:
        with pytest.raises(error, match="action"):
            venv.step(bad)
    assert bits(venv.sim.time) == bits(before[0]) and bits(venv.batch.obs) == bits(before[1])
    venv.step(np.zeros((3, 2), np.int64))  # integers are converted
    venv.step(np.zeros((3, 2))[:, ::-1])  # any strides
    with pytest.raises(ShapeError):
        venv.reset(seed=[1, 2])
    with pytest.raises(OutOfRangeError):
        venv.reset(seed=-1)
    venv.close()
    venv.close()
    with pytest.raises(ClosedEnvironmentError):
        venv.step(np.zeros((3, 2)))
    with pytest.raises(ClosedEnvironmentError):
        venv.reset()


ACTION_LAYOUTS = {
    "float32": lambda a: a,
    "float64": lambda a: a.astype(np.float64),
    "float32, Fortran order": np.asfortranarray,
    "float64, Fortran order": lambda a: np.asfortranarray(a.astype(np.float64)),
    "float64, strided": lambda a: np.repeat(a.astype(np.float64), 2, axis=0)[::2],
}


@pytest.mark.parametrize(("scenario", "overrides"), CASES)
def test_float32_actions_give_the_bits_of_the_same_values_in_float64(scenario, overrides):
    # 600 instances on 2 threads are several chunks, each widening its own actions; C-ordered
    # arrays are read in place, the others copied: every layout must give the same bits.
    n = 600
    runs = {}
    for name, layout in ACTION_LAYOUTS.items():
        venv = make_vec(n, scenario, num_threads=2, **overrides)
        venv.reset(seed=1)
        rng = np.random.default_rng(5)
        trace = []
        for _ in range(60):  # past the first episode end
            obs, reward, terminated, truncated, _ = venv.step(layout(random_actions(rng, n)))
            trace.append(bits(obs, reward, terminated, truncated))
        venv.close()
        runs[name] = trace
    for name, trace in runs.items():
        assert trace == runs["float32"], name


def test_a_non_finite_float32_action_raises_and_nothing_advances():
    n = 600
    venv = make_vec(n, "paper-step-dr", num_threads=2, action_mode="increment", **FAST)
    venv.reset(seed=0)
    actions = np.full((n, 2), 0.3, np.float32)
    venv.step(actions)
    before = bits(venv.unwrapped.sim.time, venv.unwrapped.batch.obs, venv.unwrapped.batch.voltage)
    for row, col, bad in [(0, 1, np.nan), (n - 1, 0, np.inf), (n // 2, 1, -np.inf)]:
        actions[row, col] = bad
        with pytest.raises(NonFiniteError, match=f"action: value at flat index {2 * row + col}"):
            venv.step(actions)
        actions[row, col] = 0.3
    after = bits(venv.unwrapped.sim.time, venv.unwrapped.batch.obs, venv.unwrapped.batch.voltage)
    assert after == before
    venv.step(actions)
    assert (venv.unwrapped.sim.time == np.float64(0.002)).all()
    venv.close()


@settings(max_examples=25, deadline=None)
@given(shape=st.lists(st.integers(0, 4), max_size=3), dtype=st.sampled_from(["f4", "f8", "i8"]))
def test_any_wrong_action_shape_is_refused_and_changes_nothing(shape, dtype):
    venv = GimbalVectorEnv(3, "paper-step-dr", num_threads=1, **FAST)
    venv.reset(seed=0)
    before = bits(venv.batch.obs)
    if tuple(shape) == (3, 2):
        venv.step(np.zeros(shape, dtype))
        return
    with pytest.raises(ShapeError, match=r"\(3, 2\)"):
        venv.step(np.zeros(shape, dtype))
    assert bits(venv.batch.obs) == before and (venv.sim.time == 0).all()
