"""A stable-baselines3 ``VecEnv`` straight on the Rust batch (no ``DummyVecEnv``).

::

    from stable_baselines3 import PPO
    from gimbal_gym.sb3 import GimbalSB3VecEnv

    venv = GimbalSB3VecEnv(scenario="paper-step", num_envs=64, seed=0, perturbation=0.5)
    PPO("MlpPolicy", venv).learn(100_000)

Importing this module imports stable_baselines3 (and so torch); ``import gimbal_gym`` does
not import it.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from gimbal_gym._common import as_actions, exclusive, new_batch, seed_value
from gimbal_gym._core import ResetNeededError
from gimbal_gym.envs import (
    SCALE_NAMES,
    STEP_INFO_KEYS,
    action_space,
    load_scenario,
    observation_space,
)
from gimbal_gym.envs.owner import _BatchOwner

__all__ = ["GimbalSB3VecEnv"]

# Per-instance values that get_attr reads from the batch.
_STEP_SIGNALS = (*STEP_INFO_KEYS, *SCALE_NAMES)
_PER_ENV = ("seed", "episode", *_STEP_SIGNALS)
_METHODS = ("reset", "get_wrapper_attr", "has_wrapper_attr")


class GimbalSB3VecEnv(_BatchOwner, VecEnv):
    """``num_envs`` gimbals as one SB3 ``VecEnv``; each step is one call into Rust.

    Args:
        scenario: a name in ``envs/`` or a path to a ``.toml`` file (see ``gimbal_gym.envs``).
        num_envs: number of instances.
        seed: None (random) or an int: the first ``reset()`` seeds instance i with
            seed + i, as ``VecEnv.seed(seed)`` does.
        num_threads: worker threads, or None (the default) for all cores.
        **overrides: scenario keys, e.g. ``perturbation=0.5``, ``episode_seconds=0.5``.

    SB3 conventions: episodes that end are reset in the same step; the returned
    observation is then the new episode's first, and that instance's info holds
    ``terminal_observation`` (the last observation of the ended episode) and
    ``TimeLimit.truncated`` (truncated and not terminated). Every info also has ``cost``
    (axes outside the envelope, 0, 1 or 2). Rewards are float32. ``seed(s)`` takes effect
    at the next ``reset()``, as in SB3; ``set_options`` is accepted and ignored.

    The other per-step signals are batched, without per-instance Python objects:
    ``step_info`` (a dict of arrays: ``cost``, ``normalized_error``, ``breach``,
    ``numerical_fault``, ``inv_inertia``, ``back_emf``, ``resistance``) and ``sim`` (the
    plant state). ``get_attr`` also reads them per instance (see :meth:`get_attr`).

    ``render`` and ``get_images`` are not supported (NotImplementedError).
    """

    render_mode: str | None = None

    def __init__(
        self,
        scenario: str | os.PathLike[str] = "paper-step",
        num_envs: int = 1,
        seed: int | None = None,
        num_threads: int | None = None,
        **overrides: Any,
    ) -> None:
        batch = self._own(
            new_batch(load_scenario(scenario), overrides, num_envs, num_threads, "same_step")
        )
        self.spec: gym.envs.registration.EnvSpec | None = None
        self._final_obs = batch.final_obs
        self._views = {
            "seed": batch.seeds,
            "episode": batch.episode,
            "cost": batch.cost,
            "normalized_error": batch.normalized_error,
            "breach": batch.breach,
            "numerical_fault": batch.numerical_fault,
            **{name: getattr(batch, name) for name in SCALE_NAMES},
        }
        self._user_attrs: list[dict[str, Any]] = [{} for _ in range(batch.num_envs)]
        self._actions: Any = None
        super().__init__(batch.num_envs, observation_space(batch), action_space())
        if seed is not None:
            self.seed(seed)

    @property
    def step_info(self) -> dict[str, NDArray[Any]]:
        """Copies of the last step's signals per instance (for instances reset by that step,
        of their ended episode, except the multipliers, which are the new episode's)."""
        self._live()
        return {name: self._views[name].copy() for name in _STEP_SIGNALS}

    def _reset_instances(self, seeds: Sequence[int | None], mask: NDArray[np.bool_] | None) -> None:
        batch = self._live()
        given = np.array([s is not None for s in seeds], dtype=bool)
        values = np.array([0 if s is None else seed_value(s) for s in seeds], dtype=np.uint64)
        where = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        if given.all() and mask is None:
            batch.reset(seeds=values)
        elif not given.any() and mask is None:
            batch.reset()
        else:
            if (given & where).any():
                batch.reset(seeds=values, mask=given & where)
            if (~given & where).any():
                batch.reset(mask=~given & where)

    def _scale_infos(self, indices: Iterable[int | np.integer[Any]]) -> list[dict[str, Any]]:
        return [{name: self._views[name][i].copy() for name in SCALE_NAMES} for i in indices]

    @exclusive
    def reset(self) -> VecEnvObs:
        """Resets every instance, with the seeds set by ``seed()`` (then forgotten)."""
        self._reset_instances(self._seeds, None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._scale_infos(range(self.num_envs))
        return self._obs.copy()

    @exclusive
    def step(self, actions: np.ndarray) -> VecEnvStepReturn:
        """``step_async`` then ``step_wait`` as one call, refused with ConcurrentUseError
        while another thread is stepping or resetting this VecEnv."""
        self.step_async(actions)
        return self.step_wait()

    @exclusive
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    @exclusive
    def step_wait(self) -> VecEnvStepReturn:
        batch = self._live()
        batch.ensure_ready()  # every instance reset (by reset() or env_method("reset"))
        actions, self._actions = self._actions, None
        if actions is None:
            raise ResetNeededError("step_wait() needs step_async(actions) first")
        out = batch.step_copy(as_actions(actions))
        time_limit = out["truncated"] & ~out["terminated"]
        infos: list[dict[str, Any]] = [
            {"cost": c, "TimeLimit.truncated": t}
            for c, t in zip(out["cost"].tolist(), time_limit.tolist(), strict=True)
        ]
        dones = out["terminated"] | out["truncated"]
        done = np.flatnonzero(dones)
        for i in done:
            infos[i]["terminal_observation"] = self._final_obs[i].copy()
        if done.size:
            for i, info in zip(done, self._scale_infos(done), strict=True):
                self.reset_infos[i] = info
        return out["obs"], out["reward"].astype(np.float32), dones, infos

    def close(self) -> None:
        """Releases the batch; later calls raise ClosedEnvironmentError. Idempotent."""
        self._release()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-instance values of ``attr_name``, for ``indices`` (None: all).

        Looked up in order: the per-instance signals of the last step or reset (``seed``,
        ``episode``, ``cost``, ``normalized_error``, ``breach``, ``numerical_fault``,
        ``inv_inertia``, ``back_emf``, ``resistance``: numpy scalars or (2,) copies);
        values stored by :meth:`set_attr` for that instance; then attributes shared by all
        instances (``render_mode``, ``scenario``, ``field_names``, ``episode_steps``,
        ``observation_space``, ``action_space``, ``spec``, ...), repeated.

        Raises:
            AttributeError: no such attribute.
        """
        idx = list(self._get_indices(indices))
        if attr_name in _PER_ENV:
            self._live()
            view = self._views[attr_name]
            return [view[i].copy() for i in idx]
        values = []
        for i in idx:
            if attr_name in self._user_attrs[i]:
                values.append(self._user_attrs[i][attr_name])
            else:
                values.append(getattr(self, attr_name))
        return values

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Stores ``value`` as instance attribute ``attr_name`` of ``indices`` (None: all),
        for :meth:`get_attr` (e.g. bookkeeping of callbacks). It does not change the
        simulation: the scenario is fixed at construction (make a new env to change it).

        Raises:
            AttributeError: ``attr_name`` is a per-instance signal or a property of the
                env (they are read-only).
        """
        if attr_name in _PER_ENV or isinstance(getattr(type(self), attr_name, None), property):
            raise AttributeError(
                f"{attr_name!r} is read-only on GimbalSB3VecEnv (the scenario is fixed at "
                "construction; create a new env to change it)"
            )
        for i in self._get_indices(indices):
            self._user_attrs[i][attr_name] = value

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Calls a per-instance method on ``indices`` (None: all). Supported:

        * ``"reset"`` (``seed=None``, ``options`` ignored): resets only those instances
          and returns one ``(obs, info)`` per instance, as ``gymnasium.Env.reset`` does.
        * ``"get_wrapper_attr"(name)``: :meth:`get_attr` of ``name``.
        * ``"has_wrapper_attr"(name)``: whether that attribute exists.

        Raises:
            AttributeError: any other method (instances are not Python objects).
        """
        idx = list(self._get_indices(indices))
        if method_name == "reset":
            seed = method_kwargs.get("seed", method_args[0] if method_args else None)
            # Like calling reset(seed=seed) on each selected instance.
            seeds: list[int | None] = [None if seed is None else seed_value(seed)] * self.num_envs
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[idx] = True
            self._reset_instances(seeds, mask)
            infos = self._scale_infos(idx)
            for i, info in zip(idx, infos, strict=True):
                self.reset_infos[i] = info
            return [(self._obs[i].copy(), info) for i, info in zip(idx, infos, strict=True)]
        if method_name == "get_wrapper_attr":
            name = method_args[0] if method_args else method_kwargs["name"]
            return self.get_attr(name, indices=idx)
        if method_name == "has_wrapper_attr":
            name = method_args[0] if method_args else method_kwargs["name"]
            try:
                self.get_attr(name, indices=idx)
            except AttributeError:
                return [False] * len(idx)
            return [True] * len(idx)
        raise AttributeError(
            f"GimbalSB3VecEnv.env_method supports {', '.join(map(repr, _METHODS))}, "
            f"not {method_name!r}: its instances live in one Rust batch"
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """Always False: instances are not wrapped in gymnasium wrappers (use VecEnv
        wrappers such as VecMonitor and VecNormalize)."""
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError("GimbalSB3VecEnv does not render (there is no image to get)")

    def render(self, mode: str | None = None) -> np.ndarray | None:
        raise NotImplementedError(
            "GimbalSB3VecEnv does not render; plot venv.sim.rate or the observations instead"
        )


def __getattr__(name: str) -> Any:
    # The old name of GimbalSB3VecEnv: too close to Gymnasium's GimbalVectorEnv.
    if name == "GimbalVecEnv":
        warnings.warn(
            "gimbal_gym.sb3.GimbalVecEnv is deprecated; use gimbal_gym.sb3.GimbalSB3VecEnv",
            DeprecationWarning,
            stacklevel=2,
        )
        return GimbalSB3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
