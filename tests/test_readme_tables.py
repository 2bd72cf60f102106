"""The README's generated tables match the committed results they are generated from."""

from __future__ import annotations

import importlib.util

import pytest

from conftest import ROOT

spec = importlib.util.spec_from_file_location(
    "readme_tables", ROOT / "benchmarks" / "readme_tables.py"
)
assert spec is not None and spec.loader is not None
readme_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_tables)


def test_readme_tables_are_current() -> None:
    assert readme_tables.main(["--check"]) == 0, "run python benchmarks/readme_tables.py"


def test_render_replaces_only_the_block() -> None:
    text = "before\n<!-- generated:benchmark -->\nstale\n<!-- /generated:benchmark -->\nafter\n"
    new = readme_tables.render(text, ["benchmark"])
    assert new.startswith("before\n<!-- generated:benchmark -->\n| controller |")
    assert new.endswith("\n<!-- /generated:benchmark -->\nafter\n") and "stale" not in new
    assert readme_tables.render(new, ["benchmark"]) == new


def test_throughput_block_has_every_target_with_a_verdict() -> None:
    text = "a\n<!-- generated:throughput -->\nstale\n<!-- /generated:throughput -->\nb\n"
    new = readme_tables.render(text, ["throughput"])
    rows = [line for line in new.splitlines() if line.startswith("| ") and "target" not in line]
    assert len(rows) == 7 and all(r.endswith(("| met |", "| not met |")) for r in rows)
    assert "stale" not in new and readme_tables.render(new, ["throughput"]) == new


def test_render_names_a_missing_block() -> None:
    with pytest.raises(SystemExit, match="generated:benchmark"):
        readme_tables.render("no block here\n")
