"""Render modes and the scope recording of the Gymnasium environments."""

from __future__ import annotations

from typing import Any

import numpy as np

from gimbal_gym._core import DTypeError, EnvBatch, OutOfRangeError
from gimbal_gym.scope import Scope, Window

__all__ = ["RENDER_MODES", "RenderModes"]


class RenderModes(list[str]):
    """A list of render modes whose ``in`` refuses what is not a str or None with a
    DTypeError: ``gym.make`` asks ``render_mode in metadata["render_modes"]`` before the
    env sees the argument, and then calls str methods on it (an ``AttributeError`` inside
    Gymnasium for ``render_mode=1``)."""

    def __contains__(self, mode: object) -> bool:
        if mode is not None and not isinstance(mode, str):
            raise DTypeError(
                f"render_mode: expected None or a str ({' or '.join(map(repr, self))}), "
                f"got {mode!r} ({type(mode).__name__})"
            )
        return super().__contains__(mode)


RENDER_MODES = RenderModes(["rgb_array", "human"])
"""The class's ``metadata["render_modes"]``: the scope picture of :mod:`gimbal_gym.scope`,
as an array or in a window. An instance's metadata lists "human" only where a window can
open (a display and matplotlib)."""


def _metadata(cls_metadata: dict[str, Any], batch: EnvBatch, **extra: Any) -> dict[str, Any]:
    modes = [m for m in RENDER_MODES if m != "human" or Window.unavailable() is None]
    return {**cls_metadata, "render_modes": modes, "render_fps": round(1.0 / batch.dt), **extra}


def _scope(render_mode: str | None, batch: EnvBatch, instances: int) -> Scope | None:
    """The scope recording the first ``instances`` instances, or None without rendering.

    Raises:
        DTypeError: a render mode that is not a str. OutOfRangeError: an unknown render
            mode, or "human" without a display or matplotlib.
    """
    if render_mode is None:
        return None
    if render_mode not in RENDER_MODES:
        raise OutOfRangeError(
            f"render_mode={render_mode!r} is not supported; use None, "
            + " or ".join(repr(m) for m in RENDER_MODES)
        )
    if render_mode == "human" and (reason := Window.unavailable()):
        raise OutOfRangeError(reason)
    return Scope(instances, batch.dt, batch.scenario.get("u_max"))


def _scope_fields(field_names: list[str]) -> list[int]:
    """Observation indices the scope reads: the envelope half-width, then the applied
    (clipped) actions of pitch and yaw."""
    names = ["pitch.envelope_bound", "pitch.previous_action", "yaw.previous_action"]
    return [field_names.index(name) for name in names]


def _record(scope: Scope, batch: EnvBatch, fields: list[int]) -> None:
    """One sample of the first instances of ``batch``, after a step."""
    k = len(scope.count)
    sim = batch.sim
    obs = batch.obs[:k].astype(np.float64)
    half_width = obs[:, fields[0]]
    scope.record(
        sim.time[:k],
        batch.normalized_error[:k] * half_width[:, None],
        half_width,
        obs[:, fields[1:]] * (scope.u_max or 1.0),
        sim.relative_rate[:k] - sim.rate[:k],
    )
