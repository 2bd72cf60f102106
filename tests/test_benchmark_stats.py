"""The benchmark's statistics: rliable's resamples, the probability of improvement, the
selection by the validation late breach rate, and the committed tables from their records."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from conftest import ROOT
from gimbal_gym.experiments import benchmark
from gimbal_gym.experiments.benchmark.results import (
    best_run,
    improvement_probability,
    interval_estimates,
    result_rows,
    target_line,
)

pytest.importorskip("rliable")
PUBLISHED = ROOT / "docs" / "benchmark"


def _published():
    refs = {
        p.stem: json.loads(p.read_text()) for p in sorted((PUBLISHED / "references").glob("*.json"))
    }
    records = [json.loads(p.read_text()) for p in sorted((PUBLISHED / "runs").glob("*.json"))]
    return refs, records


def test_rliables_default_resamples():
    assert benchmark.BOOTSTRAP_REPS == 50_000
    assert benchmark.BenchmarkConfig(["t"], ["ppo"], ["plain"], 1, 1, ROOT).bootstrap_reps == 50_000


def test_probability_of_improvement():
    p, low, high = benchmark.improvement_probability([0.9, 0.8, 0.7], [0.5], reps=200)
    assert p == 1.0 and low == high == 1.0
    p, *_ = benchmark.improvement_probability([0.9, 0.1], [0.5], reps=200)
    assert p == 0.5
    p, low, high = benchmark.improvement_probability([0.9, 0.6, 0.1, 0.2], [0.5], reps=200)
    assert p == 0.5 and 0.0 <= low <= p <= high <= 1.0


def _row(seed, validation_breach, validation_score):
    return {
        "task": "t",
        "algo": "ppo",
        "variant": "plain",
        "seed": seed,
        "validation_late_breach_rate": validation_breach,
        "validation_score": validation_score,
    }


def test_the_best_run_has_the_lowest_validation_breach_rate_not_the_best_score():
    rows = [_row(0, 0.05, 1.2), _row(1, 0.01, 0.9), _row(2, 0.01, 1.0), _row(3, 0.02, 2.0)]
    assert best_run(rows, "t")["seed"] == 2  # lowest rate; the score breaks the tie


def test_the_published_records_aggregate_into_the_tables():
    refs, records = _published()
    rows = result_rows(refs, records)
    # results.csv: every column it holds is the records' (the validation breach rate is
    # a column of the current aggregation).
    with open(PUBLISHED / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(rows)
    for got, want in zip(table, rows, strict=True):
        for key in got:
            value = want[key]
            if isinstance(value, float):
                assert math.isclose(float(got[key]), value, rel_tol=0, abs_tol=0), key
            else:
                assert got[key] == str(value), key
    # results.md as the current aggregation writes it (few resamples here; the command
    # uses BOOTSTRAP_REPS): IQM and CI of every primary figure, the probability of
    # improvement, no best-seed test score, the best run by the validation breach rate.
    text = benchmark.summary_markdown(refs, rows, reps=50)
    assert "best seed" not in text and "50 resamples" in text
    assert "P(better than ADRC)" in text and "P(better than PID)" in text
    for task in refs:
        best = best_run(rows, task)
        assert best["validation_late_breach_rate"] == min(
            r["validation_late_breach_rate"]
            for r in rows
            if r["task"] == task and r["variant"] != "reference"
        )
        reference = {
            r["algo"]: r for r in rows if r["task"] == task and r["variant"] == "reference"
        }
        members = [
            r
            for r in rows
            if (r["task"], r["algo"], r["variant"]) == (task, best["algo"], best["variant"])
        ]
        assert target_line(task, best, reference, members, 50) in text
        row = next(line for line in text.splitlines() if line.startswith("| ppo (residual) |"))
        assert row.count("[") == 6  # score, 3 figures, 2 probabilities


@pytest.mark.parametrize("n", [3, 5, 10])
def test_vectorized_statistics_agree_with_rliable(n):
    # The tables' IQM, probability of improvement and their bootstrap CIs use rliable's
    # definitions on all resamples at once; rliable's own (slow) implementation gives the
    # same point estimates and, up to the resampling noise (a discrete distribution of few
    # runs), the same intervals.
    from rliable import library as rly
    from rliable import metrics

    rng = np.random.default_rng(n)
    x = rng.normal(0.05, 0.01, n)
    iqm, low, high = interval_estimates(list(x), 50_000)
    data = {"x": x.reshape(-1, 1)}
    point, ci = rly.get_interval_estimates(
        data, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=4000
    )
    assert iqm == pytest.approx(point["x"][0], abs=1e-15)
    spread = x.max() - x.min()
    assert abs(low - ci["x"][0][0]) <= 0.15 * spread
    assert abs(high - ci["x"][1][0]) <= 0.15 * spread
    p, p_low, p_high = improvement_probability(list(-x), [-0.05], 50_000)
    ref = np.array([[-0.05]])
    point, ci = rly.get_interval_estimates(
        {"p": [(-x).reshape(-1, 1), ref]},
        lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
        reps=4000,
    )
    assert p == pytest.approx(point["p"][0], abs=1e-12)
    assert abs(p_low - ci["p"][0][0]) <= 0.1 and abs(p_high - ci["p"][1][0]) <= 0.1
