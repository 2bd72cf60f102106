"""The committed tables recompute from the one definition of each metric.

A sample of the figures under docs/ is recomputed from fresh rollouts with the settings
that their files record, through the code of the command that wrote them (which reads
every metric from gimbal_gym.metrics, i.e. the core's eval/metrics.rs), and compared as
written: docs/reproduce/metrics.csv (``gimbal-gym reproduce --out docs/reproduce``,
1000 instances, seed 0, 6 significant digits), rows of the feasibility map
(docs/reproduce/feasibility/feasibility.csv, PPC with the gains the row records) and the
docs/evaluate tables (metrics.csv, 9 digits, with the command and gains of evaluate.json).
Every generated page and CSV under docs/ records the command and gimbal_gym version that
wrote it (gimbal_gym.provenance).
"""

import csv
import json
import re

import numpy as np
import pytest

from conftest import ROOT
from gimbal_gym import __version__, provenance
from gimbal_gym.experiments import feasibility, reproduce
from gimbal_gym.experiments.comparison import parse_policy, run_metrics_of
from gimbal_gym.experiments.stats import METRICS, describe
from gimbal_gym.metrics import TRANSIENT_SECONDS, rollout_metrics
from gimbal_gym.policies import PPC, rollout
from gimbal_gym.tuning import SEARCHES

DOCS = ROOT / "docs"


def _rows(path, *key):
    with open(path, newline="", encoding="utf-8") as f:
        return {tuple(r[k] for k in key): r for r in csv.DictReader(f)}


@pytest.mark.parametrize(
    ("experiment", "policy"),
    [
        ("fig5-paper", "PPC"),
        ("fig5-paper", "PID"),
        ("fig5-paper-0.1ms", "PPC"),
        ("fig5-paper-0.1ms", "PPC hand-designed"),
        ("fig5-paper-0.1ms", "PID"),
        ("fig6", "PID"),
    ],
)
def test_reproduce_tables_recompute(experiment, policy):
    row = _rows(DOCS / "reproduce" / "metrics.csv", "experiment", "policy")[(experiment, policy)]
    exp = {e.name: e for e in reproduce.experiments(1000, 64, None)}[experiment]
    assert str(exp.num_envs) == row["instances"]
    result = reproduce.evaluate(exp, policy, seed=0, num_threads=None)
    got = {
        f"{key}_{w}": f"{result.summary[key][w]:.6g}"
        for key, *_ in reproduce.COLUMNS
        for w in ("mean", "worst")
    }
    assert got == {k: row[k] for k in got}


@pytest.mark.parametrize("task", ["paper-step", "paper-step-dr", "paper-sine", "paper-sine-dr"])
def test_feasibility_rows_recompute(task):
    dt, width = 0.001, 0.4
    rows = _rows(
        DOCS / "reproduce" / "feasibility" / "feasibility.csv", "dt_s", "width_rad_s", "task"
    )
    row = next(r for (d, w, t), r in rows.items() if (float(d), float(w), t) == (dt, width, task))
    settings = feasibility.Settings()
    overrides = {
        "dt": dt,
        "h_inf1": width,
        "delta1": 1.0,
        "episode_seconds": settings.episode_seconds,
    }
    policy = SEARCHES["ppc"].hand_designed()
    policy.set_params(**{k: float(row[k]) for k in SEARCHES["ppc"].bounds})
    got = feasibility._check(policy, task, overrides, settings, None)
    assert repr(got["late_breach_rate"]) == row["late_breach_rate"]
    assert repr(got["late_breach_rate_worst"]) == row["late_breach_rate_worst"]
    # The RMS over all samples, from each run's RMS: the same to rounding.
    assert got["rms_voltage"] == pytest.approx(float(row["rms_voltage"]), rel=1e-14)


@pytest.mark.parametrize(
    ("scenario", "policy"),
    # PPC and ADRC: the figures once found stale (PPC's ITAE, ADRC's worst instance).
    [("paper-step-dr", "pid"), ("paper-step-dr", "ppc"), ("paper-step-dr", "adrc")],
)
def test_evaluate_tables_recompute(scenario, policy):
    folder = DOCS / "evaluate" / scenario
    record = json.loads((folder / "evaluate.json").read_text())
    rows = _rows(folder / "metrics.csv", "policy", "metric")
    assert f"--num-envs {record['num_envs']}" in record["command"]
    spec = parse_policy(policy)
    spec.params = next(p["params"] for p in record["policies"] if p["policy"] == policy)
    values, _ = run_metrics_of(
        spec,
        scenario,
        record["overrides"],
        seed=record["seed"],
        num_envs=record["num_envs"],
        episodes=record["episodes"],
    )
    for m in METRICS:
        s = describe(values[m.key], m.worst)
        row = rows[(spec.label, m.key)]
        for c in ("mean", "std", "worst", "ci95_low", "ci95_high", "nan_fraction"):
            assert f"{s[c]:.9g}" == row[c], (m.key, c)


def test_late_breach_rate_is_the_breach_signal_after_the_transient():
    run = rollout(PPC(), "paper-step-dr", num_envs=8, seed=3, episode_seconds=1.2)
    m = rollout_metrics(run)
    late = run.time >= TRANSIENT_SECONDS
    breach = run.signals["breach"] & late[:, :, None]
    expect = breach.sum(axis=0) / late.sum(axis=0)[:, None]
    assert np.array_equal(m["late_breach_rate"], expect)
    assert m["late_breach_rate"].max() > 0  # PPC breaches on this task: not a 0 == 0 check
    nu = np.abs(run.signals["normalized_error"])
    assert np.array_equal(m["late_max_normalized_error"], np.where(late[:, :, None], nu, 0).max(0))


def test_no_late_window_is_nan_not_zero():
    run = rollout(PPC(), "paper-step", num_envs=1, episode_seconds=TRANSIENT_SECONDS)
    m = rollout_metrics(run)
    assert run.time.max() < TRANSIENT_SECONDS and m["breach_rate"].max() > 0
    assert np.isnan(m["late_breach_rate"]).all() and np.isnan(m["late_max_normalized_error"]).all()


# --- every committed table records the command and the version that made it -------------

#: ``Generated by `COMMAND` (gimbal-gym VERSION...`` (gimbal_gym.provenance.line).
RECORD = re.compile(
    r"Generated by `((?:gimbal-gym|python benchmarks/)[^`]+)` \(gimbal-gym (\d+\.\d+\.\d+)"
)
#: Generated files under docs/: every markdown page in a subdirectory (the pages directly
#: under docs/ are written by hand) and every CSV.
GENERATED_MD = sorted(p for p in DOCS.glob("*/**/*.md"))
GENERATED_CSV = sorted(DOCS.rglob("*.csv"))


def _record_of_csv(path):
    """The CSV's record: its first line (``# Generated by ...``, where its readers skip
    comments) or its provenance sidecar (gimbal_gym.provenance.record_of)."""
    first = path.read_text(encoding="utf-8").partition("\n")[0]
    if first.startswith("#"):
        found = RECORD.search(first)
        return found and {"command": found[1], "gimbal_gym": found[2]}
    return provenance.record_of(path)


def test_the_generated_files_are_found():
    names = {p.relative_to(DOCS).as_posix() for p in GENERATED_MD + GENERATED_CSV}
    assert {
        "throughput/results.md",
        "throughput/side_by_side.csv",
        "reproduce/metrics.md",
        "reproduce/metrics.csv",
    } <= names
    assert len(GENERATED_MD) >= 15 and len(GENERATED_CSV) >= 15


@pytest.mark.parametrize("path", GENERATED_MD, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_generated_page_records_its_command_and_version(path):
    found = RECORD.search(path.read_text(encoding="utf-8"))
    assert found, f"{path}: no 'Generated by `COMMAND` (gimbal-gym VERSION' line"
    assert found[2] == __version__


@pytest.mark.parametrize("path", GENERATED_CSV, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_generated_csv_records_its_command_and_version(path):
    record = _record_of_csv(path)
    assert record, f"{path}: no '# Generated by' first line and no {provenance.sidecar(path)}"
    assert record["gimbal_gym"] == __version__
    assert RECORD.match(f"Generated by `{record['command']}` (gimbal-gym {__version__}")


def test_a_table_without_its_record_fails(tmp_path):
    table = tmp_path / "results.csv"
    table.write_text("a,b\n1,2\n")
    assert _record_of_csv(table) is None
    provenance.write_sidecar(table, "gimbal-gym bench --out docs/throughput")
    assert _record_of_csv(table)["command"] == "gimbal-gym bench --out docs/throughput"
    assert not RECORD.search("Generated by `gimbal-gym benchmark` from the runs")
