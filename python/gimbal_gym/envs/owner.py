"""The base of every environment over one task batch (the Gymnasium single and vector envs,
the SB3 VecEnv)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import PARAM_SCALE_NAMES, ClosedEnvironmentError, EnvBatch, SimulatorView

__all__ = ["_BatchOwner"]


class _BatchOwner:
    """What every environment over one ``EnvBatch`` shares: the batch, its read-only plant
    view ``sim`` and the refusal of any use after ``close``. The batch owns the episode
    lifecycle (reset before step, autoreset, final observations); an owner keeps none of
    its own and reads the batch's."""

    _batch: EnvBatch | None
    _sim: SimulatorView
    field_names: list[str]
    scenario: dict[str, Any]
    episode_steps: int
    _obs: NDArray[np.float32]
    _reward: NDArray[np.float64]
    _terminated: NDArray[np.bool_]
    _truncated: NDArray[np.bool_]
    _start_fault: NDArray[np.bool_]
    _scales: list[NDArray[np.float64]]

    def _own(self, batch: EnvBatch) -> EnvBatch:
        """Takes ``batch`` as this environment's batch, with its names and its live
        (zero-copy, read-only) output views, and returns it."""
        self._batch = batch
        self._sim = batch.sim
        self.field_names = batch.field_names
        self.scenario = batch.scenario
        self.episode_steps = batch.episode_steps
        self._obs = batch.obs
        self._reward = batch.reward
        self._terminated = batch.terminated
        self._truncated = batch.truncated
        self._start_fault = batch.start_fault
        self._scales = [getattr(batch, name) for name in PARAM_SCALE_NAMES]
        return batch

    @property
    def sim(self) -> SimulatorView:
        """Read-only ``Simulator``-like view of the plant: ``rate``, ``torque`` (num_envs, 2),
        ``time`` (num_envs,), ... as live zero-copy views."""
        self._live()
        return self._sim

    @property
    def batch(self) -> EnvBatch:
        """The underlying ``gimbal_gym._core.EnvBatch``."""
        return self._live()

    def _live(self) -> EnvBatch:
        if self._batch is None:
            raise ClosedEnvironmentError(f"this {type(self).__name__} is closed")
        return self._batch

    def _release(self) -> None:
        """Drops the batch: later calls raise ClosedEnvironmentError."""
        self._batch = None
