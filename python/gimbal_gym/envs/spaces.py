"""The spaces and info keys of every environment over a task batch."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from gimbal_gym._core import PARAM_SCALE_NAMES, EnvBatch

__all__ = [
    "RESET_INFO_KEYS",
    "SCALE_NAMES",
    "STEP_INFO_KEYS",
    "action_space",
    "observation_space",
]

SCALE_NAMES: tuple[str, ...] = PARAM_SCALE_NAMES
"""The episode's plant multipliers s_J, s_E, s_R, reported in every info."""

STEP_INFO_KEYS = ("cost", "normalized_error", "breach", "numerical_fault")
"""Info keys of a step (with SCALE_NAMES)."""

RESET_INFO_KEYS = ("numerical_fault", *SCALE_NAMES)
"""Info keys of a reset: ``numerical_fault`` there says that the episode's first
observation is a fault (its first step ends the episode), and the multipliers."""


def observation_space(batch: EnvBatch) -> spaces.Box[np.float32]:
    """The float32 Box of one observation of ``batch``.

    Previous actions are in [-1, 1], time in [0, episode_seconds + dt], the envelope
    half-width in [0, its value at t = 0] and the reference within +-reference_amplitude,
    and so are the history's copies of them (``history=k``). Rates, torques, errors and
    the other optional fields have no physical bound short of the numerical-fault limit,
    so they span the finite float32 range. (An observation of a step that reports a
    numerical fault may hold inf or NaN; that step is truncated.)
    """
    low, high = batch.observation_bounds()
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box[np.float32]:
    """Normalized voltages of pitch and yaw, [-1, 1]^2 (times u_max volts)."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
