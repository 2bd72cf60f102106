"""``gimbal-gym robustness``: the worst plant in the task's randomization box for each
policy (:mod:`gimbal_gym.robustness`), found by CMA-ES, beside the worst of as many
random draws.

    gimbal-gym robustness --scenario paper-step-dr --policy pid --policy adrc \\
        [--metric late_max_normalized_error] [--evaluations 1000] [--population 20] \\
        [--seed S] --out DIR

What it writes into ``DIR``: :mod:`gimbal_gym.experiments.response.robustness`.
"""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from gimbal_gym import robustness
from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.experiments.extras import require_all
from gimbal_gym.experiments.response.robustness import RobustnessConfig, run
from gimbal_gym.experiments.settings import parse_overrides

__all__ = ["add_robustness"]


def add_robustness(subparsers: Any) -> None:
    """``gimbal-gym robustness``: the parser and its handler."""
    p = subparsers.add_parser(
        "robustness",
        help="the worst plant in the task's randomization box (CMA-ES) beside the worst of "
        "as many random draws",
        description="For every --policy, search the scenario's box (s_J, s_E, s_R and the "
        "drawn disturbance keys) for the plant that maximizes --metric, by seeded, "
        "resumable CMA-ES (at most --evaluations plants), and compare with the worst of "
        "--evaluations random draws.",
    )
    add_run_arguments(p, num_envs=None, seeds="evaluate", policies=True)
    p.add_argument(
        "--metric",
        default="late_max_normalized_error",
        choices=list(robustness.METRICS),
        help="the figure to maximize (the worse axis)",
    )
    p.add_argument("--evaluations", type=positive_int, default=1000, help="plants searched")
    p.add_argument("--population", type=positive_int, default=20, help="CMA-ES population")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def handler(args: argparse.Namespace) -> int:
        require_all("gimbal-gym robustness", [("response", ["cmaes"], "")])
        config = RobustnessConfig(
            scenario=args.scenario,
            policies=list(args.policies),
            out=args.out,
            overrides=parse_overrides(args.overrides),
            metric=args.metric,
            evaluations=args.evaluations,
            population=args.population,
            seed=args.seed,
            num_threads=args.num_threads,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        run(config, progress=progress_bar(not args.no_progress))
        return 0

    p.set_defaults(handler=handler)
