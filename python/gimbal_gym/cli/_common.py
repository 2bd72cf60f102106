"""What the subcommands' argument parsers share: argument types, the run arguments and
the progress bar."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TypeVar

from gimbal_gym.envs import scenario_names
from gimbal_gym.experiments.extras import progress_bar
from gimbal_gym.seeds import DEFAULT_SEEDS

Task = TypeVar("Task")
Result = TypeVar("Result")


SCENARIO_HELP = f"a name in envs/ ({', '.join(scenario_names())}) or a .toml path"
"""The help of a scenario argument, with the scenario names."""


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def add_run_arguments(
    p: argparse.ArgumentParser,
    *,
    num_envs: int | None,
    seeds: str,
    policies: bool = False,
    set_help: str = "scenario override (repeatable), e.g. --set perturbation=0.3",
    threads_help: str = "physics threads",
) -> None:
    """The arguments of every command that runs a scenario: --scenario, --policy
    (repeatable, into ``policies``; only with ``policies``), --out, --set (into
    ``overrides``), --num-envs (default ``num_envs``; none when it is None), --seed
    (default the first seed of the range ``seeds`` of :data:`gimbal_gym.seeds.SEED_RANGES`)
    and --num-threads."""
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    if policies:
        p.add_argument(
            "--policy",
            dest="policies",
            action="append",
            default=[],
            required=True,
            metavar="POLICY",
            help="ppc, pid, adrc, pid-ff (NAME:KEY=VALUE,... replaces parameters, e.g. "
            "pid:secant_limit=6), sb3:PATH (a `gimbal-gym train` directory or model "
            ".zip), mlp:PATH (a `gimbal-gym train --algo cma-es/ars` directory or its "
            "policy.npz) or python:MODULE:NAME / python:FILE.py:NAME (your own controller: a "
            "function on batched observations or a class built with no arguments); "
            "repeat. Agent files (model.zip, vecnormalize.pkl) are pickles: loading one "
            "runs its code, so load only agents you trust",
        )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=set_help
    )
    if num_envs is not None:
        p.add_argument(
            "--num-envs", type=positive_int, default=num_envs, help="instances per batch"
        )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEEDS[seeds],
        help=f"base seed (instance i: seed + i; default {DEFAULT_SEEDS[seeds]}, the {seeds} "
        "range of docs/benchmark.md's seed table)",
    )
    p.add_argument("--num-threads", type=positive_int, default=None, help=threads_help)


__all__ = ["SCENARIO_HELP", "add_run_arguments", "positive_float", "positive_int", "progress_bar"]
