"""Every error gimbal-gym raises, in one place (docs/errors.md): the classes the Rust core
maps its error enum onto (raised by ``gimbal_gym._core``) and the ones only the Python
layers raise. All derive from :class:`GimbalError` and from the fitting builtin, so
``except ValueError`` still catches a :class:`ShapeError`.
"""

from __future__ import annotations

from gimbal_gym._core import (
    ClosedEnvironmentError,
    ConcurrentUseError,
    DTypeError,
    GimbalError,
    NonFiniteError,
    OutOfRangeError,
    PanicError,
    ResetNeededError,
    ScenarioError,
    ShapeError,
    ThreadPoolError,
    UnknownNameError,
)

__all__ = [
    "AgentError",
    "ClosedEnvironmentError",
    "ConcurrentUseError",
    "DTypeError",
    "ExportError",
    "GimbalError",
    "NonFiniteError",
    "OutOfRangeError",
    "PanicError",
    "ResetNeededError",
    "ScenarioError",
    "SettingsError",
    "ShapeError",
    "ThreadPoolError",
    "UnknownNameError",
]


class AgentError(GimbalError, ValueError):
    """A learned agent cannot be used: its files are missing or unreadable, its
    ``train.json`` is malformed, or it was made for other observation or action spaces
    than the scenario's."""


class SettingsError(GimbalError, ValueError):
    """A command's setting is unusable: malformed ``KEY=VALUE`` text, an empty or malformed
    sweep grid, an output directory that cannot be written, results on disk computed with
    other settings, or a policy that cannot run on the scenario."""


class ExportError(GimbalError, ValueError):
    """A controller cannot be exported as asked: an unknown format, precision or delay, a
    policy that has no export, or a C compiler that is missing or fails."""
