"""Budget checkpoints: what a run would return if its training stopped at a fraction of
its budget, measured on the validation instances, with the training CPU time and the
environment steps spent so far: the axes of the budget curves.

A checkpoint is not training: its CPU and wall time (saving the model, reading it back,
evaluating it) are left out of the run's ``train_cpu_seconds`` and ``train_seconds``, so
the budget of a run with checkpoints is the budget of the same run without them.
Checkpoints never change the training: the evaluation runs on its own batch, reads the
policy without updating it or its normalization statistics, and draws no random numbers
of the learner.
"""

from __future__ import annotations

import contextlib
import json
import random
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.experiments.benchmark.protocol import CHECKPOINTS, validation_figures


class Budget:
    """Clocks of one run's training (process CPU time and wall time) that leave out the
    checkpoints' evaluations, and the checkpoints recorded so far (:attr:`points`)."""

    def __init__(
        self,
        task: str,
        overrides: Mapping[str, Any],
        eval_instances: int,
        timesteps: int,
        count: int = CHECKPOINTS,
    ):
        self.task, self.overrides, self.eval_instances = task, dict(overrides), eval_instances
        #: Environment steps at which a checkpoint is due, in order.
        self.due = [round(timesteps * k / count) for k in range(1, count + 1)] if count else []
        self.points: list[dict[str, Any]] = []
        self._cpu, self._wall = time.process_time(), time.perf_counter()
        self._left_out_cpu = self._left_out_wall = 0.0
        self._stopped: tuple[float, float] | None = None

    def train_cpu_seconds(self) -> float:
        """The process's CPU time since the start, checkpoints left out (until stop)."""
        if self._stopped is not None:
            return self._stopped[0]
        return time.process_time() - self._cpu - self._left_out_cpu

    def train_seconds(self) -> float:
        """Wall time since the start, checkpoints left out (until stop)."""
        if self._stopped is not None:
            return self._stopped[1]
        return time.perf_counter() - self._wall - self._left_out_wall

    def stop(self) -> None:
        """The training ended: the clocks keep the times they read now."""
        self._stopped = (self.train_cpu_seconds(), self.train_seconds())

    def is_due(self, timesteps: int) -> bool:
        """Whether ``timesteps`` reached the next checkpoint before the last one (the
        start included). The last is the trained policy: the caller records it when the
        training has ended (an SB3 learner updates after its last step)."""
        return not self.points or (len(self.due) > 1 and timesteps >= self.due[0])

    def record(
        self, timesteps: int, make: Callable[[], Callable[[NDArray[np.float32]], Any]]
    ) -> None:
        """The validation figures of the policy that ``make()`` returns, after ``timesteps``
        steps of training; the time of ``make`` (saving and reading back a model) is left
        out with the evaluation's."""
        cpu, wall = self.train_cpu_seconds(), self.train_seconds()
        started_cpu, started = time.process_time(), time.perf_counter()
        figures = validation_figures(make(), self.task, self.overrides, self.eval_instances)
        self.points.append(
            {
                "timesteps": int(timesteps),
                "train_cpu_seconds": round(cpu, 2),
                "train_seconds": round(wall, 2),
                **figures,
            }
        )
        while self.due and timesteps >= self.due[0]:
            self.due.pop(0)
        self._left_out_cpu += time.process_time() - started_cpu
        self._left_out_wall += time.perf_counter() - started


@contextlib.contextmanager
def _random_state_kept() -> Iterator[None]:
    """Restores the global generators of torch, numpy and Python on exit."""
    import torch

    states = torch.get_rng_state(), np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        yield
    finally:
        torch.set_rng_state(states[0])
        np.random.set_state(states[1])  # noqa: NPY002
        random.setstate(states[2])


def sb3_checkpoints(budget: Budget, algo: str) -> Any:
    """An SB3 callback that records ``budget``'s checkpoints of the model being trained:
    the model and its VecNormalize statistics as they stand, saved and read back the way
    the run's final agent is (:func:`gimbal_gym.agents.load_agent`), so that a checkpoint
    and the final evaluation run the same code."""
    from stable_baselines3.common.callbacks import BaseCallback

    from gimbal_gym.agents import load_agent
    from gimbal_gym.experiments.train import MODEL_FILE, NORMALIZATION_FILE, TRAIN_FILE

    class Checkpoints(BaseCallback):
        def _checkpoint(self) -> None:
            # Loading a model builds its networks, which draws their initial weights from
            # torch's global generator: the learner's generators are put back after.
            with _random_state_kept(), tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp)

                def saved() -> Any:
                    self.model.save(path / MODEL_FILE)
                    env = self.model.get_vec_normalize_env()
                    if env is not None:
                        env.save(str(path / NORMALIZATION_FILE))
                    (path / TRAIN_FILE).write_text(json.dumps({"algo": algo}), encoding="utf-8")
                    return load_agent(path)

                budget.record(self.num_timesteps, saved)

        def _on_training_start(self) -> None:
            self._checkpoint()

        def _on_step(self) -> bool:
            if budget.is_due(self.num_timesteps):
                self._checkpoint()
            return True

        def _on_training_end(self) -> None:
            self._checkpoint()

    return Checkpoints()
