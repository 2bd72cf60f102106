"""The examples of the README, run at tiny sizes (the train-compare-sweep path each on the
previous one's output)."""

import subprocess
import sys

import pytest

from conftest import ROOT


def example(name, *args):
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


@pytest.mark.slow
def test_train_then_compare_then_sweep(tmp_path):
    agent = tmp_path / "agent"
    printed = example(
        "train_agent.py", "--timesteps", 2048, "--episode-seconds", 0.1, "--out", agent
    )
    assert (agent / "model.zip").is_file() and "gimbal-gym evaluate" in printed
    printed = example(
        "compare_policies.py",
        "--agent",
        agent,
        "--num-envs",
        3,
        "--episode-seconds",
        0.6,
        "--out",
        tmp_path / "compare",
    )
    assert "RMSE:" in printed and (tmp_path / "compare" / "metrics.md").is_file()
    printed = example(
        "sweep_robustness.py",
        "--agent",
        agent,
        "--num-envs",
        2,
        "--episode-seconds",
        0.6,
        "--out",
        tmp_path / "sweep",
    )
    assert printed.count("breach rate after 0.5 s") == 3 * 4 * 3
    assert (tmp_path / "sweep" / "results.parquet").is_file()


def test_my_controller_matches_the_builtin_pid(tmp_path):
    out = tmp_path / "byo"
    printed = example("my_controller.py", "--num-envs", 3, "--out", out)
    assert "identical to the built-in PID: True" in printed
    table = (out / "metrics.md").read_text()
    assert "| PID | PythonPID |" in table and (out / "rate_error.png").is_file()
