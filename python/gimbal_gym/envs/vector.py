"""The native Gymnasium vector env: :class:`GimbalVectorEnv`, one call into Rust per step."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from gimbal_gym._common import as_actions, exclusive, new_batch, seed_value
from gimbal_gym._core import DTypeError, OutOfRangeError, ShapeError
from gimbal_gym.envs.owner import _BatchOwner
from gimbal_gym.envs.rendering import RENDER_MODES, _metadata, _record, _scope, _scope_fields
from gimbal_gym.envs.scenarios import load_scenario
from gimbal_gym.envs.spaces import (
    RESET_INFO_KEYS,
    SCALE_NAMES,
    STEP_INFO_KEYS,
    action_space,
    observation_space,
)
from gimbal_gym.scope import Window

__all__ = ["GimbalVectorEnv"]


class GimbalVectorEnv(
    _BatchOwner, VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]
):
    """``num_envs`` gimbals stepped together in Rust: a native Gymnasium vector env.

    Args:
        num_envs: number of instances.
        scenario: as for :class:`GimbalEnv`.
        num_threads: worker threads, or None (the default) for all cores.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default; the step after an episode's
            end resets that instance, ignores its action and returns reward 0) or
            ``AutoresetMode.SAME_STEP`` (the ending step resets it and returns the new
            episode's first observation; the last one is in ``infos["final_obs"]``, its
            info in ``infos["final_info"]``) or ``AutoresetMode.DISABLED`` (an ended
            instance stays ended until ``reset(options={"reset_mask": mask})`` restarts it;
            a ``step`` while any instance is ended raises ``ResetNeededError`` and advances
            nothing, where ``SyncVectorEnv`` fails its assertion). Strings
            "NextStep"/"SameStep"/"Disabled" work too.
        copy: True (default): ``reset``/``step`` return fresh arrays. False: they return
            the batch's live read-only views (obs, rewards, terminations, truncations),
            which the next ``step``/``reset`` overwrites in place.
        render_mode: None, ``"rgb_array"`` or ``"human"`` as for :class:`GimbalEnv`, for
            the first ``render_instances`` instances: ``render()`` returns a tuple of their
            pictures (``"human"`` shows them side by side). Gymnasium's vector
            ``RecordVideo`` wants one picture per instance: render_instances = num_envs.
        render_instances: how many instances (the first ones) are recorded and drawn
            (default 1).
        **overrides: scenario keys, as for :class:`GimbalEnv`.

    ``reset(seed=s)`` seeds instance i with s + i (a list gives one seed per instance, None
    entries keep theirs); ``options={"reset_mask": mask}`` resets only where the bool
    ``mask`` is True. Infos are dicts of arrays with ``_key`` masks, exactly as
    ``SyncVectorEnv`` builds them from :class:`GimbalEnv` infos. ``sim`` is a read-only
    ``Simulator``-like view of the plant state.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (as in GimbalEnv)
        "render_modes": RENDER_MODES,
        "render_fps": 1000,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | os.PathLike[str] = "paper-step",
        *,
        num_threads: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        render_mode: str | None = None,
        render_instances: int = 1,
        **overrides: Any,
    ) -> None:
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise OutOfRangeError(
                f"autoreset_mode={autoreset_mode!r} is not supported; use "
                "AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP or AutoresetMode.DISABLED"
            ) from None
        self.autoreset_mode = mode
        self.render_mode = render_mode
        self.copy = copy
        batch = self._own(
            new_batch(load_scenario(scenario), overrides, num_envs, num_threads, _MODES[mode])
        )
        if isinstance(render_instances, bool) or not isinstance(render_instances, int):
            raise DTypeError(f"render_instances: expected an int, got {render_instances!r}")
        if not 1 <= render_instances <= batch.num_envs:
            raise OutOfRangeError(
                f"render_instances must be in [1, num_envs = {batch.num_envs}], "
                f"got {render_instances}"
            )
        self._scope = _scope(render_mode, batch, render_instances)
        self._window: Window | None = None
        self._scope_fields = _scope_fields(batch.field_names)
        self.metadata = _metadata(type(self).metadata, batch, autoreset_mode=mode)
        self.num_envs = batch.num_envs
        self.single_observation_space = observation_space(batch)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._final_obs = batch.final_obs
        self._ended = batch.ended
        # SAME_STEP: the multipliers of the episodes that the last step ended (the batch's
        # current ones are already the next episode's).
        self._final_scales = [getattr(batch, f"final_{name}") for name in SCALE_NAMES]
        # NEXT_STEP: False where the last step only restarted an instance.
        self._stepped = batch.stepped
        # Copied once per step for the info masks that are True everywhere: one row per
        # mask, every step key's and every multiplier's (faster than a copy each).
        self._everyone = np.ones((len(STEP_INFO_KEYS) + len(SCALE_NAMES), self.num_envs), bool)

    @exclusive
    def reset(
        self,
        *,
        seed: int | list[int | None] | NDArray[np.integer[Any]] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Resets all instances, or those of ``options["reset_mask"]`` (a bool ndarray of
        shape (num_envs,) with at least one True). ``seed``: None (each draws its next
        episode), an int s (instance i gets s + i), or a list of num_envs ints or Nones or
        a 1-D integer array of num_envs seeds (e.g. ``np.arange(n)``)."""
        batch = self._live()
        n = self.num_envs
        mask = self._reset_mask(options)
        if seed is None:
            batch.reset(seeds=None, mask=mask)
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            base = seed_value(seed)
            seed_value(base + n - 1)
            super().reset(seed=base)
            batch.reset(seeds=np.arange(n, dtype=np.uint64) + np.uint64(base), mask=mask)
        else:
            if isinstance(seed, np.ndarray) and seed.ndim == 1 and seed.dtype.kind in "iu":
                seed = seed.tolist()  # a seed per instance, as a list of ints
            if not isinstance(seed, list | tuple):
                raise DTypeError(
                    f"seed: expected None, an int, or a list or 1-D integer array of num_envs "
                    f"seeds (ints or Nones), got {type(seed).__name__}"
                    + (
                        f" {seed.dtype} of shape {seed.shape}"
                        if isinstance(seed, np.ndarray)
                        else ""
                    )
                )
            seeds = list(seed)
            if len(seeds) != n:
                raise ShapeError(
                    f"seed: a list of seeds must have num_envs = {n} entries, got {len(seeds)}"
                )
            given = np.array([s is not None for s in seeds])
            values = np.array([0 if s is None else seed_value(s) for s in seeds], dtype=np.uint64)
            everywhere = np.ones(n, dtype=bool) if mask is None else mask
            if np.any(given & everywhere):
                batch.reset(seeds=values, mask=given & everywhere)
            if np.any(~given & everywhere):
                batch.reset(seeds=None, mask=~given & everywhere)
        if self._scope is not None:
            self._scope.clear(None if mask is None else mask[: len(self._scope.count)])
        infos = {}
        live = [self._start_fault, *self._scales]
        for name, s in zip(RESET_INFO_KEYS, live, strict=True):
            if mask is None:
                infos[name] = s.copy()
                infos[f"_{name}"] = np.ones(n, dtype=bool)
            else:
                infos[name] = np.where(mask if s.ndim == 1 else mask[:, None], s, s.dtype.type(0))
                infos[f"_{name}"] = mask.copy()
        return (self._obs.copy() if self.copy else self._obs), infos

    def _reset_mask(self, options: dict[str, Any] | None) -> NDArray[np.bool_] | None:
        if not options or "reset_mask" not in options:
            return None
        mask = options["reset_mask"]
        if not isinstance(mask, np.ndarray):
            raise DTypeError(
                f"options['reset_mask'] must be a numpy array, got {type(mask).__name__}"
            )
        if mask.shape != (self.num_envs,):
            raise ShapeError(
                f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}"
            )
        if mask.dtype != np.bool_:
            raise DTypeError(f"options['reset_mask'] must have dtype bool, got {mask.dtype}")
        if not mask.any():
            raise OutOfRangeError("options['reset_mask'] must contain at least one True value")
        return mask.copy()

    @exclusive
    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict
    ]:
        """One control period for every instance: one call into Rust with the GIL
        released. ``actions``: (num_envs, 2) normalized voltages (float32 or float64 read
        without conversion), clipped to [-1, 1].

        Raises:
            ShapeError, DTypeError, NonFiniteError (nothing advances), ResetNeededError
            (before the first reset; in DISABLED mode also while an instance is ended:
            nothing advances), ClosedEnvironmentError.
        """
        batch = self._live()
        # Never reset, or (DISABLED) an instance ended: refused before the actions' checks.
        batch.ensure_ready()
        # The workers copy every output into new arrays as they finish their instances:
        # the step returns those (or, copy=False, the live views) with nothing left to copy.
        out = batch.step_copy(as_actions(actions))
        if self._scope is not None:
            _record(self._scope, batch, self._scope_fields)
            if self.render_mode == "human":
                self.render()
        infos: dict[str, Any] = {}
        everyone = iter(self._everyone.copy())
        any_ended = batch.num_ended > 0
        # The instances that report no step keys (None: none of them).
        without_step_info: NDArray[np.bool_] | None = None
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if any_ended:
                ended = self._ended.copy()
                without_step_info = ended
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = self._final_obs[i].copy()
                final_info = _step_info(out, ended, everyone)
                final_info["numerical_fault"] = out["numerical_fault"] & ended
                final_info["_numerical_fault"] = ended.copy()
                for name, final in zip(SCALE_NAMES, self._final_scales, strict=True):
                    final_info[name] = np.where(ended[:, None], final, 0.0)
                    final_info[f"_{name}"] = ended.copy()
                infos["final_obs"] = final_obs
                infos["_final_obs"] = ended.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = ended.copy()
        else:
            # NEXT_STEP: instances restarted by this step report their reset info only.
            # DISABLED: every instance stepped (none was ended).
            if batch.num_restarted:
                without_step_info = ~self._stepped
        if without_step_info is None:
            infos.update(_step_info(out, None, everyone))
        elif not without_step_info.all():  # (as SyncVectorEnv: no key that no env reports)
            infos.update(_step_info(out, ~without_step_info, everyone))
        # In every info, a step's and a reset's: a restarted instance reports whether its
        # new episode's first observation is a fault (the core's numerical_fault already
        # says so after a next-step restart; after a same-step one it holds the ended
        # step's flag, which final_info reports).
        fault = out["numerical_fault"]
        if self.autoreset_mode == AutoresetMode.SAME_STEP and any_ended:
            fault = np.where(self._ended, self._start_fault, fault)
        infos["numerical_fault"] = fault
        infos["_numerical_fault"] = next(everyone)
        for name in SCALE_NAMES:
            infos[name] = out[name]
            infos[f"_{name}"] = next(everyone)
        if self.copy:
            return out["obs"], out["reward"], out["terminated"], out["truncated"], infos
        return self._obs, self._reward, self._terminated, self._truncated, infos

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """``"rgb_array"``: the scope pictures of the first ``render_instances`` instances
        (see :meth:`GimbalEnv.render`). ``"human"``: shows them and returns None. None
        without a render mode."""
        if self._scope is None:
            return None
        frames = tuple(self._scope.frame(i) for i in range(len(self._scope.count)))
        if self.render_mode == "human":
            self._window = self._window or Window()
            self._window.show(frames, self._scope.frame_steps * self._scope.dt)
            return None
        return frames

    def close_extras(self, **kwargs: Any) -> None:
        """Releases the batch (and closes a human-mode window); later calls raise
        ClosedEnvironmentError."""
        self._release()
        if self._window is not None:
            self._window.close()
            self._window = None

    def __repr__(self) -> str:
        return f"GimbalVectorEnv(num_envs={self.num_envs}, autoreset_mode={self.autoreset_mode})"


_MODES = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
    AutoresetMode.DISABLED: "disabled",
}
"""The batch's autoreset mode of each Gymnasium mode: the batch runs all three."""


def _step_info(
    out: dict[str, NDArray[Any]],
    where: NDArray[np.bool_] | None,
    everyone: Iterator[NDArray[np.bool_]],
) -> dict[str, Any]:
    """The step keys from ``out`` (a step's new arrays, see ``EnvBatch.step_copy``), with
    values where ``where`` is True and zeros elsewhere; ``where`` None: every instance
    (the masks are then taken from ``everyone``, new all-True arrays)."""
    info: dict[str, Any] = {}
    if where is not None and where.all():
        where = None
    for key in STEP_INFO_KEYS:
        if key in RESET_INFO_KEYS:
            continue  # in every info: the caller adds it
        value = out[key]
        if where is not None:
            mask = where if value.ndim == 1 else where[:, None]
            value = np.where(mask, value, value.dtype.type(0))
        info[key] = value
        info[f"_{key}"] = next(everyone) if where is None else where.copy()
    return info
