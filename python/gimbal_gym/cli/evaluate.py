"""``gimbal-gym evaluate``: policies compared on exactly the same perturbed plants.

    gimbal-gym evaluate --scenario paper-step-dr --policy ppc --policy pid \\
        --policy sb3:agents/ppo-paper-step-dr [--num-envs 1000] [--episodes 1] \\
        [--seed 2**41] [--set KEY=VALUE ...] --out DIR

Every policy runs on the same instances (:mod:`gimbal_gym.cli.comparison`: instance i of batch
j seeded ``seed + j num_envs + i``, so the same plant multipliers and disturbances), PPC
and PID inside Rust, agents batched from Python. Into ``DIR``:

* ``metrics.csv``: tidy, one row per (policy, metric): n, mean, std, worst, 95 % CI of the
  mean, NaN share (:mod:`gimbal_gym.cli.stats`);
* ``metrics.md``: the same as a table, metric by policy, with the best mean of each row;
* ``rate_error.png``: the rate error of every policy overlaid, median and 5-95 % band over
  the first batch's instances and axes, with the envelope; ``metrics.png``: the
  distribution of six metrics per policy;
* ``evaluate.json``: the command, settings and each policy's identity (gains, or the
  SHA-256 of the agent's files).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import __version__
from gimbal_gym.cli._common import (
    add_run_arguments,
    positive_int,
    progress_bar,
    require_all,
)
from gimbal_gym.cli.comparison import PolicySpec, parse_policies, run_metrics_of
from gimbal_gym.cli.settings import (
    SettingsError,
    check_output_dir,
    check_scenario,
    parse_overrides,
)
from gimbal_gym.cli.stats import METRICS, TRANSIENT_SECONDS, Metric, describe
from gimbal_gym.figures import pyplot
from gimbal_gym.policies import Rollout
from gimbal_gym.seeds import DEFAULT_SEEDS

__all__ = ["EvaluateConfig", "PolicyResult", "add_evaluate", "markdown_table", "run"]


@dataclass
class EvaluateConfig:
    """What ``gimbal-gym evaluate`` does (see the module docs)."""

    scenario: str
    policies: list[str]
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 1000
    episodes: int = 1
    seed: int = DEFAULT_SEEDS["evaluate"]
    num_threads: int | None = None
    plots: bool = True
    #: Check each sb3 agent's files against the SHA-256 in its train.json before loading.
    verify: bool = False
    command: str = "gimbal-gym evaluate"


@dataclass
class PolicyResult:
    """One policy's metrics: per (instance, axis) values and their summaries."""

    spec: PolicySpec
    values: dict[str, NDArray[np.float64]]
    summary: dict[str, dict[str, float]]
    band: dict[str, NDArray[np.float64]]


def _band(run: Rollout) -> dict[str, NDArray[np.float64]]:
    """Time, envelope half-width and the 5/50/95 % rate error over instances and axes."""
    e1 = run.signals["rate_error"].reshape(run.steps, -1)
    return {
        "time": run.time[:, 0].copy(),
        "bound": run.bound()[:, 0].copy(),
        "band": np.percentile(e1, [5.0, 50.0, 95.0], axis=1),
    }


def validate(config: EvaluateConfig) -> tuple[list[PolicySpec], dict[str, Any]]:
    """Every check before any rollout: sizes, the scenario with its overrides, every policy
    (agents loaded and matched to the observation), the output directory.

    Raises:
        SettingsError, AgentError, UnknownNameError, ScenarioError.
    """
    if config.num_envs < 1 or config.episodes < 1:
        raise SettingsError("--num-envs and --episodes must be >= 1")
    if config.seed < 0:
        raise SettingsError(f"--seed must be >= 0, got {config.seed}")
    scenario, obs_dim = check_scenario(config.scenario, config.overrides)
    specs = parse_policies(
        config.policies, obs_dim, config.scenario, config.verify, config.overrides, config.seed
    )
    check_output_dir(config.out)
    return specs, scenario


def run(
    config: EvaluateConfig,
    progress: Callable[..., Any] | None = None,
    log: Callable[[str], Any] = print,
) -> list[PolicyResult]:
    """Validates, runs every policy and writes the outputs; returns the results."""
    specs, scenario = validate(config)
    out = Path(config.out)
    jobs = list(specs)
    iterator: Any = progress(jobs, desc="evaluate", unit="policy") if progress else jobs
    results = []
    for spec in iterator:
        if hasattr(iterator, "set_postfix_str"):
            iterator.set_postfix_str(spec.label)
        values, band = run_metrics_of(
            spec,
            config.scenario,
            config.overrides,
            seed=config.seed,
            num_envs=config.num_envs,
            episodes=config.episodes,
            num_threads=config.num_threads,
            keep_first=_band,
        )
        summary = {m.key: describe(values[m.key], m.worst) for m in METRICS}
        results.append(PolicyResult(spec, values, summary, band))
    write_csv(results, config, out / "metrics.csv")
    text = markdown_table(results, config, str(scenario["reference"]))
    (out / "metrics.md").write_text(text + "\n", encoding="utf-8")
    record = {
        "command": config.command,
        "gimbal_gym": __version__,
        "scenario": config.scenario,
        "overrides": config.overrides,
        "scenario_in_effect": scenario,
        "num_envs": config.num_envs,
        "episodes": config.episodes,
        "seed": config.seed,
        "seeds": f"{config.seed} .. {config.seed + config.num_envs * config.episodes - 1}",
        "policies": [
            {"policy": r.spec.text, "label": r.spec.label, **r.spec.identity} for r in results
        ],
    }
    (out / "evaluate.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    if config.plots:
        plot_rate_error(results, config, out / "rate_error.png")
        plot_distributions(results, config, out / "metrics.png")
    log(text)
    log(
        f"wrote {out / 'metrics.md'}, metrics.csv, evaluate.json"
        + (", rate_error.png, metrics.png" if config.plots else "")
    )
    return results


def write_csv(results: Sequence[PolicyResult], config: EvaluateConfig, path: Path) -> None:
    """The tidy table: one row per (policy, metric)."""
    columns = ["n", "mean", "std", "worst", "ci95_low", "ci95_high", "nan_fraction"]
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["scenario", "policy", "metric", "unit", "worst_is", *columns])
        for r in results:
            for m in METRICS:
                s = r.summary[m.key]
                writer.writerow(
                    [config.scenario, r.spec.label, m.key, m.unit, m.worst]
                    + [s["n"]]
                    + [f"{s[c]:.9g}" for c in columns[1:]]
                )


def _fmt(value: float, spec: str) -> str:
    return "—" if not math.isfinite(value) else format(value, spec)


def cell(summary: dict[str, float], metric: Metric) -> str:
    """``mean ± CI half-width (sd std, worst w)``, with the NaN share where it means
    something (never settled, never breached)."""
    s = summary
    if s["n"] == 0:
        return "—" + (f" (all {metric.nan_means})" if metric.nan_means else "")
    half = 0.5 * (s["ci95_high"] - s["ci95_low"])
    text = (
        f"{_fmt(s['mean'], metric.spec)} ± {_fmt(half, '.2g')} "
        f"(sd {_fmt(s['std'], '.3g')}, worst {_fmt(s['worst'], metric.spec)})"
    )
    if metric.nan_means and s["nan_fraction"] > 0:
        text += f", {100 * s['nan_fraction']:.0f} % {metric.nan_means}"
    return text


def best(results: Sequence[PolicyResult], metric: Metric) -> str:
    """The policy with the best mean, by how much it beats the runner-up, and whether
    their 95 % intervals overlap. Where a NaN means something (never settled, never
    breached), the share of NaN decides first."""
    if metric.nan_means and len(results) > 1:
        share = {r.spec.label: r.summary[metric.key]["nan_fraction"] for r in results}
        order = sorted(share, key=lambda k: -share[k] if metric.nan_is_good else share[k])
        if share[order[0]] != share[order[1]]:
            return f"{order[0]} ({100 * share[order[0]]:.0f} % {metric.nan_means} vs " + (
                f"{100 * share[order[1]]:.0f} % for {order[1]})"
            )
    rows = [(r.spec.label, r.summary[metric.key]) for r in results if r.summary[metric.key]["n"]]
    if len(rows) < 2:
        return "—"
    sign = 1.0 if metric.worst == "max" else -1.0
    rows.sort(key=lambda x: sign * x[1]["mean"])
    (first, a), (_, b) = rows[0], rows[1]
    if a["mean"] == b["mean"]:
        return "tie"
    gap = abs(a["mean"] - b["mean"])
    ratio = ""
    if a["mean"] != 0 and b["mean"] != 0 and (a["mean"] > 0) == (b["mean"] > 0):
        r = max(abs(a["mean"]), abs(b["mean"])) / min(abs(a["mean"]), abs(b["mean"]))
        ratio = f", {r:.2f}x" if r < 10 else f", {r:.3g}x"
    overlap = a["ci95_low"] <= b["ci95_high"] and b["ci95_low"] <= a["ci95_high"]
    return f"{first} (by {gap:.3g}{ratio}{'; CIs overlap' if overlap else ''})"


def markdown_table(
    results: Sequence[PolicyResult], config: EvaluateConfig, reference: str = "step"
) -> str:
    """The metrics table as markdown (rows metrics, columns policies), omitting metrics
    that exist for no policy and the step metrics of a sine ``reference``."""
    n_instances = config.num_envs * config.episodes
    lines = [
        f"Scenario `{config.scenario}`"
        + (f" with `{json.dumps(config.overrides)}`" if config.overrides else "")
        + f", {n_instances} instances x 2 axes (seeds {config.seed} to "
        f"{config.seed + n_instances - 1}), the same for every policy. Cell: mean ± 95 % CI "
        "half-width (sd: standard deviation, worst case over instances and axes); best: "
        "the best mean, by how much it beats the next.",
        "",
        "| metric | unit | " + " | ".join(r.spec.label for r in results) + " | best |",
        "|---|---|" + "---|" * len(results) + "---|",
    ]
    for m in METRICS:
        if m.step_only and reference != "step":
            continue
        if all(r.summary[m.key]["n"] == 0 for r in results) and not m.nan_means:
            continue
        cells = " | ".join(cell(r.summary[m.key], m) for r in results)
        lines.append(f"| {m.heading} | {m.unit} | {cells} | {best(results, m)} |")
    lines += ["", f"Generated by `{config.command}` (gimbal-gym {__version__})."]
    return "\n".join(lines)


def plot_rate_error(results: Sequence[PolicyResult], config: EvaluateConfig, path: Path) -> None:
    """Median and 5-95 % band of e1 of every policy, transient and the rest."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8))
    first = results[0].band
    t, bound = first["time"], first["bound"]
    for ax, window in ((left, t < TRANSIENT_SECONDS), (right, t >= TRANSIENT_SECONDS)):
        if not window.any():
            ax.set_visible(False)
            continue
        spread = 0.0
        for i, r in enumerate(results):
            p5, p50, p95 = r.band["band"]
            color = f"C{i}"
            ax.fill_between(t[window], p5[window], p95[window], color=color, alpha=0.2, lw=0)
            ax.plot(t[window], p50[window], color=color, lw=0.9, label=f"{r.spec.label}")
            spread = max(spread, float(np.max(np.abs([p5[window], p95[window]]))))
        ax.plot(t[window], bound[window], color="k", lw=1.0, ls="--", label="envelope")
        ax.plot(t[window], -bound[window], color="k", lw=1.0, ls="--")
        if ax is right:
            steady = float(bound[window].min())
            limit = min(max(3.0 * steady, 1.1 * spread), 20.0 * steady)
            ax.set_ylim(-limit, limit)
        else:
            ax.set_ylim(-1.5, 1.5)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    left.set_ylabel("rate error e1 (rad/s)")
    left.set_title(f"transient, t < {TRANSIENT_SECONDS} s", fontsize=9)
    right.set_title("after the transient (median, 5-95 % band)", fontsize=9)
    # An episode shorter than the transient has no right panel: the legend goes left.
    (right if right.get_visible() else left).legend(fontsize=7, loc="upper right")
    fig.suptitle(
        f"{config.scenario}: {config.num_envs} instances x 2 axes, same plants for every policy",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_distributions(results: Sequence[PolicyResult], config: EvaluateConfig, path: Path) -> None:
    """Box plots over instances and axes of six metrics, one panel each."""
    plt = pyplot()
    keys = (
        "rmse",
        "itae",
        "late_breach_rate",
        "max_normalized_error",
        "isolation_pct",
        "rms_voltage",
    )
    chosen = [m for m in METRICS if m.key in keys]
    fig, axes = plt.subplots(1, len(chosen), figsize=(2.3 * len(chosen), 3.4))
    for ax, m in zip(axes, chosen, strict=True):
        data = []
        for r in results:
            v = r.values[m.key].ravel()
            data.append(v[np.isfinite(v)])
        if not any(d.size for d in data):
            ax.set_visible(False)
            continue
        ax.boxplot(
            [d if d.size else np.array([np.nan]) for d in data],
            tick_labels=[r.spec.label for r in results],
            showfliers=True,
            flierprops={"markersize": 2},
        )
        ax.set_title(f"{m.heading} ({m.unit})", fontsize=8)
        ax.tick_params(axis="x", labelrotation=30, labelsize=7)
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"{config.scenario}: distribution over instances and axes", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def add_evaluate(subparsers: Any) -> None:
    """``gimbal-gym evaluate``: the parser and its handler."""
    p = subparsers.add_parser(
        "evaluate",
        help="compare policies (ppc, pid, adrc, pid-ff, sb3:PATH, mlp:PATH, "
        "python:MODULE:NAME) on the "
        "same perturbed plants",
        description="Run every --policy on the same instances of --scenario (same seeds, "
        "parameter draws and disturbances) and write a metrics table (markdown and CSV: "
        "mean, std, worst case, 95 % CI per metric) and overlay plots into --out.",
    )
    add_run_arguments(p, num_envs=1000, seeds="evaluate", policies=True)
    p.add_argument("--episodes", type=positive_int, default=1, help="batches (episodes each)")
    p.add_argument(
        "--verify",
        action="store_true",
        help="before loading an sb3 agent, check its files against the SHA-256 that its "
        "train.json recorded (refuse files that differ from the trained ones)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def handler(args: argparse.Namespace) -> int:
        needs = [] if args.no_plots else [("sweep", ["matplotlib"], "--no-plots")]
        if any(p.strip().lower().startswith("sb3:") for p in args.policies):
            needs.append(("sb3", ["stable_baselines3", "torch"], ""))
        require_all("gimbal-gym evaluate", needs)
        config = EvaluateConfig(
            scenario=args.scenario,
            policies=list(args.policies),
            out=args.out,
            overrides=parse_overrides(args.overrides),
            num_envs=args.num_envs,
            episodes=args.episodes,
            seed=args.seed,
            num_threads=args.num_threads,
            plots=not args.no_plots,
            verify=args.verify,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        run(config, progress=progress_bar(not args.no_progress))
        return 0

    p.set_defaults(handler=handler)
