"""The coupled two-axis gimbal (coupling = "gimbal") through every public entry point."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gimbal_gym  # noqa: F401  (registers the environment)
from gimbal_gym import GimbalEnv, NonFiniteError, ScenarioError
from gimbal_gym.cli.main import main
from gimbal_gym.experiments.comparison import parse_policy
from gimbal_gym.experiments.settings import SettingsError
from gimbal_gym.policies import PID, rollout
from gimbal_gym.sb3 import GimbalSB3VecEnv

SCENARIOS = ["coupled-step-dr", "coupled-sine-dr"]
FAST = {"episode_seconds": 0.05}


def trajectory(env, steps=40, seed=3):
    obs, _ = env.reset(seed=seed)
    rows = [obs.copy()]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        action = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        obs, reward, *_ = env.step(action)
        rows.append(np.append(obs, reward))
    return rows


@pytest.mark.parametrize("name", SCENARIOS)
def test_gym_make_and_make_vec_agree_and_repeat(name):
    single = gym.make("gimbal_gym/Gimbal-v0", scenario=name, **FAST)
    first = trajectory(single)
    again = trajectory(single)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    vec = gym.make_vec(
        "gimbal_gym/Gimbal-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        scenario=name,
        **FAST,
    )
    obs, _ = vec.reset(seed=[3, 4, 5])
    # Instance 0 of a vector env seeded [3, ...] is the single env seeded 3.
    assert np.array_equal(obs[0], first[0])
    sim = vec.unwrapped.sim
    assert np.all(np.isfinite(sim.rate))
    vec.close()
    single.close()


def test_coupled_differs_from_decoupled_and_moves_the_line_of_sight():
    coupled = GimbalEnv("coupled-sine-dr", **FAST)
    decoupled = GimbalEnv("paper-sine-dr", **FAST)
    a = trajectory(coupled, steps=20)
    b = trajectory(decoupled, steps=20)
    assert not all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert coupled.scenario["coupling"] == "gimbal"
    assert decoupled.scenario["coupling"] == "none"


def test_sb3_vec_env_runs_coupled_and_is_repeatable():
    def run():
        venv = GimbalSB3VecEnv("coupled-step-dr", num_envs=4, seed=11, **FAST)
        obs = [venv.reset()]
        for k in range(80):
            venv.step_async(np.full((4, 2), 0.1 * np.sin(k), dtype=np.float32))
            o, r, d, _ = venv.step_wait()
            obs.append(np.concatenate([o.ravel(), r, d.astype(np.float32)]))
        venv.close()
        return np.concatenate([x.ravel() for x in obs])

    assert np.array_equal(run(), run())


@settings(max_examples=20, deadline=None)
@given(
    key=st.sampled_from(["carrier_amplitude", "carrier_omega", "carrier_phase"]),
    bad=st.sampled_from([[0.1, 0.2], [float("nan"), 0.0, 0.0], "fast", [{"min": 2, "max": 1}] * 3]),
)
def test_bad_carrier_keys_are_scenario_errors(key, bad):
    with pytest.raises(ScenarioError, match=key):
        GimbalEnv("coupled-step-dr", **{key: bad})


@settings(max_examples=25, deadline=None)
@given(
    case=st.sampled_from(
        [
            ("gyro_omega_n", 0.0),
            ("gyro_omega_n", float("inf")),
            ("gyro_zeta", -0.5),
            ("gyro_bias", {"min": 1.0, "max": -1.0}),
            ("gyro_quantization", -1e-3),
            ("gyro_delay", -1),
            ("gyro_delay", 2.5),
            ("gyro_delay", 10**6),
            ("amplifier_dead_zone", 10.0),
            ("amplifier_slew_rate", float("nan")),
        ]
    ),
    scenario=st.sampled_from(["paper-step", "coupled-step-dr"]),
)
def test_bad_sensor_and_amplifier_keys_are_scenario_errors(case, scenario):
    key, bad = case
    with pytest.raises(ScenarioError, match=key):
        GimbalEnv(scenario, **{key: bad})


def test_gimbal_keys_need_coupling_and_bad_actions_are_refused():
    with pytest.raises(ScenarioError, match="coupling"):
        GimbalEnv("paper-step", elevation=0.5)
    with pytest.raises(ScenarioError, match="carrier_amplitude"):
        GimbalEnv("coupled-step-dr", disturbance_amplitude=1.0)
    env = GimbalEnv("coupled-step-dr", **FAST)
    env.reset(seed=0)
    with pytest.raises(NonFiniteError):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    # The environment still steps normally afterwards.
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs))


@pytest.mark.parametrize("command", ["evaluate", "sweep"])
def test_evaluate_and_sweep_run_coupled_scenarios(tmp_path, command, strict_warnings):
    out = tmp_path / command
    argv = [command, "--scenario", "coupled-sine-dr", "--policy", "pid", "--policy", "ppc"]
    argv += ["--set", "episode_seconds=0.3", "--num-envs", "2", "--out", str(out), "--no-progress"]
    if command == "sweep":
        argv += ["--grid", "elevation=0,1.2", "--no-plots"]
    assert main(argv) == 0
    assert any(out.iterdir())


def test_the_coupled_observation_ends_with_the_elevation():
    env = GimbalEnv("coupled-step-dr", **FAST)
    obs, _ = env.reset(seed=2)
    assert env.field_names[-1] == "elevation" and obs.shape == (16,)
    assert env.observation_space.shape == (16,)
    assert -0.5 <= obs[-1] <= -0.2  # the scenario's starting elevation range
    assert GimbalEnv("paper-step-dr").observation_space.shape == (15,)
    with_all = GimbalEnv("coupled-step-dr", privileged=True, integral_error=True)
    assert with_all.field_names[-1] == "elevation" and len(with_all.field_names) == 20


def test_pid_secant_from_python_equals_its_rust_rollout():
    """PID(secant_limit) acting on the vector env's observations (which end with the
    elevation it reads) drives the plant exactly as its Rust rollout does."""
    n, steps = 3, 120
    pid = PID(secant_limit=6.0)
    run = rollout(pid, "coupled-sine-dr", num_envs=n, seed=4, elevation=1.2, **FAST)
    venv = gym.make_vec(
        "gimbal_gym/Gimbal-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        scenario="coupled-sine-dr",
        elevation=1.2,
        **FAST,
    )
    obs, _ = venv.reset(seed=4)
    policy = PID(secant_limit=6.0)
    for k in range(min(steps, run.rate.shape[0])):
        assert np.array_equal(venv.unwrapped.sim.rate, run.rate[k]), k
        obs, *_ = venv.step(policy(obs))
    # And the correction acts: the plain PID drives the yaw axis differently.
    plain = rollout(PID(), "coupled-sine-dr", num_envs=n, seed=4, elevation=1.2, **FAST)
    assert not np.array_equal(plain.rate[:, :, 1], run.rate[:, :, 1])
    assert np.array_equal(plain.rate[0], run.rate[0])


def test_secant_correction_is_refused_on_the_decoupled_model():
    with pytest.raises(ScenarioError, match="coupling"):
        rollout(PID(secant_limit=4.0), "paper-step", num_envs=1, **FAST)
    with pytest.raises(ValueError, match="secant_limit"):
        PID(secant_limit=0.5)


def test_policies_on_the_command_line_take_parameters():
    spec = parse_policy("pid:secant_limit=6")
    assert spec.kind == "pid" and spec.params == {"secant_limit": 6.0}
    assert spec.label == "PID (secant_limit=6)"
    assert spec.identity["params"]["secant_limit"] == 6.0
    assert parse_policy("pid").identity["params"]["secant_limit"] == 0.0
    for bad, needle in [
        ("pid:secant_limit", "KEY=VALUE"),
        ("pid:secant_limit=fast", "KEY=VALUE"),
        ("pid:gain=1", "gain"),
        ("pid:secant_limit=0.5", "secant_limit"),
    ]:
        with pytest.raises(SettingsError, match=needle):
            parse_policy(bad)


def test_sweep_describes_one_axis(tmp_path):
    def sweep(out, axis):
        argv = ["sweep", "--scenario", "coupled-sine-dr", "--policy", "pid:secant_limit=6"]
        argv += ["--grid", "elevation=1.2", "--set", "episode_seconds=0.2", "--num-envs", "3"]
        argv += ["--out", str(out), "--no-progress", "--no-plots", "--axis", axis]
        assert main(argv) == 0
        rows = (out / "results.csv").read_text().splitlines()
        header = rows[0].split(",")
        rmse = next(r.split(",") for r in rows if ",rmse," in r)
        return float(rmse[header.index("mean")]), int(rmse[header.index("n")])

    both, n_both = sweep(tmp_path / "both", "both")
    pitch, n_pitch = sweep(tmp_path / "pitch", "pitch")
    yaw, n_yaw = sweep(tmp_path / "yaw", "yaw")
    assert (n_both, n_pitch, n_yaw) == (6, 3, 3)
    assert both == pytest.approx((pitch + yaw) / 2, rel=1e-12)
    assert pitch != yaw
