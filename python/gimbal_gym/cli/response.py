"""``gimbal-gym response``: disturbance isolation, tracking and loop gain against frequency
and amplitude (:mod:`gimbal_gym.response`), for any policy ``evaluate`` takes.

    gimbal-gym response --scenario paper-step-dr --policy ppc --policy pid --policy adrc \\
        [--frequencies 0.1:100:40] [--amplitudes 0.01,0.1,1] [--plants 100] \\
        [--measure isolation,tracking,loop] [--friction-off] [--set KEY=VALUE ...] --out DIR

Into ``DIR``: ``response.json`` (the command, the settings, every policy's curves: per
frequency and amplitude the mean, best and worst over plants and axes, and the wall time
of each sweep), ``isolation.md`` (isolation degree and |LOS/w| at the ``--table``
frequencies for each amplitude), ``margins.md`` (gain and phase margins and crossovers,
median and worst over plants and axes; tracking bandwidth and resonance peak),
``isolation.png``, ``tracking.png``, ``loop.png`` (Bode-style, every policy overlaid: mean
line, band from best to worst plant) and ``amplitude.png`` (isolation and tracking
against amplitude at the ``--table`` frequencies).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import __version__, provenance, response
from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.experiments.comparison import PolicySpec, parse_policies, policy_overrides
from gimbal_gym.experiments.extras import require_all
from gimbal_gym.experiments.settings import (
    SettingsError,
    check_output_dir,
    check_scenario,
    parse_overrides,
)
from gimbal_gym.figures import pyplot
from gimbal_gym.policies import POLICIES

__all__ = ["add_response", "factory_of", "parse_floats", "parse_sweep", "run_overrides"]


def parse_sweep(text: str) -> list[float]:
    """``LOW:HIGH:COUNT`` (log-spaced, Hz) or a comma list of numbers."""
    try:
        if ":" in text:
            low, high, count = text.split(":")
            return response.log_frequencies(float(low), float(high), int(count)).tolist()
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(
            f"expected LOW:HIGH:COUNT (log-spaced) or V1,V2,... numbers, got {text!r}"
        ) from None


def parse_floats(text: str) -> list[float]:
    """A comma list of numbers."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(f"expected comma-separated numbers, got {text!r}") from None


def factory_of(spec: PolicySpec, scenario: dict[str, Any]) -> Callable[[], Callable[[Any], Any]]:
    """Fresh controllers of ``spec``: a reference policy adopting ``scenario``'s u_max
    (and PPC its envelope), the agent, or a new instance of your own controller."""
    if spec.kind == "sb3":
        return spec.agent
    if spec.kind == "python":
        return spec.python_policy
    return response.reference_factory(spec.kind, spec.params, spec.task, scenario)


def run_overrides(spec: PolicySpec, overrides: dict[str, Any]) -> dict[str, Any]:
    """The scenario options ``spec`` runs with (:func:`policy_overrides`), plus what its law
    reads unless given (a policy's ``scenario_overrides``: PID-FF's privileged
    observation), as :func:`gimbal_gym.policies.rollout` adds them."""
    own = policy_overrides(spec, overrides)
    if spec.kind in POLICIES:
        return {**POLICIES[spec.kind].scenario_overrides, **own}
    if spec.kind == "python":
        return {**getattr(spec.python_policy(), "scenario_overrides", {}), **own}
    return own


def _sweep_all(
    specs: Sequence[PolicySpec],
    args: argparse.Namespace,
    overrides: dict[str, Any],
    kinds: Sequence[str],
    frequencies: dict[str, list[float]],
    amplitudes: dict[str, list[float]],
    log: Callable[[str], Any],
) -> dict[str, dict[str, response.Response]]:
    progress = progress_bar(not args.no_progress)
    results: dict[str, dict[str, response.Response]] = {}
    for spec in specs:
        own = run_overrides(spec, overrides)
        check_scenario(args.scenario, own)
        scenario = response.scenario_in_effect(args.scenario, own)
        make = factory_of(spec, scenario)
        results[spec.label] = {}
        for kind in kinds:
            r = response.measure(
                kind,
                make,
                args.scenario,
                own,
                frequencies=frequencies[kind],
                amplitudes=amplitudes[kind],
                plants=args.plants,
                seed=args.seed,
                num_threads=args.num_threads,
                progress=progress,
            )
            results[spec.label][kind] = r
            log(
                f"{spec.label} {kind}: {len(frequencies[kind])} frequencies x "
                f"{len(amplitudes[kind])} amplitudes x {args.plants} plants in {r.seconds:.1f} s"
            )
    return results


def _curves(r: response.Response) -> dict[str, Any]:
    s = response.summarize(r)
    out: dict[str, Any] = {
        "frequency_hz": r.frequency.tolist(),
        "amplitude": r.amplitude.tolist(),
        "seconds": round(r.seconds, 2),
        **{k: _finite(v) for k, v in s.items()},
    }
    if r.kind == "loop":
        out["margins"] = _margins(r)
    if r.kind == "tracking":
        out["bandwidth"] = [
            dict(
                zip(
                    ("bandwidth_hz", "peak_db", "peak_hz"),
                    response.tracking_bandwidth(r.frequency, s["mean_db"][:, m]),
                    strict=True,
                )
            )
            for m in range(r.amplitude.size)
        ]
    return out


def _finite(values: np.ndarray) -> Any:
    """Values rounded to 4 decimals as lists, a non-finite value (an axis stuck by
    friction responds exactly 0: -inf dB) as None (JSON has no infinity)."""
    v = np.round(values, 4).astype(object)
    v[~np.isfinite(values)] = None
    return v.tolist()


def _margins(r: response.Response) -> list[dict[str, float]]:
    """Per amplitude: median and worst over (plant, axis) of each margin figure."""
    rows = []
    for m in range(r.amplitude.size):
        each = [
            response.margins(r.frequency, r.value[:, m, p, a])
            for p in range(r.plants)
            for a in range(2)
        ]
        row: dict[str, float] = {}
        for key in each[0]:
            v = np.array([e[key] for e in each])
            row[key + "_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan
            worst = np.nanmin(v) if np.isfinite(v).any() else math.nan
            row[key + "_worst"] = float(worst)
        rows.append(row)
    return rows


def _nearest(freq: np.ndarray, f: float) -> int:
    return int(np.argmin(np.abs(np.log(freq / f))))


def isolation_table(results: dict[str, dict[str, response.Response]], at: Sequence[float]) -> str:
    """Markdown: isolation degree (mean, worst) and mean |LOS/w| per policy, amplitude and
    table frequency (the nearest sweep frequency)."""
    first = next(k["isolation"] for k in results.values() if "isolation" in k)
    shown = [first.frequency[_nearest(first.frequency, f)] for f in at]
    lines = [
        "Isolation degree 100 (1 - |LOS/w|) %, mean and worst over plants and axes, and "
        "the mean |LOS/w|, at the sweep frequencies nearest the table's.",
        "",
        "| policy | amplitude (rad/s) | "
        + " | ".join(f"{f:.3g} Hz: mean % / worst % / mean dB" for f in shown)
        + " |",
        "|---|---|" + "---|" * len(at),
    ]
    for label, kinds in results.items():
        r = kinds.get("isolation")
        if r is None:
            continue
        s = response.summarize(r)
        for m, amplitude in enumerate(r.amplitude):
            cells = []
            for f in at:
                i = _nearest(r.frequency, f)
                cells.append(
                    f"{s['mean_percent'][i, m]:.1f} / {s['worst_percent'][i, m]:.1f} / "
                    f"{s['mean_db'][i, m]:.1f}"
                )
            lines.append(f"| {label} | {amplitude:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def margins_table(results: dict[str, dict[str, response.Response]]) -> str:
    """Markdown: margins (median / worst over plants and axes) and tracking bandwidth."""
    lines = [
        "Loop gain at the plant input by injection: median / least over plants and axes. "
        "Tracking of the mean response: -3 dB bandwidth (first crossing; nan: none in the "
        "sweep) and resonance peak.",
        "",
        "| policy | injection (V) | gain crossover (Hz) | phase margin (deg) | "
        "phase crossover (Hz) | gain margin (dB) |",
        "|---|---|---|---|---|---|",
    ]
    fmt = "{:.1f}"
    for label, kinds in results.items():
        r = kinds.get("loop")
        if r is None:
            continue
        for m, row in enumerate(_margins(r)):
            cells = [
                f"{fmt.format(row[k + '_median'])} / {fmt.format(row[k + '_worst'])}"
                for k in (
                    "gain_crossover_hz",
                    "phase_margin_deg",
                    "phase_crossover_hz",
                    "gain_margin_db",
                )
            ]
            lines.append(f"| {label} | {r.amplitude[m]:g} | " + " | ".join(cells) + " |")
    if any("tracking" in k for k in results.values()):
        lines += [
            "",
            "| policy | amplitude (rad/s) | -3 dB bandwidth (Hz) | resonance peak (dB at Hz) |",
            "|---|---|---|---|",
        ]
    for label, kinds in results.items():
        r = kinds.get("tracking")
        if r is None:
            continue
        s = response.summarize(r)
        for m, amplitude in enumerate(r.amplitude):
            bw, peak, at = response.tracking_bandwidth(r.frequency, s["mean_db"][:, m])
            lines.append(f"| {label} | {amplitude:g} | {bw:.1f} | {peak:+.2f} at {at:.3g} |")
    return "\n".join(lines)


def plot_bode(results: dict[str, dict[str, response.Response]], kind: str, path: Path) -> None:
    """Magnitude and phase against frequency, a column per amplitude, every policy
    overlaid: the mean over plants and axes, and a band from the best to the worst."""
    plt = pyplot()
    first = next(k[kind] for k in results.values() if kind in k)
    cols = first.amplitude.size
    fig, axes = plt.subplots(2, cols, figsize=(4.2 * cols, 6), sharex=True, squeeze=False)
    unit = "V" if kind == "loop" else "rad/s"
    for label, kinds in results.items():
        r = kinds.get(kind)
        if r is None:
            continue
        s = response.summarize(r)
        for m in range(cols):
            (line,) = axes[0, m].semilogx(r.frequency, s["mean_db"][:, m], label=label)
            axes[0, m].fill_between(
                r.frequency,
                s["best_db"][:, m],
                s["worst_db"][:, m],
                alpha=0.2,
                color=line.get_color(),
            )
            axes[1, m].semilogx(r.frequency, s["phase_deg"][:, m], color=line.get_color())
            axes[1, m].fill_between(
                r.frequency,
                s["phase_min_deg"][:, m],
                s["phase_max_deg"][:, m],
                alpha=0.15,
                color=line.get_color(),
            )
            axes[0, m].set_title(f"amplitude {r.amplitude[m]:g} {unit}")
    ylabel = {
        "isolation": "|LOS rate / carrier rate| (dB)",
        "tracking": "|x1 / x_d| (dB)",
        "loop": "|L| at plant input (dB)",
    }[kind]
    for m in range(cols):
        axes[0, m].set_ylabel(ylabel)
        axes[1, m].set_ylabel("phase (deg)")
        axes[1, m].set_xlabel("frequency (Hz)")
        for ax in axes[:, m]:
            ax.grid(True, which="both", alpha=0.3)
        if kind == "isolation":
            axes[0, m].axhline(20 * math.log10(0.05), color="k", ls=":", lw=1)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{kind}: mean over plants and axes, band best to worst plant")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_amplitude(results: dict[str, dict[str, response.Response]], path: Path) -> None:
    """Isolation degree and tracking magnitude against amplitude at fixed frequencies."""
    plt = pyplot()
    kinds = [k for k in ("isolation", "tracking") if any(k in v for v in results.values())]
    first = next(iter(results.values()))[kinds[0]]
    cols = first.frequency.size
    fig, axes = plt.subplots(len(kinds), cols, figsize=(4 * cols, 3.3 * len(kinds)), squeeze=False)
    for label, by in results.items():
        for row, kind in enumerate(kinds):
            r = by[kind]
            s = response.summarize(r)
            for i in range(r.frequency.size):
                ax = axes[row, i]
                y = s["mean_percent"][i] if kind == "isolation" else s["mean_db"][i]
                lo = s["worst_percent"][i] if kind == "isolation" else s["best_db"][i]
                hi = (
                    (100 - 100 * 10 ** (s["best_db"][i] / 20))
                    if kind == "isolation"
                    else s["worst_db"][i]
                )
                (line,) = ax.semilogx(r.amplitude, y, marker="o", ms=3, label=label)
                ax.fill_between(r.amplitude, lo, hi, alpha=0.2, color=line.get_color())
                ax.set_title(f"{kind} at {r.frequency[i]:g} Hz")
                ax.set_xlabel("amplitude (rad/s)")
                ax.set_ylabel("isolation (%)" if kind == "isolation" else "|x1/x_d| (dB)")
                ax.grid(True, which="both", alpha=0.3)
                if kind == "isolation":
                    ax.axhline(95, color="k", ls=":", lw=1)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_response(subparsers: Any) -> None:
    """``gimbal-gym response``: the parser and its handler."""
    p = subparsers.add_parser(
        "response",
        help="disturbance isolation, tracking and loop gain / margins against frequency "
        "and amplitude, for any policy",
        description="Measure, in batched runs (one instance per frequency, amplitude and "
        "plant), the isolation |LOS rate / carrier rate|, the tracking x1/x_d and the loop "
        "gain at the plant input (by injection) of every --policy, and write tables and "
        "Bode-style plots into --out (docs/response.md).",
    )
    add_run_arguments(p, num_envs=None, seeds="evaluate", policies=True)
    p.add_argument("--plants", type=positive_int, default=100, help="plants per cell")
    p.add_argument(
        "--measure",
        default="isolation,tracking,loop",
        help="comma list of isolation, tracking, loop",
    )
    p.add_argument(
        "--frequencies", default="0.1:100:40", help="Hz: LOW:HIGH:COUNT (log) or V1,V2,..."
    )
    p.add_argument("--amplitudes", default="0.01,0.1,1", help="carrier-rate amplitudes, rad/s")
    p.add_argument("--tracking-amplitudes", default="0.1,1", help="reference amplitudes, rad/s")
    p.add_argument("--injection", default="0.5", help="plant-input injection amplitudes, V")
    p.add_argument(
        "--loop-frequencies",
        default="1:400:40",
        help="Hz of the loop-gain sweep (its crossovers lie higher than the isolation's band)",
    )
    p.add_argument(
        "--by-amplitude",
        action="store_true",
        help="amplitude dependence: --frequencies are the fixed frequencies (e.g. 1,10,50) "
        "and --amplitudes / --tracking-amplitudes the sweep (e.g. 0.001:1:13); writes "
        "amplitude.png",
    )
    p.add_argument(
        "--friction-off", action="store_true", help="no friction on either axis (linear loop)"
    )
    p.add_argument("--table", default="1,10,50", help="frequencies (Hz) of isolation.md's columns")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def handler(args: argparse.Namespace) -> int:
        needs = [] if args.no_plots else [("response", ["matplotlib"], "--no-plots")]
        if any(t.strip().lower().startswith("sb3:") for t in args.policies):
            needs.append(("sb3", ["stable_baselines3", "torch"], ""))
        require_all("gimbal-gym response", needs)
        if args.seed < 0:
            raise SettingsError(f"--seed must be >= 0, got {args.seed}")
        kinds = [k.strip() for k in args.measure.split(",") if k.strip()]
        bad = [k for k in kinds if k not in response.KINDS]
        if bad or not kinds:
            raise SettingsError(f"--measure: expected some of {list(response.KINDS)}, got {bad}")
        overrides = parse_overrides(args.overrides)
        if args.friction_off:
            overrides = {**response.friction_off(), **overrides}
        _, obs_dim = check_scenario(args.scenario, overrides)
        specs = parse_policies(args.policies, obs_dim, args.scenario, False, overrides, args.seed)
        check_output_dir(args.out)
        frequencies = parse_sweep(args.frequencies)
        amplitudes = {
            "isolation": parse_sweep(args.amplitudes),
            "tracking": parse_sweep(args.tracking_amplitudes),
            "loop": parse_sweep(args.injection),
        }
        out = Path(args.out)
        command = "gimbal-gym " + shlex.join(args.argv)
        sweeps = {k: frequencies for k in kinds}
        if "loop" in kinds and not args.by_amplitude:
            sweeps["loop"] = parse_sweep(args.loop_frequencies)
        results = _sweep_all(specs, args, overrides, kinds, sweeps, amplitudes, print)
        record = {
            "command": command,
            "gimbal_gym": __version__,
            "scenario": args.scenario,
            "overrides": overrides,
            "plants": args.plants,
            "seed": args.seed,
            "policies": [{"policy": s.text, "label": s.label, **s.identity} for s in specs],
            "results": {
                label: {kind: _curves(r) for kind, r in by.items()} for label, by in results.items()
            },
            "settings": {
                label: {kind: r.settings for kind, r in by.items()} for label, by in results.items()
            },
        }
        (out / "response.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        header = f"{provenance.line(command)}\n\n"
        written = ["response.json"]
        if "isolation" in kinds:
            at = parse_floats(args.table) if not args.by_amplitude else frequencies
            text = header + isolation_table(results, at)
            (out / "isolation.md").write_text(text + "\n", encoding="utf-8")
            print(text)
            written.append("isolation.md")
        if "loop" in kinds or "tracking" in kinds:
            text = header + margins_table(results)
            (out / "margins.md").write_text(text + "\n", encoding="utf-8")
            print(text)
            written.append("margins.md")
        if not args.no_plots:
            if args.by_amplitude:
                plot_amplitude(results, out / "amplitude.png")
                written.append("amplitude.png")
            else:
                for kind in kinds:
                    plot_bode(results, kind, out / f"{kind}.png")
                    written.append(f"{kind}.png")
        print(f"wrote {', '.join(written)} into {out}")
        return 0

    p.set_defaults(handler=handler)
