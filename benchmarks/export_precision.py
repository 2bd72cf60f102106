"""What limited precision and a computation delay cost each exported controller, in closed
loop: writes docs/export/precision.md, precision.csv and precision.png.

    python benchmarks/export_precision.py [--num-envs 1000] [--out docs/export]

Every controller (the tuned PID, ADRC, PID-FF, PPC and the committed best agent) is
exported at f64, f32, q15 and int8, with and without a one-period delay, compiled, and run
on the evaluation instances (seeds 0 .. num_envs - 1, ``gimbal-gym evaluate``'s default)
of paper-sine-dr and paper-step-dr; the float original runs on the same instances. The
table gives the late breach rate (after 0.5 s), RMSE and RMS voltage, means over instances
and axes, and each one's change against the original.
"""

from __future__ import annotations

import argparse
import csv
import shlex
import sys
from pathlib import Path

import numpy as np

from gimbal_gym import provenance
from gimbal_gym.experiments.stats import instance_metrics
from gimbal_gym.export.controllers import controller_of
from gimbal_gym.export.parity import calibrate, export, exported_run, original_run

ROOT = Path(__file__).resolve().parent.parent
BEST_AGENT = "sb3:agents/ppo-lagrangian-residual-paper-sine-dr"
POLICIES = ("pid", "adrc", "pid-ff", "ppc", BEST_AGENT)
SCENARIOS = ("paper-sine-dr", "paper-step-dr")
VARIANTS = [(p, d) for d in (0, 1) for p in ("f64", "f32", "q15", "int8")]
FIGURES = ("late_breach_rate", "rmse", "rms_voltage")


def figures(run):  # type: ignore[no-untyped-def]
    m = instance_metrics(run)
    return {k: float(np.nanmean(m[k])) for k in FIGURES}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "export")
    args = parser.parse_args()
    command = "python benchmarks/export_precision.py " + shlex.join(sys.argv[1:])
    seeds = np.arange(args.num_envs, dtype=np.uint64)
    rows = []
    for scenario in SCENARIOS:
        for text in POLICIES:
            ctrl = controller_of(text, scenario)
            base = figures(original_run(ctrl, scenario, seeds))
            rows.append(
                {"scenario": scenario, "controller": ctrl.label, "variant": "original", **base}
            )
            scales = calibrate(ctrl, scenario)
            for precision, delay in VARIANTS:
                lib = export(ctrl, "gg_precision", precision, delay, scenario, scales)
                fig = figures(exported_run(ctrl, lib.policy(len(seeds)), scenario, seeds))
                row = {
                    "scenario": scenario,
                    "controller": ctrl.label,
                    "variant": f"{precision}" + (" + delay" if delay else ""),
                    **fig,
                }
                rows.append(row)
                print(scenario, ctrl.label, row["variant"], fig, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "precision.csv", "w", newline="", encoding="utf-8") as f:
        f.write(f"# {provenance.line(command)}\n")
        w = csv.DictWriter(f, fieldnames=["scenario", "controller", "variant", *FIGURES])
        w.writeheader()
        w.writerows(rows)
    lines = [
        "# Exported controllers at limited precision and with a computation delay",
        "",
        f"{provenance.line(command)} Do not edit by hand. {args.num_envs} instances "
        f"x 2 axes per scenario, seeds 0 to {args.num_envs - 1}; means over instances and axes; "
        "in brackets the change against the float original (the Rust law, or the agent "
        "through torch). Precisions and the delay: docs/export.md.",
    ]
    for scenario in SCENARIOS:
        lines += ["", f"## {scenario}", ""]
        lines += [
            "| controller | variant | breach rate after 0.5 s | RMSE (rad/s) | RMS voltage (V) |",
            "|---|---|---|---|---|",
        ]
        base: dict[str, float] = {}
        for r in rows:
            if r["scenario"] != scenario:
                continue
            if r["variant"] == "original":
                base = r
                cells = [f"{r[k]:.4g}" for k in FIGURES]
            else:
                cells = [f"{r[k]:.4g} ({r[k] - base[k]:+.2g})" for k in FIGURES]
            lines.append(f"| {r['controller']} | {r['variant']} | " + " | ".join(cells) + " |")
    (args.out / "precision.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    plot(rows, args.out / "precision.png", command)
    print(f"wrote {args.out / 'precision.md'}, precision.csv, precision.png")
    return 0


def plot(rows, path, command):  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    variants = ["original"] + [f"{p}" + (" + delay" if d else "") for p, d in VARIANTS]
    fig, axes = plt.subplots(1, len(SCENARIOS), figsize=(13, 4.8), sharey=True)
    width = 0.8 / len(controllers)
    for ax, scenario in zip(axes, SCENARIOS, strict=True):
        for i, c in enumerate(controllers):
            values = {
                r["variant"]: r["late_breach_rate"]
                for r in rows
                if r["scenario"] == scenario and r["controller"] == c
            }
            x = np.arange(len(variants)) + (i - (len(controllers) - 1) / 2) * width
            ax.bar(x, [values[v] for v in variants], width, label=c)
        ax.set_xticks(np.arange(len(variants)), variants, rotation=40, ha="right")
        ax.set_title(scenario)
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("breach rate after 0.5 s")
    axes[-1].legend(fontsize=8)
    fig.suptitle(command, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
