"""Writes the README's generated tables from the committed results, so that the front page
never holds a number typed in by hand.

    python benchmarks/readme_tables.py           # rewrite the blocks in README.md
    python benchmarks/readme_tables.py --check   # exit 1 if README.md is out of date

A generated block sits between ``<!-- generated:NAME -->`` and ``<!-- /generated:NAME -->``;
``benchmark`` comes from ``docs/benchmark/results.csv`` (written by ``gimbal-gym benchmark``),
``throughput`` from ``docs/bench/results.csv`` (written by ``gimbal-gym bench``).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from gimbal_gym.cli.benchmark import REFERENCE_LABELS, interval_estimates

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BENCHMARK_CSV = ROOT / "docs" / "benchmark" / "results.csv"
BENCH_CSV = ROOT / "docs" / "bench" / "results.csv"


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


def throughput_table(path: Path = BENCH_CSV) -> str:
    """The throughput targets at 4096 instances and 2 threads, each with its figure from the
    committed ``gimbal-gym bench`` run and whether it is met."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))

    def rate(prefix: str, threads: int | None, n: int = 4096) -> float:
        want = "" if threads is None else str(threads)
        for r in rows:
            name, r_threads, r_n = r["implementation"], r["threads"], int(r["num_envs"])
            if name.startswith(prefix) and r_threads == want and r_n == n:
                return float(r["steps_per_s"])
        raise SystemExit(f"{path}: no row {prefix!r}, threads {want or '-'}, num_envs {n}")

    vec = "gimbal_gym vector env (make_vec)"
    v1, v2 = rate(vec, 1), rate(vec, 2)
    cartpole = rate("Gymnasium CartPole vector env", None)
    pool1, pool2 = rate("EnvPool CartPole-v1", 1), rate("EnvPool CartPole-v1", 2)
    kernel = rate("Rust kernel: EnvBatch::step", 2)
    single, single_cartpole = (
        rate("gimbal_gym single env", None, 1),
        rate("Gymnasium CartPole-v1", None, 1),
    )
    coupled = rate("gimbal_gym vector env, coupled gimbal", 2)

    def row(target: str, measured: str, ratio: float, goal: float) -> str:
        return f"| {target} | {measured} | {'met' if ratio >= goal else 'not met'} |"

    lines = [
        "| target (4096 instances, 2 threads, `gym.make_vec`) | measured | |",
        "|---|---|---|",
        row(
            ">= 1.0x Gymnasium's numpy CartPole vector env",
            f"{_si(v2)} vs {_si(cartpole)} steps/s = {v2 / cartpole:.2f}x",
            v2 / cartpole,
            1.0,
        ),
        row(
            ">= 30x EnvPool CartPole-v1 (sync, 2 threads)",
            f"{_si(v2)} vs {_si(pool2)} = {v2 / pool2:.1f}x (vs EnvPool on 1 thread: "
            f"{v2 / pool1:.1f}x)",
            v2 / pool2,
            30.0,
        ),
        row(
            ">= 1.8x two-thread scaling",
            f"{_si(v2)} / {_si(v1)} = {v2 / v1:.2f}x",
            v2 / v1,
            1.8,
        ),
        row(
            "Python API >= 85 % of the Rust kernel (`EnvBatch::step`, criterion)",
            f"{_si(v2)} vs {_si(kernel)} = {100 * v2 / kernel:.0f} %",
            v2 / kernel,
            0.85,
        ),
        row(
            "single env (`gym.make`) >= 1.0x CartPole-v1 (`gym.make`)",
            f"{_si(single)} vs {_si(single_cartpole)} = {single / single_cartpole:.2f}x",
            single / single_cartpole,
            1.0,
        ),
        row(
            "coupled gimbal (`coupled-step-dr`) >= 50 % of the decoupled rate",
            f"{_si(coupled)} vs {_si(v2)} = {100 * coupled / v2:.0f} %",
            coupled / v2,
            0.5,
        ),
        "| no allocation per step | `crates/gimbal-core/tests/no_alloc.rs`: 0 in 200 steps, "
        "1-3 threads (asserted by `make test`) | met |",
    ]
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
