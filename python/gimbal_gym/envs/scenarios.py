"""Scenarios by name or path: the ``envs/*.toml`` files and the task batches made from them."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gimbal_gym._core import EnvBatch, ScenarioError, UnknownNameError

__all__ = ["SCENARIO_DIRS", "load_scenario", "new_env_batch", "scenario_names"]

_PACKAGE_SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
_REPO_SCENARIOS = Path(__file__).resolve().parent.parent.parent.parent / "envs"
SCENARIO_DIRS = tuple(d for d in (_PACKAGE_SCENARIOS, _REPO_SCENARIOS) if d.is_dir())
"""Where scenario names are looked up: the copies shipped in the package
(``gimbal_gym/scenarios``, links to ``envs/`` in the repository), then ``envs/`` of a
source checkout."""


def scenario_names() -> list[str]:
    """The names accepted as ``scenario=`` (the ``envs/*.toml`` files, without suffix)."""
    return sorted({p.stem for d in SCENARIO_DIRS for p in d.glob("*.toml")})


def _scenario_file(scenario: str | os.PathLike[str]) -> Path:
    text = os.fspath(scenario)
    if isinstance(scenario, os.PathLike) or text.endswith(".toml") or os.sep in text:
        path = Path(text)
        if not path.is_file():
            raise ScenarioError(f"scenario file {text!r} does not exist")
        return path
    for d in SCENARIO_DIRS:
        path = d / f"{text}.toml"
        if path.is_file():
            return path
    raise UnknownNameError(
        f"unknown scenario {text!r}; valid names are: {', '.join(scenario_names())} "
        "(or give a path to a .toml file)"
    )


def load_scenario(scenario: str | os.PathLike[str]) -> str:
    """The TOML text of ``scenario``: a name in ``envs/`` (e.g. ``"paper-step"``) or a path
    to a ``.toml`` file.

    Raises:
        UnknownNameError: an unknown name (the message lists the valid ones).
        ScenarioError: a path that does not exist, or a file that is not UTF-8 text.
    """
    path = _scenario_file(scenario)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"scenario file {os.fspath(path)!r} is not UTF-8 text (TOML must be): "
            f"byte {e.start} is {e.object[e.start : e.start + 1]!r}"
        ) from None


def new_env_batch(
    scenario: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    *,
    num_envs: int,
    num_threads: int | None,
    autoreset: str,
    seed: int,
) -> EnvBatch:
    """An ``EnvBatch`` of ``scenario`` (a name or path) with ``overrides`` (a residual PID
    has the core's tuned gains unless the scenario sets ``residual_pid``)."""
    return EnvBatch(
        load_scenario(scenario),
        dict(overrides),
        num_envs=num_envs,
        num_threads=num_threads,
        autoreset=autoreset,
        seed=seed,
    )
