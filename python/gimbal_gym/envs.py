"""Gymnasium environments over the Rust task batch (`gimbal_gym._core.EnvBatch`).

``import gimbal_gym`` registers ``"gimbal_gym/Gimbal-v0"``::

    env = gym.make("gimbal_gym/Gimbal-v0", scenario="paper-step", perturbation=0.5)
    venv = gym.make_vec("gimbal_gym/Gimbal-v0", num_envs=4096,
                        vectorization_mode="vector_entry_point", scenario="paper-step")

:class:`GimbalEnv` is a ``gymnasium.Env`` over a one-instance batch; :class:`GimbalVectorEnv`
is a native ``gymnasium.vector.VectorEnv`` whose step is one call into Rust. Instance ``i``
of a vector env seeded ``s`` (or ``[s_0, s_1, ...]``) equals a single env seeded ``s + i``
(or ``s_i``), step for step, bit for bit, in all three autoreset modes.

docs/environment.md documents the observation, reward, cost, info keys, autoreset and copy
semantics.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from gimbal_gym._common import (
    SEED_END,
    as_actions,
    exclusive,
    new_batch,
    seed_value,
)
from gimbal_gym._core import (
    PARAM_SCALE_NAMES,
    ClosedEnvironmentError,
    DTypeError,
    EnvBatch,
    OutOfRangeError,
    ResetNeededError,
    ScenarioError,
    ShapeError,
    SimulatorView,
    UnknownNameError,
)
from gimbal_gym.scope import Scope, Window

__all__ = [
    "ENV_ID",
    "SCALE_NAMES",
    "GimbalEnv",
    "GimbalVectorEnv",
    "load_scenario",
    "new_env_batch",
    "observation_space",
    "register_envs",
    "scenario_names",
]

ENV_ID = "gimbal_gym/Gimbal-v0"
"""The Gymnasium id of the environment."""

SCALE_NAMES: tuple[str, ...] = PARAM_SCALE_NAMES
"""The episode's plant multipliers s_J, s_E, s_R, reported in every info."""

STEP_INFO_KEYS = ("cost", "normalized_error", "breach", "numerical_fault")
"""Info keys of a step (with SCALE_NAMES); a reset's info has SCALE_NAMES only."""

_PACKAGE_SCENARIOS = Path(__file__).resolve().parent / "scenarios"
_REPO_SCENARIOS = Path(__file__).resolve().parent.parent.parent / "envs"
SCENARIO_DIRS = tuple(d for d in (_PACKAGE_SCENARIOS, _REPO_SCENARIOS) if d.is_dir())
"""Where scenario names are looked up: the copies shipped in the package
(``gimbal_gym/scenarios``, links to ``envs/`` in the repository), then ``envs/`` of a
source checkout."""


def scenario_names() -> list[str]:
    """The names accepted as ``scenario=`` (the ``envs/*.toml`` files, without suffix)."""
    return sorted({p.stem for d in SCENARIO_DIRS for p in d.glob("*.toml")})


def _scenario_file(scenario: str | os.PathLike[str]) -> Path:
    text = os.fspath(scenario)
    if isinstance(scenario, os.PathLike) or text.endswith(".toml") or os.sep in text:
        path = Path(text)
        if not path.is_file():
            raise ScenarioError(f"scenario file {text!r} does not exist")
        return path
    for d in SCENARIO_DIRS:
        path = d / f"{text}.toml"
        if path.is_file():
            return path
    raise UnknownNameError(
        f"unknown scenario {text!r}; valid names are: {', '.join(scenario_names())} "
        "(or give a path to a .toml file)"
    )


def load_scenario(scenario: str | os.PathLike[str]) -> str:
    """The TOML text of ``scenario``: a name in ``envs/`` (e.g. ``"paper-step"``) or a path
    to a ``.toml`` file.

    Raises:
        UnknownNameError: an unknown name (the message lists the valid ones).
        ScenarioError: a path that does not exist, or a file that is not UTF-8 text.
    """
    path = _scenario_file(scenario)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"scenario file {os.fspath(path)!r} is not UTF-8 text (TOML must be): "
            f"byte {e.start} is {e.object[e.start : e.start + 1]!r}"
        ) from None


def new_env_batch(
    scenario: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    *,
    num_envs: int,
    num_threads: int | None,
    autoreset: str,
    seed: int,
) -> EnvBatch:
    """An ``EnvBatch`` of ``scenario`` (a name or path) with ``overrides`` (a residual PID
    has the core's tuned gains unless the scenario sets ``residual_pid``)."""
    return EnvBatch(
        load_scenario(scenario),
        dict(overrides),
        num_envs=num_envs,
        num_threads=num_threads,
        autoreset=autoreset,
        seed=seed,
    )


def observation_space(batch: EnvBatch) -> spaces.Box[np.float32]:
    """The float32 Box of one observation of ``batch``.

    Previous actions are in [-1, 1], time in [0, episode_seconds + dt], the envelope
    half-width in [0, its value at t = 0] and the reference within +-reference_amplitude.
    Rates, torques and errors have no physical bound short of the numerical-fault limit,
    so they span the finite float32 range. (An observation of a step that reports a
    numerical fault may hold inf or NaN; that step is truncated.)
    """
    low, high = batch.observation_bounds()
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box[np.float32]:
    """Normalized voltages of pitch and yaw, [-1, 1]^2 (times u_max volts)."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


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


class GimbalEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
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

    ``Box`` of float32, 15 values (17 with ``privileged=True``), names in ``field_names``.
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
    and, with ``privileged=True``, indices 15 + a ``carrier_rate`` (the true w, rad/s);
    then ``integral_error`` of both axes (with ``integral_error=True``) and, last, the
    ``elevation`` angle theta (rad, ``coupling="gimbal"`` only; docs/environment.md).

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
    and yaw). Info of ``step``: those plus ``cost`` (float), ``normalized_error`` ((2,)
    float64, nu), ``breach`` ((2,) bool) and ``numerical_fault`` (bool).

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
        self._batch: EnvBatch | None = new_batch(
            load_scenario(scenario), overrides, 1, num_threads, "next_step"
        )
        batch = self._batch
        self.render_mode = render_mode
        self._scope = _scope(render_mode, batch, 1)
        self._window: Window | None = None
        self._scope_fields = _scope_fields(batch.field_names)
        self.metadata = _metadata(type(self).metadata, batch)
        self.observation_space = observation_space(batch)
        self.action_space = action_space()
        self.field_names: list[str] = batch.field_names
        self.scenario: dict[str, Any] = batch.scenario
        self.episode_steps: int = batch.episode_steps
        self._sim = batch.sim
        self._action = np.zeros((1, 2), dtype=np.float64)
        self._obs = batch.obs
        self._reward = batch.reward
        self._cost = batch.cost
        self._terminated = batch.terminated
        self._truncated = batch.truncated
        self._fault = batch.numerical_fault
        self._normalized_error = batch.normalized_error
        self._breach = batch.breach
        self._scales = [getattr(batch, name) for name in SCALE_NAMES]
        self._seeded = False
        self._needs_reset = True

    @property
    def sim(self) -> SimulatorView:
        """Read-only ``Simulator``-like view of the plant (rate, torque, time: (1, 2)/(1,))."""
        self._live()
        return self._sim

    @property
    def batch(self) -> EnvBatch:
        """The underlying one-instance ``gimbal_gym._core.EnvBatch``."""
        return self._live()

    def _live(self) -> EnvBatch:
        if self._batch is None:
            raise ClosedEnvironmentError("this GimbalEnv is closed")
        return self._batch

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
        elif not self._seeded:
            seeds = self.np_random.integers(0, SEED_END, size=1, dtype=np.uint64)
        else:
            seeds = None
        batch.reset(seeds=seeds)
        if self._scope is not None:
            self._scope.clear()
        self._seeded = True
        self._needs_reset = False
        return self._obs[0].copy(), self._scale_info()

    @exclusive
    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One control period (dt) with ``action`` (shape (2,), clipped to [-1, 1]).

        Raises:
            ShapeError: not of shape (2,). DTypeError: not real numbers.
            NonFiniteError: NaN or infinity (nothing advances).
            ResetNeededError: before reset or after the episode ended.
        """
        batch = self._live()
        if self._needs_reset:
            raise ResetNeededError("step() needs reset() first (never reset, or the episode ended)")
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
        self._needs_reset = terminated or truncated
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
        self._batch = None
        if self._window is not None:
            self._window.close()
            self._window = None


class GimbalVectorEnv(VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]):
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
        # DISABLED runs the batch in next-step mode and never steps it while an instance
        # is ended, so the batch's own autoreset never fires.
        autoreset = "same_step" if mode == AutoresetMode.SAME_STEP else "next_step"
        self._batch: EnvBatch | None = new_batch(
            load_scenario(scenario), overrides, num_envs, num_threads, autoreset
        )
        batch = self._batch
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
        self.field_names: list[str] = batch.field_names
        self.scenario: dict[str, Any] = batch.scenario
        self.episode_steps: int = batch.episode_steps
        self._sim = batch.sim
        self._obs = batch.obs
        self._final_obs = batch.final_obs
        self._reward = batch.reward
        self._terminated = batch.terminated
        self._truncated = batch.truncated
        self._ended = batch.ended
        self._scales = [getattr(batch, name) for name in SCALE_NAMES]
        # Instances that the last step ended and no reset restarted since: NEXT_STEP
        # resets them on the next step, DISABLED refuses to step until they are reset.
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        # Whether any entry of _autoreset is True (kept, since a scan costs more).
        self._restarting = False
        # Copied once per step for the info masks that are True everywhere: one row per
        # mask, every step key's and every multiplier's (faster than a copy each).
        self._everyone = np.ones((len(STEP_INFO_KEYS) + len(SCALE_NAMES), self.num_envs), bool)
        # SAME_STEP: the multipliers of each instance's running episode (the batch already
        # holds the next episode's when an episode ends).
        self._episode_scales = [s.copy() for s in self._scales]
        self._started = False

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
            raise ClosedEnvironmentError("this GimbalVectorEnv is closed")
        return self._batch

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
        self._started = True
        if self._scope is not None:
            self._scope.clear(None if mask is None else mask[: len(self._scope.count)])
        if mask is None:
            self._autoreset[:] = False
            self._restarting = False
            for cached, s in zip(self._episode_scales, self._scales, strict=True):
                cached[:] = s
            infos = {}
            for name, s in zip(SCALE_NAMES, self._scales, strict=True):
                infos[name] = s.copy()
                infos[f"_{name}"] = np.ones(n, dtype=bool)
        else:
            self._autoreset[mask] = False
            self._restarting = bool(self._autoreset.any())
            for cached, s in zip(self._episode_scales, self._scales, strict=True):
                cached[mask] = s[mask]
            infos = {}
            for name, s in zip(SCALE_NAMES, self._scales, strict=True):
                infos[name] = np.where(mask[:, None], s, 0.0)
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
        if not self._started:
            raise ResetNeededError("step() needs reset() first")
        restarting = self._restarting
        if self.autoreset_mode == AutoresetMode.DISABLED and restarting:
            raise ResetNeededError(
                "autoreset_mode=DISABLED: instances "
                f"{np.flatnonzero(self._autoreset).tolist()} ended; restart them with "
                'reset(options={"reset_mask": terminations | truncations}) before step()'
            )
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
                for name, cached, s in zip(
                    SCALE_NAMES, self._episode_scales, self._scales, strict=True
                ):
                    final_info[name] = np.where(ended[:, None], cached, 0.0)
                    final_info[f"_{name}"] = ended.copy()
                    cached[ended] = s[ended]
                infos["final_obs"] = final_obs
                infos["_final_obs"] = ended.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = ended.copy()
        else:
            # NEXT_STEP: instances restarted by this step report their reset info only.
            # DISABLED: every instance stepped (none was ended).
            if restarting:
                without_step_info = self._autoreset.copy()
            if restarting or any_ended:  # (else both are False everywhere)
                np.copyto(self._autoreset, self._ended)
            self._restarting = any_ended
        if without_step_info is None:
            infos.update(_step_info(out, None, everyone))
        elif not without_step_info.all():  # (as SyncVectorEnv: no key that no env reports)
            infos.update(_step_info(out, ~without_step_info, everyone))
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
        self._batch = None
        if self._window is not None:
            self._window.close()
            self._window = None

    def __repr__(self) -> str:
        return f"GimbalVectorEnv(num_envs={self.num_envs}, autoreset_mode={self.autoreset_mode})"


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
        value = out[key]
        if where is not None:
            mask = where if value.ndim == 1 else where[:, None]
            value = np.where(mask, value, value.dtype.type(0))
        info[key] = value
        info[f"_{key}"] = next(everyone) if where is None else where.copy()
    return info


def register_envs() -> None:
    """Registers ``gimbal_gym/Gimbal-v0`` with Gymnasium (done by ``import gimbal_gym``)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="gimbal_gym.envs:GimbalEnv",
            vector_entry_point="gimbal_gym.envs:GimbalVectorEnv",
            # GimbalEnv enforces reset-before-step itself, with ResetNeededError (a
            # GimbalError); gymnasium's OrderEnforcing would raise its own class first.
            order_enforce=False,
        )
