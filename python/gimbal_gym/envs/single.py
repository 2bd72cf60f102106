"""The Gymnasium env of one gimbal: :class:`GimbalEnv`, over a one-instance task batch."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from gimbal_gym._common import SEED_END, exclusive, new_batch, seed_value
from gimbal_gym._core import DTypeError, ShapeError
from gimbal_gym.envs.owner import _BatchOwner
from gimbal_gym.envs.rendering import RENDER_MODES, _metadata, _record, _scope, _scope_fields
from gimbal_gym.envs.scenarios import load_scenario
from gimbal_gym.envs.spaces import SCALE_NAMES, action_space, observation_space
from gimbal_gym.scope import Window

__all__ = ["GimbalEnv"]


class GimbalEnv(_BatchOwner, gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """One two-axis gimbal tracking a rate reference inside its PPC envelope.

    ## Description

    The two-axis optronic stabilized platform of Wang et al., "Prescribed Performance
    Control for Two-axis Optronic Stabilized Platform": per axis (pitch 0, yaw 1) a
    DC-motor-driven gimbal with Stribeck friction and stick-slip, shaken by the angular
    rate of its carrier. Each axis must track the rate reference x_d(t) of the scenario
    (a step or a sine) while its rate error e1 = x1 - x_d stays inside the prescribed
    performance envelope |e1| < delta1 h1(t), h1(t) = csch(kappa1 t + theta1) + h_inf1.
    One step is one control period ``dt`` (1 ms). The physics resolves stick-slip exactly
    (docs/physics.md); the full spec is docs/environment.md.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the normalized voltages of pitch and yaw. Each is
    clipped to [-1, 1], multiplied by ``u_max`` (10 V) and held for one period. NaN or
    infinite actions are refused (``NonFiniteError``) and nothing advances.

    ## Observation Space

    ``Box`` of float32, 15 values plus the optional fields below, names in
    ``field_names``.
    For axis a (0 pitch, 1 yaw), index 7a + k holds:

    | k | field | unit | bounds |
    |---|-------|------|--------|
    | 0 | ``rate_error``: e1 = measured x1 - x_d | rad/s | float32 range |
    | 1 | ``reference``: x_d | rad/s | +-reference_amplitude |
    | 2 | ``rate``: measured x1 (through the ``gyro_*`` options) | rad/s | float32 range |
    | 3 | ``torque``: motor torque x2 | N·m | float32 range |
    | 4 | ``envelope_bound``: delta1 h1(t) | rad/s | [0, delta1 h1(0)] |
    | 5 | ``normalized_error``: e1 / (delta1 h1(t)) | - | float32 range |
    | 6 | ``previous_action`` (clipped) | - | [-1, 1] |

    then index 14 ``time`` (s since the episode started, in [0, episode_seconds + dt])
    and then, each block after the ones before it, in this order (both axes each):

    - ``carrier_rate`` (``privileged=True``): the true w, rad/s;
    - ``integral_error`` (``integral_error=True``): ∫e1 dt since reset, rad;
    - ``relative_rate`` (``relative_rate=True``): v = x1 + w from a base-mounted gyro,
      rad/s, through ``relative_rate_noise``, ``relative_rate_omega_n``,
      ``relative_rate_zeta``;
    - ``adrc_z1``, ``adrc_z2``, ``adrc_z3`` per axis (``adrc_states=True``): the ADRC
      observer's rate (rad/s), its derivative (rad/s²) and the total disturbance
      (rad/s³) after this period's update, 0 at reset;
    - ``history{j}.*`` for j = 1..k (``history=k``, 0 to 16): indices 0 to 13 of the
      observation j steps back, bounded as those; at reset, copies of the reset
      observation's;
    - last, the ``elevation`` angle theta (rad, ``coupling="gimbal"`` only).

    All of them span the float32 range, except the history's copies of bounded fields
    (docs/environment.md, "Observation").

    ## Rewards

    With nu_a = e1_a / (delta1 h1(t)) the true normalized error (no gyro effects), a_a the
    clipped action and lambda = ``effort_penalty`` (0.01):

    - ``reward="envelope"`` (default): mean_a (1 - min(nu_a^2, 1)) - lambda mean_a a_a^2,
      in [-lambda, 1]: 1 at zero error, 0 on or outside the envelope.
    - ``reward="tracking"``: -mean_a min((e1_a / A)^2, 100) - lambda mean_a a_a^2, A the
      reference amplitude, in [-100 - lambda, 0].

    A step with a numerical fault pays 0. The constraint cost ``info["cost"]``
    (Safety-Gymnasium convention) is the number of axes outside the envelope: 0, 1 or 2.

    ## Starting State

    At rest: x1 = x2 = 0, t = 0, previous action 0. Every reset draws the episode's plant
    multipliers s_J, s_E, s_R from U[1 - p, 1 + p] (p = ``perturbation``) and any ranged
    disturbance amplitude, frequency and phase, keyed by (seed, episode index).
    ``reset(seed=s)`` reseeds; ``reset()`` draws the next episode of the current seed
    (the first reset of an unseeded env derives its seed from ``self.np_random``).

    ## Episode End

    - Termination: only with ``terminate_on_breach=True``, when an axis leaves the
      envelope.
    - Truncation: after ``episode_seconds / dt`` steps (5000 by default: the time limit
      is the environment's own, no ``TimeLimit`` wrapper), or on a numerical fault (the
      state or an observed field turned non-finite, or the state or the measured rate
      reached 1e6; ``info["numerical_fault"]`` is True).

    After the end, ``step`` raises ``ResetNeededError`` until ``reset``.

    ## Arguments

    ```python
    import gymnasium as gym
    env = gym.make("gimbal_gym/Gimbal-v0", scenario="paper-step-dr", perturbation=0.3)
    ```

    Args:
        scenario: a name in ``envs/`` (``"paper-step"``, ``"paper-step-dr"``,
            ``"paper-sine"``, ``"paper-sine-dr"``) or a path to a ``.toml`` file.
        num_threads: worker threads of the underlying batch (default 1: one instance).
        render_mode: None (default), ``"rgb_array"`` (``render()`` returns the scope
            picture of :mod:`gimbal_gym.scope`, (360, 480, 3) uint8: rate error against
            the envelope, voltage and carrier rate over the last 0.5 s) or ``"human"``
            (that picture in a matplotlib window, in real time; needs a display).
            ``metadata["render_fps"]`` is 1 / dt (one frame per step, 1000 by default);
            the picture is redrawn 50 times per episode second and returned unchanged in
            between (a 5 s episode draws 251 pictures).
        **overrides: scenario keys replacing the file's values (docs/environment.md lists
            them), e.g. ``perturbation=0.5``, ``reward="tracking"``,
            ``terminate_on_breach=True``, ``privileged=True``, ``gyro_noise=0.01``,
            ``episode_seconds=1.0``, ``**{"pitch.J_L": 0.002}``.

    ``reset`` and ``step`` return fresh copies. Info of ``reset``: the episode's
    multipliers ``inv_inertia``, ``back_emf``, ``resistance`` (each (2,) float64, pitch
    and yaw) and ``numerical_fault`` (bool: the first observation is already a fault, so
    the first step ends the episode). Info of ``step``: the multipliers, ``cost``
    (float), ``normalized_error`` ((2,) float64, nu), ``breach`` ((2,) bool) and
    ``numerical_fault`` (bool: this step's).

    Raises:
        UnknownNameError: unknown scenario name or key (the message lists the valid ones).
        ScenarioError: a value out of range; DTypeError: an override of the wrong type.
        ResetNeededError / ClosedEnvironmentError: ``step`` before the first ``reset`` or
            after the episode ended / any use after ``close``.
    """

    # Gymnasium declares metadata an instance attribute, so it cannot be a ClassVar here.
    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 1000}  # noqa: RUF012

    def __init__(
        self,
        scenario: str | os.PathLike[str] = "paper-step",
        *,
        num_threads: int | None = 1,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        # The batch refuses to step an ended episode: ResetNeededError until reset().
        batch = self._own(new_batch(load_scenario(scenario), overrides, 1, num_threads, "disabled"))
        self.render_mode = render_mode
        self._scope = _scope(render_mode, batch, 1)
        self._window: Window | None = None
        self._scope_fields = _scope_fields(batch.field_names)
        self.metadata = _metadata(type(self).metadata, batch)
        self.observation_space = observation_space(batch)
        self.action_space = action_space()
        self._action = np.zeros((1, 2), dtype=np.float64)
        self._cost = batch.cost
        self._fault = batch.numerical_fault
        self._normalized_error = batch.normalized_error
        self._breach = batch.breach

    @exclusive
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Starts an episode. ``seed`` reseeds the instance (its episodes restart); without
        it the next episode of the current seed is drawn (the first reset of an unseeded
        env derives its seed from ``self.np_random``). ``options`` are ignored."""
        batch = self._live()
        if seed is not None:
            seed_value(seed)  # checked before gymnasium's own seeding sees it
            if not isinstance(seed, int):
                # Gymnasium's Env.reset takes only a Python int (its seeding refuses numpy
                # integers); refused here with the documented class instead.
                raise DTypeError(
                    f"seed: expected a Python int (as Gymnasium's Env.reset), got "
                    f"{type(seed).__name__} {seed}: pass int(seed)"
                )
        super().reset(seed=seed)
        if seed is not None:
            seeds: NDArray[np.uint64] | None = np.array([seed_value(seed)], dtype=np.uint64)
        elif not batch.started:
            seeds = self.np_random.integers(0, SEED_END, size=1, dtype=np.uint64)
        else:
            seeds = None
        batch.reset(seeds=seeds)
        if self._scope is not None:
            self._scope.clear()
        info = {"numerical_fault": bool(self._start_fault[0]), **self._scale_info()}
        return self._obs[0].copy(), info

    @exclusive
    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One control period (dt) with ``action`` (shape (2,), clipped to [-1, 1]).

        Raises:
            ShapeError: not of shape (2,). DTypeError: not real numbers.
            NonFiniteError: NaN or infinity (nothing advances).
            ResetNeededError: before reset or after the episode ended.
        """
        batch = self._live()
        batch.ensure_ready()  # never reset, or the episode ended: before the action's checks
        a = np.asarray(action)
        if a.shape != (2,):
            raise ShapeError(f"action: expected shape (2,), got shape {a.shape}")
        if a.dtype.kind not in "biuf":
            raise DTypeError(f"action: expected real numbers, got dtype {a.dtype}")
        self._action[0] = a
        batch.step(self._action)
        if self._scope is not None:
            _record(self._scope, batch, self._scope_fields)
            if self.render_mode == "human":
                self.render()
        terminated = bool(self._terminated[0])
        truncated = bool(self._truncated[0])
        info = {
            "cost": float(self._cost[0]),
            "normalized_error": self._normalized_error[0].copy(),
            "breach": self._breach[0].copy(),
            "numerical_fault": bool(self._fault[0]),
            **self._scale_info(),
        }
        return self._obs[0].copy(), float(self._reward[0]), terminated, truncated, info

    def _scale_info(self) -> dict[str, Any]:
        return {name: s[0].copy() for name, s in zip(SCALE_NAMES, self._scales, strict=True)}

    def render(self) -> NDArray[np.uint8] | None:
        """``"rgb_array"``: the scope picture of the episode so far ((360, 480, 3) uint8,
        read-only). ``"human"``: shows it (``step`` does so too) and returns None. None
        without a render mode."""
        if self._scope is None:
            return None
        frame = self._scope.frame(0)
        if self.render_mode == "human":
            self._window = self._window or Window()
            self._window.show(frame, self._scope.frame_steps * self._scope.dt)
            return None
        return frame

    def close(self) -> None:
        """Releases the batch (and closes a human-mode window); later calls raise
        ClosedEnvironmentError. Idempotent."""
        self._release()
        if self._window is not None:
            self._window.close()
            self._window = None
