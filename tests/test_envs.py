"""Tests of the Gymnasium environments (gimbal_gym.envs) through their public API."""

import math
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gimbal_gym
from conftest import ROOT, SENSORS, bits
from gimbal_gym import (
    ClosedEnvironmentError,
    DTypeError,
    GimbalEnv,
    GimbalError,
    GimbalVectorEnv,
    NonFiniteError,
    OutOfRangeError,
    ResetNeededError,
    ScenarioError,
    ShapeError,
    UnknownNameError,
)
from gimbal_gym.envs import SCALE_NAMES, STEP_INFO_KEYS, scenario_names

REPO_ENVS = ROOT / "envs"
FAST = {"episode_seconds": 0.05}  # 50 control periods per episode
# Staggered episode ends: a fast-shrinking envelope that random actions breach at random
# times, ending those episodes (terminated), plus the time limit (truncated).
STAGGERED = {
    **FAST,
    "terminate_on_breach": True,
    "kappa1": 150.0,
    "privileged": True,
    "gyro_noise": 0.01,
}
CASES = [
    ("paper-step-dr", FAST),
    ("paper-sine-dr", STAGGERED),
    ("paper-step", {**FAST, "reward": "tracking", "disturbance_omega": {"min": 1, "max": 5}}),
    (
        "paper-sine-dr",
        {**STAGGERED, "residual": "pid", "action_mode": "increment", "integral_error": True},
    ),
    (
        "paper-sine-dr",
        {**STAGGERED, "residual": "adrc", "residual_scale": 1.0},
    ),
    ("paper-sine-dr", {**STAGGERED, **SENSORS}),
    ("coupled-sine-dr", {**FAST, **SENSORS, "privileged": True}),
]


def make_vec(num_envs, scenario="paper-step", **kwargs):
    return gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        **kwargs,
    )


def sync_of_singles(num_envs, scenario, overrides, mode):
    """Gymnasium's own SyncVectorEnv over single environments: the reference."""
    return SyncVectorEnv(
        [lambda: GimbalEnv(scenario, **overrides) for _ in range(num_envs)],
        autoreset_mode=mode,
    )


def assert_identical(a, b, path="infos"):
    """Same structure, types, dtypes, shapes and bits (object arrays element by element)."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), (path, sorted(a), sorted(b))
        for key in a:
            assert_identical(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert bits(a) == bits(b), path
    else:
        assert a == b, path


def random_actions(rng, num_envs):
    # Half of them outside [-1, 1]: clipping must agree too.
    return rng.uniform(-2.0, 2.0, (num_envs, 2)).astype(np.float32)


# --- registration, scenarios, spaces ---------------------------------------------------


def test_registered_with_both_entry_points():
    spec = gym.spec(gimbal_gym.ENV_ID)
    assert spec.entry_point == "gimbal_gym.envs:GimbalEnv"
    assert spec.vector_entry_point == "gimbal_gym.envs:GimbalVectorEnv"
    env = gym.make(gimbal_gym.ENV_ID, scenario="paper-step")
    assert isinstance(env.unwrapped, GimbalEnv)
    venv = make_vec(3)
    assert isinstance(venv.unwrapped, GimbalVectorEnv)
    assert venv.num_envs == 3
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_every_scenario_is_shipped_in_the_package():
    repo = sorted(p.stem for p in REPO_ENVS.glob("*.toml"))
    assert repo, "no scenarios in envs/"
    package = Path(gimbal_gym.__file__).parent / "scenarios"
    shipped = sorted(p.stem for p in package.glob("*.toml"))
    assert shipped == repo, "add a link python/gimbal_gym/scenarios/NAME.toml -> envs/"
    for name in repo:
        assert (package / f"{name}.toml").read_text() == (REPO_ENVS / f"{name}.toml").read_text()
    assert scenario_names() == repo


@pytest.mark.parametrize("name", scenario_names())
def test_each_scenario_builds_and_reports_its_values(name):
    env = GimbalEnv(name)
    text = tomllib.loads((REPO_ENVS / f"{name}.toml").read_text())
    assert env.scenario["perturbation"] == text["perturbation"]
    assert env.scenario["reference"] == ("sine" if "sine" in name else "step")
    assert env.episode_steps == round(5.0 / text.get("dt", 1e-3))
    # The coupled model's observation ends with the elevation angle.
    assert env.observation_space.shape == (16 if env.scenario["coupling"] == "gimbal" else 15,)


def test_scenario_path_and_overrides(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('reference = "sine"\nepisode_seconds = 0.02\n')
    for scenario in (path, str(path)):
        env = GimbalEnv(scenario, perturbation=0.25, **{"pitch.J_L": 0.002})
        assert env.scenario["reference"] == "sine"
        assert env.scenario["perturbation"] == 0.25
        assert env.episode_steps == 20
        assert env.sim.plant_params(0)["J_L"] == 0.002
        assert env.sim.plant_params(1)["J_L"] == 0.0012
    env = gym.make(gimbal_gym.ENV_ID, scenario="paper-step", privileged=True, u_max=5.0)
    assert env.observation_space.shape == (17,)
    assert env.unwrapped.field_names[-2:] == ["pitch.carrier_rate", "yaw.carrier_rate"]
    assert env.unwrapped.sim.u_max == 5.0


def test_unknown_scenario_and_key_list_the_valid_names():
    with pytest.raises(UnknownNameError, match="paper-step-dr") as e:
        GimbalEnv("paper-stpe")
    assert isinstance(e.value, ValueError) and isinstance(e.value, GimbalError)
    with pytest.raises(UnknownNameError, match="perturbation") as e:
        gym.make(gimbal_gym.ENV_ID, scenario="paper-step", pertubation=0.5)
    assert "terminate_on_breach" in str(e.value)
    with pytest.raises(UnknownNameError, match="perturbation"):
        make_vec(2, pertubation=0.5)
    with pytest.raises(ScenarioError, match="does not exist"):
        GimbalEnv("/nonexistent/scenario.toml")
    with pytest.raises(ScenarioError, match="perturbation"):
        GimbalEnv("paper-step", perturbation=1.5)
    with pytest.raises(DTypeError, match="gyro_noise"):
        GimbalEnv("paper-step", gyro_noise=None)
    with pytest.raises(ScenarioError):
        GimbalEnv("paper-step", reward="speed")
    with pytest.raises(ValueError, match="render"):
        GimbalEnv("paper-step", render_mode="ansi")
    with pytest.raises(ValueError, match="autoreset"):
        GimbalVectorEnv(2, autoreset_mode="Sometimes")


def test_learning_options_extend_the_observation_and_use_the_tuned_pid():
    from gimbal_gym.policies import default_gains

    env = GimbalEnv("paper-sine-dr", residual="pid", integral_error=True, privileged=True)
    names = env.unwrapped.field_names
    assert names[-4:] == [
        "pitch.carrier_rate",
        "yaw.carrier_rate",
        "pitch.integral_error",
        "yaw.integral_error",
    ]
    assert env.observation_space.shape == (19,)
    tuned = default_gains()["pid"]
    assert env.unwrapped.scenario["residual_pid"] == {
        k: tuned[k] for k in ("kp", "ki", "kd", "derivative_filter")
    }
    own = {"kp": 1.0, "ki": 10.0, "kd": 0.0, "derivative_filter": 0.0}
    env = GimbalEnv("paper-sine-dr", residual="pid", residual_pid=own)
    assert env.unwrapped.scenario["residual_pid"] == own
    with pytest.raises(ScenarioError, match="residual_scale"):
        GimbalEnv("paper-sine-dr", residual="pid", residual_scale=2.0)
    tuned = default_gains()["adrc"]
    env = GimbalEnv("paper-sine-dr", residual="adrc", residual_scale=1.0)
    assert env.unwrapped.scenario["residual_adrc"] == {
        k: tuned[k] for k in ("omega_o", "omega_c", "b0")
    }
    with pytest.raises(ScenarioError, match="residual_adrc"):
        GimbalEnv("paper-sine-dr", residual="pid", residual_adrc={"omega_c": 100.0})
    with pytest.raises(ScenarioError, match="action_mode"):
        GimbalEnv("paper-sine-dr", action_mode="delta")


def test_spaces():
    env = GimbalEnv("paper-sine-dr", privileged=True)
    space = env.observation_space
    assert space.dtype == np.float32 and space.shape == (17,)
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    a = env.action_space
    assert (a.dtype, a.shape) == (np.float32, (2,))
    assert (a.low == -1).all() and (a.high == 1).all()
    venv = GimbalVectorEnv(4, "paper-sine-dr", privileged=True)
    assert venv.single_observation_space == space
    assert venv.single_action_space == a
    assert venv.observation_space.shape == (4, 17)
    assert venv.action_space.shape == (4, 2)


@pytest.mark.parametrize(("scenario", "overrides"), CASES)
def test_observations_stay_in_the_space(scenario, overrides):
    env = GimbalEnv(scenario, **overrides)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=1)
    assert obs in env.observation_space
    for _ in range(3 * env.episode_steps):
        obs, reward, terminated, truncated, _ = env.step(random_actions(rng, 1)[0])
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert math.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset()


# --- Gymnasium's and the passive checkers ------------------------------------------------


@pytest.mark.parametrize(("scenario", "overrides"), CASES)
def test_gymnasium_check_env_passes_without_warnings(scenario, overrides, strict_warnings):
    env = gym.make(gimbal_gym.ENV_ID, scenario=scenario, **overrides)
    check_env(env.unwrapped)
    # gym.make wraps in PassiveEnvChecker: a short rollout through it must not warn either.
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())


def test_vector_env_through_make_vec_does_not_warn(strict_warnings):
    venv = make_vec(4, "paper-step-dr", **FAST)
    venv.reset(seed=0)
    for _ in range(60):
        venv.step(venv.action_space.sample())
    venv.close()


# --- single env behaviour -----------------------------------------------------------------


def test_single_env_step_returns_and_infos():
    env = GimbalEnv("paper-step-dr", **FAST)
    obs, info = env.reset(seed=7)
    assert set(info) == set(SCALE_NAMES)
    for name in SCALE_NAMES:
        assert info[name].shape == (2,) and info[name].dtype == np.float64
        assert ((info[name] >= 0.5) & (info[name] <= 1.5)).all()
    assert obs[env.field_names.index("time")] == 0.0
    obs, reward, terminated, truncated, info = env.step(np.array([0.1, -0.1], np.float32))
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert set(info) == set(STEP_INFO_KEYS) | set(SCALE_NAMES)
    assert type(info["cost"]) is float and type(info["numerical_fault"]) is bool
    assert info["normalized_error"].shape == (2,) and info["breach"].dtype == np.bool_
    assert info["cost"] == info["breach"].sum()
    assert (info["breach"] == (np.abs(info["normalized_error"]) >= 1)).all()
    nu = obs[[env.field_names.index(f"{a}.normalized_error") for a in ("pitch", "yaw")]]
    np.testing.assert_allclose(nu, info["normalized_error"], rtol=1e-6)
    assert obs[env.field_names.index("time")] == np.float32(1e-3)


def test_single_env_truncates_at_the_time_limit_and_needs_reset():
    env = GimbalEnv("paper-step", **FAST)
    env.reset(seed=0)
    for k in range(1, env.episode_steps + 1):
        obs, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated
        assert truncated == (k == env.episode_steps)
    assert obs[env.field_names.index("time")] == np.float32(0.05)
    with pytest.raises(ResetNeededError, match="reset") as e:
        env.step(np.zeros(2))
    assert isinstance(e.value, RuntimeError)
    obs, _ = env.reset()
    assert obs[env.field_names.index("time")] == 0.0
    env.step(np.zeros(2))


def test_terminate_on_breach():
    env = GimbalEnv("paper-step", **FAST, terminate_on_breach=True, kappa1=200.0)
    env.reset(seed=0)
    for _ in range(env.episode_steps):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["cost"] > 0 and info["breach"].any()


def test_actions_are_clipped():
    env = GimbalEnv("paper-step-dr", **FAST)
    runs = []
    for action in ([5.0, -9.0], [1.0, -1.0]):
        env.reset(seed=3)
        runs.append([env.step(np.array(action))[:2] for _ in range(5)])
    for (o1, r1), (o2, r2) in zip(*runs, strict=True):
        assert bits(o1) == bits(o2) and r1 == r2
    prev = [env.field_names.index(f"{a}.previous_action") for a in ("pitch", "yaw")]
    assert list(runs[0][-1][0][prev]) == [1.0, -1.0]


def test_single_env_bad_actions_change_nothing():
    env = GimbalEnv("paper-step-dr", **FAST)
    with pytest.raises(ResetNeededError):
        env.step(np.zeros(2))
    env.reset(seed=0)
    env.step(np.array([0.2, 0.3]))
    before = (env.sim.time.copy(), env.sim.rate.copy(), env.batch.obs.copy())
    for bad, error in [
        (np.zeros(3), ShapeError),
        (np.zeros((1, 2)), ShapeError),
        (0.5, ShapeError),
        (np.array(["a", "b"]), DTypeError),
        (np.array([np.nan, 0.0]), NonFiniteError),
        (np.array([0.0, np.inf]), NonFiniteError),
    ]:
        with pytest.raises(error) as e:
            env.step(bad)
        assert isinstance(e.value, GimbalError)
        if error is ShapeError:
            assert "(2,)" in str(e.value) and isinstance(e.value, ValueError)
        if error is NonFiniteError:
            assert isinstance(e.value, ValueError)
        if error is DTypeError:
            assert isinstance(e.value, TypeError)
    after = (env.sim.time, env.sim.rate, env.batch.obs)
    for x, y in zip(before, after, strict=True):
        assert bits(x) == bits(y)
    env.step([0.1, 0.1])  # array-likes of real numbers work
    env.step(np.array([1, 0]))


def test_single_env_close():
    env = GimbalEnv("paper-step")
    env.reset(seed=0)
    env.close()
    env.close()
    for call in (lambda: env.step(np.zeros(2)), lambda: env.reset(), lambda: env.sim):
        with pytest.raises(ClosedEnvironmentError) as e:
            call()
        assert isinstance(e.value, RuntimeError) and isinstance(e.value, GimbalError)
    wrapped = gym.make(gimbal_gym.ENV_ID, scenario="paper-step")
    with pytest.raises(ResetNeededError):  # ours: the spec has no OrderEnforcing
        wrapped.step(np.zeros(2, np.float32))


def test_single_env_seeding_follows_gymnasium():
    env = GimbalEnv("paper-step-dr", **FAST, gyro_noise=0.01)

    def episode(seed=None):
        obs, info = env.reset(seed=seed)
        trace = [obs]
        for _ in range(10):
            trace.append(env.step(np.array([0.3, -0.2]))[0])
        return bits(np.array(trace)), bits(info["back_emf"])

    first, second = episode(5), episode()
    assert episode(5) == first and episode() == second
    assert first != second  # the next episode draws a new plant and new noise
    assert episode(6) != first
    assert env.np_random_seed == 6
    # An unseeded env derives its seed from np_random, so seeding np_random reproduces it.
    envs = [GimbalEnv("paper-step-dr", **FAST) for _ in range(2)]
    for e in envs:
        e.np_random = np.random.default_rng(42)
    infos = [e.reset()[1]["inv_inertia"] for e in envs]
    assert bits(infos[0]) == bits(infos[1])
    with pytest.raises(OutOfRangeError):
        env.reset(seed=2**64)


# --- vector env == N single envs ----------------------------------------------------------


def run_both(num_envs, scenario, overrides, mode, steps, seed, extra_resets=()):
    """Steps the native vector env and SyncVectorEnv of single envs side by side, asserting
    identical results; returns what happened for further checks."""
    native = GimbalVectorEnv(num_envs, scenario, autoreset_mode=mode, num_threads=2, **overrides)
    reference = sync_of_singles(num_envs, scenario, overrides, mode)
    rng = np.random.default_rng(seed)
    ended = 0
    for out_n, out_r in [(native.reset(seed=seed), reference.reset(seed=seed))]:
        assert_identical(out_n[0], out_r[0], "obs")
        assert_identical(out_n[1], out_r[1])
    for k in range(steps):
        if k in extra_resets:
            kwargs = extra_resets[k]
            assert_identical(native.reset(**kwargs), reference.reset(**kwargs), f"reset {k}")
        actions = random_actions(rng, num_envs)
        out_n, out_r = native.step(actions), reference.step(actions.copy())
        for name, a, b in zip(
            ("obs", "reward", "term", "trunc"), out_n[:4], out_r[:4], strict=True
        ):
            assert_identical(a, b, f"step {k} {name}")
        assert_identical(out_n[4], out_r[4], f"step {k} infos")
        done = out_n[2] | out_n[3]
        ended += int(np.sum(done))
        if mode == AutoresetMode.DISABLED and done.any():
            # The user restarts what ended, every other time with fresh seeds.
            kwargs = {"options": {"reset_mask": done}}
            if k % 2:
                kwargs["seed"] = 1000 + k
            assert_identical(native.reset(**kwargs), reference.reset(**kwargs), f"reset {k}")
    return ended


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


def test_thread_count_does_not_change_results():
    outs = []
    for threads in (1, 2, 3):
        venv = GimbalVectorEnv(37, "paper-sine-dr", num_threads=threads, **STAGGERED)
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


# --- autoreset ------------------------------------------------------------------------------


def step_until_first_end(venv, actions):
    for k in range(venv.episode_steps + 1):
        out = venv.step(actions)
        if (out[2] | out[3]).any():
            return k, out
    raise AssertionError("no episode ended")


def test_next_step_autoreset():
    venv = make_vec(3, "paper-step-dr", **FAST)
    t = venv.unwrapped.field_names.index("time")
    obs, _ = venv.reset(seed=0)
    actions = np.zeros((3, 2), np.float32)
    k, (obs, reward, term, trunc, info) = step_until_first_end(venv, actions)
    assert k == venv.unwrapped.episode_steps - 1 and trunc.all() and not term.any()
    assert (obs[:, t] == np.float32(0.05)).all()  # the last observation
    assert info["_cost"].all()
    old_scales = info["back_emf"]
    assert (venv.unwrapped.batch.episode == 0).all()
    # The next step resets: its action is ignored, reward 0, first observation.
    results = []
    for a in (actions, np.ones((3, 2), np.float32)):
        twin = make_vec(3, "paper-step-dr", **FAST)
        twin.reset(seed=0)
        step_until_first_end(twin, actions)
        results.append(twin.step(a))
    obs, reward, term, trunc, info = results[0]
    assert bits(obs) == bits(results[1][0])
    assert (obs[:, t] == 0).all() and not reward.any() and not (term | trunc).any()
    for key in STEP_INFO_KEYS:  # a reset reports reset info only (no env has step keys)
        assert key not in info and f"_{key}" not in info
    assert info["_back_emf"].all()
    assert bits(info["back_emf"]) != bits(old_scales)
    assert bits(info["back_emf"]) == bits(twin.unwrapped.sim.param_scale("back_emf"))
    assert (twin.unwrapped.batch.episode == 1).all()
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_disabled_autoreset_keeps_ended_instances_until_a_masked_reset():
    venv = make_vec(3, "paper-step-dr", autoreset_mode=AutoresetMode.DISABLED, **FAST)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    t = venv.unwrapped.field_names.index("time")
    venv.reset(seed=0)
    actions = np.zeros((3, 2), np.float32)
    _, (obs, _, _, trunc, info) = step_until_first_end(venv, actions)
    assert trunc.all() and info["_cost"].all() and (obs[:, t] == np.float32(0.05)).all()
    state = bits(venv.unwrapped.sim.rate), bits(venv.unwrapped.sim.time)
    # Stepping while an instance is ended is refused, and nothing advances.
    with pytest.raises(ResetNeededError, match=r"instances \[0, 1, 2\] ended"):
        venv.step(actions)
    assert (bits(venv.unwrapped.sim.rate), bits(venv.unwrapped.sim.time)) == state
    # A reset of some of them still leaves the others ended.
    obs, info = venv.reset(options={"reset_mask": np.array([True, False, True])})
    assert obs[0, t] == 0 and obs[2, t] == 0 and obs[1, t] == np.float32(0.05)
    assert info["_back_emf"].tolist() == [True, False, True]
    with pytest.raises(ResetNeededError, match=r"instances \[1\] ended"):
        venv.step(actions)
    venv.reset(options={"reset_mask": np.array([False, True, False])})
    obs, reward, term, trunc, info = venv.step(np.ones((3, 2), np.float32))
    # Every instance stepped with its action: no ignored step as in NEXT_STEP.
    assert (obs[:, t] == np.float32(0.001)).all() and info["_cost"].all()
    assert not (term | trunc).any() and (reward != 0).all()


def test_same_step_autoreset_final_obs_and_final_info():
    venv = make_vec(4, "paper-sine-dr", autoreset_mode=AutoresetMode.SAME_STEP, **STAGGERED)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    t = venv.unwrapped.field_names.index("time")
    venv.reset(seed=2)
    rng = np.random.default_rng(0)
    previous = None
    seen_final = 0
    for _ in range(150):
        obs, _, term, trunc, info = venv.step(random_actions(rng, 4))
        ended = term | trunc
        if not ended.any():
            assert "final_obs" not in info and "final_info" not in info
            assert info["_cost"].all()
        else:
            seen_final += 1
            assert (info["_final_obs"] == ended).all() and (info["_final_info"] == ended).all()
            final_info = info["final_info"]
            for i in range(4):
                if ended[i]:
                    assert obs[i, t] == 0  # the new episode's first observation
                    last = info["final_obs"][i]
                    assert last.dtype == np.float32 and last.shape == (17,)
                    assert last[t] > 0
                    assert final_info["_cost"][i] and final_info["_back_emf"][i]
                    # final_info holds the ended episode's multipliers ...
                    assert bits(final_info["back_emf"][i]) == bits(previous["back_emf"][i])
                    assert not info["_cost"][i]
                else:
                    assert info["final_obs"][i] is None
                    assert not final_info["_cost"][i]
                    assert bits(info["back_emf"][i]) == bits(previous["back_emf"][i])
            # ... and the top level those of the running episodes.
            assert bits(info["back_emf"]) == bits(venv.unwrapped.sim.param_scale("back_emf"))
        previous = info
    assert seen_final >= 3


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
