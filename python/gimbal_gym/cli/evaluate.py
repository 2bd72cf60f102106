"""The ``gimbal-gym evaluate`` command line: its arguments, and the call of
:mod:`gimbal_gym.experiments.evaluate`, where the experiment lives."""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.experiments.evaluate import (
    EvaluateConfig,
    run,
)
from gimbal_gym.experiments.extras import require_all
from gimbal_gym.experiments.settings import (
    parse_overrides,
)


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
