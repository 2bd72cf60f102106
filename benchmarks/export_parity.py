"""Open- and closed-loop parity of every export with its original: writes
docs/export/parity.md and parity.csv.

    python benchmarks/export_parity.py [--num-envs 1000] [--out docs/export]

Per controller and format: the largest open-loop difference on the observations of 20
instances (1e5 observations, in units of u_max) and the largest relative difference of the
evaluate table's 96 figures (16 metrics x mean, std, worst, 95 % CI, NaN share) over
``--num-envs`` instances of paper-sine-dr (seeds 0 ..), with the figure it occurs in. The
last row runs the original agent itself in batches of 8 instead of one batch: torch's
float32 results depend on the batch shape, which sets how closely any float32 export of an
agent can follow its original in closed loop.
"""

from __future__ import annotations

import argparse
import csv
import shlex
import sys
from pathlib import Path

import numpy as np

from gimbal_gym import provenance
from gimbal_gym.agents import python_rollout
from gimbal_gym.experiments.export import evaluate_figures, open_loop_tolerance
from gimbal_gym.export.c import generate_c
from gimbal_gym.export.compiled import compile_c
from gimbal_gym.export.controllers import controller_of
from gimbal_gym.export.onnx import OnnxPolicy, onnx_bytes
from gimbal_gym.export.parity import check, compare, original_run

ROOT = Path(__file__).resolve().parent.parent
BEST_AGENT = "sb3:agents/ppo-lagrangian-residual-paper-sine-dr"
SCENARIO = "paper-sine-dr"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "export")
    args = parser.parse_args()
    command = "python benchmarks/export_parity.py " + shlex.join(sys.argv[1:])
    rows = []

    def add(label: str, fmt: str, tolerance: float, r) -> None:  # type: ignore[no-untyped-def]
        row = {
            "controller": label,
            "export": fmt,
            "open_loop_observations": r.open_loop_observations,
            "open_loop_max_abs": r.open_loop_max_abs,
            "open_loop_tolerance": tolerance,
            "closed_loop_instances": r.closed_loop_instances,
            "closed_loop_max_relative": r.closed_loop_max_relative,
            "worst_figure": r.closed_loop_worst_figure,
        }
        rows.append(row)
        print(row, flush=True)

    for text in ("pid", "adrc", "pid-ff", "ppc", BEST_AGENT):
        ctrl = controller_of(text, SCENARIO)
        for precision in ("f64", "f32"):
            lib = compile_c(generate_c(ctrl, "gg_parity", precision))
            opened = compile_c(generate_c(ctrl, "gg_parity_open", precision, command_from_obs=True))
            r = check(
                ctrl, lib.policy, opened.policy, SCENARIO, evaluate_figures, num_envs=args.num_envs
            )
            add(ctrl.label, f"C {precision}", open_loop_tolerance(ctrl, precision), r)
    data = onnx_bytes(ctrl)
    r = check(
        ctrl,
        lambda n: OnnxPolicy(data, n),
        lambda n: OnnxPolicy(data, n, command_from_obs=True),
        SCENARIO,
        evaluate_figures,
        num_envs=args.num_envs,
    )
    add(ctrl.label, "ONNX (onnxruntime)", open_loop_tolerance(ctrl, "onnx"), r)
    seeds = np.arange(args.num_envs, dtype=np.uint64)
    agent = ctrl.agent

    def in_batches_of_8(obs):  # type: ignore[no-untyped-def]
        return np.concatenate([agent(obs[i : i + 8]) for i in range(0, len(obs), 8)])

    a = evaluate_figures(original_run(ctrl, SCENARIO, seeds))
    b = evaluate_figures(
        python_rollout(in_batches_of_8, SCENARIO, seeds=seeds, **ctrl.train_overrides)
    )
    worst, key = compare(a, b)
    rows.append(
        {
            "controller": ctrl.label,
            "export": "none: the original in batches of 8 (torch)",
            "open_loop_observations": "",
            "open_loop_max_abs": "",
            "open_loop_tolerance": "",
            "closed_loop_instances": args.num_envs,
            "closed_loop_max_relative": worst,
            "worst_figure": key,
        }
    )
    print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "parity.csv", "w", newline="", encoding="utf-8") as f:
        f.write(f"# {provenance.line(command)}\n")
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        "# Parity of the exports with their originals",
        "",
        f"{provenance.line(command)} Do not edit by hand. Scenario {SCENARIO}; open loop: "
        "the observations of 20 instances (seeds 0-19) replayed, difference in units of "
        f"u_max; closed loop: {args.num_envs} instances (seeds 0 to {args.num_envs - 1}), "
        "the largest relative difference over the evaluate table's 96 figures "
        "(docs/export.md explains the tolerances).",
        "",
        "| controller | export | open loop: max abs difference (tolerance) | closed loop: "
        "max relative difference | in figure |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        ol = (
            f"{r['open_loop_max_abs']:.3g} ({r['open_loop_tolerance']:g})"
            if r["open_loop_max_abs"] != ""
            else "-"
        )
        lines.append(
            f"| {r['controller']} | {r['export']} | {ol} | "
            f"{r['closed_loop_max_relative']:.3g} | {r['worst_figure'] or '-'} |"
        )
    (args.out / "parity.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {args.out / 'parity.md'}, parity.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
