"""gimbal-gym evaluate: same instances for every policy, tables, plots, bad input."""

import csv
import json
import math
import zipfile

import numpy as np
import pytest

from conftest import ROOT
from gimbal_gym import ScenarioError, UnknownNameError
from gimbal_gym.agents import AgentError, load_agent, python_rollout
from gimbal_gym.cli.main import main
from gimbal_gym.experiments.comparison import instance_seeds, parse_policy
from gimbal_gym.experiments.evaluate import EvaluateConfig
from gimbal_gym.experiments.evaluate import run as evaluate
from gimbal_gym.experiments.settings import SettingsError, parse_overrides
from gimbal_gym.experiments.stats import METRICS, describe, instance_metrics
from gimbal_gym.policies import PID, PPC, rollout

AGENT = ROOT / "agents" / "ppo-paper-step-dr"
SIGNALS = ("rate_error", "reference", "rate", "voltage", "carrier_rate")


@pytest.mark.parametrize("scenario", ["paper-step-dr", "paper-sine-dr"])
@pytest.mark.parametrize("policy", [PPC, PID])
def test_python_rollout_equals_the_rust_rollout_bit_for_bit(scenario, policy):
    seeds = np.arange(5, 11, dtype=np.uint64)
    rust = rollout(policy(), scenario, num_envs=6, seeds=seeds, fields=SIGNALS, episode_seconds=0.7)
    python = python_rollout(policy(), scenario, seeds=seeds, episode_seconds=0.7)
    for name in SIGNALS:
        np.testing.assert_array_equal(python.signals[name], rust.signals[name], err_msg=name)
    np.testing.assert_array_equal(python.time, rust.time)
    np.testing.assert_array_equal(python.ended, rust.ended)
    assert python.envelope == rust.envelope
    assert python.disturbance_omega == rust.disturbance_omega == 3.0
    assert python.reference_kind == rust.reference_kind
    # The instances differ from each other (the perturbation draws are per seed).
    assert not np.array_equal(rust.signals["rate"][:, 0], rust.signals["rate"][:, 1])


def test_describe_counts_mean_std_worst_interval_and_nan():
    values = np.array([[1.0, 2.0], [3.0, np.nan], [6.0, 8.0]])
    d = describe(values, "max")
    finite = np.array([1.0, 2.0, 3.0, 6.0, 8.0])
    assert d["n"] == 5
    assert d["mean"] == pytest.approx(4.0)
    assert d["std"] == pytest.approx(finite.std(ddof=1))
    half = 1.959963984540054 * finite.std(ddof=1) / math.sqrt(5)
    assert (d["ci95_low"], d["ci95_high"]) == pytest.approx((4.0 - half, 4.0 + half))
    assert d["worst"] == 8.0
    assert describe(values, "min")["worst"] == 1.0
    assert d["nan_fraction"] == pytest.approx(1 / 6)
    empty = describe(np.full(4, np.nan))
    assert empty["n"] == 0 and math.isnan(empty["mean"]) and empty["nan_fraction"] == 1.0


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_evaluate_writes_tables_and_plots_from_the_same_instances(tmp_path, capsys):
    out = tmp_path / "eval"
    argv = [
        "evaluate",
        "--scenario",
        "paper-step-dr",
        "--policy",
        "ppc",
        "--policy",
        "pid",
        "--policy",
        f"sb3:{AGENT}",
        "--num-envs",
        "3",
        "--episodes",
        "2",
        "--seed",
        "4",
        "--set",
        "episode_seconds=2.5",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for name in ("metrics.csv", "metrics.md", "evaluate.json", "rate_error.png", "metrics.png"):
        assert (out / name).stat().st_size > 0, name
    rows = read_rows(out / "metrics.csv")
    agent = load_agent(AGENT)
    labels = ["PPC", "PID", agent.label]
    assert [r["policy"] for r in rows] == [p for p in labels for _ in METRICS]
    assert {r["metric"] for r in rows} == {m.key for m in METRICS}
    # The PID rows are the statistics of a direct rollout on seeds 4..9.
    seeds = np.concatenate([instance_seeds(4, 3, j) for j in range(2)])
    direct = instance_metrics(
        rollout(
            PID(), "paper-step-dr", num_envs=6, seeds=seeds, fields=SIGNALS, episode_seconds=2.5
        )
    )
    pid = {r["metric"]: r for r in rows if r["policy"] == "PID"}
    for m in METRICS:
        expected = describe(direct[m.key], m.worst)
        assert int(pid[m.key]["n"]) == expected["n"]
        for column in ("mean", "worst", "ci95_low", "nan_fraction"):
            got, want = float(pid[m.key][column]), expected[column]
            assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, rel=1e-8)
    # The agent's rows are the statistics of its own batched rollouts on the same seeds.
    runs = [
        python_rollout(agent, "paper-step-dr", seeds=s, episode_seconds=2.5)
        for s in (seeds[:3], seeds[3:])
    ]
    mine = np.concatenate([instance_metrics(r)["rmse"] for r in runs])
    agent_rmse = next(r for r in rows if r["policy"] == agent.label and r["metric"] == "rmse")
    assert int(agent_rmse["n"]) == 12
    assert float(agent_rmse["mean"]) == pytest.approx(describe(mine)["mean"], rel=1e-8)
    table = (out / "metrics.md").read_text()
    assert table.strip() in printed
    for label in labels:
        assert f"| {label} " in table or f" {label} |" in table
    assert "| RMSE | rad/s |" in table and "best" in table
    assert "nan" not in table.lower()
    record = json.loads((out / "evaluate.json").read_text())
    assert record["seeds"] == "4 .. 9"
    assert record["policies"][2]["sha256"] == agent.sha256
    assert record["policies"][0]["params"] == PPC().params


def test_evaluate_is_bitwise_repeatable_for_any_thread_count(tmp_path):
    tables = []
    for threads in (1, 3):
        config = EvaluateConfig(
            scenario="paper-sine-dr",
            policies=["pid", f"sb3:{AGENT}"],
            out=tmp_path / f"t{threads}",
            overrides={"episode_seconds": 0.6},
            num_envs=4,
            num_threads=threads,
            plots=False,
        )
        evaluate(config, log=lambda _: None)
        tables.append((config.out / "metrics.csv").read_text())
    assert tables[0] == tables[1]


def bad(argv, tmp_path, capsys):
    out = tmp_path / "never"
    status = main(["evaluate", *argv, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert status == 2
    assert not out.exists(), "an error must come before any output"
    return err


def test_bad_policies_fail_before_any_work(tmp_path, capsys):
    base = ["--scenario", "paper-step-dr", "--num-envs", "2"]
    err = bad([*base, "--policy", "lqr"], tmp_path, capsys)
    assert "expected ppc, pid, adrc, pid-ff, sb3:PATH" in err and "python:MODULE:NAME" in err
    err = bad([*base, "--policy", "ppc", "--policy", "ppc"], tmp_path, capsys)
    assert "more than once" in err
    err = bad([*base, "--policy", f"sb3:{tmp_path / 'missing'}"], tmp_path, capsys)
    assert "no such file" in err
    (tmp_path / "empty").mkdir()
    err = bad([*base, "--policy", f"sb3:{tmp_path / 'empty'}"], tmp_path, capsys)
    assert "has no model.zip" in err
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    err = bad([*base, "--policy", f"sb3:{junk}"], tmp_path, capsys)
    assert "not a stable-baselines3 model zip" in err
    # Trained on 15 observations, asked to act on the 17 of the privileged observation.
    err = bad([*base, "--set", "privileged=true", "--policy", f"sb3:{AGENT}"], tmp_path, capsys)
    assert "15" in err and "17" in err and "privileged" in err


def test_a_model_with_other_spaces_is_refused(tmp_path):
    from stable_baselines3 import PPO

    path = tmp_path / "pendulum.zip"
    PPO("MlpPolicy", "Pendulum-v1", n_steps=64, device="cpu").save(path)
    with zipfile.ZipFile(path) as z:
        assert "data" in z.namelist()
    with pytest.raises(AgentError, match=r"action space .*Box\(-1, 1, \(2,\)\)"):
        parse_policy(f"sb3:{path}")


def test_bad_scenario_overrides_and_output_dir(tmp_path, capsys):
    base = ["--policy", "pid", "--num-envs", "2"]
    err = bad(["--scenario", "paper-step-dr", "--set", "perturbaton=0.1", *base], tmp_path, capsys)
    assert "perturbaton" in err and "perturbation" in err  # lists the valid keys
    err = bad(["--scenario", "paper-step-dr", "--set", "perturbation=2", *base], tmp_path, capsys)
    assert "perturbation" in err
    err = bad(["--scenario", "paper-step-dr", "--set", "perturbation", *base], tmp_path, capsys)
    assert "KEY=VALUE" in err
    err = bad(["--scenario", "no-such-scenario", *base], tmp_path, capsys)
    assert "paper-step-dr" in err
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    status = main(["evaluate", "--scenario", "paper-step", *base, "--out", str(blocker / "sub")])
    assert status == 2
    assert "cannot be written" in capsys.readouterr().err
    with pytest.raises(SettingsError):
        parse_overrides(["a=1", "a=2"])
    with pytest.raises(UnknownNameError):
        evaluate(
            EvaluateConfig("paper-step", ["pid"], tmp_path / "x", overrides={"nope": 1}),
            log=lambda _: None,
        )
    with pytest.raises(ScenarioError):
        evaluate(
            EvaluateConfig("paper-step", ["pid"], tmp_path / "x", overrides={"dt": -1.0}),
            log=lambda _: None,
        )
