"""Hostile and careless input: each case once broke the promise of docs/errors.md (a hang, a
silent NaN, an unflagged infinity, a raw traceback, work done before a refusal, an input
accepted and ignored) or surprised a new user. One test per case, named after it."""

import json
import os
import shutil
import stat
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import gimbal_gym  # noqa: F401  (registers the environments)
from conftest import ROOT
from gimbal_gym import (
    DTypeError,
    OutOfRangeError,
    ScenarioError,
)
from gimbal_gym._core import EnvBatch
from gimbal_gym.agents import AgentError, AgentFiles, read_agent_files
from gimbal_gym.cli.main import build_parser, main
from gimbal_gym.envs import GimbalEnv, GimbalVectorEnv, load_scenario, scenario_names

AGENT = ROOT / "agents" / "ppo-paper-step-dr"
SHORT = {"episode_seconds": 0.02}


def batch(overrides, scenario="paper-step", n=1):
    return EnvBatch(load_scenario(scenario), overrides, num_envs=n, num_threads=1, seed=0)


def run_cli(argv, capsys):
    status = main(argv)
    out, err = capsys.readouterr()
    return status, out, err


# --- found with hostile input -------------------------------------------------------------


def test_gyro_omega_n_huge_is_refused_not_a_hang():
    # Once: omega_n^2 overflowed, the squaring count saturated at 2^32 - 1 (a hang that
    # SIGINT did not stop). A subprocess, so that a regression fails instead of hanging.
    code = (
        "import gymnasium as gym, gimbal_gym\n"
        "try:\n"
        "    gym.make_vec('gimbal_gym/Gimbal-v0', num_envs=1,"
        " vectorization_mode='vector_entry_point', gyro_omega_n=1e300)\n"
        "except gimbal_gym.ScenarioError as e:\n"
        "    print('ScenarioError:', e)\n"
    )
    try:
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=30
        )
    except subprocess.TimeoutExpired:
        pytest.fail("gyro_omega_n=1e300 hangs")
    assert "ScenarioError" in done.stdout, done.stderr
    assert "gyro_omega_n * dt must be at most 1e4" in done.stdout and len(done.stdout) < 400


def test_gyro_omega_n_huge_through_evaluate_exits_2_at_once(tmp_path):
    # The command-line reproduction, in a subprocess (a hang fails, not hangs).
    argv = ["evaluate", "--scenario", "paper-step", "--policy", "pid", "--no-plots"]
    argv += ["--set", "gyro_omega_n=1e300", "--out", str(tmp_path / "out")]
    try:
        done = subprocess.run(
            [sys.executable, "-m", "gimbal_gym.cli", *argv],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("evaluate --set gyro_omega_n=1e300 hangs")
    assert done.returncode == 2 and "gyro_omega_n" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()


def test_gyro_omega_n_nan_range_is_refused():
    # Once: from about 5e15 rad/s at dt = 1 ms every rate_error was NaN, unflagged.
    for w in (5e15, 1e13):
        with pytest.raises(ScenarioError, match=r"gyro_omega_n \* dt .*double precision"):
            batch({"gyro_omega_n": w})
    with pytest.raises(ScenarioError, match="gyro_zeta must be in"):
        batch({"gyro_omega_n": 500.0, "gyro_zeta": 1e300})
    # The bound is on omega_n dt: the same omega_n at a shorter period is fine.
    b = batch({"gyro_omega_n": 1e6, "dt": 1e-4, **SHORT})
    b.reset()
    b.step(np.zeros((1, 2)))
    assert np.isfinite(b.obs).all() and not b.numerical_fault.any()


@pytest.mark.parametrize(
    ("scenario", "overrides", "key"),
    [
        ("paper-step", {"gyro_bias": 1e300}, "gyro_bias"),
        ("paper-step", {"gyro_bias": 1e30}, "gyro_bias"),
        ("coupled-step-dr", {"elevation": 1e300}, "elevation"),
        ("coupled-step-dr", {"carrier_amplitude": [1e300] * 3}, "carrier_amplitude"),
        ("coupled-step-dr", {"carrier_amplitude": [1e30] * 3}, "carrier_amplitude"),
    ],
)
def test_unflagged_infinities_are_refused_keys(scenario, overrides, key):
    with pytest.raises(ScenarioError, match=key):
        batch(overrides, scenario)


def test_observation_beyond_the_bound_is_a_fault():
    # A valid but absurd gyro noise: the state is fine, what the controller sees is not.
    b = batch({"gyro_noise": 1e30, **SHORT}, n=3)
    b.reset()
    assert b.numerical_fault.all()  # the reset's first observation is flagged
    b.step(np.zeros((3, 2)))
    assert b.numerical_fault.all() and b.truncated.all() and (b.reward == 0).all()
    # Through the env: truncated with the flag, never an unflagged infinity.
    env = GimbalEnv("paper-step", reference_amplitude=1e300, **SHORT)
    obs, _ = env.reset(seed=0)
    assert not np.isfinite(obs).all()
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert info["numerical_fault"] and truncated and not terminated and reward == 0.0


@pytest.mark.filterwarnings("ignore:.*not within the observation space")  # documented
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_a_fault_at_reset_is_in_the_reset_info(mode):
    # Every observation of gyro_noise = 1e30 is a fault, the first one of each episode
    # included: the reset's info says so, in the single env and in every vector mode.
    env = GimbalEnv("paper-step", gyro_noise=1e30, **SHORT)
    _, info = env.reset(seed=0)
    assert info["numerical_fault"] is True
    clean = GimbalEnv("paper-step", **SHORT)
    assert clean.reset(seed=0)[1]["numerical_fault"] is False
    venv = GimbalVectorEnv(3, "paper-step", gyro_noise=1e30, autoreset_mode=mode, **SHORT)
    _, info = venv.reset(seed=0)
    assert info["numerical_fault"].all() and info["_numerical_fault"].all()
    _, info = venv.reset(options={"reset_mask": np.array([True, False, False])})
    assert list(info["_numerical_fault"]) == [True, False, False]
    *_, truncated, info = venv.step(np.zeros((3, 2)))
    assert truncated.all()
    if mode == AutoresetMode.SAME_STEP:  # restarted at once: the new episode's flag
        assert info["final_info"]["numerical_fault"].all()
    else:
        *_, info = venv.step(np.zeros((3, 2)))  # the restart's info is a reset info
        assert "cost" not in info
    assert info["numerical_fault"].all() and info["_numerical_fault"].all()
    # A fault in a step whose next episode starts clean: the restart reports False.
    venv = GimbalVectorEnv(2, "paper-step", u_max=1e300, autoreset_mode=mode, **SHORT)
    venv.reset(seed=0)
    *_, truncated, info = venv.step(np.ones((2, 2)))
    assert truncated.all()
    if mode == AutoresetMode.SAME_STEP:
        assert info["final_info"]["numerical_fault"].all()
    else:
        assert info["numerical_fault"].all()
        *_, info = venv.step(np.zeros((2, 2)))
        assert "cost" not in info
    assert not info["numerical_fault"].any() and info["_numerical_fault"].all()


def test_non_utf8_scenario_file_is_a_scenario_error(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes("description = 'caf\u00e9'\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin1\.toml.*not UTF-8"):
        GimbalEnv(path)
    argv = ["evaluate", "--scenario", str(path), "--policy", "pid", "--no-plots"]
    status, _, err = run_cli([*argv, "--out", str(tmp_path / "out")], capsys)
    assert status == 2 and "not UTF-8" in err and "Traceback" not in err
    assert len(err.splitlines()) == 1


def test_deeply_nested_toml_is_a_short_scenario_error(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid TOML") as e:
        GimbalEnv(path)
    assert len(str(e.value)) < 2000
    argv = ["evaluate", "--scenario", str(path), "--policy", "pid", "--no-plots"]
    status, _, err = run_cli([*argv, "--out", str(tmp_path / "out")], capsys)
    assert status == 2 and "Traceback" not in err and len(err) < 2000


def test_train_json_not_an_object_through_evaluate_exits_2(tmp_path, capsys):
    # The reproduction on the command line: a valid agent whose train.json is a
    # JSON list is refused with one line, no traceback.
    agent = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ppo-paper-step-dr", agent)
    (agent / "train.json").write_text("[1, 2]\n", encoding="utf-8")
    argv = ["evaluate", "--scenario", "paper-step", "--policy", f"sb3:{agent}", "--no-plots"]
    status, _, err = run_cli([*argv, "--num-envs", "2", "--out", str(tmp_path / "o")], capsys)
    assert status == 2 and "train.json" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ([1, 2], "must hold a JSON object"),
        ("text", "must hold a JSON object"),
        ({"algo": 3, "sha256": {"model": "0"}}, '"algo" must be a string'),
        ({"algo": "ppo", "sha256": ["x"]}, '"sha256" must be an object'),
    ],
)
def test_train_json_not_an_object_is_an_agent_error(tmp_path, record, message):
    agent = tmp_path / "agent"
    agent.mkdir()
    shutil.copy(AGENT / "model.zip", agent / "model.zip")
    (agent / "train.json").write_text(json.dumps(record), encoding="utf-8")
    for verify in (False, True):
        with pytest.raises(AgentError, match=message):
            read_agent_files(agent, verify=verify)
    with pytest.raises(AgentError, match=message):
        AgentFiles("agent", b"", None, record)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "extra",
    [
        ["--policy", "pid:secant_limit=6"],
        ["--policy", "pid-ff", "--set", "privileged=false"],
    ],
)
def test_sweep_checks_policy_compatibility_before_work(tmp_path, capsys, extra):
    out = tmp_path / "out"
    argv = ["sweep", "--scenario", "paper-step", "--policy", "ppc", *extra]
    argv += ["--grid", "perturbation=0,0.1", "--num-envs", "2", "--no-plots", "--no-progress"]
    status, _, err = run_cli([*argv, "--set", "episode_seconds=0.02", "--out", str(out)], capsys)
    assert status == 2, err
    assert "cannot run on this scenario" in err and "  " not in err.strip()
    assert not out.exists()  # nothing computed or stored


def test_evaluate_checks_policy_compatibility_before_work(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["evaluate", "--scenario", "paper-step", "--policy", "ppc", "--policy", "pid-ff"]
    argv += ["--set", "privileged=false", "--num-envs", "2", "--no-plots", "--no-progress"]
    status, _, err = run_cli([*argv, "--out", str(out)], capsys)
    assert status == 2 and "pid-ff" in err and "privileged" in err
    assert not out.exists()


def test_benchmark_preflight_imports_the_statistics_stack(tmp_path, capsys):
    code = (
        "import sys\n"
        "sys.modules['arch.bootstrap'] = None\n"  # installed, but fails at import
        "from gimbal_gym.cli.main import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    out = tmp_path / "out"
    argv = ["benchmark", "--task", "paper-step", "--algo", "ppo", "--seeds", "1"]
    done = subprocess.run(
        [sys.executable, "-c", code, *argv, "--timesteps", "64", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if "needs" in done.stderr and "pip install" in done.stderr and "arch" not in done.stderr:
        pytest.skip("the benchmark's extras are not installed")
    assert done.returncode == 2, done.stderr[-2000:]
    assert "arch.bootstrap does not import" in done.stderr and "Traceback" not in done.stderr
    assert not out.exists()


def test_benchmark_resume_removes_killed_runs_temporary_directories(tmp_path):
    from gimbal_gym.experiments.benchmark.training import remove_leftovers

    runs = tmp_path / "runs"
    (runs / ".ppo-paper-step-plain-s0.abc123").mkdir(parents=True)
    (runs / ".ppo-paper-step-plain-s0.abc123" / "model.zip").write_bytes(b"partial")
    (runs / "ppo-paper-step-plain-s0").mkdir()
    removed = remove_leftovers(runs)
    assert [p.name for p in removed] == [".ppo-paper-step-plain-s0.abc123"]
    assert sorted(p.name for p in runs.iterdir()) == ["ppo-paper-step-plain-s0"]


def test_residual_settings_without_residual_are_refused():
    for overrides in ({"residual_scale": 0.5}, {"residual_pid": {"kp": 1.0}}):
        with pytest.raises(ScenarioError, match='set residual = "pid"'):
            batch(overrides)
    batch({"residual": "pid", "residual_scale": 0.5})


def test_increment_scale_without_increment_actions_is_refused():
    # Once accepted and ignored, as residual_scale without residual.
    for overrides in (
        {"increment_scale": 0.5},
        {"action_mode": "absolute", "increment_scale": 0.5},
    ):
        with pytest.raises(ScenarioError, match='set action_mode = "increment"'):
            batch(overrides)
    batch({"action_mode": "increment", "increment_scale": 0.5})


def test_each_models_carrier_keys_are_refused_on_the_other():
    # Once accepted and ignored: carrier_omega/phase on the decoupled axes, the
    # disturbance's omega/phase on the coupled gimbal (only the amplitudes were refused).
    for key, value in (("carrier_omega", [5.0, 3.0, 3.0]), ("carrier_phase", [0.0, 1.0, 0.0])):
        with pytest.raises(ScenarioError, match=f"{key} applies to the coupled gimbal only"):
            batch({key: value})
    for key in ("disturbance_omega", "disturbance_phase"):
        with pytest.raises(ScenarioError, match=f"{key} applies to the decoupled axes only"):
            batch({key: 5.0}, "coupled-step-dr")


def test_load_inertia_with_the_coupled_gimbal_is_refused():
    for axis in ("pitch", "yaw"):
        with pytest.raises(ScenarioError, match=f"{axis}.J_L applies to the decoupled"):
            batch({f"{axis}.J_L": 0.002}, "coupled-step-dr")
    batch({"pitch.J_L": 0.002})  # the decoupled axes use it


def test_render_mode_not_a_str_is_a_dtype_error():
    with pytest.raises(DTypeError, match="render_mode: expected None or a str"):
        gym.make("gimbal_gym/Gimbal-v0", render_mode=1)
    with pytest.raises(DTypeError, match="render_mode"):
        GimbalEnv("paper-step", render_mode=1)  # type: ignore[arg-type]
    with pytest.raises(OutOfRangeError, match="not supported"):
        GimbalEnv("paper-step", render_mode="video")


def test_num_envs_too_large_names_the_valid_range():
    with pytest.raises(OutOfRangeError, match=r"num_envs: must be in \[1, 2\*\*63\)"):
        batch({}, n=2**64)
    with pytest.raises(OutOfRangeError, match=r"num_envs: must be >= 1"):
        batch({}, n=0)


# --- found when tried as a new user would ---------------------------------------------------


def test_sweep_outputs_have_the_usual_mode(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["sweep", "--scenario", "paper-step", "--policy", "pid", "--grid", "perturbation=0"]
    argv += ["--num-envs", "2", "--no-plots", "--no-progress", "--set", "episode_seconds=0.02"]
    pytest.importorskip("pyarrow")
    status, _, err = run_cli([*argv, "--out", str(out)], capsys)
    assert status == 0, err
    umask = os.umask(0)
    os.umask(umask)
    files = [p for p in out.rglob("*") if p.is_file()]
    assert {"results.csv", "summary.md", "sweep.json"} <= {p.name for p in files}
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask, p


def test_unknown_flag_prints_the_subcommands_usage(tmp_path, capsys):
    argv = ["evaluate", "--scenario", "paper-step", "--policy", "pid", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as e:
        main([*argv, "--bogus"])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert err.startswith("usage: gimbal-gym evaluate") and "unrecognized arguments: --bogus" in err


@pytest.mark.parametrize("flag", ["--num-env", "--no-plot"])
def test_abbreviated_flags_are_refused(tmp_path, capsys, flag):
    out = str(tmp_path / "out")
    argv = ["evaluate", "--scenario", "paper-step", "--policy", "pid", "--out", out, flag]
    with pytest.raises(SystemExit) as e:
        main([*argv, "3"] if flag == "--num-env" else argv)
    assert e.value.code == 2 and "unrecognized arguments" in capsys.readouterr().err
    parser = build_parser()
    assert parser.allow_abbrev is False
    assert all(p.allow_abbrev is False for p in parser.subcommands.values())


def test_help_shows_defaults_and_scenario_names(capsys):
    for command in ("evaluate", "sweep", "train", "reproduce", "benchmark"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")  # (wrapped at "-")
        assert "(default: " in text, command
        assert "%%" not in text, command
        if command != "reproduce":
            assert all(name in text for name in scenario_names()), command


def test_evaluate_names_every_missing_extra_at_once(tmp_path):
    code = (
        "import sys\n"
        "for name in ('matplotlib', 'stable_baselines3', 'torch'):\n"
        "    sys.modules[name] = None\n"
        "from gimbal_gym.cli.main import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    argv = ["evaluate", "--scenario", "paper-step-dr", "--policy", f"sb3:{AGENT}"]
    done = subprocess.run(
        [sys.executable, "-c", code, *argv, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert (
        "needs matplotlib and stable_baselines3 and torch: pip install 'gimbal-gym[sweep,sb3]'"
        in done.stderr
    )


def test_train_budget_shorter_than_an_episode_warns():
    from gimbal_gym.experiments.train import TrainConfig, short_budget_warning

    config = TrainConfig(algo="ppo", scenario="paper-step", timesteps=100, out=ROOT, num_envs=4)
    warning = short_budget_warning(config)
    assert warning is not None and "shorter than one episode" in warning and "20000" in warning
    config = TrainConfig(algo="ppo", scenario="paper-step", timesteps=20000, out=ROOT, num_envs=4)
    assert short_budget_warning(config) is None


def test_video_extra_and_cpu_torch_guidance():
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text("utf-8"))["project"][
        "optional-dependencies"
    ]
    assert {"moviepy", "imageio"} <= {r.split(">")[0].split("=")[0] for r in extras["video"]}
    for doc in ("README.md", "docs/commands.md"):
        text = (ROOT / doc).read_text("utf-8")
        assert "[video]" in text and "download.pytorch.org/whl/cpu" in text, doc


def test_vector_reset_accepts_a_seed_array():
    venv = GimbalVectorEnv(3, "paper-step-dr", **SHORT)
    from_array, _ = venv.reset(seed=np.arange(5, 8))
    from_list, _ = venv.reset(seed=[5, 6, 7])
    from_int, _ = venv.reset(seed=5)
    assert np.array_equal(from_array, from_list) and np.array_equal(from_array, from_int)
    with pytest.raises(DTypeError, match="1-D integer array"):
        venv.reset(seed=np.zeros(3))
    with pytest.raises(DTypeError):
        venv.reset(seed=np.arange(6).reshape(3, 2))


def test_single_env_numpy_seed_is_refused_as_gymnasium_does():
    # Gymnasium's own Env.reset (its seeding) takes only a Python int: np.int64 is refused
    # there too, here with the documented class before anything changes.
    env = GimbalEnv("paper-step-dr", **SHORT)
    with pytest.raises(DTypeError, match="Python int"):
        env.reset(seed=np.int64(3))
    obs, _ = env.reset(seed=3)
    assert np.array_equal(obs, GimbalEnv("paper-step-dr", **SHORT).reset(seed=3)[0])


def test_benchmark_failed_aggregation_leaves_the_previous_results(tmp_path, monkeypatch):
    # Once: results.csv was rewritten, then the aggregation died, leaving a results.md of
    # the previous invocation that disagreed with it.
    from gimbal_gym.experiments.benchmark import runs

    (tmp_path / "results.csv").write_text("old\n")
    (tmp_path / "results.md").write_text("old\n")

    def broken(*args, **kwargs):
        raise RuntimeError("aggregation failed")

    monkeypatch.setattr(runs, "summary_markdown", broken)
    with pytest.raises(RuntimeError, match="aggregation failed"):
        runs.write_results(tmp_path, {}, [], None, plots=False)
    assert (tmp_path / "results.csv").read_text() == "old\n"
    assert (tmp_path / "results.md").read_text() == "old\n"
