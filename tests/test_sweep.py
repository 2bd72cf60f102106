"""gimbal-gym sweep: tidy results, resume, determinism (threads, seeds, Ray), bad input."""

import csv
import json

import numpy as np
import pytest

import gimbal_gym.experiments.sweep as sweep_module
from conftest import ROOT
from gimbal_gym import ScenarioError, UnknownNameError
from gimbal_gym.cli.main import main
from gimbal_gym.experiments.comparison import instance_seeds
from gimbal_gym.experiments.settings import SettingsError
from gimbal_gym.experiments.stats import METRICS, describe, instance_metrics
from gimbal_gym.experiments.sweep import SweepConfig, parse_grid
from gimbal_gym.experiments.sweep import run as sweep
from gimbal_gym.policies import PID, rollout
from gimbal_gym.seeds import DEFAULT_SEEDS

AGENT = ROOT / "agents" / "ppo-paper-step-dr"
TINY = {"episode_seconds": 0.6}
GRID = {"perturbation": [0.0, 0.5], "disturbance_omega": [3.0, 30.0]}


def config(out, **changes):
    settings = {
        "scenario": "paper-step-dr",
        "policies": ["ppc", "pid"],
        "grid": GRID,
        "out": out,
        "overrides": dict(TINY),
        "num_envs": 3,
        "plots": False,
    }
    settings.update(changes)
    return SweepConfig(**settings)


def quiet(_):
    pass


def test_sweep_writes_one_tidy_table_csv_and_parquet(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = [
        "sweep",
        "--scenario",
        "paper-step-dr",
        "--policy",
        "ppc",
        "--policy",
        "pid",
        "--grid",
        "perturbation=0,0.5",
        "--grid",
        "disturbance_omega=3,30",
        "--set",
        "episode_seconds=0.6",
        "--num-envs",
        "3",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for name in ("results.csv", "results.parquet", "summary.md", "sweep.png", "sweep.json"):
        assert (out / name).stat().st_size > 0, name
    assert len(list((out / "cells").glob("*.json"))) == 8
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * 2 * len(METRICS)
    assert list(rows[0])[:4] == ["perturbation", "disturbance_omega", "policy", "metric"]
    import pyarrow.parquet as pq

    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == len(rows)
    for a, b in zip(rows, table, strict=True):
        assert a["policy"] == b["policy"] and a["metric"] == b["metric"]
        assert float(a["perturbation"]) == b["perturbation"]
        assert float(a["mean"]) == b["mean"] or (np.isnan(b["mean"]) and a["mean"] == "nan")
    # A cell is exactly what evaluate computes for that point: PID at (0.5, 30 rad/s).
    seeds = instance_seeds(DEFAULT_SEEDS["sweep"], 3, 0)  # the sweep's default --seed
    run = rollout(
        PID(),
        "paper-step-dr",
        num_envs=3,
        seeds=seeds,
        fields=("rate_error", "reference", "rate", "voltage", "carrier_rate"),
        perturbation=0.5,
        disturbance_omega=30.0,
        **TINY,
    )
    direct = instance_metrics(run)
    cell = {
        r["metric"]: r
        for r in table
        if r["policy"] == "PID" and r["perturbation"] == 0.5 and r["disturbance_omega"] == 30
    }
    for m in METRICS:
        expected = describe(direct[m.key], m.worst)
        got = cell[m.key]
        assert got["n"] == expected["n"]
        assert got["mean"] == expected["mean"] or np.isnan(expected["mean"])
    assert "breach rate after 0.5 s" in printed and "| 0.5 | 30 |" in printed


def test_parse_grid_rejects_empty_and_malformed_grids():
    assert parse_grid(["perturbation=0,0.25", "reward=tracking,envelope"]) == {
        "perturbation": [0, 0.25],
        "reward": ["tracking", "envelope"],
    }
    for items, match in [
        ([], "at least one --grid"),
        (["perturbation"], "KEY=VALUE"),
        (["perturbation="], "KEY=VALUE"),
        (["=0,1"], "KEY=VALUE"),
        (["perturbation=0,,0.5"], "empty value"),
        (["perturbation=0,0"], "given twice"),
        (["perturbation=0", "perturbation=1"], "given twice"),
    ]:
        with pytest.raises(SettingsError, match=match):
            parse_grid(items)


def test_bad_grids_fail_before_any_work(tmp_path, capsys):
    out = tmp_path / "never"
    base = ["sweep", "--scenario", "paper-step-dr", "--policy", "pid", "--out", str(out)]
    assert main([*base, "--grid", "perturbaton=0,0.5"]) == 2
    err = capsys.readouterr().err
    assert "perturbaton" in err and "disturbance_omega" in err  # the valid keys are listed
    assert main([*base, "--grid", "perturbation=0,1.5"]) == 2
    assert "perturbation" in capsys.readouterr().err
    assert main([*base, "--grid", "perturbation=0,,1"]) == 2
    assert "empty value" in capsys.readouterr().err
    assert main([*base, "--grid", "perturbation=0", "--set", "perturbation=0.1"]) == 2
    assert "both --grid and --set" in capsys.readouterr().err
    assert main([*base, "--grid", "perturbation=0", "--policy", f"sb3:{tmp_path}"]) == 2
    assert "model.zip" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(UnknownNameError, match="scenario key"):
        sweep(config(out, grid={"nope": [1]}), log=quiet)
    with pytest.raises(ScenarioError):
        sweep(config(out, grid={"dt": [0.001, -1.0]}), log=quiet)
    with pytest.raises(SettingsError, match="empty"):
        sweep(config(out, grid={}), log=quiet)
    with pytest.raises(SettingsError, match="plot-metric"):
        sweep(config(out, plot_metrics=("speed",)), log=quiet)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SettingsError, match="cannot be written"):
        sweep(config(blocker / "sub"), log=quiet)
    assert not out.exists()


class SimulatedKillError(Exception):
    pass


def test_an_interrupted_sweep_resumes_without_redoing_finished_cells(tmp_path, monkeypatch):
    fresh = sweep(config(tmp_path / "fresh"), log=quiet)
    out = tmp_path / "resumed"
    real = sweep_module.compute_cell
    calls = []

    def interrupted(task):
        if len(calls) == 3:
            raise SimulatedKillError("killed")
        calls.append(task.file_name)
        return real(task)

    monkeypatch.setattr(sweep_module, "compute_cell", interrupted)
    with pytest.raises(SimulatedKillError):
        sweep(config(out), log=quiet)
    # Three finished cells on disk, no result table a resume could trust.
    assert sorted(p.name for p in (out / "cells").glob("*.json")) == sorted(calls)
    assert not (out / "results.csv").exists() and not (out / "results.parquet").exists()
    # A stray temporary file (a write cut short) is never read as a cell.
    (out / "cells" / f".{calls[0]}.abc.tmp").write_text('{"meta": ')
    monkeypatch.setattr(sweep_module, "compute_cell", lambda task: calls.append(task) or real(task))
    messages = []
    resumed = sweep(config(out), log=messages.append)
    assert len(calls) == 8  # 3 before the interruption, 5 now
    assert "resuming: 3 of 8 cells" in messages[0]
    assert json.dumps(resumed) == json.dumps(fresh)
    # A cell whose stored settings differ, or that cannot be read, is recomputed, saying so.
    cells = sorted((out / "cells").glob("*.json"))
    record = json.loads(cells[0].read_text())
    record["meta"]["seed"] = 99
    cells[0].write_text(json.dumps(record))
    cells[1].write_text("{ half a file")
    messages.clear()
    again = sweep(config(out), log=messages.append)
    assert len(calls) == 10
    assert any("recomputing 1 stored cell(s): computed with other settings" in m for m in messages)
    assert any("recomputing 1 stored cell(s): unreadable" in m for m in messages)
    assert json.dumps(again) == json.dumps(fresh)
    # Other settings (a new seed) reuse nothing, and give other results.
    messages.clear()
    other = sweep(config(out, seed=1000), log=messages.append)
    assert len(calls) == 18
    assert any("ignoring 8 cell file(s)" in m for m in messages)
    assert json.dumps(other) != json.dumps(fresh)


def means(rows):
    return np.array([r["mean"] for r in rows], dtype=np.float64)


def test_sweep_is_bitwise_identical_for_1_2_and_7_threads_and_differs_across_seeds(tmp_path):
    policies = ["ppc", "pid", f"sb3:{AGENT}"]
    grid = {"perturbation": [0.0, 0.5]}
    results = [
        sweep(
            config(tmp_path / f"t{n}", policies=policies, grid=grid, num_threads=n, num_envs=5),
            log=quiet,
        )
        for n in (1, 2, 7)
    ]
    assert json.dumps(results[0]) == json.dumps(results[1]) == json.dumps(results[2])
    assert (tmp_path / "t1" / "results.csv").read_bytes() == (
        tmp_path / "t7" / "results.csv"
    ).read_bytes()
    other = sweep(
        config(tmp_path / "s1", policies=policies, grid=grid, num_threads=2, num_envs=5, seed=1),
        log=quiet,
    )
    for label in ("PPC", "PID", results[0][-1]["policy"]):
        mine = [r for r in results[0] if r["policy"] == label and r["metric"] == "rmse"]
        theirs = [r for r in other if r["policy"] == label and r["metric"] == "rmse"]
        assert not np.array_equal(means(mine), means(theirs)), label


def test_ray_backend_gives_the_local_results(tmp_path):
    ray = pytest.importorskip("ray")
    policies = ["ppc", f"sb3:{AGENT}"]
    grid = {"perturbation": [0.0, 0.5]}
    local = sweep(config(tmp_path / "local", policies=policies, grid=grid), log=quiet)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    try:
        remote = sweep(
            config(tmp_path / "ray", policies=policies, grid=grid, backend="ray"), log=quiet
        )
    finally:
        ray.shutdown()
    assert json.dumps(remote) == json.dumps(local)
    assert (tmp_path / "ray" / "results.csv").read_bytes() == (
        tmp_path / "local" / "results.csv"
    ).read_bytes()
