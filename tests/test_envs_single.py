"""Tests of the Gymnasium environments (gimbal_gym.envs) through their public API: registration,
scenarios, spaces, the checkers and the single env."""

import math
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import gimbal_gym
from conftest import bits
from env_cases import (
    CASES,
    FAST,
    REPO_ENVS,
    make_vec,
    random_actions,
)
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
from gimbal_gym.envs import RESET_INFO_KEYS, SCALE_NAMES, STEP_INFO_KEYS, scenario_names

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


# --- single env behaviour -----------------------------------------------------------------


def test_single_env_step_returns_and_infos():
    env = GimbalEnv("paper-step-dr", **FAST)
    obs, info = env.reset(seed=7)
    assert set(info) == set(RESET_INFO_KEYS) and info["numerical_fault"] is False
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
