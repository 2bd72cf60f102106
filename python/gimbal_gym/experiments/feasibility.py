"""The PPC feasibility map: where in (control period, envelope width) PPC can hold the
rate envelope, measured against the analytic boundary of the reproduce report.

    gimbal-gym reproduce --feasibility --out docs/reproduce/feasibility

The report's argument: a proportional barrier law holds the friction torque F_f(1) of the
step's operating point inside |e1| < delta1 h_inf1 only with a local gain of at least
2.233 F_f / (delta1 h_inf1), while the rate integrator sampled at T is unstable above
2 J_L / T. So PPC needs delta1 h_inf1 > 2.233 F_f T / (2 J_L) (0.202 rad/s at 1 ms). The
map tests it: for every control period ``DTS`` and steady envelope width ``WIDTHS`` (the
scenarios' h_inf1 set to the width, delta1 = 1, amplitude 1 rad/s), PPC is retuned with
the gain search of :mod:`gimbal_gym.tuning` (the same cost as ``benchmarks/tune.py``, on
a reduced budget that is the same for every cell) and its breach rate after 0.5 s is
measured on ``paper-step`` and ``paper-step-dr``; where the step task is held, the sine
tasks ``paper-sine`` and ``paper-sine-dr`` are run with the same gains.

Cells are stored one JSON file each under ``OUT/cells/`` as they finish, so an interrupted
run resumes where it stopped (a stored cell is reused only if its settings match).
Outputs: ``feasibility.md`` (settings, table, verdict), ``feasibility.csv`` and
``feasibility.png`` (heatmaps with the analytic boundary).
"""

from __future__ import annotations

import csv
import json
import math
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import Simulator, __version__, provenance
from gimbal_gym.envs import load_scenario
from gimbal_gym.figures import pyplot
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import ReferencePolicy, rollout
from gimbal_gym.tuning import SEARCHES, search

#: Control periods of the map, s.
DTS = (1e-3, 5e-4, 2e-4, 1e-4, 5e-5)
#: Steady envelope half-widths delta1 h_inf1, fractions of the 1 rad/s amplitude.
WIDTHS = (0.03, 0.05, 0.10, 0.20, 0.40)
#: Step tasks of the map and the sine tasks run where the step task is held.
STEP_TASKS = ("paper-step", "paper-step-dr")
SINE_TASKS = ("paper-sine", "paper-sine-dr")
#: A task is held where PPC's mean breach rate after 0.5 s is below this.
HELD = 1e-3


@dataclass(frozen=True)
class Settings:
    """The budget of every cell (the same for all)."""

    #: Episode length, s: 0.5 s of transient and then one whole period (2.09 s) of the
    #: 3 rad/s carrier disturbance, whose trough on the step task brings the relative
    #: rate to zero.
    episode_seconds: float = 2.6
    #: The search's candidates per generation and generations.
    candidates: int = 16
    generations: int = 8
    #: Perturbed plants of the search besides the nominal one.
    robust_draws: int = 2
    #: Instances of each randomized task's check (seeds 0, 1, ...); nominal tasks use one
    #: instance (their instances are identical).
    check_envs: int = 16
    seed: int = 0


def least_gain_factor() -> float:
    """cosh^2(x*) / x* with x* the root of 2 x tanh x = 1 (see ``PpcParams::default``)."""
    lo, hi = 0.1, 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 2 * mid * math.tanh(mid) < 1 else (lo, mid)
    x = 0.5 * (lo + hi)
    return math.cosh(x) ** 2 / x


def control_period_analysis(h_steady: float, dt: float) -> dict[str, float]:
    """The numbers behind PPC's failure at a period ``dt`` (see the report)."""
    p = Simulator(1).plant_params(0)
    v = 1.0  # steady relative rate on the step, rad/s: x1 = 1 plus a zero-mean disturbance
    friction = p["F_c"] + (p["F_s"] - p["F_c"]) * math.exp(-((v / p["v_s"]) ** 2)) + p["B_v"] * v
    least_gain = least_gain_factor() * friction / h_steady
    limit = 2.0 * p["J_L"] / dt
    return {
        "friction": friction,
        "least_gain": least_gain,
        "limit": limit,
        "needed_bound": least_gain_factor() * friction * dt / (2.0 * p["J_L"]),
        "J_L": p["J_L"],
    }


def boundary(dt: float) -> float:
    """The analytic least steady width delta1 h_inf1 (rad/s) at control period ``dt``."""
    return control_period_analysis(0.03, dt)["needed_bound"]


def _cell_name(dt: float, width: float) -> str:
    return f"dt{dt * 1e3:g}ms-width{width * 100:g}pct.json"


def _check(
    policy: ReferencePolicy,
    task: str,
    overrides: Mapping[str, Any],
    settings: Settings,
    threads: int | None,
) -> dict[str, float]:
    randomized = task.endswith("-dr")
    run = rollout(
        policy,
        task,
        num_envs=settings.check_envs if randomized else 1,
        seed=settings.seed,
        num_threads=threads,
        fields=("reference", "rate", "voltage"),
        **overrides,
    )
    # The late breach rate of gimbal_gym.metrics (NaN if an episode ends by 0.5 s); the
    # RMS voltage over every sample of every (instance, axis), from each run's RMS (all
    # runs have the same length).
    m = rollout_metrics(run)
    rate = m["late_breach_rate"]
    return {
        "late_breach_rate": float(rate.mean()),
        "late_breach_rate_worst": float(rate.max()),
        "rms_voltage": float(np.sqrt(np.mean(np.square(m["rms_voltage"])))),
    }


def cell(dt: float, width: float, settings: Settings, threads: int | None) -> dict[str, Any]:
    """Tune PPC for one (dt, width) and measure it on the step tasks (and on the sine
    tasks where ``paper-step`` is held)."""
    started = time.perf_counter()
    overrides = {
        "dt": dt,
        "h_inf1": width,
        "delta1": 1.0,
        "episode_seconds": settings.episode_seconds,
    }
    found = search(
        SEARCHES["ppc"],
        scenario="paper-step",
        candidates=settings.candidates,
        generations=settings.generations,
        robust_draws=settings.robust_draws,
        seed=settings.seed,
        overrides=overrides,
        num_threads=threads,
    )
    policy = SEARCHES["ppc"].hand_designed()
    policy.set_params(**found["params"])
    tasks = {t: _check(policy, t, overrides, settings, threads) for t in STEP_TASKS}
    if tasks["paper-step"]["late_breach_rate"] < HELD:
        tasks |= {t: _check(policy, t, overrides, settings, threads) for t in SINE_TASKS}
    return {
        "dt": dt,
        "width": width,
        "boundary": boundary(dt),
        "settings": asdict(settings),
        "version": __version__,
        "params": found["params"],
        "objective": found["objective"],
        "tasks": tasks,
        "seconds": time.perf_counter() - started,
    }


def run_map(
    out: Path,
    settings: Settings = Settings(),
    *,
    dts: Iterable[float] = DTS,
    widths: Iterable[float] = WIDTHS,
    num_threads: int | None = None,
    plots: bool = True,
    progress: Callable[..., Any] | None = None,
) -> list[dict[str, Any]]:
    """Every cell, computed or reused from ``out/cells``; writes the outputs (the PNG only
    with ``plots``)."""
    store = out / "cells"
    store.mkdir(parents=True, exist_ok=True)
    # The costly cells (short periods) first, so the remaining time shrinks fastest.
    jobs = [(dt, w) for dt in sorted(dts) for w in widths]
    iterator: Any = progress(jobs, desc="feasibility", unit="cell") if progress else jobs
    cells = []
    for dt, width in iterator:
        path = store / _cell_name(dt, width)
        stored = json.loads(path.read_text(encoding="utf-8")) if path.exists() else None
        if stored is None or stored.get("settings") != asdict(settings):
            stored = cell(dt, width, settings, num_threads)
            path.write_text(json.dumps(stored, indent=1), encoding="utf-8")
        cells.append(stored)
    write(cells, settings, out, plots)
    return cells


def _held(c: Mapping[str, Any], task: str) -> bool | None:
    t = c["tasks"].get(task)
    return None if t is None else t["late_breach_rate"] < HELD


def verdict(cells: list[dict[str, Any]]) -> list[str]:
    """Does the simulation confirm the boundary, and where not: one line per step task.

    The boundary is derived for the nominal plant; with perturbation p the multiplier s_J
    of 1/J_L reaches 1 + p, which lowers the sampled loop's stability limit
    2 J_L / (s_J T) and so raises the least width by up to 1 + p times."""

    def name(c: Mapping[str, Any]) -> str:
        return f"({c['dt'] * 1e3:g} ms, {c['width'] * 100:g} %)"

    lines = []
    for task in STEP_TASKS:
        scale = 1.0 + float(tomllib.loads(load_scenario(task)).get("perturbation", 0.0))
        feasible = [c for c in cells if c["width"] > scale * c["boundary"]]
        infeasible = [c for c in cells if c["width"] <= scale * c["boundary"]]
        held_feasible = [c for c in feasible if _held(c, task)]
        held_infeasible = [c for c in infeasible if _held(c, task)]
        which = "boundary" if scale == 1.0 else f"boundary x {scale:g} (the stiffest draw)"
        line = (
            f"* `{task}`, against the {which}: of the {len(infeasible)} cells it calls "
            f"infeasible, {len(infeasible) - len(held_infeasible)} were not held"
        )
        if held_infeasible:
            line += " (held nonetheless: " + ", ".join(map(name, held_infeasible)) + ")"
        line += f"; of the {len(feasible)} it calls feasible, {len(held_feasible)} were held"
        missed = [c for c in feasible if not _held(c, task)]
        if missed:
            line += "; not held: " + ", ".join(
                f"{name(c)} at {c['tasks'][task]['late_breach_rate']:.3g} (worst "
                f"instance {c['tasks'][task]['late_breach_rate_worst']:.3g})"
                for c in missed
            )
        lines.append(line + ".")
    return lines


def write(cells: list[dict[str, Any]], settings: Settings, out: Path, plots: bool = True) -> None:
    """feasibility.csv, feasibility.png (with ``plots``) and feasibility.md."""
    tasks = STEP_TASKS + SINE_TASKS
    with open(out / "feasibility.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "dt_s",
                "width_rad_s",
                "boundary_rad_s",
                "task",
                "late_breach_rate",
                "late_breach_rate_worst",
                "rms_voltage",
                *SEARCHES["ppc"].bounds,
            ]
        )
        for c in cells:
            for task in tasks:
                if task in c["tasks"]:
                    t = c["tasks"][task]
                    writer.writerow(
                        [
                            c["dt"],
                            c["width"],
                            c["boundary"],
                            task,
                            t["late_breach_rate"],
                            t["late_breach_rate_worst"],
                            t["rms_voltage"],
                            *(c["params"][k] for k in SEARCHES["ppc"].bounds),
                        ]
                    )
    if plots:
        _plot(cells, out / "feasibility.png")
    dts = sorted({c["dt"] for c in cells}, reverse=True)
    command = "gimbal-gym reproduce --feasibility"
    provenance.write_sidecar(out / "feasibility.csv", command)
    widths = sorted({c["width"] for c in cells})
    by = {(c["dt"], c["width"]): c for c in cells}
    lines = [
        "# Where PPC can work: the feasibility map",
        "",
        provenance.line(command) + " Every number is computed by that command.",
        "",
        "PPC's breach rate after 0.5 s (fraction of samples with |e1| >= delta1 h1(t), mean "
        "over instances and axes) with its gains retuned in every cell. Steady envelope width "
        "delta1 h_inf1 as % of the 1 rad/s amplitude (delta1 = 1, h_inf1 = width; kappa1 and "
        "theta1 the scenarios'). Analytic boundary (reproduce report): PPC needs "
        "delta1 h_inf1 > 2.233 F_f(1) T / (2 J_L) "
        f"= {boundary(1e-3):.3g} rad/s x T / 1 ms.",
        "",
        "## Budget (the same for every cell)",
        "",
        f"* Search: `gimbal_gym.tuning.search` (the cross-entropy search and cost of "
        f"`benchmarks/tune.py`: ITAE + 1 rad·s per breached sample, on `paper-step`, its "
        f"nominal plant and {settings.robust_draws} perturbed plants) with "
        f"{settings.candidates} candidates x {settings.generations} generations = "
        f"{settings.candidates * settings.generations} evaluations per cell (the default "
        "gains used 1536, on 8 perturbed plants), seed "
        f"{settings.seed}, from the core's hand-designed PPC.",
        f"* Episodes of {settings.episode_seconds:g} s (0.5 s transient, then one whole "
        "period of the carrier disturbance).",
        f"* Checks: {settings.check_envs} instances of each randomized task (seeds "
        f"{settings.seed}..{settings.seed + settings.check_envs - 1}, disjoint from the "
        "search's plants), one of each nominal task. The sine tasks run only where "
        f"`paper-step` is held (breach rate after 0.5 s < {HELD:g}).",
        "",
        "## Verdict",
        "",
        *verdict(cells),
        "",
        "## Table",
        "",
        "Breach rate after 0.5 s; `paper-step-dr` and `paper-sine-dr` as mean / worst "
        "instance; bold where held; * marks the cells the boundary predicts feasible.",
        "",
    ]
    for task in tasks:
        lines += [f"### {task}", ""]
        lines.append("| width | " + " | ".join(f"{dt * 1e3:g} ms" for dt in dts) + " |")
        lines.append("|---" * (len(dts) + 1) + "|")
        for w in widths:
            row = [f"{w * 100:g} %"]
            for dt in dts:
                found = by.get((dt, w))
                t = None if found is None else found["tasks"].get(task)
                if t is None:
                    row.append("—")
                    continue
                text = f"{t['late_breach_rate']:.3g}"
                if task.endswith("-dr"):
                    text += f" / {t['late_breach_rate_worst']:.3g}"
                if t["late_breach_rate"] < HELD:
                    text = f"**{text}**"
                if found is not None and w > found["boundary"]:
                    text += " *"
                row.append(text)
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    lines += [
        *(["![feasibility.png](feasibility.png)", ""] if plots else []),
        f"Wall time of the cells: {sum(c['seconds'] for c in cells):.0f} s.",
        "",
    ]
    (out / "feasibility.md").write_text("\n".join(lines), encoding="utf-8")


def _plot(cells: list[dict[str, Any]], path: Path) -> None:
    plt = pyplot()
    dts = sorted({c["dt"] for c in cells})
    widths = sorted({c["width"] for c in cells})
    by = {(c["dt"], c["width"]): c for c in cells}
    tasks = [t for t in STEP_TASKS + SINE_TASKS if any(t in c["tasks"] for c in cells)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 4.0), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        grid = np.full((len(widths), len(dts)), np.nan)
        for i, w in enumerate(widths):
            for j, dt in enumerate(dts):
                t = by.get((dt, w), {}).get("tasks", {}).get(task)
                if t is not None:
                    grid[i, j] = t["late_breach_rate"]
        image = ax.imshow(grid, origin="lower", cmap="magma_r", vmin=0.0, vmax=1.0, aspect="auto")
        for i in range(len(widths)):
            for j in range(len(dts)):
                if not math.isnan(grid[i, j]):
                    ax.text(
                        j,
                        i,
                        f"{grid[i, j]:.2g}",
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white" if grid[i, j] > 0.5 else "black",
                    )
        # The boundary as the edge between the cells it calls infeasible and feasible
        # (solid), and its exact value (dashed, log-linear between the cells' rows).
        scale = 1.0 + float(tomllib.loads(load_scenario(task)).get("perturbation", 0.0))
        edges = [(1.0, "-", "analytic boundary")]
        if scale != 1.0:
            edges.append((scale, ":", f"boundary x {scale:g} (stiffest draw)"))
        for factor, style, label in edges:
            edge_x, edge_y = [], []
            for j, dt in enumerate(dts):
                first = sum(w <= factor * boundary(dt) for w in widths)
                edge_x += [j - 0.5, j + 0.5]
                edge_y += [first - 0.5, first - 0.5]
            ax.plot(edge_x, edge_y, style, color="tab:cyan", lw=2.5, label=label)
        fine = np.geomspace(dts[0], dts[-1], 200)
        x = np.interp(np.log(fine), np.log(dts), np.arange(len(dts)))
        y = np.interp(
            np.log([boundary(d) for d in fine]),
            np.log(widths),
            np.arange(len(widths)),
            left=-0.5,
            right=len(widths) - 0.5,
        )
        ax.plot(x, y, "--", color="tab:cyan", lw=1.0, label="boundary value")
        ax.set_xticks(range(len(dts)), [f"{d * 1e3:g}" for d in dts])
        ax.set_yticks(range(len(widths)), [f"{w * 100:g}" for w in widths])
        ax.set_xlabel("control period T, ms")
        if ax is axes[0][0]:
            ax.set_ylabel("steady width delta1 h_inf1, % of amplitude")
        ax.set_title(f"{task}: breach rate after 0.5 s", fontsize=9)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=7, ncol=2)
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
