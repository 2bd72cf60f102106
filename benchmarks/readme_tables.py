"""Writes the README's generated tables from the committed results, so that the front page
never holds a number typed in by hand.

    python benchmarks/readme_tables.py           # rewrite the blocks in README.md
    python benchmarks/readme_tables.py --check   # exit 1 if README.md is out of date

A generated block sits between ``<!-- generated:NAME -->`` and ``<!-- /generated:NAME -->``;
``benchmark`` comes from ``docs/benchmark/results.csv`` (written by ``gimbal-gym benchmark``).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gimbal_gym.cli.benchmark import REFERENCE_LABELS, interval_estimates

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
BENCHMARK_CSV = ROOT / "docs" / "benchmark" / "results.csv"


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


BLOCKS: dict[str, Callable[[], str]] = {"benchmark": benchmark_table}


def render(text: str) -> str:
    """``text`` with every generated block replaced by its current content."""
    for name, make in BLOCKS.items():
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
