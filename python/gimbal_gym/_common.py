"""What the Python environments (``envs`` and ``sb3``) share: a new batch (a residual PID
with the tuned gains), the checks of
seeds and actions, and the guard of their ``reset``/``step``.

One caller at a time: the Rust calls release the GIL, so a second Python thread could
otherwise step an environment while the first is still in its step (or reading its
outputs). The bindings refuse that with :class:`gimbal_gym.ConcurrentUseError` for the Rust
objects; :func:`exclusive` does the same for the Python layers over them (whose steps also
read the batch's buffers after the Rust call), without ever blocking: the refused call
raises at once and changes nothing.
"""

from __future__ import annotations

import functools
import threading
import tomllib
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import ConcurrentUseError, DTypeError, EnvBatch, OutOfRangeError

F = TypeVar("F", bound=Callable[..., Any])

_LOCK = "_gimbal_call_lock"

SEED_END = 2**64
"""Seeds are integers in [0, SEED_END)."""


def exclusive(method: F) -> F:
    """Makes ``method`` raise ConcurrentUseError while another thread is inside an
    ``exclusive`` method of the same object (the same thread may nest them)."""

    @functools.wraps(method)
    def guarded(self: Any, *args: Any, **kwargs: Any) -> Any:
        lock = self.__dict__.get(_LOCK) or self.__dict__.setdefault(_LOCK, threading.RLock())
        if not lock.acquire(blocking=False):
            raise ConcurrentUseError(
                f"{type(self).__name__}.{method.__name__}: this environment is in use by "
                "a call from another thread; use one environment per thread, or guard it "
                "with a lock"
            )
        try:
            return method(self, *args, **kwargs)
        finally:
            lock.release()

    return guarded  # type: ignore[return-value]


def with_residual_gains(text: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``overrides`` plus ``residual_pid`` = the tuned PID gains (``default_gains.toml``)
    when the scenario (TOML ``text`` with ``overrides``) has ``residual = "pid"`` and sets
    no ``residual_pid`` of its own, so a residual agent starts from the tuned PID."""
    merged = dict(overrides)
    if "residual_pid" in merged or merged.get("residual", "") not in ("pid", ""):
        return merged
    try:
        table = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError):
        return merged  # the core reports it (and parses deep nesting without recursion)
    if merged.get("residual", table.get("residual")) == "pid" and "residual_pid" not in table:
        from gimbal_gym.policies import PID_PARAM_NAMES, default_gains

        gains = default_gains()["pid"]
        merged["residual_pid"] = {
            k: v for k, v in gains.items() if k in PID_PARAM_NAMES and k != "u_max"
        }
    return merged


def new_batch(
    scenario_toml: str,
    overrides: dict[str, Any],
    num_envs: int,
    num_threads: int | None,
    autoreset: str,
) -> EnvBatch:
    """A batch of the scenario ``scenario_toml`` (TOML text) with a random seed."""
    # Unseeded environments are random, as in Gymnasium; reset(seed=...) reseeds.
    seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
    return EnvBatch(
        scenario_toml,
        with_residual_gains(scenario_toml, overrides),
        num_envs=num_envs,
        num_threads=num_threads,
        autoreset=autoreset,
        seed=seed,
    )


def seed_value(seed: Any) -> int:
    """``seed`` as an int, or DTypeError/OutOfRangeError unless an integer in [0, 2**64)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise DTypeError(f"seed: expected an int in [0, 2**64) or None, got {seed!r}")
    if not 0 <= int(seed) < SEED_END:
        raise OutOfRangeError(f"seed: must be in [0, 2**64), got {seed}")
    return int(seed)


def as_actions(actions: Any) -> NDArray[np.floating[Any]]:
    """float32/float64 arrays as they are; other real arrays and array-likes as float64."""
    a = np.asarray(actions)
    if a.dtype == np.float64 or a.dtype == np.float32:
        return a
    if a.dtype.kind in "biu":
        return a.astype(np.float64)
    raise DTypeError(f"actions: expected real numbers, got a {a.dtype} array of shape {a.shape}")
