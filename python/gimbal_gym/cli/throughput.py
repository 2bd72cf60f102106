"""``gimbal-gym bench``: throughput of gimbal_gym and its peers, measured in one run."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from gimbal_gym.experiments.extras import require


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
        "throughput.png into --out. The criterion rows need a source checkout and cargo; "
        "an installed package skips them.",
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
    from gimbal_gym._throughput import throughput

    needs = {m for row in throughput.selected(args.only) for m in row.needs}
    require("gimbal-gym bench", "bench", "matplotlib", *sorted(needs))
    kernel = not args.no_kernel
    if kernel and throughput.checkout() is None:
        print(
            "gimbal-gym bench: no source checkout, so no criterion rows (they run "
            "`cargo bench` in one)",
            file=sys.stderr,
        )
        kernel = False
    args.out.mkdir(parents=True, exist_ok=True)
    command = "gimbal-gym " + shlex.join(args.argv)
    if args.no_progress:
        report = throughput.run(
            args.out, args.quick, kernel, args.only, lambda label: None, command
        )
    else:
        from tqdm import tqdm

        with tqdm(total=throughput.count(kernel, args.only, args.quick), unit="config") as bar:

            def progress(label: str) -> None:
                if bar.n or bar.desc:
                    bar.update(1)
                bar.set_description(label[:60])

            report = throughput.run(args.out, args.quick, kernel, args.only, progress, command)
            bar.update(1)
    print(Path(report).read_text())
    print(f"table: {report}")
    return 0
