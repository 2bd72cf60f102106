"""``gimbal-gym response``: disturbance isolation, tracking and loop gain against frequency
and amplitude (:mod:`gimbal_gym.response`), for any policy ``evaluate`` takes.

    gimbal-gym response --scenario paper-step-dr --policy ppc --policy pid --policy adrc \\
        [--frequencies 0.1:100:40] [--amplitudes 0.01,0.1,1] [--plants 100] \\
        [--measure isolation,tracking,loop] [--friction-off] [--set KEY=VALUE ...] --out DIR

What it writes into ``DIR``: :mod:`gimbal_gym.experiments.response`.
"""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.experiments.extras import require_all
from gimbal_gym.experiments.response import ResponseConfig, parse_floats, parse_sweep, run
from gimbal_gym.experiments.settings import parse_overrides

__all__ = ["add_response"]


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
        config = ResponseConfig(
            scenario=args.scenario,
            policies=list(args.policies),
            out=args.out,
            overrides=parse_overrides(args.overrides),
            kinds=[k.strip() for k in args.measure.split(",") if k.strip()],
            frequencies=parse_sweep(args.frequencies),
            loop_frequencies=parse_sweep(args.loop_frequencies),
            amplitudes={
                "isolation": parse_sweep(args.amplitudes),
                "tracking": parse_sweep(args.tracking_amplitudes),
                "loop": parse_sweep(args.injection),
            },
            by_amplitude=args.by_amplitude,
            friction_off=args.friction_off,
            table=parse_floats(args.table),
            plants=args.plants,
            seed=args.seed,
            num_threads=args.num_threads,
            plots=not args.no_plots,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        run(config, progress=progress_bar(not args.no_progress))
        return 0

    p.set_defaults(handler=handler)
