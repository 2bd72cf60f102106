"""The benchmark's figures: rliable performance profiles of the score, learning curves,
and the Lagrangians' episode cost against its limit."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym.experiments.benchmark.protocol import LAGRANGIANS
from gimbal_gym.experiments.benchmark.results import run_groups
from gimbal_gym.figures import pyplot


def plot_performance_profile(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """rliable performance profiles of the normalized score, one panel per task: the
    fraction of runs scoring above tau, with stratified-bootstrap 95 % bands."""
    from rliable import library as rly

    plt = pyplot()
    groups = run_groups(rows)
    tasks = sorted({t for t, _, _ in groups})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        data = {
            (algo if variant == "plain" else f"{algo} ({variant})"): np.array(
                [[m["score"]] for m in members]
            )
            for (t, algo, variant), members in groups.items()
            if t == task
        }
        all_scores = np.concatenate([v.ravel() for v in data.values()])
        low = min(0.0, float(np.nanmin(all_scores)))
        high = max(1.2, float(np.nanmax(all_scores)))
        taus = np.linspace(low, high, 101)
        profiles, cis = rly.create_performance_profile(data, taus, reps=500)
        for i, (name, profile) in enumerate(profiles.items()):
            ax.plot(taus, profile, label=name, color=f"C{i % 10}")
            ax.fill_between(taus, cis[name][0], cis[name][1], alpha=0.15, color=f"C{i % 10}")
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_title(f"{task}: runs with score > tau (PID = 1, dashed)", fontsize=9)
        ax.set_xlabel("normalized score tau")
        ax.set_ylabel("fraction of runs")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_learning_curves(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Episode return against environment steps, median over seeds per configuration."""
    plt = pyplot()
    tasks = sorted({r["meta"]["task"] for r in records})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        configs: dict[str, list[Any]] = {}
        for r in records:
            m = r["meta"]
            if m["task"] == task and r["curve"]:
                label = m["algo"] if m["variant"] == "plain" else f"{m['algo']} ({m['variant']})"
                configs.setdefault(label, []).append(np.asarray(r["curve"], dtype=np.float64))
        for i, (label, curves) in enumerate(sorted(configs.items())):
            for j, c in enumerate(curves):
                ax.plot(
                    c[:, 0],
                    c[:, 1],
                    ".-",
                    ms=2,
                    lw=0.6,
                    alpha=0.6,
                    color=f"C{i % 10}",
                    label=label if j == 0 else None,
                )
        ax.set_title(f"{task}: training episode return (each seed)", fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return")
        ax.grid(alpha=0.3)
        if configs:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no training episode finished", ha="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_lagrangian(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Both Lagrangians: episode cost J_c against its limit, and the multiplier, per seed
    (one colour per algorithm), one column per task."""
    plt = pyplot()
    lag = [r for r in records if r["meta"]["algo"] in LAGRANGIANS and r["lagrangian"]]
    tasks = sorted({r["meta"]["task"] for r in lag})
    fig, axes = plt.subplots(
        2, len(tasks), figsize=(6 * len(tasks), 6), squeeze=False, sharex="col"
    )
    for col, task in enumerate(tasks):
        top, bottom = axes[0][col], axes[1][col]
        limits = set()
        for colour, algo in enumerate(LAGRANGIANS):
            runs = [x for x in lag if x["meta"]["task"] == task and x["meta"]["algo"] == algo]
            for i, r in enumerate(runs):
                h = np.asarray(r["lagrangian"], dtype=np.float64)
                limits.add(r["meta"]["cost_limit"])
                label = f"{algo} ({len(runs)} seeds)" if i == 0 else None
                top.plot(h[:, 0], h[:, 1], color=f"C{colour}", lw=0.8, alpha=0.6, label=label)
                bottom.plot(h[:, 0], h[:, 2], color=f"C{colour}", lw=0.8, alpha=0.6)
        for limit in sorted(limits):
            top.axhline(limit, color="k", ls="--", lw=1, label=f"limit {limit:g}")
        top.set_title(f"{task}: episode cost (breached axis-samples)", fontsize=9)
        top.set_ylabel("mean episode cost J_c")
        top.set_yscale("symlog", linthresh=10)
        top.grid(alpha=0.3)
        top.legend(fontsize=7)
        bottom.set_ylabel("Lagrange multiplier")
        bottom.set_yscale("symlog", linthresh=1)
        bottom.set_xlabel("environment steps")
        bottom.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_budget_curves(
    records: Sequence[Mapping[str, Any]],
    refs: Mapping[str, Mapping[str, Any]],
    path: Path,
) -> bool:
    """The budget curves: per task (rows), the validation score and the validation late
    breach rate of what each configuration would return if its training stopped there,
    against the training CPU-minutes and against the environment steps (columns). Each
    configuration's median over its seeds per checkpoint (the checkpoints are at the same
    fractions of every run's budget), its seeds' range shaded; the tuned references'
    validation figures as horizontal lines. False (nothing written) without checkpoints."""
    from gimbal_gym.experiments.benchmark.protocol import normalized_score, run_label

    with_budget = [r for r in records if r.get("budget")]
    if not with_budget:
        return False
    plt = pyplot()
    tasks = sorted({r["meta"]["task"] for r in with_budget})
    fig, axes = plt.subplots(len(tasks), 4, figsize=(20, 3.6 * len(tasks)), squeeze=False)
    for row, task in zip(axes, tasks, strict=True):
        ref = refs[task]
        anchors = {"zero": ref["zero"]["validation"], "pid": ref["pid"]["validation"]}
        configs: dict[str, list[Sequence[Mapping[str, Any]]]] = {}
        for r in with_budget:
            m = r["meta"]
            if m["task"] == task:
                label = f"{run_label(m['algo'], m['num_envs'])} ({m['variant']})"
                configs.setdefault(label, []).append(r["budget"])
        for i, (label, runs) in enumerate(sorted(configs.items())):
            k = min(len(points) for points in runs)
            cpu = np.array([[p["train_cpu_seconds"] / 60 for p in pts[:k]] for pts in runs])
            steps = np.array([[p["timesteps"] for p in pts[:k]] for pts in runs], dtype=float)
            score = np.array([[normalized_score(p["J"], anchors) for p in pts[:k]] for pts in runs])
            late = np.array([[p["late_breach_rate"] for p in pts[:k]] for pts in runs])
            for col, (x, y) in enumerate(
                [(cpu, score), (cpu, late), (steps, score), (steps, late)]
            ):
                ax = row[col]
                mid = np.median(x, axis=0)
                ax.plot(
                    mid,
                    np.median(y, axis=0),
                    ".-",
                    color=f"C{i % 10}",
                    label=f"{label}, {len(runs)} seeds",
                )
                ax.fill_between(mid, y.min(axis=0), y.max(axis=0), color=f"C{i % 10}", alpha=0.15)
        for col, (xlabel, ylabel) in enumerate(
            [
                ("training CPU-minutes", "validation score (PID = 1)"),
                ("training CPU-minutes", "validation late breach rate"),
                ("environment steps", "validation score (PID = 1)"),
                ("environment steps", "validation late breach rate"),
            ]
        ):
            ax = row[col]
            for j, name in enumerate(("pid", "adrc", "pid-ff")):
                value = (
                    normalized_score(ref[name]["validation"]["J"], anchors)
                    if "score" in ylabel
                    else ref[name]["validation"]["late_breach_rate"]
                )
                ax.axhline(value, color="k", ls=("--", "-", ":")[j], lw=0.8, label=name.upper())
            if "breach" in ylabel:
                ax.set_yscale("symlog", linthresh=1e-3)
            if "steps" in xlabel:  # budgets from 10^5 to 10^8 steps; the start at 0
                ax.set_xscale("symlog", linthresh=1e5)
                ax.set_xlim(left=0)
            ax.set_title(f"{task}", fontsize=9)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True
