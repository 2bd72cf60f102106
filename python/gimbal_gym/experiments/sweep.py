"""``gimbal-gym sweep``: policies over a grid of scenario settings, thousands of instances
per cell, resumable, locally or as Ray tasks.

    gimbal-gym sweep --scenario paper-step-dr --policy ppc --policy pid \\
        --grid perturbation=0,0.1,0.2,0.3,0.4,0.5 --grid disturbance_omega=1,3,10,30 \\
        [--num-envs 1000] [--episodes 1] [--seed 2**42] [--set KEY=VALUE ...] \\
        [--axis both|pitch|yaw] --out DIR [--backend local|ray] [--ray-address ADDRESS]

A *cell* is one point of the grid (the Cartesian product of the ``--grid`` values, applied
as scenario overrides on top of ``--set``) and one policy. Each cell runs
``num_envs x episodes`` instances in the Rust batch (the statistics pool both axes, or
take the one ``--axis`` names), seeded as in
:mod:`gimbal_gym.experiments.comparison` (the same seeds in every cell: every policy and every grid
point faces the same underlying draws, common random numbers), and reduces every metric of
:data:`gimbal_gym.experiments.stats.METRICS` to n, mean, std, worst, 95 % CI and NaN share.

Into ``DIR``:

* ``cells/<policy>-<hash>.json``: one finished cell, written atomically (a temporary file,
  then ``os.replace``), with the settings that produced it: scenario name and SHA-256 of its
  TOML text, overrides, the cell's grid values, the policy's identity (gains, or the
  SHA-256 of an agent's model and normalization files), seed, num_envs, episodes and the
  gimbal-gym version. The name hashes those settings; a rerun reuses a cell only when its
  stored settings equal the ones it would compute with, and recomputes (and says so) any
  that do not or cannot be read. An interrupted sweep therefore resumes where it stopped.
* ``results.csv`` and ``results.parquet``: the tidy table, one row per (grid point, policy,
  metric), columns the grid keys, ``policy``, ``metric``, ``unit``, ``worst_is``, ``n``,
  ``mean``, ``std``, ``worst``, ``ci95_low``, ``ci95_high``, ``nan_fraction``; written
  (atomically) only once every cell is done, and removed when a sweep starts.
* ``summary.md``: per plotted metric, the mean of every policy at every grid point;
  ``sweep.png``: heatmaps over the first two grid keys (mean over any further keys) or, for
  one key, curves with 95 % CIs; ``sweep.json``: the command and settings.

``--backend ray`` runs each cell as a Ray task (``ray.init(address=--ray-address)``, a
local Ray when none is given, or the one already initialized); results are identical to
the local backend's, bit for bit, as they are for any ``--num-threads``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import re
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import __version__
from gimbal_gym._core import GimbalError
from gimbal_gym.envs import load_scenario
from gimbal_gym.experiments.backends import run_on_ray
from gimbal_gym.experiments.comparison import (
    PolicySpec,
    check_compatible,
    parse_policies,
    policy_overrides,
    run_metrics_of,
)
from gimbal_gym.experiments.extras import require
from gimbal_gym.experiments.settings import (
    SettingsError,
    check_output_dir,
    check_scenario,
    parse_assignment,
    parse_value,
    write_atomic,
)
from gimbal_gym.experiments.stats import METRICS, describe
from gimbal_gym.figures import pyplot
from gimbal_gym.seeds import DEFAULT_SEEDS

__all__ = [
    "BACKENDS",
    "SWEEP_AXES",
    "CellTask",
    "SweepConfig",
    "compute_cell",
    "parse_grid",
    "run",
]

BACKENDS = ("local", "ray")
#: ``--axis`` choices; the metric columns are (pitch, yaw).
SWEEP_AXES = ("both", "pitch", "yaw")
#: Metrics of summary.md and sweep.png unless --plot-metric says otherwise.
PLOT_METRICS = ("late_breach_rate", "rmse", "rms_voltage")
RESULT_FILES = ("results.csv", "results.parquet", "summary.md", "sweep.png")
_STAT_COLUMNS = ("n", "mean", "std", "worst", "ci95_low", "ci95_high", "nan_fraction")


@dataclass
class SweepConfig:
    """What ``gimbal-gym sweep`` does (see the module docs). ``grid`` maps each scenario
    key to its values, in order."""

    scenario: str
    policies: list[str]
    grid: dict[str, list[Any]]
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 1000
    episodes: int = 1
    seed: int = DEFAULT_SEEDS["sweep"]
    num_threads: int | None = None
    backend: str = "local"
    ray_address: str | None = None
    plot_metrics: tuple[str, ...] = PLOT_METRICS
    plots: bool = True
    command: str = "gimbal-gym sweep"
    #: Which axis the statistics describe: "both" (pooled), "pitch" or "yaw".
    axis: str = "both"


@dataclass
class CellTask:
    """One cell to compute: everything a worker needs, with no file access (the scenario
    travels as text, an agent as bytes inside its PolicySpec)."""

    meta: dict[str, Any]
    scenario_text: str
    overrides: dict[str, Any]
    policy: PolicySpec
    num_threads: int | None

    @property
    def file_name(self) -> str:
        """``cells/`` file name: the policy label and a hash of the settings."""
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", self.policy.label).strip("-") or "policy"
        return f"{slug}-{settings_hash(self.meta)[:20]}.json"


def settings_hash(meta: dict[str, Any]) -> str:
    """SHA-256 of a cell's settings (canonical JSON)."""
    return hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["perturbation=0,0.1", "disturbance_omega=1,3"]`` -> ``{key: [values]}``; values
    are read as TOML scalars (numbers, true/false, strings).

    Raises:
        SettingsError: no grid, a malformed item, an empty value list or value, a key or a
            value given twice.
    """
    if not items:
        raise SettingsError("give at least one --grid KEY=V1,V2,... (e.g. perturbation=0,0.25,0.5)")
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, text = parse_assignment(item, "--grid")
        if key in grid:
            raise SettingsError(f"--grid {key} is given twice; list all its values in one")
        parts = [p.strip() for p in text.split(",")]
        if any(not p for p in parts):
            raise SettingsError(f"--grid {item!r}: an empty value (expected {key}=V1,V2,...)")
        values = [parse_value(p) for p in parts]
        if any(isinstance(v, dict | list) for v in values):
            raise SettingsError(f"--grid {item!r}: values must be numbers, booleans or strings")
        if len({json.dumps(v) for v in values}) != len(values):
            raise SettingsError(f"--grid {item!r}: a value is given twice")
        grid[key] = values
    return grid


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The Cartesian product of the grid, first key slowest."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def validate(config: SweepConfig) -> tuple[list[CellTask], list[PolicySpec]]:
    """Every check before any rollout: sizes, backend (and that Ray imports), every grid
    point as a scenario (key and value), every policy against every point's observation,
    the output directory, pyarrow for Parquet. Returns the cells to compute.

    Raises:
        SettingsError, AgentError, UnknownNameError, ScenarioError.
    """
    if config.num_envs < 1 or config.episodes < 1:
        raise SettingsError("--num-envs and --episodes must be >= 1")
    if config.seed < 0:
        raise SettingsError(f"--seed must be >= 0, got {config.seed}")
    if config.axis not in SWEEP_AXES:
        raise SettingsError(f"--axis {config.axis!r}: choose one of {', '.join(SWEEP_AXES)}")
    if config.backend not in BACKENDS:
        raise SettingsError(f"--backend {config.backend!r}: choose one of {', '.join(BACKENDS)}")
    if not config.grid or any(not v for v in config.grid.values()):
        raise SettingsError("the grid is empty: give --grid KEY=V1,V2,...")
    clash = sorted(set(config.grid) & set(config.overrides))
    if clash:
        raise SettingsError(f"{clash} are both --grid and --set keys; give each key once")
    unknown = sorted(set(config.plot_metrics) - {m.key for m in METRICS})
    if unknown:
        raise SettingsError(
            f"--plot-metric {unknown}: valid metrics are {', '.join(m.key for m in METRICS)}"
        )
    text = load_scenario(config.scenario)
    check_scenario(config.scenario, config.overrides)
    points = grid_points(config.grid)
    obs_dims = []
    for point in points:
        try:
            _, obs_dim = check_scenario(config.scenario, {**config.overrides, **point})
        except GimbalError as e:
            raise type(e)(f"--grid point {point}: {e}") from e
        obs_dims.append(obs_dim)
    specs = parse_policies(
        config.policies, obs_dims[0], config.scenario, overrides=config.overrides, seed=config.seed
    )
    for spec in specs:
        for point, obs_dim in zip(points, obs_dims, strict=True):
            if spec.kind == "sb3":
                if spec.recorded:  # its train.json options may change the observation
                    own = policy_overrides(spec, {**config.overrides, **point})
                    _, obs_dim = check_scenario(config.scenario, own)
                spec.agent().check(obs_dim, f"grid point {point}")
            else:
                try:
                    check_compatible(spec, config.scenario, {**config.overrides, **point})
                except SettingsError as e:
                    raise SettingsError(f"--grid point {point}: {e}") from e
    require("gimbal-gym sweep (Parquet results)", "sweep", "pyarrow")
    if config.plots:
        require("gimbal-gym sweep", "sweep", "matplotlib", instead="--no-plots")
    if config.backend == "ray":
        require("--backend ray", "ray", "ray", instead="--backend local")
    check_output_dir(config.out)
    base = {
        "scenario": config.scenario,
        "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "overrides": config.overrides,
        "seed": config.seed,
        "num_envs": config.num_envs,
        "episodes": config.episodes,
        "gimbal_gym": __version__,
    }
    if config.axis != "both":  # pooled cells keep the settings (and names) they had
        base["axis"] = config.axis
    threads = config.num_threads if config.backend == "local" else config.num_threads or 1
    tasks = [
        CellTask(
            meta={**base, "cell": point, "policy": spec.identity},
            scenario_text=text,
            overrides={**config.overrides, **point},
            policy=spec,
            num_threads=threads,
        )
        for point in points
        for spec in specs
    ]
    return tasks, specs


def compute_cell(task: CellTask) -> dict[str, Any]:
    """Runs one cell and returns its record: the settings (``meta``) and one summary row
    per metric. A module-level function, so Ray workers import it."""
    with tempfile.TemporaryDirectory(prefix="gimbal-sweep-") as tmp:
        path = Path(tmp) / "scenario.toml"
        path.write_text(task.scenario_text, encoding="utf-8")
        meta = task.meta
        values, _ = run_metrics_of(
            task.policy,
            path,
            task.overrides,
            seed=meta["seed"],
            num_envs=meta["num_envs"],
            episodes=meta["episodes"],
            num_threads=task.num_threads,
        )
    if "axis" in meta:
        column = SWEEP_AXES.index(meta["axis"]) - 1
        values = {key: v[:, column] for key, v in values.items()}
    rows = [{"metric": m.key, **describe(values[m.key], m.worst)} for m in METRICS]
    return {"meta": meta, "label": task.policy.label, "rows": rows}


def _read_cell(path: Path, meta: dict[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """A stored cell if it holds results of exactly ``meta``; else None and why not."""
    if not path.is_file():
        return None, ""
    try:
        record = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as e:
        return None, f"unreadable ({e})"
    if not isinstance(record, dict) or record.get("meta") != json.loads(json.dumps(meta)):
        return None, "computed with other settings"
    rows = record.get("rows")
    if not isinstance(rows, list) or [r.get("metric") for r in rows] != [m.key for m in METRICS]:
        return None, "incomplete"
    return record, ""


def _write_cell(path: Path, record: dict[str, Any]) -> None:
    write_atomic(path, (json.dumps(record, indent=1) + "\n").encode())


def _run_local(tasks: Iterable[CellTask], done: Callable[[CellTask, dict[str, Any]], None]) -> None:
    for task in tasks:
        done(task, compute_cell(task))


def run(
    config: SweepConfig,
    progress: Callable[..., Any] | None = None,
    log: Callable[[str], Any] = print,
) -> list[dict[str, Any]]:
    """Validates, computes the cells not already on disk, and writes the results; returns
    the tidy rows (see the module docs)."""
    tasks, specs = validate(config)
    out = Path(config.out)
    cells_dir = out / "cells"
    cells_dir.mkdir(exist_ok=True)
    for name in RESULT_FILES:
        (out / name).unlink(missing_ok=True)
    write_atomic(
        out / "sweep.json",
        (json.dumps(_manifest(config, specs), indent=2) + "\n").encode(),
    )
    records: dict[str, dict[str, Any]] = {}
    todo: list[CellTask] = []
    redo: dict[str, int] = {}
    for task in tasks:
        record, why = _read_cell(cells_dir / task.file_name, task.meta)
        if record is not None:
            records[task.file_name] = record
        else:
            todo.append(task)
            if why:
                redo[why] = redo.get(why, 0) + 1
    wanted = {t.file_name for t in tasks}
    others = [p for p in cells_dir.glob("*.json") if p.name not in wanted]
    if records:
        log(f"resuming: {len(records)} of {len(tasks)} cells already done in {cells_dir}")
    for why, count in redo.items():
        log(f"recomputing {count} stored cell(s): {why}")
    if others:
        log(f"ignoring {len(others)} cell file(s) in {cells_dir} from other settings")
    bar = progress(total=len(todo), desc="sweep", unit="cell") if progress and todo else None

    def done(task: CellTask, record: dict[str, Any]) -> None:
        _write_cell(cells_dir / task.file_name, record)
        records[task.file_name] = record
        if bar is not None:
            bar.set_postfix_str(f"{task.policy.label} {task.meta['cell']}", refresh=False)
            bar.update(1)

    try:
        if config.backend == "ray" and todo:
            run_on_ray(compute_cell, todo, config.ray_address, done)
        else:
            _run_local(todo, done)
    finally:
        if bar is not None:
            bar.close()
    rows = tidy_rows(config, [records[t.file_name] for t in tasks])
    write_tables(rows, config, out)
    summary = summary_markdown(rows, config, specs)
    write_atomic(out / "summary.md", (summary + "\n").encode())
    if config.plots:
        plot_sweep(rows, config, specs, out / "sweep.png")
    log(summary)
    log(
        f"wrote {out / 'results.csv'}, results.parquet, summary.md"
        + (", sweep.png" if config.plots else "")
        + f" ({len(tasks)} cells, {len(todo)} computed now)"
    )
    return rows


def _manifest(config: SweepConfig, specs: Sequence[PolicySpec]) -> dict[str, Any]:
    return {
        "command": config.command,
        "gimbal_gym": __version__,
        "scenario": config.scenario,
        "overrides": config.overrides,
        "grid": config.grid,
        "axis": config.axis,
        "policies": [{"policy": s.text, "label": s.label, **s.identity} for s in specs],
        "num_envs": config.num_envs,
        "episodes": config.episodes,
        "seed": config.seed,
        "backend": config.backend,
    }


def tidy_rows(config: SweepConfig, records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (grid point, policy, metric), in grid then policy order."""
    units = {m.key: m for m in METRICS}
    rows = []
    for record in records:
        point = record["meta"]["cell"]
        for r in record["rows"]:
            metric = units[r["metric"]]
            rows.append(
                {
                    **{key: point[key] for key in config.grid},
                    "policy": record["label"],
                    "metric": metric.key,
                    "unit": metric.unit,
                    "worst_is": metric.worst,
                    **{c: r[c] for c in _STAT_COLUMNS},
                }
            )
    return rows


def write_tables(rows: Sequence[dict[str, Any]], config: SweepConfig, out: Path) -> None:
    """results.csv (floats written exactly, as repr) and results.parquet, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(rows[0]) if rows else []
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    write_atomic(out / "results.csv", text.getvalue().encode())
    table = pa.Table.from_pylist([dict(r) for r in rows])
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(out / "results.parquet", sink.getvalue().to_pybytes())


def _lookup(
    rows: Sequence[dict[str, Any]], metric: str, keys: Sequence[str]
) -> dict[tuple[Any, ...], dict[str, Any]]:
    """The rows of ``metric`` by (grid values..., policy)."""
    return {(*(r[k] for k in keys), r["policy"]): r for r in rows if r["metric"] == metric}


def summary_markdown(
    rows: Sequence[dict[str, Any]], config: SweepConfig, specs: Sequence[PolicySpec]
) -> str:
    """Per plotted metric, a table of every policy's mean at every grid point."""
    keys = list(config.grid)
    labels = [s.label for s in specs]
    n = config.num_envs * config.episodes
    lines = [
        f"Sweep of `{config.scenario}`"
        + (f" with `{json.dumps(config.overrides)}`" if config.overrides else "")
        + f" over {' x '.join(f'{k} in {config.grid[k]}' for k in keys)}: {n} instances x "
        + ("2 axes" if config.axis == "both" else f"the {config.axis} axis")
        + f" per cell (seeds {config.seed} to {config.seed + n - 1}, the same in every "
        "cell). Cells: mean over instances"
        + (" and axes" if config.axis == "both" else "")
        + " (sd in the CSV).",
        "",
    ]
    metrics = {m.key: m for m in METRICS}
    for key in config.plot_metrics:
        m = metrics[key]
        table = _lookup(rows, key, keys)
        lines += [f"**{m.heading}** ({m.unit}, mean)", ""]
        lines.append("| " + " | ".join(keys) + " | " + " | ".join(labels) + " |")
        lines.append("|" + "---|" * (len(keys) + len(labels)))
        for point in grid_points(config.grid):
            values = [point[k] for k in keys]
            cells = []
            for label in labels:
                mean = table[(*values, label)]["mean"]
                cells.append("—" if not math.isfinite(mean) else format(mean, m.spec))
            lines.append(
                "| " + " | ".join(str(v) for v in values) + " | " + " | ".join(cells) + " |"
            )
        lines.append("")
    lines.append(f"Generated by `{config.command}` (gimbal-gym {__version__}).")
    return "\n".join(lines)


def plot_sweep(
    rows: Sequence[dict[str, Any]],
    config: SweepConfig,
    specs: Sequence[PolicySpec],
    path: Path,
) -> None:
    """Heatmaps (two or more grid keys; mean over keys after the second) or curves with
    95 % CIs (one key) of the plotted metrics, every policy on the same color scale."""
    plt = pyplot()

    keys = list(config.grid)
    labels = [s.label for s in specs]
    metrics = {m.key: m for m in METRICS}
    chosen = [metrics[k] for k in config.plot_metrics]
    if len(keys) == 1:
        fig, axes = plt.subplots(
            1, len(chosen), figsize=(4.2 * len(chosen), 3.4), squeeze=False, layout="constrained"
        )
        xs = config.grid[keys[0]]
        for ax, m in zip(axes[0], chosen, strict=True):
            table = _lookup(rows, m.key, keys)
            for i, label in enumerate(labels):
                r = [table[(x, label)] for x in xs]
                mean = np.array([c["mean"] for c in r], dtype=float)
                low = np.array([c["ci95_low"] for c in r], dtype=float)
                high = np.array([c["ci95_high"] for c in r], dtype=float)
                pos = np.arange(len(xs))
                ax.errorbar(
                    pos,
                    mean,
                    yerr=[mean - low, high - mean],
                    marker="o",
                    ms=3,
                    capsize=2,
                    color=f"C{i}",
                    label=label,
                )
            ticks = [str(x) for x in xs]
            # Long values (e.g. angles in rad) would run into each other level.
            slant = 30 if max(map(len, ticks)) * len(ticks) > 40 else 0
            ax.set_xticks(np.arange(len(xs)), ticks, rotation=slant, fontsize=7)
            ax.set_xlabel(keys[0])
            ax.set_title(f"{m.heading} ({m.unit})", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
    else:
        ys, xs = config.grid[keys[0]], config.grid[keys[1]]
        fig, axes = plt.subplots(
            len(chosen),
            len(labels),
            figsize=(3.4 * len(labels) + 1.0, 2.9 * len(chosen)),
            squeeze=False,
            layout="constrained",
        )
        for row_axes, m in zip(axes, chosen, strict=True):
            grids = []
            for label in labels:
                grid = np.full((len(ys), len(xs)), np.nan)
                for i, y in enumerate(ys):
                    for j, x in enumerate(xs):
                        means = [
                            r["mean"]
                            for r in rows
                            if r["metric"] == m.key
                            and r["policy"] == label
                            and r[keys[0]] == y
                            and r[keys[1]] == x
                        ]
                        finite = [v for v in means if math.isfinite(v)]
                        grid[i, j] = float(np.mean(finite)) if finite else np.nan
                grids.append(grid)
            stacked = np.array(grids)
            vmin = float(np.nanmin(stacked)) if np.isfinite(stacked).any() else 0.0
            vmax = float(np.nanmax(stacked)) if np.isfinite(stacked).any() else 1.0
            for ax, label, grid in zip(row_axes, labels, grids, strict=True):
                image = ax.imshow(
                    grid, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax
                )
                for i in range(len(ys)):
                    for j in range(len(xs)):
                        if math.isfinite(grid[i, j]):
                            ax.text(
                                j,
                                i,
                                format(grid[i, j], ".2g"),
                                ha="center",
                                va="center",
                                fontsize=6,
                                color="w" if grid[i, j] < (vmin + vmax) / 2 else "k",
                            )
                ax.set_xticks(range(len(xs)), [str(x) for x in xs], fontsize=7)
                ax.set_yticks(range(len(ys)), [str(y) for y in ys], fontsize=7)
                ax.set_xlabel(keys[1], fontsize=8)
                ax.set_ylabel(keys[0], fontsize=8)
                ax.set_title(f"{label}: {m.heading}", fontsize=8)
            fig.colorbar(image, ax=list(row_axes), shrink=0.8, label=m.unit)
        if len(keys) > 2:
            fig.text(0.01, 0.005, f"mean over {', '.join(keys[2:])}", fontsize=7)
    n = config.num_envs * config.episodes
    axes_text = "2 axes" if config.axis == "both" else f"the {config.axis} axis"
    fig.suptitle(f"{config.scenario} sweep: {n} instances x {axes_text} per cell", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
