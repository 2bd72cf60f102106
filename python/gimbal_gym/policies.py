"""The reference policies (docs/design.md section 2 and 8: PPC, PID, ADRC, PID-FF) and
closed-loop rollouts.

    from gimbal_gym.policies import PPC, PID, rollout

    ppc = PPC()                       # tuned default gains (default_gains.toml)
    pid = PID(task="sine-random")      # the gains tuned for that task, where it has its own
    ppc.params                        # {"k1": ..., "k2": ..., "kappa1": ..., ...}
    action = ppc(obs)                 # obs (obs_dim,) -> (2,), or (N, obs_dim) -> (N, 2)

    pid = PID(kp=2.0)                 # tuned defaults with kp replaced
    action = pid(obs, reset_mask=dones)

    adrc = ADRC(omega_c=150.0)        # linear ADRC: observer and controller bandwidths
    pidff = PIDFF()                   # PID + Stribeck feed-forward, privileged observations

    run = rollout(PPC(), "paper-step-dr", num_envs=1000, seed=0)
    run.rate_error.shape              # (5000, 1000, 2): (time, instance, axis), rad/s

    run = rollout(my_controller, "paper-step-dr", num_envs=1000)   # your own controller

Your own controller is any callable on batched observations, ``f(obs) -> actions`` with
``obs`` (N, obs_dim) float32 and actions (N, 2) normalized voltages (u / u_max, clipped to
[-1, 1] as the environments do), or an object with such a ``__call__`` and optionally
``reset(mask)`` (bool (N,): clear the state of those instances; called with all True
before the first sample and with the instances that restarted after each step where an
episode ended). :func:`rollout` runs it from Python (:func:`python_rollout`) on the same
instances, seeds and samples as a reference policy in Rust, so the two are compared on the
same plants (docs/commands.md, "Your own controller"). An object's ``scenario_overrides``
mapping, if it has one, applies like a reference policy's (e.g. ``{"privileged": True}``).

The policies are implemented in Rust (``gimbal_gym._core.PpcPolicy``, ``PidPolicy``,
``AdrcPolicy``, ``PidFfPolicy``) and see only what an agent sees: the observation of
``gimbal_gym`` environments (layout in ``gimbal-core``'s ``observation.rs``: per axis a,
rate error ``7a``, reference ``7a+1``, rate ``7a+2``, torque ``7a+3``, envelope bound
``7a+4``, normalized error ``7a+5``, previous action ``7a+6``; time since reset at index 14;
with ``privileged=True`` the carrier rate of each axis at 15 + a, which only PIDFF reads).
They return normalized actions u / u_max in [-1, 1] as float64 arrays, exactly what the Rust
rollout applies, so feeding a policy the observations of an environment reproduces
:func:`rollout` bit for bit.

Default gains come from the core's gains file (``crates/gimbal-core/default_gains.toml``,
compiled into the extension; ``task=NAME`` selects a task's own table), written by
``benchmarks/tune.py`` (a seeded search with the same budget and cost for every policy,
:mod:`gimbal_gym.tuning`). Keyword arguments replace single parameters. PPC's rate envelope (kappa1,
theta1, h_inf1, delta1) defaults to the paper scenarios' (10 /s, 0.1, 0.03 rad/s, 1);
:func:`rollout` makes PPC adopt the scenario's envelope and every policy its u_max.

Errors: a parameter out of range (k <= 0, delta <= 0, kappa <= 0, h_inf <= 0, u_max <= 0, a
negative PID gain, an ADRC bandwidth or b0 <= 0, NaN) raises
:class:`gimbal_gym.OutOfRangeError` (a ValueError) when the policy is built or the parameter
set, before any step; an unknown name raises :class:`gimbal_gym.UnknownNameError`;
observations of the wrong shape (a policy built for N environments given M != N) raise
:class:`gimbal_gym.ShapeError` (a ValueError).
"""

from __future__ import annotations

import itertools
import math
import numbers
import os
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gimbal_gym import _core
from gimbal_gym._core import DTypeError, NonFiniteError, OutOfRangeError, ShapeError
from gimbal_gym.envs import load_scenario, new_env_batch

__all__ = [
    "ADRC",
    "ADRC_PARAM_NAMES",
    "DEFAULT_GAINS_PATH",
    "MLP",
    "PID",
    "PIDFF",
    "PID_FF_PARAM_NAMES",
    "PID_PARAM_NAMES",
    "POLICIES",
    "PPC",
    "PPC_PARAM_NAMES",
    "PYTHON_ROLLOUT_FIELDS",
    "ReferencePolicy",
    "Rollout",
    "check_actions",
    "default_gains",
    "gain_tasks",
    "mlp_param_count",
    "policy_name",
    "python_rollout",
    "rollout",
    "task_of",
]

#: The section 2 parameter names of PPC, in order (from the core).
PPC_PARAM_NAMES: tuple[str, ...] = _core.PPC_PARAM_NAMES
#: The parameter names of PID, in order (from the core).
PID_PARAM_NAMES: tuple[str, ...] = _core.PID_PARAM_NAMES
#: The parameter names of ADRC, in order (from the core).
ADRC_PARAM_NAMES: tuple[str, ...] = _core.ADRC_PARAM_NAMES
#: The parameter names of PID-FF, in order (from the core).
PID_FF_PARAM_NAMES: tuple[str, ...] = _core.PID_FF_PARAM_NAMES

#: The gains file in a source tree (what ``benchmarks/tune.py`` writes). The core compiles
#: it in (``gimbal_gym._core.DEFAULT_GAINS_TOML``), so a change takes effect once the
#: extension is rebuilt; an installed package reads only the compiled-in text.
DEFAULT_GAINS_PATH = Path(__file__).parents[2] / "crates" / "gimbal-core" / "default_gains.toml"

_OBS_DIM = _core.OBS_BASE_DIM


def default_gains(
    path: str | os.PathLike[str] | None = None, task: str | None = None
) -> dict[str, dict[str, float]]:
    """The ``[ppc]``, ``[pid]``, ``[adrc]`` and ``[pid-ff]`` tables of a gains file: by
    default the core's own (the text compiled into ``gimbal_gym._core``), else the file at
    ``path``. With ``task``, a ``[tasks.TASK.POLICY]`` table replaces the default's
    parameters name by name (docs/design.md section 2).

    Only parameters the file names are returned; the others keep the core's hand-designed
    defaults. A missing file, or a policy without a table, gives an empty table.

    Raises:
        UnknownNameError: a table names a parameter the policy does not have.
        ScenarioError: a ``tasks`` entry that is not a table.
    """
    if path is None:
        table = tomllib.loads(_core.DEFAULT_GAINS_TOML)
    else:
        try:
            with open(path, "rb") as f:
                table = tomllib.load(f)
        except FileNotFoundError:
            table = {}
    source = "default_gains.toml" if path is None else str(path)
    tasks = table.get("tasks", {})
    if not isinstance(tasks, dict) or not all(isinstance(v, dict) for v in tasks.values()):
        raise _core.ScenarioError(f"{source}: [tasks] must hold one table per task")
    own = tasks.get(task, {}) if task is not None else {}
    gains: dict[str, dict[str, float]] = {}
    for policy, cls in POLICIES.items():
        names = cls.param_names
        gains[policy] = {}
        for where, section in (
            (f"[{policy}]", table.get(policy, {})),
            (f"[tasks.{task}.{policy}]", own.get(policy, {})),
        ):
            unknown = sorted(set(section) - set(names))
            if unknown:
                raise _core.UnknownNameError(
                    f"{source}: {where} has unknown parameters {unknown}; valid: {list(names)}"
                )
            gains[policy].update({k: float(v) for k, v in section.items()})
    return gains


def task_of(scenario: str | os.PathLike[str]) -> str | None:
    """The task name that selects gains for ``scenario``: its name when it is one of
    ``envs/`` (given by name), else None (a path gets the default gains)."""
    from gimbal_gym.envs import scenario_names

    return scenario if isinstance(scenario, str) and scenario in scenario_names() else None


def gain_tasks(path: str | os.PathLike[str] | None = None) -> list[str]:
    """The tasks with gains of their own in the gains file (default: the core's)."""
    if path is None:
        table = tomllib.loads(_core.DEFAULT_GAINS_TOML)
    else:
        with open(path, "rb") as f:
            table = tomllib.load(f)
    return sorted(table.get("tasks", {}))


def _as_batch(obs: ArrayLike) -> tuple[NDArray[Any], bool]:
    """``obs`` as a 2-D array and whether it was a single observation."""
    array = np.asarray(obs)
    if array.ndim == 1:
        return array[np.newaxis, :], True
    if array.ndim == 2:
        return array, False
    raise ShapeError(
        f"obs: expected one observation (obs_dim,) or a batch (num_envs, obs_dim), "
        f"got an array of shape {array.shape}"
    )


def _real(name: str, value: Any) -> float:
    """A parameter value as float; DTypeError (naming it) for a non-number."""
    if isinstance(value, bool | str | bytes) or not isinstance(value, numbers.Real):
        raise DTypeError(f"{name}: expected a real number, got {type(value).__name__}")
    return float(value)


class _Policy:
    """What PPC and PID share: defaults, params, and the batch size fixed once."""

    #: The name on the command line and in the gains file, e.g. "pid-ff".
    name: ClassVar[str]
    #: The name in tables and plots, e.g. "PID-FF".
    label: ClassVar[str]
    #: The parameter names, in the core's order.
    param_names: ClassVar[tuple[str, ...]]
    #: The least observation length (and the default of the probe built for checks).
    _min_obs_dim = _OBS_DIM
    #: Scenario overrides that :func:`rollout` adds unless given (what the law reads).
    scenario_overrides: ClassVar[Mapping[str, Any]] = {}

    def __init__(
        self,
        num_envs: int | None,
        obs_dim: int | None,
        params: Mapping[str, float],
        task: str | None = None,
    ):
        defaults = default_gains(task=task).get(self.name, {})
        self.task = task
        self._params = {**defaults, **{k: _real(k, v) for k, v in params.items()}}
        # Build a one-environment policy now, so bad parameters fail here.
        probe = self._make(1, self._min_obs_dim if obs_dim is None else obs_dim, self._params)
        self._params = dict(probe.params)
        self._num_envs = num_envs
        self._obs_dim = obs_dim
        self._inner: Any = None
        if num_envs is not None and obs_dim is not None:
            self._inner = self._make(num_envs, obs_dim, self._params)

    def _make(self, num_envs: int, obs_dim: int, params: Mapping[str, float]) -> Any:
        raise NotImplementedError

    @property
    def params(self) -> dict[str, float]:
        """A copy of every parameter, by name (SI units)."""
        return dict(self._params)

    def set_params(self, **params: float) -> None:
        """Replaces the named parameters; all are checked first, so an error changes
        nothing (raises OutOfRangeError, UnknownNameError)."""
        merged = {**self._params, **{k: _real(k, v) for k, v in params.items()}}
        probe = self._make(1, self._obs_dim or self._min_obs_dim, merged)
        self._params = dict(probe.params)
        if self._inner is not None:
            self._inner = self._make(
                self._num_envs or 1, self._obs_dim or self._min_obs_dim, self._params
            )

    @property
    def num_envs(self) -> int | None:
        """Environments per call; None until the first call fixes it."""
        return self._num_envs

    @property
    def obs_dim(self) -> int | None:
        """Entries per observation; None until the first call fixes it."""
        return self._obs_dim

    def _batch_for(self, obs: ArrayLike) -> tuple[NDArray[Any], bool, Any]:
        """The observations as a batch, whether they were a single one, and the Rust policy
        to act with. A first call fixes the batch size only once it succeeded
        (:meth:`_acted`), so a refused call changes nothing."""
        batch, single = _as_batch(obs)
        n, dim = batch.shape
        if dim < self._min_obs_dim:
            what = (
                "the privileged observation of gimbal_gym environments (privileged=True: "
                "the carrier rate of a base-mounted gyro)"
                if self._min_obs_dim > _OBS_DIM
                else "the layout of gimbal_gym environments"
            )
            raise ShapeError(
                f"obs: {type(self).__name__} needs observations of at least "
                f"{self._min_obs_dim} entries ({what}), got shape {np.shape(obs)}"
            )
        num_envs = n if self._num_envs is None else self._num_envs
        obs_dim = dim if self._obs_dim is None else self._obs_dim
        if n != num_envs:
            what = "a single observation" if single else f"{n} observations"
            raise ShapeError(
                f"obs: this {type(self).__name__} was built for {num_envs} "
                f"environment(s) but got {what} (shape {np.shape(obs)}); make one policy "
                f"per batch size"
            )
        inner = self._inner or self._make(num_envs, obs_dim, self._params)
        return batch, single, inner

    def _acted(self, inner: Any) -> None:
        """Keeps ``inner`` (and the batch size it fixes) after a call that succeeded."""
        if self._inner is None:
            self._inner = inner
            self._num_envs, self._obs_dim = inner.num_envs, inner.obs_dim

    @property
    def core(self) -> Any:
        """The Rust policy (what :func:`rollout` runs); built at the first call."""
        return self._inner or self._make(1, self._obs_dim or self._min_obs_dim, self._params)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v:.6g}" for k, v in self._params.items())
        return f"{type(self).__name__}(num_envs={self._num_envs}, {params})"


class PPC(_Policy):
    """The paper's Prescribed Performance Controller (docs/design.md section 2), stateless.

    Per axis, with t the observation's time since reset::

        h1 = csch(kappa1 t + theta1) + h_inf1 ;  mu1 = e1 / h1
        a2 = -k1 ln((mu1 + delta1) / (delta1 - mu1))        virtual torque, N·m
        h2 = csch(kappa2 t + theta2) + h_inf2 ;  mu2 = (x2 - a2) / h2
        u  = -k2 ln((mu2 + delta2) / (delta2 - mu2)), limited to +-u_max   V

    Where |mu| >= delta (a breach) the logarithm is taken as +-inf, its limit: the
    voltage is +-u_max against the error, never NaN.

    Args:
        num_envs: environments per call; None (default) fixes it at the first call, a
            single observation (obs_dim,) counting as one.
        obs_dim: entries per observation (>= 15); None takes it from the first call.
        task: a task name whose own gains (``[tasks.TASK.ppc]`` of the gains file) replace
            the default tuned ones; None (default): the default ``[ppc]`` table.
        **params: section 2 names (k1, k2 in N·m and V; kappa in 1/s; theta, delta
            dimensionless; h_inf1 in rad/s, h_inf2 in N·m; u_max in V) replacing the
            tuned defaults.
    """

    name = "ppc"
    label = "PPC"
    param_names = PPC_PARAM_NAMES

    def __init__(
        self,
        num_envs: int | None = None,
        *,
        obs_dim: int | None = None,
        task: str | None = None,
        **params: float,
    ):
        super().__init__(num_envs, obs_dim, params, task)

    def _make(self, num_envs: int, obs_dim: int, params: Mapping[str, float]) -> Any:
        return _core.PpcPolicy(num_envs, obs_dim, dict(params))

    def __call__(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Normalized actions for ``obs``: (obs_dim,) -> (2,), (N, obs_dim) -> (N, 2)."""
        batch, single, inner = self._batch_for(obs)
        action = inner.act(batch)
        self._acted(inner)
        return action[0] if single else action


class _Stateful(_Policy):
    """What the policies with memory (PID, ADRC, PIDFF) share: the control period and
    the state resets at episode starts (documented on :class:`PID`)."""

    _core_class: Any

    def __init__(
        self,
        num_envs: int | None = None,
        *,
        dt: float = 1e-3,
        obs_dim: int | None = None,
        detect_episode_starts: bool = True,
        task: str | None = None,
        **params: float,
    ):
        self._dt = _real("dt", dt)
        self.detect_episode_starts = detect_episode_starts
        super().__init__(num_envs, obs_dim, params, task)

    def _make(self, num_envs: int, obs_dim: int, params: Mapping[str, float]) -> Any:
        return self._core_class(num_envs, obs_dim, self._dt, dict(params))

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self._dt

    def __call__(self, obs: ArrayLike, reset_mask: ArrayLike | None = None) -> NDArray[np.float64]:
        """Advance one period and return normalized actions: (obs_dim,) -> (2,),
        (N, obs_dim) -> (N, 2). ``reset_mask``: None, or bool (N,) (a bool for a single
        observation): clear those environments' state first."""
        batch, single, inner = self._batch_for(obs)
        if reset_mask is not None:
            reset_mask = np.atleast_1d(np.asarray(reset_mask))
        action = inner.act(batch, reset_mask, self.detect_episode_starts)
        self._acted(inner)
        return action[0] if single else action

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Clear the state of every environment, or where the bool ``mask`` is True."""
        if self._inner is not None:
            self._inner.reset(None if mask is None else np.atleast_1d(np.asarray(mask)))


class PID(_Stateful):
    """A discrete PID on the rate error x_d - x1 (docs/design.md section 2), per axis.

    ``P = kp r``, filtered derivative ``kd s / (1 + tau s)`` (backward Euler, no kick after
    reset), integral by backward Euler with conditional-integration anti-windup (|I| <=
    u_max), output limited to +-u_max, normalized by u_max.

    Episode ends: the state of an environment is cleared before acting

    * where ``reset_mask`` is True (e.g. the ``dones`` of the previous vector-env step:
      the observation passed is then the first of a new episode), and
    * if ``detect_episode_starts`` (default True), where the observation's time field is
      exactly 0, which every environment writes at the first observation of an episode
      (so the state resets on its own with Gymnasium's next-step and same-step autoreset
      alike).

    Args:
        num_envs: environments per call; None (default) fixes it at the first call.
        dt: control period, s (the environment's, default 1e-3).
        obs_dim: entries per observation; None takes it from the first call.
        detect_episode_starts: reset on observations whose time is 0 (see above).
        task: a task name whose own gains (``[tasks.TASK.pid]``) replace the default
            tuned ones; None (default): the default ``[pid]`` table.
        **params: kp (V per rad/s), ki (V per rad), kd (V·s per rad/s),
            derivative_filter (tau, s), u_max (V), replacing the tuned defaults, and
            secant_limit (default 0: off): the coupled gimbal's secant correction of yaw,
            which multiplies the yaw error by sec(theta) clamped to +-secant_limit (>= 1;
            theta is the elevation, the last field of the coupled observation). It reads
            that field whatever the observation is, so use it on coupled scenarios only
            (:func:`rollout` refuses it on the decoupled ones).
    """

    name = "pid"
    label = "PID"
    param_names = PID_PARAM_NAMES
    _core_class = _core.PidPolicy

    @property
    def integral(self) -> NDArray[np.float64] | None:
        """The integral term of every (env, axis), V, (num_envs, 2); None before the
        first call."""
        return None if self._inner is None else self._inner.integral


class ADRC(_Stateful):
    """Linear active disturbance rejection control on the rate loop, per axis.

    Per axis, y = x1 obeys y'' = b u + f exactly, with b = C_m k_PWM / (L_a J_L) and f
    everything else (back-EMF, armature lag, carrier rate, friction and its jumps). A
    discrete extended state observer (Gao's bandwidth parametrization, discretized for the
    control period: estimation error with a triple pole at exp(-omega_o dt)) estimates
    (y, y', f); the law ``u = (omega_c^2 (x_d - z1) + 2 omega_c (x_d' - z2) - z3) / b0``
    (x_d' the backward difference of the reference) cancels f and places a double pole at
    -omega_c, limited to +-u_max. The observer is fed the applied, limited voltage. It
    reads only the observation's measured rate and reference. State resets as for
    :class:`PID`.

    Args:
        num_envs, dt, obs_dim, detect_episode_starts, task: as for :class:`PID`.
        **params: omega_o (observer bandwidth, rad/s), omega_c (controller bandwidth,
            rad/s), b0 (input gain, rad/s^3 per V; the nominal b is about 31 502), u_max
            (V), each finite and > 0, replacing the tuned defaults.
    """

    name = "adrc"
    label = "ADRC"
    param_names = ADRC_PARAM_NAMES
    _core_class = _core.AdrcPolicy


class PIDFF(_Stateful):
    """PID with Stribeck friction feed-forward ("pid-ff"), per axis.

    The PID of :class:`PID` plus the voltage that drives the motor torque to the friction
    torque of the nominal Table 1 model at the desired relative rate v_d = x_d + w of the
    bearing, predicted ``friction_anticipation`` seconds ahead, with the sign of eq. 2
    replaced by a ramp of width ``friction_smoothing``; the feed-forward inverts the
    nominal armature (R_a F + L_a dF/dt) / (C_m k_PWM) so the torque reverses in time at
    the zero crossings of v.

    Friction acts on the relative rate, so this policy needs the carrier rate w. It reads it
    from the privileged observation (``privileged=True``, 17 entries): on a real platform a
    second rate gyro mounted on the base (carrier), which stabilized platforms carry.
    :func:`rollout` turns ``privileged`` on for it; fed a 15-entry observation it raises
    :class:`gimbal_gym.ShapeError`. State resets as for :class:`PID`.

    Args:
        num_envs, dt, obs_dim, detect_episode_starts, task: as for :class:`PID`.
        **params: the PID's, friction_smoothing (rad/s, > 0) and friction_anticipation
            (s, >= 0), replacing the tuned defaults.
    """

    name = "pid-ff"
    label = "PID-FF"
    param_names = PID_FF_PARAM_NAMES
    _core_class = _core.PidFfPolicy
    _min_obs_dim = _OBS_DIM + 2
    scenario_overrides: ClassVar[Mapping[str, Any]] = {"privileged": True}


#: Any reference policy.
ReferencePolicy = PPC | PID | ADRC | PIDFF

#: The reference policies by name (``--policy`` and the gains file's tables).
POLICIES: dict[str, type[ReferencePolicy]] = {cls.name: cls for cls in (PPC, PID, ADRC, PIDFF)}


class MLP:
    """A small MLP on the observation, evaluated in Rust ("mlp"): the policy that
    :mod:`gimbal_gym.search` (CMA-ES, ARS) trains, whole episodes running without Python
    (:func:`rollout`).

    The network reads the whole observation, centred and scaled, x = (obs - input_mean) *
    input_scale; its hidden layers (at most 4 of at most 64 units; none: a linear
    policy a = x W + b) are tanh; its output, one normalized voltage per axis, is linear
    and **clipped** to [-1, 1] (not squashed). Arithmetic is float32; the result is the
    same network's in numpy within float rounding (``tests/test_mlp.py``).

    A bank: weights of shape (count, in, out) and biases (count, out) hold ``count``
    networks; on N observations (N a multiple of count) instance i runs network i // (N //
    count), so that :func:`rollout` evaluates a whole population of candidates in one call.

    As a residual over a classical controller, run it on a scenario with ``residual =
    "pid"`` (or ``"adrc"``): the environment adds the network's output, scaled by
    ``residual_scale``, to the classical controller's (docs/design.md section 8).

    Args:
        weights: one array per layer, (in, out) or (count, in, out); the first ``in`` is
            the observation size, the last ``out`` is 2.
        biases: one array per layer, (out,) or (count, out).
        input_mean, input_scale: None (0 and 1) or (obs_dim,) arrays.

    Raises:
        ShapeError: shapes that do not chain or do not fit the observations.
        OutOfRangeError: a layer wider than 64, more than 4 hidden layers, an output other
            than 2. NonFiniteError: NaN or inf in a weight or an observation.
    """

    name = "mlp"
    label = "MLP"
    scenario_overrides: ClassVar[Mapping[str, Any]] = {}

    def __init__(
        self,
        weights: Sequence[ArrayLike],
        biases: Sequence[ArrayLike],
        input_mean: ArrayLike | None = None,
        input_scale: ArrayLike | None = None,
    ):
        if isinstance(weights, np.ndarray) or isinstance(biases, np.ndarray):
            raise DTypeError("weights, biases: expected lists of arrays, one per layer")
        self._inner = _core.MlpPolicy(
            [np.asarray(w) for w in weights],
            [np.asarray(b) for b in biases],
            None if input_mean is None else np.asarray(input_mean),
            None if input_scale is None else np.asarray(input_scale),
        )
        self.weights = [np.array(w, dtype=np.float32) for w in weights]
        self.biases = [np.array(b, dtype=np.float32) for b in biases]
        dim = self.sizes[0]
        self.input_mean = (
            np.zeros(dim, np.float32) if input_mean is None else np.array(input_mean, np.float32)
        )
        self.input_scale = (
            np.ones(dim, np.float32) if input_scale is None else np.array(input_scale, np.float32)
        )

    @classmethod
    def from_vectors(
        cls,
        sizes: Sequence[int],
        theta: ArrayLike,
        input_mean: ArrayLike | None = None,
        input_scale: ArrayLike | None = None,
    ) -> MLP:
        """The network (theta of shape (P,)) or bank (theta (count, P)) whose parameters
        are ``theta``, layer by layer W (in x out, row-major) then b: the layout
        :meth:`vector` returns and the search methods perturb.

        Raises:
            ShapeError: theta has another length than :func:`mlp_param_count` of sizes.
        """
        theta = np.asarray(theta, dtype=np.float64)
        bank = theta.ndim == 2
        rows = theta if bank else theta[np.newaxis]
        p = mlp_param_count(sizes)
        if theta.ndim not in (1, 2) or rows.shape[1] != p:
            raise ShapeError(
                f"theta: expected ({p},) or (count, {p}) for sizes {list(sizes)}, "
                f"got shape {theta.shape}"
            )
        weights, biases, at = [], [], 0
        for i, o in itertools.pairwise(sizes):
            w = rows[:, at : at + i * o].reshape(-1, i, o)
            at += i * o
            b = rows[:, at : at + o]
            at += o
            weights.append(w if bank else w[0])
            biases.append(b if bank else b[0])
        return cls(weights, biases, input_mean, input_scale)

    def vector(self) -> NDArray[np.float64]:
        """The parameters as one vector (P,), or (count, P) for a bank (see
        :meth:`from_vectors`)."""
        rows = [
            part.reshape(self.count, -1)
            for w, b in zip(self.weights, self.biases, strict=True)
            for part in (w, b)
        ]
        flat = np.concatenate(rows, axis=1).astype(np.float64)
        return flat if self.weights[0].ndim == 3 else flat[0]

    @property
    def sizes(self) -> list[int]:
        """Layer widths: the observation size, the hidden layers, then 2."""
        return list(self._inner.sizes)

    @property
    def count(self) -> int:
        """Networks in the bank (1 for a single network)."""
        return int(self._inner.count)

    @property
    def core(self) -> Any:
        """The Rust policy (what :func:`rollout` runs)."""
        return self._inner

    @property
    def params(self) -> dict[str, float]:
        """No named gains: the weights are :attr:`weights` and :attr:`biases`."""
        return {}

    def __call__(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Actions (N, 2) of observations (N, obs_dim), or (2,) of one (obs_dim,)."""
        batch, single = _as_batch(obs)
        out = self._inner.act(batch)
        return out[0] if single else out

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Nothing to clear: the network has no memory."""

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the network to ``path`` (.npz: w0, b0, w1, b1, ..., input_mean,
        input_scale), which :meth:`load` reads back."""
        arrays: dict[str, Any] = {f"w{i}": w for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases)})
        arrays.update(input_mean=self.input_mean, input_scale=self.input_scale)
        with open(path, "wb") as f:
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MLP:
        """The network :meth:`save` wrote to ``path``.

        Raises:
            OSError: no such file. ShapeError, DTypeError, NonFiniteError: the file does
            not hold a valid network (missing or malformed arrays).
        """
        with np.load(path, allow_pickle=False) as data:
            layers = sum(1 for k in data.files if k.startswith("w") and k[1:].isdigit())
            missing = [
                k
                for k in [
                    *(f"w{i}" for i in range(layers)),
                    *(f"b{i}" for i in range(layers)),
                    "input_mean",
                    "input_scale",
                ]
                if k not in data.files
            ]
            if layers == 0 or missing:
                raise ShapeError(
                    f"{os.fspath(path)}: not an MLP file (missing {missing or ['w0']})"
                )
            return cls(
                [data[f"w{i}"] for i in range(layers)],
                [data[f"b{i}"] for i in range(layers)],
                data["input_mean"],
                data["input_scale"],
            )

    def __repr__(self) -> str:
        return f"MLP(sizes={self.sizes}, count={self.count})"


def mlp_param_count(sizes: Sequence[int]) -> int:
    """Weights and biases of one network with layer widths ``sizes``."""
    return sum(i * o + o for i, o in itertools.pairwise(sizes))


@dataclass(frozen=True)
class Rollout:
    """The recorded signals of one :func:`rollout` (units: rad/s, N·m, V, s).

    Per-axis signals are (T, num_envs, 2) float64 (``breach`` bool), time-major: sample k
    is the state at t_k before action k, and the voltage applied over [t_k, t_k + dt).
    ``time`` and ``ended`` are (T, num_envs); ``episode_return`` (num_envs,). Attribute
    access reaches the signals: ``run.rate_error`` is ``run.signals["rate_error"]``.
    """

    scenario: str
    overrides: dict[str, Any]
    policy: str
    params: dict[str, float]
    dt: float
    steps: int
    num_envs: int
    seed: int
    signals: dict[str, NDArray[Any]]
    time: NDArray[np.float64]
    ended: NDArray[np.bool_]
    envelope: dict[str, float]
    reference_kind: str
    reference_amplitude: float
    disturbance_omega: float | None
    u_max: float
    #: Each instance's sum of the task's rewards over the recorded steps (num_envs,), from
    #: the Rust rollout (None from a Python one, which returns it through its
    #: ``episode_return`` argument).
    episode_return: NDArray[np.float64] | None = None

    def __getattr__(self, name: str) -> NDArray[Any]:
        signals = self.__dict__.get("signals", {})
        if name in signals:
            return signals[name]
        raise AttributeError(
            f"{name!r}: not a field of Rollout nor a recorded signal ({sorted(signals)})"
        )

    def bound(self) -> NDArray[np.float64]:
        """The envelope half-width delta1 h1(t) at every sample, rad/s, (T, num_envs)."""
        e = self.envelope
        x = e["kappa1"] * self.time + e["theta1"]
        return e["delta1"] * (1.0 / np.sinh(x) + e["h_inf1"])


#: Signals :func:`python_rollout` records (all by default).
PYTHON_ROLLOUT_FIELDS = ("rate_error", "reference", "rate", "voltage", "carrier_rate", "action")


def rollout(
    policy: ReferencePolicy | MLP | Callable[[NDArray[np.float32]], ArrayLike],
    scenario: str | os.PathLike[str] = "paper-step",
    *,
    num_envs: int = 1,
    seed: int = 0,
    num_threads: int | None = None,
    params: Mapping[str, ArrayLike] | None = None,
    stop_at_first_end: bool = False,
    fields: Sequence[str] | None = None,
    seeds: ArrayLike | None = None,
    **overrides: Any,
) -> Rollout:
    """Run ``policy`` in closed loop on ``num_envs`` instances of ``scenario`` for one
    episode and return every signal: a reference policy entirely in Rust (no Python per
    step), any other callable from Python (:func:`python_rollout`), on the same instances,
    seeds and samples.

    Sample k is the state at t_k = k dt before action k (sample 0 the reset state at t =
    0), the voltage the one applied over [t_k, t_k + dt); this is the convention of
    :func:`gimbal_gym.metrics.rollout_metrics` and of every table.

    Args:
        policy: a PPC, PID, ADRC or PIDFF; its parameters are used. PPC adopts the
            scenario's rate envelope and every policy its u_max; the policy's
            ``scenario_overrides`` (PIDFF: ``privileged=True``) apply unless given. Or
            your own controller: a callable ``f(obs (N, obs_dim) float32) -> (N, 2)``
            normalized actions, or an object with ``__call__`` and optionally
            ``reset(mask)`` (see the module docs).
        scenario: a name in ``envs/`` or a path to a TOML file (as the environments
            take it: :func:`gimbal_gym.envs.load_scenario`).
        num_envs: instances; instance i is seeded ``seed + i``.
        seed: the base seed (>= 0).
        num_threads: physics threads (None: all cores); results do not depend on it.
        params: per-instance parameters, name -> array (num_envs,), replacing the
            policy's (one gain candidate per instance, as ``benchmarks/tune.py`` uses);
            reference policies only.
        stop_at_first_end: stop when any episode ends early instead of restarting it.
        fields: signals to record (default all): rate_error, reference, rate, torque,
            voltage, action, carrier_rate, normalized_error, breach (your own
            controller: those of :data:`PYTHON_ROLLOUT_FIELDS`).
        seeds: None, or one integer seed per instance (num_envs,), replacing seed + i.
        **overrides: scenario keys, e.g. ``perturbation=0.5``, ``dt=1e-4``,
            ``disturbance_phase={"min": -3.14, "max": 3.14}``.

    Raises:
        DTypeError: ``policy`` is not callable, or returned actions that are not real
            numbers. ShapeError: it returned another shape than (N, 2). NonFiniteError: it
            returned NaN or inf. OutOfRangeError: ``params`` or a field a Python rollout
            does not record, given with your own controller. UnknownNameError,
            ScenarioError: a bad scenario, key or value.
    """
    if not isinstance(policy, _Policy | MLP):
        if params is not None:
            raise OutOfRangeError(
                "params: per-instance parameters apply to the reference policies (PPC, PID, "
                "ADRC, PID-FF) only; give your own controller its parameters itself"
            )
        if seeds is None:
            if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
                raise OutOfRangeError(f"seed: must be an integer >= 0, got {seed!r}")
            if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral):
                raise DTypeError(f"num_envs: expected an integer, got {type(num_envs).__name__}")
            if num_envs < 1:
                raise OutOfRangeError(f"num_envs: must be >= 1, got {num_envs}")
            seeds = np.arange(int(seed), int(seed) + int(num_envs), dtype=np.uint64)
        else:
            seeds = _seed_array(seeds, num_envs)
        own = {**getattr(policy, "scenario_overrides", {}), **overrides}
        return python_rollout(
            policy,
            scenario,
            seeds=seeds,
            num_threads=num_threads,
            stop_at_first_end=stop_at_first_end,
            fields=fields,
            **own,
        )
    text = load_scenario(scenario)
    overrides = {**policy.scenario_overrides, **overrides}
    out = _core.rollout(
        text,
        dict(overrides),
        policy.core,
        num_envs,
        seed,
        num_threads,
        None if params is None else {k: np.asarray(v) for k, v in params.items()},
        stop_at_first_end,
        None if fields is None else list(fields),
        None if seeds is None else np.asarray(seeds),
    )
    meta = {
        "dt",
        "steps",
        "num_envs",
        "time",
        "ended",
        "envelope",
        "reference_kind",
        "reference_amplitude",
        "disturbance_omega",
        "u_max",
        "episode_return",
    }
    return Rollout(
        scenario=os.fspath(scenario),
        overrides=dict(overrides),
        policy=type(policy).__name__,
        params=policy.params,
        dt=out["dt"],
        steps=out["steps"],
        num_envs=out["num_envs"],
        seed=seed,
        signals={k: v for k, v in out.items() if k not in meta},
        time=out["time"],
        ended=out["ended"],
        envelope=out["envelope"],
        reference_kind=out["reference_kind"],
        reference_amplitude=out["reference_amplitude"],
        disturbance_omega=out["disturbance_omega"],
        u_max=out["u_max"],
        episode_return=out["episode_return"],
    )


def policy_name(policy: Any) -> str:
    """The name of a policy in tables: a reference policy's class name, a function's
    ``__name__``, or an object's ``name`` attribute or class name."""
    if isinstance(policy, _Policy | MLP):
        return type(policy).__name__
    name = getattr(policy, "__name__", None) or getattr(policy, "name", None)
    return str(name) if isinstance(name, str) and name else type(policy).__name__


def _seed_array(seeds: ArrayLike, num_envs: int) -> NDArray[np.uint64]:
    """``seeds`` as uint64 (num_envs,), refused as the Rust rollout refuses them."""
    array = np.asarray(seeds)
    what = f"{array.dtype} array of shape {array.shape}"
    if array.dtype.kind not in "iu" or array.dtype == np.bool_:
        raise DTypeError(f"seeds: expected integer array of shape ({num_envs},), got {what}")
    if array.shape != (num_envs,):
        raise ShapeError(f"seeds: expected integer array of shape ({num_envs},), got {what}")
    if array.dtype.kind == "i" and (array < 0).any():
        i = int(np.argmax(array < 0))
        raise OutOfRangeError(f"seeds: must be >= 0, got {array[i]} at index {i}")
    return array.astype(np.uint64)


def check_actions(policy: Any, actions: Any, n: int, k: int) -> NDArray[np.float64]:
    """What ``policy`` returned at sample ``k`` as float64 (n, 2) actions, or DTypeError
    (not real numbers), ShapeError (another shape) or NonFiniteError (NaN, inf), naming
    the policy, the sample and what was wrong."""
    who = f"policy {policy_name(policy)!r}"
    try:
        array = np.asarray(actions)
    except Exception as e:  # e.g. a ragged list
        raise DTypeError(f"{who} returned {type(actions).__name__} at sample {k}: {e}") from e
    if array.dtype.kind not in "fiu":
        raise DTypeError(
            f"{who} returned actions of dtype {array.dtype} at sample {k}; expected real "
            "numbers (float normalized voltages u / u_max)"
        )
    if array.shape != (n, 2):
        raise ShapeError(
            f"{who} returned actions of shape {array.shape} at sample {k}; expected ({n}, 2): "
            "one (pitch, yaw) normalized voltage per instance for observations "
            f"({n}, obs_dim)"
        )
    out = np.asarray(array, dtype=np.float64)
    bad = ~np.isfinite(out)
    if bad.any():
        i, axis = (int(v) for v in np.argwhere(bad)[0])
        raise NonFiniteError(
            f"{who} returned {out[i, axis]} at sample {k} (instance {i}, axis {axis}); "
            "actions must be finite"
        )
    return out


def python_rollout(
    policy: Callable[[NDArray[np.float32]], ArrayLike],
    scenario: str | os.PathLike[str] = "paper-step",
    *,
    seeds: ArrayLike,
    num_threads: int | None = None,
    label: str | None = None,
    episode_return: NDArray[np.float64] | None = None,
    stop_at_first_end: bool = False,
    fields: Sequence[str] | None = None,
    prepare: Callable[[Any], None] | None = None,
    **overrides: Any,
) -> Rollout:
    """One episode of ``policy`` on ``len(seeds)`` instances of ``scenario`` (instance i
    seeded ``seeds[i]``), one batched ``policy(obs)`` call per control period, recording
    the signals of :data:`PYTHON_ROLLOUT_FIELDS` as :func:`rollout` does in Rust
    (time-major (T, N, 2), rad/s and V; the same samples: fed PPC or PID it reproduces the
    Rust rollout bit for bit).

    ``policy`` maps float32 observations (N, obs_dim) to normalized actions (N, 2); they
    are applied as the environments do (clipped to [-1, 1] and times u_max; the recorded
    voltage is what was applied, residual PID included, and ``action`` what the policy
    returned). An object's ``reset(mask)``, if it has one, is called with all True before
    the first sample and with the restarted instances after a step where an episode ended
    (same-step autoreset: the next observation is the new episode's first); a reference
    PID also resets on its own where the observation's time is 0. ``episode_return``, if
    given ((N,) float64), receives each instance's return: the sum of the environment's
    rewards over the episode. ``label`` names the policy in the result (default
    :func:`policy_name`). ``prepare``, if given, is called with the
    :class:`gimbal_gym._core.EnvBatch` before its reset, e.g. to fix its draws
    (``set_plant_scales``, as :mod:`gimbal_gym.robustness` does).

    Raises:
        UnknownNameError, ScenarioError: a bad scenario, key or value.
        DTypeError: ``policy`` is not callable or returned non-numbers. ShapeError: it
            returned another shape than (N, 2). NonFiniteError: it returned NaN or inf.
        OutOfRangeError: a field it does not record.
    """
    if not callable(policy):
        raise DTypeError(
            f"policy: expected a reference policy or a callable f(obs (N, obs_dim)) -> "
            f"actions (N, 2), got {type(policy).__name__}"
        )
    wanted = PYTHON_ROLLOUT_FIELDS if fields is None else tuple(fields)
    unknown = [f for f in wanted if f not in PYTHON_ROLLOUT_FIELDS]
    if unknown:
        raise OutOfRangeError(
            f"fields: a Python rollout records {list(PYTHON_ROLLOUT_FIELDS)}, not {unknown}"
        )
    seed_array = np.asarray(seeds, dtype=np.uint64).reshape(-1)
    n = int(seed_array.size)
    batch = new_env_batch(
        scenario, overrides, num_envs=n, num_threads=num_threads, autoreset="same_step", seed=0
    )
    if episode_return is not None and episode_return.shape != (n,):
        raise ShapeError(f"episode_return: expected shape ({n},), got {episode_return.shape}")
    s = batch.scenario
    steps, dt, u_max = batch.episode_steps, batch.dt, float(s["u_max"])
    rate = np.empty((steps, n, 2))
    voltage = np.empty((steps, n, 2))
    carrier = np.empty((steps, n, 2))
    action = np.empty((steps, n, 2))
    time = np.empty((steps, n))
    ended = np.empty((steps, n), dtype=bool)
    sim, obs = batch.sim, batch.obs
    reset = getattr(policy, "reset", None)
    if prepare is not None:
        prepare(batch)
    batch.reset(seeds=seed_array)
    draws = np.array(batch.reference_draws)  # each instance's frequency and phase
    if callable(reset):
        reset(np.ones(n, dtype=bool))
    if episode_return is not None:
        episode_return[:] = 0.0
    recorded = steps
    for k in range(steps):
        time[k] = sim.time
        rate[k] = sim.rate
        np.subtract(sim.relative_rate, sim.rate, out=carrier[k])
        action[k] = check_actions(policy, policy(obs), n, k)
        batch.step(action[k])
        voltage[k] = batch.voltage
        if episode_return is not None:
            episode_return += batch.reward
        ended[k] = batch.ended
        if ended[k].any():
            if callable(reset):
                reset(ended[k].copy())
            if stop_at_first_end:
                recorded = k + 1
                break
    reference = _reference(s, time[:recorded], draws)
    rate, voltage, carrier, action = (a[:recorded] for a in (rate, voltage, carrier, action))
    signals = {
        "rate_error": rate - reference,
        "reference": reference,
        "rate": rate,
        "voltage": voltage,
        "carrier_rate": carrier,
        "action": action,
    }
    return Rollout(
        scenario=os.fspath(scenario),
        overrides=dict(overrides),
        policy=policy_name(policy) if label is None else label,
        params=dict(getattr(policy, "params", {}) or {}),
        dt=dt,
        steps=recorded,
        num_envs=n,
        seed=int(seed_array[0]) if n else 0,
        signals={k: signals[k] for k in wanted},
        time=time[:recorded],
        ended=ended[:recorded],
        envelope={k: float(s[k]) for k in ("kappa1", "theta1", "h_inf1", "delta1")},
        reference_kind=str(s["reference"]),
        reference_amplitude=float(s["reference_amplitude"]),
        disturbance_omega=_fixed(s["disturbance_omega"]),
        u_max=u_max,
    )


def _reference(
    s: Mapping[str, Any], time: NDArray[np.float64], draws: NDArray[np.float64]
) -> NDArray[np.float64]:
    """x_d at every sample, (T, N, 2), as ``reference.rs`` computes it, with each
    instance's frequency and phase ``draws`` (N, 2)."""
    amplitude = float(s["reference_amplitude"])
    if s["reference"] == "step":
        x_d = np.full(time.shape, amplitude)
    else:
        x_d = amplitude * np.sin(2.0 * math.pi * draws[:, 0] * time + draws[:, 1])
    return np.repeat(x_d[:, :, np.newaxis], 2, axis=2)


def _fixed(value: Any) -> float | None:
    """A scenario value that is one number, or None when drawn from a range."""
    return float(value) if isinstance(value, int | float) else None
