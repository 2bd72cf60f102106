"""One caller at a time: the guard of the Python environments' ``reset``/``step``.

The Rust calls release the GIL, so a second Python thread could otherwise step an
environment while the first is still in its step (or reading its outputs). The bindings
refuse that with :class:`gimbal_gym.ConcurrentUseError` for the Rust objects; this
decorator does the same for the Python layers over them (whose steps also read the
batch's buffers after the Rust call), without ever blocking: the refused call raises at
once and changes nothing.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from gimbal_gym._core import ConcurrentUseError

F = TypeVar("F", bound=Callable[..., Any])

_LOCK = "_gimbal_call_lock"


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
