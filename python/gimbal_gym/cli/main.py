"""The ``gimbal-gym`` console script: one subcommand per module of this package.

    gimbal-gym reproduce --out DIR [--num-envs 1000] [--seed 0] [--seconds S]
    gimbal-gym train --algo ppo|sac --scenario S --timesteps N --out DIR
    gimbal-gym evaluate --scenario S --policy ppc --policy pid --policy sb3:PATH --out DIR
    gimbal-gym sweep --scenario S --policy ... --grid KEY=V1,V2 ... --out DIR [--backend ray]
    gimbal-gym bench --out DIR [--quick] [--no-kernel] [--only TEXT]
    gimbal-gym benchmark --task T --algo A [--variant V] --seeds N --timesteps N --out DIR
    gimbal-gym export --policy P --format c|onnx [--precision f32|q15|int8] --out DIR

Each subcommand is registered by an ``add_<name>(subparsers)`` function listed in
:data:`SUBCOMMANDS`, which adds its parser and sets ``handler`` to a function taking the
parsed arguments and returning the exit status. To add one, write a module here with both
functions and append the first to the list.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from gimbal_gym import GimbalError, __version__
from gimbal_gym.cli.bench import add_bench
from gimbal_gym.cli.benchmark import add_benchmark
from gimbal_gym.cli.evaluate import add_evaluate
from gimbal_gym.cli.export import add_export
from gimbal_gym.cli.reproduce import add_reproduce
from gimbal_gym.cli.sweep import add_sweep
from gimbal_gym.cli.train import add_train

#: The subcommands, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable[[Any], None]] = [
    add_reproduce,
    add_evaluate,
    add_sweep,
    add_train,
    add_bench,
    add_benchmark,
    add_export,
]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="gimbal-gym",
        description="gimbal-gym: batched two-axis optronic stabilized platform simulator.",
    )
    parser.add_argument("--version", action="version", version=f"gimbal-gym {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gimbal-gym`` script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        return int(args.handler(args))
    except GimbalError as e:
        print(f"gimbal-gym {args.command}: error: {e}", file=sys.stderr)
        return 2
