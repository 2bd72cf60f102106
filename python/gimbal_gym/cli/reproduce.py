"""The ``gimbal-gym reproduce`` command line: its arguments, and the call of
:mod:`gimbal_gym.experiments.reproduce`, where the experiment lives."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from gimbal_gym.cli._common import positive_float, positive_int, progress_bar
from gimbal_gym.experiments.extras import require
from gimbal_gym.experiments.feasibility import run_map
from gimbal_gym.experiments.reproduce import (
    run,
)
from gimbal_gym.policies import POLICIES


def add_reproduce(subparsers: Any) -> None:
    """``gimbal-gym reproduce``: rerun the seed paper's Fig. 5-7 and write a report."""
    p = subparsers.add_parser(
        "reproduce",
        help="rerun the paper's experiments over many instances and write a report",
        description="Rerun the seed paper's Fig. 5, 6 and 7 with PPC and PID over "
        "--num-envs instances each (batched Rust rollouts), plus PPC at a 0.1 ms control "
        "period, and write report.md, metrics.csv, metrics.md and PNG plots into --out.",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--num-envs", type=positive_int, default=1000, help="instances per experiment")
    p.add_argument("--seed", type=int, default=0, help="base seed (instance i: seed + i)")
    p.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        help="episode length, s (default: the scenarios' 5 s; shorter for quick runs)",
    )
    p.add_argument(
        "--fine-envs",
        type=positive_int,
        default=64,
        help="instances of the 0.1 ms control-period run (10x the steps)",
    )
    p.add_argument(
        "--policy",
        dest="policies",
        action="append",
        default=[],
        choices=[n for n in POLICIES if n not in ("ppc", "pid")],
        help="also run this reference policy in every experiment (PPC and PID always run); repeat",
    )
    p.add_argument(
        "--feasibility",
        action="store_true",
        help="instead, compute the PPC feasibility map over control period x envelope width "
        "(retuning PPC per cell; resumable: cells are stored in --out/cells) and write "
        "feasibility.md, feasibility.csv and feasibility.png into --out",
    )
    p.add_argument(
        "--isolation-plants",
        type=int,
        default=20,
        help="plants per cell of the report's isolation sweep across frequency and "
        "amplitude (0: skip it)",
    )
    p.add_argument("--num-threads", type=positive_int, default=None, help="default: all")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=reproduce)


def reproduce(args: argparse.Namespace) -> int:
    if not args.no_plots:
        require("gimbal-gym reproduce", "reproduce", "matplotlib", instead="--no-plots")
    progress = progress_bar(not args.no_progress)
    if args.feasibility:
        run_map(args.out, num_threads=args.num_threads, plots=not args.no_plots, progress=progress)
        print(f"report: {args.out / 'feasibility.md'}")
        return 0
    report = run(
        args.out,
        num_envs=args.num_envs,
        seed=args.seed,
        seconds=args.seconds,
        fine_envs=args.fine_envs,
        num_threads=args.num_threads,
        plots=not args.no_plots,
        command="gimbal-gym " + shlex.join(args.argv),
        progress=progress,
        extra_policies=args.policies,
        isolation_plants=args.isolation_plants,
    )
    print(f"report: {report}")
    return 0
