"""The ``gimbal-gym`` console script: one subcommand per task.

    gimbal-gym reproduce --out DIR [--num-envs 1000] [--seed 0] [--seconds S]
    gimbal-gym train --algo ppo|sac --scenario S --timesteps N --out DIR
    gimbal-gym evaluate --scenario S --policy ppc --policy pid --policy sb3:PATH --out DIR
    gimbal-gym sweep --scenario S --policy ... --grid KEY=V1,V2 ... --out DIR [--backend ray]

Each subcommand is registered by an ``add_<name>(subparsers)`` function listed in
:data:`SUBCOMMANDS`, which adds its parser and sets ``handler`` to a function taking the
parsed arguments and returning the exit status. To add one (``evaluate``, ``sweep``,
``train``, ``bench``), write both functions and append the first to the list.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gimbal_gym import GimbalError, __version__
from gimbal_gym.evaluate import add_evaluate
from gimbal_gym.sweep import add_sweep
from gimbal_gym.train import add_train


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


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
    p.add_argument("--num-envs", type=_positive_int, default=1000, help="instances per experiment")
    p.add_argument("--seed", type=int, default=0, help="base seed (instance i: seed + i)")
    p.add_argument(
        "--seconds",
        type=_positive_float,
        default=None,
        help="episode length, s (default: the scenarios' 5 s; shorter for quick runs)",
    )
    p.add_argument(
        "--fine-envs",
        type=_positive_int,
        default=64,
        help="instances of the 0.1 ms control-period run (10x the steps)",
    )
    p.add_argument("--num-threads", type=_positive_int, default=None, help="default: all")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=reproduce)


def reproduce(args: argparse.Namespace) -> int:
    from gimbal_gym import reproduce as experiments

    progress: Callable[..., Any] | None = None
    if not args.no_progress:
        from tqdm import tqdm

        progress = tqdm
    report = experiments.run(
        args.out,
        num_envs=args.num_envs,
        seed=args.seed,
        seconds=args.seconds,
        fine_envs=args.fine_envs,
        num_threads=args.num_threads,
        plots=not args.no_plots,
        command="gimbal-gym " + shlex.join(args.argv),
        progress=progress,
    )
    print(f"report: {report}")
    return 0


def add_bench(subparsers: Any) -> None:
    """``gimbal-gym bench``: throughput of gimbal_gym and its peers, measured in one run."""
    p = subparsers.add_parser(
        "bench",
        help="measure environment steps/s of gimbal_gym and its peers in one run",
        description="Measure environment steps per second (one instance, both axes, one "
        "1 ms period) of the gimbal_gym vector env (plain and with PPC in Rust), the single "
        "env, the SB3 VecEnv, a numpy RK4 implementation of the same plant, Gymnasium's "
        "CartPole vector and sync envs, EnvPool's CartPole and the Rust kernels (criterion), "
        "at num_envs 1..16384 and 1 and 2 threads. Writes results.md, results.csv and "
        "throughput.png into --out. Runs from a source checkout (code in benchmarks/).",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="tiny timing windows (a smoke run)")
    p.add_argument(
        "--no-kernel", action="store_true", help="skip the criterion rows (they need cargo)"
    )
    p.add_argument(
        "--only",
        action="append",
        metavar="TEXT",
        help="keep only rows whose name contains TEXT (repeatable)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=bench)


def bench(args: argparse.Namespace) -> int:
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "throughput.py"
    if not path.is_file():
        raise GimbalError(
            f"gimbal-gym bench runs from a source checkout: {path} does not exist "
            "(clone the repository and install it with `make dev`)"
        )
    spec = importlib.util.spec_from_file_location("gimbal_gym_throughput", path)
    assert spec is not None and spec.loader is not None
    throughput = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = throughput  # dataclasses look their module up there
    spec.loader.exec_module(throughput)
    args.out.mkdir(parents=True, exist_ok=True)
    kernel = not args.no_kernel
    if args.no_progress:
        report = throughput.run(args.out, args.quick, kernel, args.only, lambda label: None)
    else:
        from tqdm import tqdm

        with tqdm(total=throughput.count(kernel, args.only), unit="config") as bar:

            def progress(label: str) -> None:
                if bar.n or bar.desc:
                    bar.update(1)
                bar.set_description(label[:60])

            report = throughput.run(args.out, args.quick, kernel, args.only, progress)
            bar.update(1)
    print(Path(report).read_text())
    print(f"table: {report}")
    return 0


#: The subcommands, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable[[Any], None]] = [
    add_reproduce,
    add_evaluate,
    add_sweep,
    add_train,
    add_bench,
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


if __name__ == "__main__":
    sys.exit(main())
