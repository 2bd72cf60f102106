"""Side-by-side throughput of two or more builds of the extension, in one sitting.

    python benchmarks/compare_builds.py old=/tmp/old.so new=python/gimbal_gym/_core.abi3.so

Each build is a copy of ``gimbal_gym/_core.abi3.so`` (loaded in place of
``gimbal_gym._core``, the rest of the package from this checkout), or the ``python``
directory of another checkout with its extension built in place (the whole package from
there, for changes on both sides of the binding). Every round runs each build in a fresh
process at each thread count, in turn, so the builds share the machine's state; the
figure per build is the median over rounds of ``gym.make_vec`` steps per second
(``gimbal-gym bench``'s vector-env row and workload), and the ratio is to the first build.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys

CHILD = """
import importlib.util, os, sys
if os.path.isdir(sys.argv[1]):
    sys.path.insert(0, sys.argv[1])
else:
    spec = importlib.util.spec_from_file_location("gimbal_gym._core", sys.argv[1])
    core = importlib.util.module_from_spec(spec)
    sys.modules["gimbal_gym._core"] = core
    spec.loader.exec_module(core)
from gimbal_gym._throughput import throughput
n, threads, seconds, scenario = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
step = throughput._gimbal_vector(threads, scenario=scenario)(n)
print(statistics.median(throughput.measure(step, seconds, 3)) * n)
"""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "builds",
        nargs="+",
        metavar="NAME=PATH",
        help="a name and a _core .so or a package directory",
    )
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--seconds", type=float, default=0.5, help="per measurement window")
    p.add_argument("--scenario", default="paper-step")
    args = p.parse_args()
    builds = [b.split("=", 1) for b in args.builds]
    rates: dict[tuple[str, int], list[float]] = {}
    child = "import statistics\n" + CHILD
    for r in range(args.rounds):
        for threads in args.threads:
            for name, path in builds:
                argv = [path, str(args.num_envs), str(threads), str(args.seconds), args.scenario]
                out = subprocess.run(
                    [sys.executable, "-c", child, *argv],
                    check=True,
                    capture_output=True,
                    text=True,
                )
                rates.setdefault((name, threads), []).append(float(out.stdout))
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
    print(f"make_vec {args.scenario}, {args.num_envs} envs, median of {args.rounds} rounds")
    print("| build | threads | M steps/s | min | max | ratio |")
    print("|---|---|---|---|---|---|")
    for threads in args.threads:
        base = statistics.median(rates[(builds[0][0], threads)])
        for name, _ in builds:
            x = rates[(name, threads)]
            m = statistics.median(x)
            print(
                f"| {name} | {threads} | {m / 1e6:.3f} | {min(x) / 1e6:.3f} | "
                f"{max(x) / 1e6:.3f} | {m / base:.3f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
