"""What the subcommands share: argument types, the check for optional packages, the
progress bar and the Ray runner (matplotlib's set-up is the library's,
:func:`gimbal_gym.figures.pyplot`)."""

from __future__ import annotations

import argparse
import importlib.util
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from gimbal_gym.cli.settings import SettingsError
from gimbal_gym.envs import scenario_names
from gimbal_gym.seeds import DEFAULT_SEEDS

Task = TypeVar("Task")
Result = TypeVar("Result")


def require(what: str, extra: str, *modules: str, instead: str = "") -> None:
    """Raises SettingsError, before any work, when a module ``what`` needs is missing,
    naming the modules and the pyproject extra that installs them (e.g. "gimbal-gym
    reproduce needs matplotlib: pip install 'gimbal-gym[reproduce]' (or --no-plots)")."""
    require_all(what, [(extra, modules, instead)])


def require_all(what: str, needs: Sequence[tuple[str, Sequence[str], str]]) -> None:
    """:func:`require` for several extras at once, ``needs`` = (extra, modules, instead)
    each: one message names every missing module and one pip command every extra they
    need (the alternative ``instead`` only where a single extra is missing)."""
    missing = [
        (extra, [m for m in modules if importlib.util.find_spec(m) is None], instead)
        for extra, modules, instead in needs
    ]
    missing = [m for m in missing if m[1]]
    if missing:
        names = [name for _, modules, _ in missing for name in modules]
        extras = ",".join(dict.fromkeys(extra for extra, _, _ in missing))
        alternative = f" (or {missing[0][2]})" if len(missing) == 1 and missing[0][2] else ""
        raise SettingsError(
            f"{what} needs {' and '.join(names)}: pip install 'gimbal-gym[{extras}]'{alternative}"
        )


SCENARIO_HELP = f"a name in envs/ ({', '.join(scenario_names())}) or a .toml path"
"""The help of a scenario argument, with the scenario names."""


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def add_run_arguments(
    p: argparse.ArgumentParser,
    *,
    num_envs: int,
    seeds: str,
    policies: bool = False,
    set_help: str = "scenario override (repeatable), e.g. --set perturbation=0.3",
    threads_help: str = "physics threads",
) -> None:
    """The arguments of every command that runs a scenario: --scenario, --policy
    (repeatable, into ``policies``; only with ``policies``), --out, --set (into
    ``overrides``), --num-envs (default ``num_envs``), --seed (default the first seed of the
    range ``seeds`` of :data:`gimbal_gym.seeds.SEED_RANGES`) and --num-threads."""
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    if policies:
        p.add_argument(
            "--policy",
            dest="policies",
            action="append",
            default=[],
            required=True,
            metavar="POLICY",
            help="ppc, pid, adrc, pid-ff (NAME:KEY=VALUE,... replaces parameters, e.g. "
            "pid:secant_limit=6), sb3:PATH (a `gimbal-gym train` directory or model "
            ".zip), mlp:PATH (a `gimbal-gym train --algo cma-es/ars` directory or its "
            "policy.npz) or python:MODULE:NAME / python:FILE.py:NAME (your own controller: a "
            "function on batched observations or a class built with no arguments); "
            "repeat. Agent files (model.zip, vecnormalize.pkl) are pickles: loading one "
            "runs its code, so load only agents you trust",
        )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=set_help
    )
    p.add_argument("--num-envs", type=positive_int, default=num_envs, help="instances per batch")
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEEDS[seeds],
        help=f"base seed (instance i: seed + i; default {DEFAULT_SEEDS[seeds]}, the {seeds} "
        "range of docs/benchmark.md's seed table)",
    )
    p.add_argument("--num-threads", type=positive_int, default=None, help=threads_help)


def progress_bar(show: bool) -> Callable[..., Any] | None:
    """``tqdm.tqdm`` (the ``progress`` argument of the commands' ``run``), or None when
    ``show`` is false (``--no-progress``)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm


def run_on_ray(
    compute: Callable[..., Result],
    tasks: Sequence[Task],
    address: str | None,
    done: Callable[[Task, Result], None],
    *args: Any,
) -> None:
    """Runs ``compute(task, *args)`` for every task as a Ray task of one CPU, on the
    cluster at ``address`` (None: a local one, started and shut down here unless Ray is
    already running), and calls ``done(task, result)`` as each finishes. ``compute`` must
    be a module-level function, so that the workers import it."""
    import ray

    started = False
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(compute)
        pending = {remote.remote(task, *args): task for task in tasks}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                done(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()
