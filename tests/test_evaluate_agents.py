"""Every agent evaluated as it was trained: its train.json options reach it alone, a
conflicting --set is refused, and the reference policies run on the plain task."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from conftest import ROOT
from gimbal_gym.cli.main import main
from gimbal_gym.experiments.benchmark.protocol import (
    EVAL_INSTANCES,
    EVAL_SEED_BASE,
    evaluate_policy,
)
from gimbal_gym.experiments.comparison import AGENT_OPTIONS, parse_policies, policy_overrides
from gimbal_gym.experiments.settings import SettingsError, check_scenario

pytest.importorskip("stable_baselines3")
AGENT = "agents/ppo-lagrangian-residual-paper-sine-dr"
RUN = ROOT / "docs" / "benchmark" / "runs" / "paper-sine-dr__ppo-lagrangian__residual__s3.json"


def _specs(overrides):
    _, obs_dim = check_scenario("paper-sine-dr", overrides)
    return parse_policies(
        [f"sb3:{ROOT / AGENT}", "pid", "adrc"], obs_dim, "paper-sine-dr", overrides=overrides
    )


def test_the_agent_gets_its_recorded_options_and_the_references_the_plain_task():
    agent, pid, adrc = _specs({"perturbation": 0.3})
    recorded = json.loads((ROOT / AGENT / "train.json").read_text())["overrides"]
    assert agent.recorded == recorded == {"residual": "pid", "residual_scale": 0.1}
    assert agent.identity["overrides"] == recorded
    assert policy_overrides(agent, {"perturbation": 0.3}) == {"perturbation": 0.3, **recorded}
    # --set options that belong to agents never reach a reference policy.
    given = {"perturbation": 0.3, "residual": "pid", "residual_scale": 0.1}
    for spec in (pid, adrc):
        assert policy_overrides(spec, given) == {"perturbation": 0.3}
    assert set(AGENT_OPTIONS) >= set(recorded)


def test_only_the_options_that_define_the_agent_follow_it(tmp_path):
    # An agent trained on short, perturbed episodes is evaluated on the evaluation's own
    # episodes: only its action and observation options are its own.
    agent = tmp_path / "agent"
    shutil.copytree(ROOT / AGENT, agent)
    record = json.loads((agent / "train.json").read_text())
    record["overrides"] = {**record["overrides"], "episode_seconds": 0.1, "perturbation": 0.2}
    (agent / "train.json").write_text(json.dumps(record))
    (spec,) = parse_policies(
        [f"sb3:{agent}"], 15, "paper-sine-dr", overrides={"episode_seconds": 0.6}
    )
    assert spec.recorded == {"residual": "pid", "residual_scale": 0.1}
    assert policy_overrides(spec, {"episode_seconds": 0.6})["episode_seconds"] == 0.6


def test_a_set_option_that_conflicts_with_the_recorded_ones_is_refused(tmp_path):
    with pytest.raises(SettingsError, match=r"residual_scale = 0\.2 \(--set\) but 0\.1"):
        _specs({"residual": "pid", "residual_scale": 0.2})
    # The same value is no conflict.
    assert _specs({"residual": "pid"})[0].recorded["residual"] == "pid"
    code = main(
        [
            "evaluate",
            "--scenario",
            "paper-sine-dr",
            "--policy",
            f"sb3:{ROOT / AGENT}",
            "--set",
            "residual=none",
            "--out",
            str(tmp_path / "x"),
            "--no-plots",
            "--no-progress",
        ]
    )
    assert code == 2


def _late_breach_rate(out) -> dict[str, float]:
    with open(out / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["metric"] == "late_breach_rate"]
    return {r["policy"]: float(r["mean"]) for r in rows}


@pytest.mark.slow
def test_the_committed_residual_agent_through_the_cli_gets_its_benchmark_figure(tmp_path):
    # docs/commands.md: gimbal-gym evaluate --scenario S --policy sb3:PATH ... --out DIR,
    # on the instances the benchmark reported (its evaluation seeds, 2^40 + i, i < 1000).
    out = tmp_path / "eval"
    argv = ["evaluate", "--scenario", "paper-sine-dr", "--policy", f"sb3:{ROOT / AGENT}"]
    argv += ["--policy", "pid", "--seed", str(EVAL_SEED_BASE), "--num-envs", str(EVAL_INSTANCES)]
    assert main([*argv, "--out", str(out), "--no-plots", "--no-progress"]) == 0
    got = _late_breach_rate(out)
    label = "ppo-lagrangian-residual-paper-sine-dr"
    # The benchmark's own evaluation of the same agent (protocol.evaluate_policy) ...
    from gimbal_gym.agents import load_agent

    record = json.loads(RUN.read_text())
    figure = evaluate_policy(
        load_agent(ROOT / AGENT), "paper-sine-dr", record["meta"]["overrides"], EVAL_INSTANCES
    )["late_breach_rate"]
    assert abs(got[label] - figure) < 1e-6
    # ... and the committed record, written by an earlier build of the same protocol: the
    # late breach rate agrees to 1e-5 (9.4e-6 apart, 0.0465 either way).
    assert abs(got[label] - record["evaluation"]["late_breach_rate"]) < 2e-5
    # PID ran on the plain task with its tuned gains: the benchmark's PID row.
    refs = json.loads(
        (ROOT / "docs" / "benchmark" / "references" / "paper-sine-dr.json").read_text()
    )
    assert np.isclose(got["PID"], refs["pid"]["late_breach_rate"], rtol=0, atol=1e-6)
