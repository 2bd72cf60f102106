"""Where an experiment's independent tasks run: the Ray runner (the local loop is each
experiment's own)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

Task = TypeVar("Task")
Result = TypeVar("Result")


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
