"""Copies a finished ``gimbal-gym benchmark`` directory into the repository without its
models, so that the committed tables, plots and run records are the command's own output.

    python benchmarks/publish_benchmark.py DIR [--dest docs/benchmark]
    python benchmarks/publish_benchmark.py --regenerate [--dest docs/benchmark]

Copies ``results.md``, ``results.csv``, the plots and ``references/*.json`` as they are, and
each ``runs/<name>/run.json`` as ``runs/<name>.json`` (the models stay in DIR: a few MB per
run; ``gimbal-gym benchmark --export-best agents`` commits the best one per task). Files in
the destination that DIR no longer has are removed, so the copy is never a mix of two runs.

``--regenerate`` rewrites the destination's ``results.md``, ``results.csv`` and plots from
its own ``references/*.json`` and ``runs/*.json`` with the current aggregation
(``gimbal_gym.experiments.benchmark``), without training or evaluating anything.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULT_FILES = (
    "results.md",
    "results.csv",
    "performance_profile.png",
    "learning_curves.png",
    "lagrangian_cost.png",
    "budget_curves.png",
)


def publish(src: Path, dest: Path) -> int:
    """Copies ``src`` into ``dest``; returns the number of runs."""
    if not (src / "results.csv").is_file():
        raise SystemExit(f"{src} has no results.csv: run gimbal-gym benchmark --out {src} first")
    for sub in ("references", "runs"):
        shutil.rmtree(dest / sub, ignore_errors=True)
        (dest / sub).mkdir(parents=True)
    for name in RESULT_FILES:
        (dest / name).unlink(missing_ok=True)
        if (src / name).is_file():
            shutil.copy2(src / name, dest / name)
    for path in sorted((src / "references").glob("*.json")):
        shutil.copy2(path, dest / "references" / path.name)
    runs = sorted((src / "runs").glob("*/run.json"))
    for path in runs:
        shutil.copy2(path, dest / "runs" / f"{path.parent.name}.json")
    return len(runs)


def regenerate(dest: Path, reps: int | None = None, command: str | None = None) -> int:
    """Rewrites the tables and plots of a published directory from its run records;
    returns the number of runs."""
    import json

    from gimbal_gym.experiments.benchmark import BOOTSTRAP_REPS, write_results

    refs = {
        p.stem: json.loads(p.read_text("utf-8"))
        for p in sorted((dest / "references").glob("*.json"))
    }
    records = [json.loads(p.read_text("utf-8")) for p in sorted((dest / "runs").glob("*.json"))]
    reps = BOOTSTRAP_REPS if reps is None else reps
    write_results(dest, refs, records, None, reps=reps, command=command)
    return len(records)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("src", type=Path, nargs="?", help="the benchmark's --out directory")
    parser.add_argument("--dest", type=Path, default=ROOT / "docs" / "benchmark")
    parser.add_argument(
        "--regenerate", action="store_true", help="rewrite --dest's tables from its records"
    )
    args = parser.parse_args(argv)
    if args.regenerate:
        command = shlex.join(
            ["python", "benchmarks/publish_benchmark.py", *(sys.argv[1:] if argv is None else argv)]
        )
        print(f"regenerated {args.dest} from {regenerate(args.dest, command=command)} runs")
        return 0
    if args.src is None:
        parser.error("give the benchmark's --out directory, or --regenerate")
    print(f"copied {publish(args.src, args.dest)} runs to {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
