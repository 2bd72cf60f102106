"""Writes the README's generated tables from the committed results, so that the front page
never holds a number typed in by hand.

    python benchmarks/readme_tables.py           # rewrite the blocks in README.md
    python benchmarks/readme_tables.py --check   # exit 1 if README.md is out of date

A generated block sits between ``<!-- generated:NAME -->`` and ``<!-- /generated:NAME -->``;
``benchmark`` comes from ``docs/benchmark/results.csv`` (written by ``gimbal-gym benchmark``),
``throughput`` from ``docs/throughput/side_by_side.csv`` and ``docs/throughput/results.csv``
(written by ``gimbal-gym bench``), with the CartPole ratio of
``docs/throughput/outside_harness.csv`` (``python benchmarks/outside_harness.py --with-bench``,
run right after it) beside the bench's.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from gimbal_gym._throughput.throughput import (
    CARTPOLE_SINGLE,
    CARTPOLE_VECTOR,
    COUPLED,
    ENVPOOL,
    KERNEL_CALL,
    SINGLE,
    VECTOR,
)
from gimbal_gym.experiments.benchmark import REFERENCE_LABELS, interval_estimates

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BENCHMARK_CSV = ROOT / "docs" / "benchmark" / "results.csv"
BENCH_CSV = ROOT / "docs" / "throughput" / "results.csv"
SIDE_BY_SIDE_CSV = ROOT / "docs" / "throughput" / "side_by_side.csv"
HARNESS_CSV = ROOT / "docs" / "throughput" / "outside_harness.csv"


def benchmark_table(path: Path = BENCHMARK_CSV) -> str:
    """One row per controller, one pair of columns per task: the normalized score (IQM over
    training seeds with its 95 % CI for learned rows) and the breach rate after 0.5 s (the
    median over seeds)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    groups: dict[tuple[str, str], dict[str, list[dict[str, str]]]] = {}
    for r in rows:
        groups.setdefault((r["algo"], r["variant"]), {}).setdefault(r["task"], []).append(r)
    head = "| controller | " + " | ".join(
        f"`{t}` score | `{t}` breach rate after 0.5 s" for t in tasks
    )
    lines = [head + " |", "|---" * (1 + 2 * len(tasks)) + "|"]
    for (algo, variant), by_task in groups.items():
        if variant == "reference":
            label = REFERENCE_LABELS[algo]
        else:
            label = algo if variant == "plain" else f"{algo} ({variant})"
        cells = [label]
        for task in tasks:
            members = by_task.get(task, [])
            if not members:
                cells += ["-", "-"]
                continue
            scores = [float(m["score"]) for m in members]
            breach = float(np.median([float(m["late_breach_rate"]) for m in members]))
            if variant == "reference":
                cells.append(f"{scores[0]:.3f}")
            elif len(scores) == 1:
                cells.append(f"{scores[0]:.3f} (1 seed)")
            else:
                iqm, low, high = interval_estimates(scores)
                cells.append(f"{iqm:.3f} [{low:.3f}, {high:.3f}] ({len(scores)} seeds)")
            cells.append(f"{breach:.4f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _si(x: float) -> str:
    return f"{x / 1e6:.2f} M" if x >= 1e6 else f"{x / 1e3:.0f} k"


def throughput_table(
    path: Path = SIDE_BY_SIDE_CSV, kernel_path: Path = BENCH_CSV, harness_path: Path = HARNESS_CSV
) -> str:
    """The throughput targets at 4096 instances and 2 threads, each with its figure from the
    committed ``gimbal-gym bench`` run and whether it is met. A ratio of two configurations
    is the median over the side-by-side rounds of the ratio within each round. The Python
    API is compared with the kernel in the rounds (the env's own ``EnvBatch.step``); the
    criterion figure, measured apart, is quoted beside it."""
    with open(path, newline="") as f:
        rounds = list(csv.DictReader(f))

    def rates(name: str, threads: int | None, n: int = 4096) -> dict[int, float]:
        want = "" if threads is None else str(threads)
        got = {
            int(r["round"]): float(r["steps_per_s"])
            for r in rounds
            if (r["implementation"], r["threads"], int(r["num_envs"])) == (name, want, n)
        }
        if not got:
            raise SystemExit(f"{path}: no rounds of {name!r}, threads {want or '-'}, {n}")
        return got

    def median(x: dict[int, float]) -> float:
        return float(np.median(list(x.values())))

    def shown(ratio: float, percent: bool) -> str:
        if percent:
            return f"{100 * ratio:.0f} %"
        return f"{ratio:.2f}x" if ratio < 10 else f"{ratio:.1f}x"

    def row(target: str, ratio: float, measured: str, goal: float, percent: bool) -> str:
        verdict = "met" if ratio >= goal else "not met"
        return f"| {target} | {shown(ratio, percent)} ({measured}) | {verdict} |"

    def per_round(a: dict[int, float], b: dict[int, float]) -> list[float]:
        """a/b within each round that both have."""
        return [a[k] / b[k] for k in sorted(a.keys() & b.keys())]

    def versus(
        target: str,
        a: dict[int, float],
        b: dict[int, float],
        goal: float,
        percent: bool = False,
        note: str = "",
    ) -> str:
        """The row for a/b: the median over the rounds of the ratio within each."""
        ratios = per_round(a, b)
        spread = f"{shown(min(ratios), percent)} to {shown(max(ratios), percent)}"
        measured = f"{_si(median(a))} vs {_si(median(b))} steps/s; rounds {spread}{note}"
        return row(target, float(np.median(ratios)), measured, goal, percent)

    with open(kernel_path, newline="") as f:
        kernel = next(
            float(r["steps_per_s"])
            for r in csv.DictReader(f)
            if r["implementation"].startswith("Rust kernel: EnvBatch::step")
            and (r["threads"], r["num_envs"]) == ("2", "4096")
        )
    with open(harness_path, newline="") as f:
        harness = [float(r["ratio"]) for r in csv.DictReader(f)]
    outside = (
        f"; outside harness: {shown(float(np.median(harness)), False)} "
        f"({shown(min(harness), False)} to {shown(max(harness), False)}, {len(harness)} rounds)"
    )
    v1, v2 = rates(VECTOR, 1), rates(VECTOR, 2)
    pool1 = float(np.median(per_round(v2, rates(ENVPOOL, 1))))
    lines = [
        f"| target (4096 instances, 2 threads, `gym.make_vec`; {len(v2)} side-by-side "
        "rounds) | measured | |",
        "|---|---|---|",
        versus(
            ">= 1.0x Gymnasium's numpy CartPole vector env",
            v2,
            rates(CARTPOLE_VECTOR, None),
            1.0,
            note=outside,
        ),
        versus(
            ">= 30x EnvPool CartPole-v1 (sync, 2 threads)",
            v2,
            rates(ENVPOOL, 2),
            30.0,
            note=f"; vs EnvPool on 1 thread: {pool1:.1f}x",
        ),
        versus(">= 1.8x two-thread scaling", v2, v1, 1.8),
        versus(
            "Python API >= 85 % of the Rust kernel (`EnvBatch.step`, no copies)",
            v2,
            rates(KERNEL_CALL, 2),
            0.85,
            percent=True,
            note=f"; vs criterion's `EnvBatch::step`, outside the rounds: "
            f"{100 * median(v2) / kernel:.0f} %",
        ),
        versus(
            "single env (`gym.make`) >= 1.0x CartPole-v1 (`gym.make`)",
            rates(SINGLE, None, 1),
            rates(CARTPOLE_SINGLE, None, 1),
            1.0,
        ),
        versus(
            "coupled gimbal (`coupled-step-dr`) >= 50 % of the decoupled rate",
            rates(COUPLED, 2),
            v2,
            0.5,
            percent=True,
        ),
    ]
    lines.append(
        "| no allocation per step | `crates/gimbal-core/tests/no_alloc.rs`: 0 in 200 steps, "
        "1-3 threads (asserted by `make test`) | met |"
    )
    return "\n".join(lines)


BLOCKS: dict[str, Callable[[], str]] = {
    "benchmark": benchmark_table,
    "throughput": throughput_table,
}


def render(text: str, names: Iterable[str] | None = None) -> str:
    """``text`` with the generated blocks ``names`` (all if None) replaced by their current
    content."""
    for name in BLOCKS if names is None else names:
        make = BLOCKS[name]
        pattern = re.compile(
            rf"(<!-- generated:{name} -->\n).*?(<!-- /generated:{name} -->)", re.DOTALL
        )
        match = pattern.search(text)
        if match is None:
            raise SystemExit(f"README.md has no <!-- generated:{name} --> block")
        block = match.group(1) + make() + "\n" + match.group(2)
        text = text[: match.start()] + block + text[match.end() :]
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="fail if README.md is stale")
    args = parser.parse_args(argv)
    text = README.read_text(encoding="utf-8")
    new = render(text)
    if args.check:
        if new != text:
            print("README.md is out of date: run python benchmarks/readme_tables.py")
            return 1
        return 0
    README.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
