"""The ``gimbal-gym sweep`` command line: its arguments, and the call of
:mod:`gimbal_gym.experiments.sweep`, where the experiment lives."""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.experiments.settings import (
    parse_overrides,
)
from gimbal_gym.experiments.sweep import (
    BACKENDS,
    PLOT_METRICS,
    SWEEP_AXES,
    SweepConfig,
    parse_grid,
    run,
)


def add_sweep(subparsers: Any) -> None:
    """``gimbal-gym sweep``: the parser and its handler."""
    p = subparsers.add_parser(
        "sweep",
        help="run policies over a grid of scenario settings (resumable; local or Ray)",
        description="Run every --policy on --num-envs x --episodes instances at every point "
        "of the --grid (Cartesian product of scenario overrides); write one tidy table "
        "(results.csv, results.parquet), summary.md and sweep.png into --out. Finished cells "
        "are kept in --out/cells, so an interrupted sweep resumes.",
    )
    add_run_arguments(
        p,
        num_envs=1000,
        seeds="sweep",
        policies=True,
        set_help="scenario override applied to every cell (repeatable)",
        threads_help="physics threads per cell (default: all cores locally, 1 per Ray task)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        required=True,
        metavar="KEY=V1,V2,...",
        help="a scenario key and its values (repeatable: the grid is the product)",
    )
    p.add_argument("--episodes", type=positive_int, default=1, help="batches per cell")
    p.add_argument(
        "--axis",
        choices=SWEEP_AXES,
        default="both",
        help="the statistics of both axes pooled (default), or of pitch or yaw alone",
    )
    p.add_argument("--backend", choices=BACKENDS, default="local", help="where cells run")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: local)")
    p.add_argument(
        "--plot-metric",
        dest="plot_metrics",
        action="append",
        default=None,
        metavar="METRIC",
        help=f"metric of summary.md and sweep.png (repeatable; default {', '.join(PLOT_METRICS)})",
    )
    p.add_argument("--no-plots", action="store_true", help="skip sweep.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def handler(args: argparse.Namespace) -> int:
        config = SweepConfig(
            scenario=args.scenario,
            policies=list(args.policies),
            grid=parse_grid(args.grid),
            out=args.out,
            overrides=parse_overrides(args.overrides),
            num_envs=args.num_envs,
            episodes=args.episodes,
            seed=args.seed,
            num_threads=args.num_threads,
            backend=args.backend,
            ray_address=args.ray_address,
            plot_metrics=tuple(args.plot_metrics or PLOT_METRICS),
            plots=not args.no_plots,
            command="gimbal-gym " + shlex.join(args.argv),
            axis=args.axis,
        )
        run(config, progress=progress_bar(not args.no_progress))
        return 0

    p.set_defaults(handler=handler)
