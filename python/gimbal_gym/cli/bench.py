"""``gimbal-gym bench``: throughput of gimbal_gym and its peers, measured in one run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gimbal_gym import GimbalError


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

    path = Path(__file__).resolve().parents[3] / "benchmarks" / "throughput.py"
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
