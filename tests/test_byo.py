"""Your own controller as a first-class policy: rollout, rollout_metrics, evaluate, sweep.

The Python twin of the tuned PID (examples/my_controller.py) gives the built-in PID's
figures bit for bit; a callable that returns unusable actions gets a documented error.
"""

import csv
import importlib.util
import json

import numpy as np
import pytest

from conftest import ROOT
from gimbal_gym import DTypeError, GimbalError, NonFiniteError, ShapeError
from gimbal_gym.cli.main import main
from gimbal_gym.metrics import METRIC_NAMES, rollout_metrics
from gimbal_gym.policies import PID, PPC, rollout

EXAMPLE = ROOT / "examples" / "my_controller.py"
TWIN = f"python:{EXAMPLE}:PythonPID"


def _example():
    spec = importlib.util.spec_from_file_location("my_controller", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_python_pid_twin_matches_the_builtin_pid_through_rollout_metrics():
    twin = _example().PythonPID()
    assert {"kp", "ki", "kd", "derivative_filter", "u_max"} <= set(PID().params)
    mine = rollout(twin, "paper-step-dr", num_envs=12, seed=5)
    ref = rollout(PID(), "paper-step-dr", num_envs=12, seed=5)
    assert mine.policy == "PythonPID" and mine.steps == ref.steps
    assert mine.time[0].tolist() == [0.0] * 12  # sample 0 is the reset state at t = 0
    for key in ("rate", "voltage", "reference", "rate_error", "carrier_rate", "action"):
        assert np.array_equal(mine.signals[key], ref.signals[key]), key
    a, b = rollout_metrics(mine), rollout_metrics(ref)
    assert set(a) == set(METRIC_NAMES) and "late_breach_rate" in a
    for key in METRIC_NAMES:
        assert np.array_equal(a[key], b[key], equal_nan=True), key
    # Not a 0 == 0 check: the PID's figures are nonzero and differ from PPC's.
    assert a["rmse"].min() > 0
    assert not np.array_equal(
        a["itae"], rollout_metrics(rollout(PPC(), "paper-step-dr", num_envs=12, seed=5))["itae"]
    )


def _csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_python_pid_twin_matches_the_builtin_pid_through_evaluate(tmp_path):
    out = tmp_path / "eval"
    args = ["evaluate", "--scenario", "paper-step-dr", "--policy", "pid", "--policy", TWIN]
    args += ["--num-envs", "3", "--episodes", "2", "--seed", "7", "--no-plots"]
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    rows = _csv(out / "metrics.csv")
    by = {
        p: [{k: v for k, v in r.items() if k != "policy"} for r in rows if r["policy"] == p]
        for p in ("PID", "PythonPID")
    }
    assert by["PID"] and by["PID"] == by["PythonPID"]
    late = next(r for r in by["PID"] if r["metric"] == "late_breach_rate")
    assert late["n"] == "12"
    table = (out / "metrics.md").read_text()
    assert "| PID | PythonPID |" in table
    for line in table.splitlines():
        if line.startswith("| ") and "±" in line:
            cells = line.split(" | ")
            assert cells[2] == cells[3], line  # the PID and PythonPID columns
    record = json.loads((out / "evaluate.json").read_text())
    mine = record["policies"][1]
    assert mine["kind"] == "python" and mine["name"] == "PythonPID" and len(mine["sha256"]) == 64


def test_own_controller_in_a_sweep_and_the_plots(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "byo_policies.py").write_text(
        "import numpy as np\n\n"
        "def hold(obs):\n"
        "    return np.clip(-3.0 * obs[:, [0, 7]], -1.0, 1.0)\n"
    )
    out = tmp_path / "sweep"
    args = ["sweep", "--scenario", "paper-step", "--policy", "pid"]
    args += ["--policy", "python:byo_policies:hold", "--grid", "perturbation=0,0.2"]
    args += ["--num-envs", "2", "--set", "episode_seconds=0.6", "--no-progress", "--no-plots"]
    assert main([*args, "--out", str(out)]) == 0
    rows = _csv(out / "results.csv")
    assert {r["policy"] for r in rows} == {"PID", "hold"}
    out = tmp_path / "eval"
    args = ["evaluate", "--scenario", "paper-step", "--policy", "python:byo_policies:hold"]
    args += ["--policy", "ppc", "--num-envs", "2", "--set", "episode_seconds=0.6"]
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    assert (out / "rate_error.png").stat().st_size > 0 and "| hold | PPC |" in (
        out / "metrics.md"
    ).read_text()


class _Counting:
    """A class policy that records its reset masks and counts its calls."""

    def __init__(self):
        self.resets, self.calls = [], 0

    def reset(self, mask):
        self.resets.append(np.asarray(mask).copy())

    def __call__(self, obs):
        self.calls += 1
        return np.zeros((len(obs), 2), dtype=np.float32)


def test_class_policy_reset_and_calls():
    policy = _Counting()
    run = rollout(policy, "paper-step", num_envs=3, episode_seconds=0.05)
    assert policy.calls == run.steps == 50
    # Before the first sample, and after the last step, where the time limit ends every
    # episode (as the Rust rollout resets its policies).
    assert [m.tolist() for m in policy.resets] == [[True] * 3, [True] * 3]
    assert run.policy == "_Counting" and np.all(run.signals["action"] == 0.0)


@pytest.mark.parametrize(
    ("returned", "error", "words"),
    [
        (lambda n: np.zeros((n, 3)), ShapeError, "shape (2, 3)"),
        (lambda n: np.zeros(2 * n), ShapeError, "expected (2, 2)"),
        (lambda n: np.full((n, 2), "x"), DTypeError, "dtype <U1"),
        (lambda n: None, DTypeError, "dtype object"),
        (lambda n: np.full((n, 2), np.nan), NonFiniteError, "nan at sample 0"),
        (lambda n: [[0.0, np.inf]] * n, NonFiniteError, "instance 0, axis 1"),
    ],
)
def test_bad_actions_get_documented_errors(returned, error, words):
    def bad(obs):
        return returned(len(obs))

    with pytest.raises(error, match="policy 'bad'") as info:
        rollout(bad, "paper-step", num_envs=2, episode_seconds=0.01)
    assert isinstance(info.value, GimbalError) and words in str(info.value)


@pytest.mark.parametrize(
    ("seeds", "error"), [([0, 1, 2], ShapeError), ([0.5, 1], DTypeError), ([-1, 2], GimbalError)]
)
def test_bad_seeds_are_refused_as_for_a_reference_policy(seeds, error):
    for policy in (PID(), lambda obs: obs[:, :2] * 0.0):
        with pytest.raises(error, match="seeds"):
            rollout(policy, "paper-step", num_envs=2, seeds=seeds, episode_seconds=0.01)


def test_not_callable_and_unsupported_options_are_refused():
    with pytest.raises(DTypeError, match="callable"):
        rollout(object(), "paper-step")
    with pytest.raises(GimbalError, match="params"):
        rollout(lambda obs: obs[:, :2], "paper-step", params={"kp": np.ones(1)})
    with pytest.raises(GimbalError, match="fields"):
        rollout(lambda obs: obs[:, :2], "paper-step", fields=["torque"])


@pytest.mark.parametrize(
    ("policy", "words"),
    [
        ("python:no_such_module_xyz:f", "cannot import"),
        ("python:byo_bad:missing", "no function or class 'missing'"),
        ("python:byo_bad:wrong_shape", "shape (1, 3)"),
        ("python:byo_bad:Broken", "Broken() failed"),
        ("python:nofile.py:f", "no such file"),
        ("python:justone", "expected python:MODULE:NAME"),
    ],
)
def test_cli_refuses_bad_controllers_before_any_work(tmp_path, monkeypatch, capsys, policy, words):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "byo_bad.py").write_text(
        "import numpy as np\n\n"
        "def wrong_shape(obs):\n"
        "    return np.zeros((len(obs), 3))\n\n"
        "class Broken:\n"
        "    def __init__(self):\n"
        "        raise RuntimeError('no')\n"
    )
    out = tmp_path / "out"
    args = ["evaluate", "--scenario", "paper-step", "--policy", "pid", "--policy", policy]
    assert main([*args, "--num-envs", "2", "--no-plots", "--out", str(out)]) == 2
    assert words in capsys.readouterr().err
    assert not (out / "metrics.csv").exists()


def test_own_controller_in_the_benchmark_beside_the_references(tmp_path):
    from gimbal_gym.experiments.benchmark import (
        FIGURES,
        BenchmarkConfig,
        summary_markdown,
        validate,
    )
    from gimbal_gym.experiments.benchmark.results import result_rows
    from gimbal_gym.experiments.benchmark.runs import _references
    from gimbal_gym.experiments.settings import SettingsError

    base = {
        "tasks": ["paper-step"],
        "algos": ["ppo"],
        "variants": ["plain"],
        "seeds": 1,
        "timesteps": 10,
        "eval_instances": 3,
        "out": tmp_path / "b",
    }
    for bad, words in [("pid", "your own controller"), (f"python:{EXAMPLE}:nothing", "nothing")]:
        with pytest.raises(SettingsError, match=words):
            validate(BenchmarkConfig(**base, policies=(bad,)))
    assert not (tmp_path / "b").exists()  # refused before any work
    config = BenchmarkConfig(**base, policies=(TWIN,))
    validate(config)
    (tmp_path / "b").mkdir(exist_ok=True)
    refs = _references(config, log=lambda line: None)
    ref = refs["paper-step"]
    twin = ref["own"]["PythonPID"]
    assert twin["identity"]["kind"] == "python"
    # The same instances and the same metrics: the PID's twin has the PID's figures.
    for key in ("J", *FIGURES, "breach_free_fraction"):
        assert twin[key] == ref["pid"][key], key
    assert twin["validation"] == ref["pid"]["validation"]
    rows = result_rows(refs, [])
    assert [r["algo"] for r in rows] == ["zero", "pid", "adrc", "pid-ff", "PythonPID"]
    assert "| PythonPID | - | - | - | 1.000 |" in summary_markdown(refs, rows, config)
    # Stored beside the references: a rerun does not evaluate it again.
    again = _references(config, log=pytest.fail)
    assert again["paper-step"]["own"] == ref["own"]


def test_benchmark_command_takes_your_controller(tmp_path, capsys):
    # The command line's --policy reaches the protocol: a reference name is refused
    # before any work, and the flag is in the help.
    out = tmp_path / "b"
    args = ["benchmark", "--task", "paper-step", "--algo", "ppo", "--seeds", "1"]
    assert main([*args, "--timesteps", "10", "--policy", "pid", "--out", str(out)]) == 2
    assert "your own controller" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        main(["benchmark", "--help"])
    assert "python:MODULE:NAME" in capsys.readouterr().out


def test_own_controller_in_the_response_beside_the_pid(tmp_path):
    # Through `gimbal-gym response`, the PID's Python twin has the built-in PID's curves.
    out = tmp_path / "r"
    args = ["response", "--scenario", "paper-step", "--policy", "pid", "--policy", TWIN]
    sweep = ["--frequencies", "1,20", "--amplitudes", "0.1", "--measure", "isolation"]
    assert (
        main([*args, *sweep, "--plants", "2", "--no-plots", "--no-progress", "--out", str(out)])
        == 0
    )
    results = json.loads((out / "response.json").read_text())["results"]
    assert set(results) == {"PID", "PythonPID"}
    twin, pid = (results[k]["isolation"] for k in ("PythonPID", "PID"))
    twin.pop("seconds"), pid.pop("seconds")  # wall time, the one figure that differs
    assert twin == pid


def test_a_make_vec_loop_that_records_the_reset_observation_gets_rollouts_samples():
    # The samples of rollout are the reset observation, then one per step: a loop of your
    # own over gym.make_vec that records the reset observation too gets them bit for bit;
    # one that records only the steps' observations (the issue's loop) sees other samples.
    import gymnasium as gym

    n, seed = 3, 7
    run = rollout(PID(), "paper-step-dr", num_envs=n, seed=seed, episode_seconds=0.3)
    venv = gym.make_vec(
        "gimbal_gym/Gimbal-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        scenario="paper-step-dr",
        episode_seconds=0.3,
    )
    obs, _ = venv.reset(seed=seed)
    errors = (
        venv.unwrapped.field_names.index("pitch.rate_error"),
        venv.unwrapped.field_names.index("yaw.rate_error"),
    )
    pid, samples = PID(), [obs[:, errors]]
    for _ in range(len(run.time) - 1):
        obs, *_ = venv.step(pid(obs))
        samples.append(obs[:, errors])
    assert np.array_equal(np.array(samples), run.signals["rate_error"].astype(np.float32))
    steps_only = np.array(samples[1:]) ** 2
    assert np.sqrt(steps_only.mean()) != np.sqrt((run.signals["rate_error"] ** 2).mean())
