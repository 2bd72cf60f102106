"""The ``gimbal-gym`` console script: one subcommand per module of this package.

    gimbal-gym reproduce --out DIR [--num-envs 1000] [--seed 0] [--seconds S]
    gimbal-gym train --algo ppo|sac --scenario S --timesteps N --out DIR
    gimbal-gym evaluate --scenario S --policy ppc --policy pid --policy sb3:PATH --out DIR
    gimbal-gym sweep --scenario S --policy ... --grid KEY=V1,V2 ... --out DIR [--backend ray]
    gimbal-gym bench --out DIR [--quick] [--no-kernel] [--only TEXT]
    gimbal-gym benchmark --task T --algo A [--variant V] --seeds N --timesteps N --out DIR
    gimbal-gym export --policy P --format c|onnx [--precision f32|q15|int8] --out DIR
    gimbal-gym response --scenario S --policy P ... [--friction-off] [--by-amplitude] --out DIR
    gimbal-gym robustness --scenario S --policy P ... [--metric M] [--evaluations N] --out DIR

Each subcommand is registered by an ``add_<name>(subparsers)`` function listed in
:data:`SUBCOMMANDS`, which adds its parser and sets ``handler`` to a function taking the
parsed arguments and returning the exit status. To add one, write a module here with both
functions and append the first to the list.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from gimbal_gym import GimbalError, __version__
from gimbal_gym.cli.benchmark import add_benchmark
from gimbal_gym.cli.evaluate import add_evaluate
from gimbal_gym.cli.export import add_export
from gimbal_gym.cli.reproduce import add_reproduce
from gimbal_gym.cli.response import add_response
from gimbal_gym.cli.robustness import add_robustness
from gimbal_gym.cli.sweep import add_sweep
from gimbal_gym.cli.throughput import add_bench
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
    add_response,
    add_robustness,
]


class _ShowDefaults(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help where it has a default worth naming
    (not None, False or an empty list, and the help does not give it already)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or default is None
            or default is False
            or default == []
            or default == argparse.SUPPRESS
            or action.required
            or not action.option_strings
        ):
            return action.help
        return text + " (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """The parser of the script and of every subcommand: no abbreviated options (an
    abbreviation could later name another option), and help that shows the defaults."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        base = kwargs.get("formatter_class", argparse.HelpFormatter)
        kwargs["formatter_class"] = type(f"Defaults{base.__name__}", (_ShowDefaults, base), {})
        super().__init__(*args, **kwargs)
        #: The subcommands' parsers by name (the script's parser only).
        self.subcommands: Mapping[str, argparse.ArgumentParser] = {}


def build_parser() -> Parser:
    """The argument parser with every subcommand."""
    parser = Parser(
        prog="gimbal-gym",
        description="gimbal-gym: batched two-axis optronic stabilized platform simulator.",
    )
    parser.add_argument("--version", action="version", version=f"gimbal-gym {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=Parser
    )
    for add in SUBCOMMANDS:
        add(subparsers)
    parser.subcommands = subparsers.choices
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gimbal-gym`` script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        # The subcommand's own usage, not the script's (argparse's default).
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    args.argv = argv
    try:
        return int(args.handler(args))
    except GimbalError as e:
        print(f"gimbal-gym {args.command}: error: {e}", file=sys.stderr)
        return 2
