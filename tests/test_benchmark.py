"""gimbal-gym benchmark: disjoint seed ranges, a tiny configuration end to end (train,
evaluate, aggregate with rliable, resume), and its command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gimbal_gym.experiments import benchmark
from gimbal_gym.experiments.benchmark import (
    EVAL_INSTANCES,
    EVAL_SEED_BASE,
    MAX_TRAIN_SEED,
    TRAIN_SEED_STRIDE,
    VALIDATION_SEED_BASE,
    BenchmarkConfig,
    evaluation_seeds,
    training_seeds,
)
from gimbal_gym.experiments.settings import SettingsError


@settings(deadline=None)
@given(st.integers(0, MAX_TRAIN_SEED - 1), st.integers(1, TRAIN_SEED_STRIDE))
def test_training_can_never_draw_a_validation_or_evaluation_seed(seed, num_envs):
    seeds = training_seeds(seed, num_envs)
    held_out = np.concatenate(
        [evaluation_seeds(), evaluation_seeds(benchmark.VALIDATION_INSTANCES, VALIDATION_SEED_BASE)]
    )
    assert len(seeds) == num_envs
    assert int(seeds.max()) < VALIDATION_SEED_BASE < EVAL_SEED_BASE
    assert not np.isin(seeds, held_out).any()
    # Runs of different seeds never share an instance either.
    if seed > 0:
        assert not np.isin(seeds, training_seeds(seed - 1, num_envs)).any()


@pytest.mark.parametrize(
    ("seed", "num_envs"), [(-1, 1), (MAX_TRAIN_SEED, 1), (0, 0), (0, TRAIN_SEED_STRIDE + 1)]
)
def test_seeds_that_could_overlap_are_refused(seed, num_envs):
    with pytest.raises(SettingsError):
        training_seeds(seed, num_envs)


def test_evaluation_set_is_the_protocols():
    seeds = evaluation_seeds()
    assert len(seeds) == EVAL_INSTANCES == 1000
    assert int(seeds[0]) == EVAL_SEED_BASE


def test_confidence_intervals_do_not_depend_on_the_global_random_state():
    # rliable's bootstrap reads numpy's legacy global generator, hence the legacy calls.
    pytest.importorskip("rliable")
    scores = [0.1, 0.5, 0.9, 1.2, 0.3]
    np.random.seed(1)  # noqa: NPY002
    first = benchmark.interval_estimates(scores, reps=200)
    after = np.random.random()  # noqa: NPY002
    np.random.seed(2)  # noqa: NPY002
    assert benchmark.interval_estimates(scores, reps=200) == first
    # The caller's global state is given back.
    np.random.seed(1)  # noqa: NPY002
    benchmark.interval_estimates(scores, reps=200)
    assert np.random.random() == after  # noqa: NPY002


def test_bad_settings_fail_before_any_work(tmp_path):
    base = {"tasks": ["paper-step-dr"], "seeds": 1, "timesteps": 10, "out": tmp_path / "b"}
    for bad, match in [
        ({"algos": ["a2c"], "variants": ["plain"]}, "a2c"),
        ({"algos": ["ppo"], "variants": ["fancy"]}, "fancy"),
        ({"algos": ["ppo-lagrangian"], "variants": ["plain"]}, "cost-limit"),
        ({"algos": ["ppo"], "variants": ["plain"], "first_seed": MAX_TRAIN_SEED}, "seed"),
    ]:
        with pytest.raises(SettingsError, match=match):
            benchmark.validate(BenchmarkConfig(**{**base, **bad}))
    assert not (tmp_path / "b").exists()


@pytest.mark.slow
def test_tiny_benchmark_trains_evaluates_aggregates_and_resumes(tmp_path, capsys):
    pytest.importorskip("sb3_contrib")
    out = tmp_path / "bench"
    config = BenchmarkConfig(
        tasks=["paper-step-dr"],
        algos=["ppo", "ppo-lagrangian"],
        variants=["residual"],
        seeds=2,
        timesteps=256,
        out=out,
        num_envs=2,
        cost_limit=5.0,
        eval_instances=4,
        bootstrap_reps=200,
    )
    rows = benchmark.run(config, log=lambda _: None)
    runs = sorted(p.name for p in (out / "runs").iterdir())
    ppo = "paper-step-dr__ppo__residual__s1__n2"
    lag = "paper-step-dr__ppo-lagrangian__residual__s0__n2"
    assert runs == sorted(
        f"paper-step-dr__{algo}__residual__s{s}__n2"
        for algo in ("ppo", "ppo-lagrangian")
        for s in (0, 1)
    )
    record = json.loads((out / "runs" / ppo / "run.json").read_text())
    assert record["evaluation"]["instances"] == 4
    # Budget checkpoints: the untrained policy, then k/K of the budget; the last one is
    # the trained agent, so its figures are the run's validation figures bit for bit.
    budget = record["budget"]
    steps = [p["timesteps"] for p in budget]
    assert steps[0] == 0 and steps[-1] == record["timesteps"] and steps == sorted(steps)
    assert len(budget) <= benchmark.CHECKPOINTS + 1
    assert budget[-1] == {**budget[-1], **record["validation"]}
    assert budget[0]["J"] != budget[-1]["J"]
    train = json.loads((out / "runs" / ppo / "train.json").read_text())
    assert train["instance_seeds"] == [TRAIN_SEED_STRIDE, TRAIN_SEED_STRIDE + 1]
    assert train["overrides"] == {"residual": "pid", "residual_scale": 0.1}
    lagrangian = json.loads((out / "runs" / lag / "run.json").read_text())["lagrangian"]
    assert lagrangian and len(lagrangian[0]) == 3
    with open(out / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows) == len(benchmark.REFERENCES) + 4
    pid = next(r for r in table if r["algo"] == "pid")
    zero = next(r for r in table if r["algo"] == "zero")
    assert float(pid["score"]) == 1.0 and float(zero["score"]) == 0.0
    agents = [r for r in table if r["variant"] == "residual"]
    assert len(agents) == 4 and all(np.isfinite(float(r["score"])) for r in agents)
    text = (out / "results.md").read_text()
    assert all(label in text for label in benchmark.REFERENCE_LABELS.values())
    assert "ppo x2 (residual)" in text and "ppo-lagrangian x2 (residual)" in text
    assert "IQM" in text
    for name in (
        "performance_profile.png",
        "learning_curves.png",
        "lagrangian_cost.png",
        "budget_curves.png",
    ):
        assert (out / name).stat().st_size > 1000
    # Resumed: nothing is trained again.
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/model.zip")}
    logs: list[str] = []
    benchmark.run(config, log=logs.append)
    assert any("resuming: 4 of 4" in line for line in logs)
    assert stamps == {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/model.zip")}
    # The agent loads like any other.
    from gimbal_gym.agents import load_agent

    agent = load_agent(out / "runs" / lag)
    assert agent.algo == "PPO-LAGRANGIAN"


@pytest.mark.slow
def test_checkpoints_leave_the_training_unchanged(tmp_path):
    # The same run with and without budget checkpoints trains the same agent.
    common = dict(
        tasks=["paper-step-dr"],
        algos=["ppo"],
        variants=["plain"],
        seeds=1,
        timesteps=512,
        num_envs=2,
        eval_instances=3,
        bootstrap_reps=100,
        plots=False,
    )
    with_points = benchmark.run(
        BenchmarkConfig(**common, out=tmp_path / "a", checkpoints=4), log=lambda _: None
    )
    without = benchmark.run(
        BenchmarkConfig(**common, out=tmp_path / "b", checkpoints=0), log=lambda _: None
    )
    learned = [[r for r in rows if r["variant"] == "plain"] for rows in (with_points, without)]
    for key in ("J", "late_breach_rate", "rmse", "rms_voltage", "validation_score"):
        assert learned[0][0][key] == learned[1][0][key], key
    name = "paper-step-dr__ppo__plain__s0__n2"
    a = json.loads((tmp_path / "a" / "runs" / name / "run.json").read_text())["budget"]
    b = json.loads((tmp_path / "b" / "runs" / name / "run.json").read_text())["budget"]
    assert [p["timesteps"] for p in a] == [0, 128, 256, 384, 512] and b == []


def test_a_batch_table_replaces_the_algorithms_values():
    small, large = benchmark.hyperparameters("ppo"), benchmark.hyperparameters("ppo", 1024)
    assert (large["n_steps"], large["batch_size"], large["n_epochs"]) == (32, 8192, 5)
    assert {k: v for k, v in large.items() if k not in ("n_steps", "batch_size", "n_epochs")} == {
        k: v for k, v in small.items() if k not in ("n_steps", "batch_size", "n_epochs")
    }
    assert benchmark.hyperparameters("sac", 1024) == benchmark.hyperparameters("sac")
    with pytest.raises(SettingsError, match="no \\[batch\\] table"):
        benchmark.hyperparameters("batch")
