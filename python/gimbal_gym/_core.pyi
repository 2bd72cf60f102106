"""Type stub of the compiled extension ``gimbal_gym._core`` (crate ``gimbal-py``)."""

from typing import Any, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ADRC_PARAM_NAMES",
    "DEFAULT_GAINS_TOML",
    "OBS_BASE_DIM",
    "PARAM_SCALE_NAMES",
    "PID_FF_PARAM_NAMES",
    "PID_PARAM_NAMES",
    "PPC_PARAM_NAMES",
    "TRANSIENT_SECONDS",
    "AdrcPolicy",
    "ClosedEnvironmentError",
    "ConcurrentUseError",
    "DTypeError",
    "EnvBatch",
    "GimbalError",
    "MlpPolicy",
    "NonFiniteError",
    "OutOfRangeError",
    "PanicError",
    "PidFfPolicy",
    "PidPolicy",
    "PpcPolicy",
    "ResetNeededError",
    "ScenarioError",
    "ShapeError",
    "Simulator",
    "SimulatorView",
    "ThreadPoolError",
    "UnknownNameError",
    "__version__",
    "_panic_for_tests",
    "control_effort",
    "disturbance_isolation",
    "envelope_breaches",
    "rollout",
    "run_metrics",
    "steady_state_error",
    "step_info",
    "tracking_errors",
]

__version__: str
#: PPC parameter names, in order.
PPC_PARAM_NAMES: tuple[str, ...]
#: PID parameter names, in order.
PID_PARAM_NAMES: tuple[str, ...]
#: ADRC parameter names, in order.
ADRC_PARAM_NAMES: tuple[str, ...]
#: PID-FF parameter names, in order.
PID_FF_PARAM_NAMES: tuple[str, ...]
#: Length of an observation without privileged fields.
OBS_BASE_DIM: int
#: The transient, s: the late envelope metrics count the samples at t >= this.
TRANSIENT_SECONDS: float
#: The text of the gains file (crates/gimbal-core/default_gains.toml) compiled into the core.
DEFAULT_GAINS_TOML: str
#: Names of the perturbed coefficients' multipliers (s_J, s_E, s_R), in order.
PARAM_SCALE_NAMES: tuple[str, ...]

class GimbalError(Exception):
    """Base class of every error raised by gimbal_gym."""

class ShapeError(GimbalError, ValueError):
    """An array argument has the wrong shape (or number of elements)."""

class NonFiniteError(GimbalError, ValueError):
    """An input holds NaN or infinity."""

class OutOfRangeError(GimbalError, ValueError):
    """A value is outside its allowed range (e.g. num_envs <= 0, dt <= 0, a scale <= 0)."""

class UnknownNameError(GimbalError, ValueError):
    """A parameter or scale name that does not exist; the message lists the valid names."""

class DTypeError(GimbalError, TypeError):
    """An argument has the wrong type or dtype (e.g. float32 where float64 is required)."""

class ScenarioError(GimbalError, ValueError):
    """A scenario (TOML file or keyword override) that cannot be used."""

class ThreadPoolError(GimbalError, RuntimeError):
    """The worker thread pool could not be created."""

class PanicError(GimbalError, RuntimeError):
    """An internal error (a Rust panic) inside the simulator: a bug."""

class ConcurrentUseError(GimbalError, RuntimeError):
    """A call on an object while another thread's call on it is still running."""

@final
class Simulator:
    """A batch of ``num_envs`` independent two-axis gimbals (axis 0 pitch, 1 yaw).

    ``rate``, ``torque``, ``relative_rate``, ``friction_mode`` and ``time`` are live,
    read-only, zero-copy views of the simulator's buffers that change on every step.
    """

    def __new__(cls, num_envs: int, dt: float = 1e-3, num_threads: int | None = None) -> Simulator:
        """Nominal plant on both axes, zero state and clock, no disturbance, no voltage
        limit. ``dt`` in seconds (> 0); ``num_threads`` >= 1 or None for all cores."""

    @property
    def num_envs(self) -> int:
        """Number of instances."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def num_threads(self) -> int:
        """Worker threads used by step."""

    @property
    def u_max(self) -> float | None:
        """Voltage limit in V (None: unlimited, the default)."""

    @u_max.setter
    def u_max(self, u_max: float | None) -> None: ...
    @property
    def rate(self) -> NDArray[np.float64]:
        """Inertial rate x1, rad/s, (num_envs, 2): live read-only view."""

    @property
    def torque(self) -> NDArray[np.float64]:
        """Motor torque x2, N·m, (num_envs, 2): live read-only view."""

    @property
    def relative_rate(self) -> NDArray[np.float64]:
        """Relative rate v = x1 + w, rad/s, (num_envs, 2): live read-only view."""

    @property
    def friction_mode(self) -> NDArray[np.int8]:
        """0 stuck, -1/+1 slipping, (num_envs, 2) int8: live read-only view."""

    @property
    def angle(self) -> NDArray[np.float64] | None:
        """Coupled gimbal angles [theta, psi], rad, (num_envs, 2) copy; None if decoupled."""

    @property
    def gimbal_inertia(self) -> dict[str, float] | None:
        """Coupled gimbal moments "A_x" ... "E_z", kg·m²; None if decoupled."""

    @property
    def time(self) -> NDArray[np.float64]:
        """Seconds since each instance's last reset, (num_envs,): live read-only view."""

    @property
    def numerical_fault(self) -> NDArray[np.bool_]:
        """Instances that the last step took out of bounds (and reset), (num_envs,)."""

    def step(self, voltage: NDArray[np.float64]) -> None:
        """Advance one period with ``voltage`` (float64, (num_envs, 2), V)."""

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Zero state and clock of all instances, or where the bool ``mask`` is True."""

    def set_param_scale(self, name: str, values: ArrayLike) -> None:
        """Set s_J ("inv_inertia"), s_E ("back_emf") or s_R ("resistance"), (num_envs, 2)."""

    def param_scale(self, name: str) -> NDArray[np.float64]:
        """A (num_envs, 2) copy of one set of multipliers."""

    def perturb(
        self,
        perturbation: float,
        seed: int,
        episode: ArrayLike | None = None,
        mask: ArrayLike | None = None,
    ) -> None:
        """Draw all three multipliers from U[1 - p, 1 + p], keyed by seed and episode."""

    def set_disturbance(self, amplitude: ArrayLike, omega: ArrayLike, phase: ArrayLike) -> None:
        """w = sum_k A sin(omega t + phase); each (num_envs, 2) or (num_envs, 2, K)."""

    def set_plant_params(self, axis: int, params: dict[str, float]) -> None:
        """Replace Table 1 parameters ("J_L", "C_m", ...) of ``axis`` for every instance."""

    def set_coupling(self, coupled: bool, inertia: dict[str, float] | None = None) -> None:
        """Switch to the coupled two-axis gimbal (or back) and reset every instance."""

    def set_carrier(self, amplitude: ArrayLike, omega: ArrayLike, phase: ArrayLike) -> None:
        """Carrier body rates p, q, r (coupled); each (num_envs, 3) or (num_envs, 3, K)."""

    def set_initial_angle(self, angle: ArrayLike) -> None:
        """The angles [theta, psi] (rad, (num_envs, 2)) each instance resets to (coupled)."""

    def plant_params(self, axis: int) -> dict[str, float]:
        """The Table 1 parameters of ``axis`` by symbol."""

def _panic_for_tests(message: str) -> None:
    """Panic inside the guard used by every simulator call (raises PanicError)."""

# --- Task environments (crates/gimbal-py/src/env.rs) ---------------------------------------

class ResetNeededError(GimbalError, RuntimeError):
    """An environment was stepped before reset() (or after its episode ended)."""

class ClosedEnvironmentError(GimbalError, RuntimeError):
    """An environment was used after close()."""

@final
class EnvBatch:
    """``num_envs`` task environments of one scenario, stepped together in Rust.

    Every output is a live, read-only, zero-copy view that changes on each step/reset.
    """

    def __new__(
        cls,
        scenario: str,
        overrides: dict[str, Any] | None = None,
        num_envs: int = 1,
        num_threads: int | None = None,
        autoreset: str = "next_step",
        seed: int = 0,
    ) -> EnvBatch:
        """``scenario`` is TOML text; ``autoreset`` "next_step", "same_step" or "disabled";
        instance i starts with seed ``seed + i``."""

    def reset(self, seeds: ArrayLike | None = None, mask: ArrayLike | None = None) -> None:
        """New episodes everywhere or where ``mask``; ``seeds`` (num_envs,) reseeds them."""

    def ensure_ready(self) -> None:
        """Raises ResetNeededError unless every instance can step (each was reset; with
        autoreset "disabled", none has an ended episode): what ``step`` checks first."""

    @property
    def started(self) -> bool:
        """Whether every instance was reset at least once."""

    def step(self, actions: NDArray[np.float64] | NDArray[np.float32]) -> None:
        """One control period with (num_envs, 2) normalized voltages (GIL released)."""

    def step_copy(
        self, actions: NDArray[np.float64] | NDArray[np.float32]
    ) -> dict[str, NDArray[Any]]:
        """``step``, returning new arrays that copy its outputs, by attribute name (``obs``,
        ``reward``, ``cost``, ``terminated``, ``truncated``, ``numerical_fault``,
        ``normalized_error``, ``breach``, ``inv_inertia``, ``back_emf``, ``resistance``)."""

    @property
    def num_envs(self) -> int:
        """Number of instances."""

    @property
    def obs_dim(self) -> int:
        """Length of one observation."""

    @property
    def episode_steps(self) -> int:
        """Control periods per episode."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def num_threads(self) -> int:
        """Worker threads used by step."""

    @property
    def autoreset(self) -> str:
        """The autoreset mode: "next_step", "same_step" or "disabled"."""

    @property
    def field_names(self) -> list[str]:
        """Observation field names in index order."""

    def observation_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(low, high) bounds of one observation, each (obs_dim,) float32."""

    @property
    def scenario(self) -> dict[str, Any]:
        """The scenario in effect (every key; h_inf1 resolved)."""

    @property
    def obs(self) -> NDArray[np.float32]:
        """(num_envs, obs_dim) observations."""

    @property
    def final_obs(self) -> NDArray[np.float32]:
        """(num_envs, obs_dim) last observations of episodes ended by the last step."""

    @property
    def final_inv_inertia(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_J of episodes ended by the last step (same_step)."""

    @property
    def final_back_emf(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_E of episodes ended by the last step (same_step)."""

    @property
    def final_resistance(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_R of episodes ended by the last step (same_step)."""

    @property
    def stepped(self) -> NDArray[np.bool_]:
        """(num_envs,) stepped in the last step (False: next_step only restarted it)."""

    @property
    def num_restarted(self) -> int:
        """How many instances the last step only restarted (False entries of ``stepped``)."""

    @property
    def reward(self) -> NDArray[np.float64]:
        """(num_envs,) rewards of the last step."""

    @property
    def voltage(self) -> NDArray[np.float64]:
        """(num_envs, 2) voltages applied in the last step, V."""

    @property
    def cost(self) -> NDArray[np.float64]:
        """(num_envs,) axes outside the envelope in the last step."""

    @property
    def terminated(self) -> NDArray[np.bool_]:
        """(num_envs,) ended by a breach."""

    @property
    def truncated(self) -> NDArray[np.bool_]:
        """(num_envs,) ended by the time limit or a numerical fault."""

    @property
    def ended(self) -> NDArray[np.bool_]:
        """(num_envs,) ended in the last step."""

    @property
    def num_ended(self) -> int:
        """How many instances ended in the last step (the True entries of ``ended``)."""

    @property
    def numerical_fault(self) -> NDArray[np.bool_]:
        """(num_envs,) state left physical bounds in the last step."""

    @property
    def start_fault(self) -> NDArray[np.bool_]:
        """(num_envs,) the current episode's first observation is a fault."""

    @property
    def normalized_error(self) -> NDArray[np.float64]:
        """(num_envs, 2) e1 / (delta1 h1(t))."""

    @property
    def breach(self) -> NDArray[np.bool_]:
        """(num_envs, 2) outside the envelope."""

    @property
    def episode(self) -> NDArray[np.uint64]:
        """(num_envs,) episode index since the last seeding."""

    @property
    def seeds(self) -> NDArray[np.uint64]:
        """(num_envs,) current seeds."""

    @property
    def reference_draws(self) -> NDArray[np.float64]:
        """(num_envs, 2) reference frequency (Hz) and phase (rad) of the current episode."""
    def set_disturbance(self, amplitude: ArrayLike, omega: ArrayLike, phase: ArrayLike) -> None:
        """Fixes the carrier-rate disturbance of every (env, axis) ((num_envs, 2) each,
        rad/s, rad/s, rad, within the scenario's ranges) from each instance's next
        episode on, until ``clear_overrides``."""

    def set_reference_timing(self, frequency: ArrayLike, phase: ArrayLike) -> None:
        """Fixes the reference frequency (Hz) and phase (rad) of every instance ((num_envs,)
        each, within the scenario's ranges) from its next episode on."""

    def set_plant_scales(
        self, inv_inertia: ArrayLike, back_emf: ArrayLike, resistance: ArrayLike
    ) -> None:
        """Fixes s_J, s_E, s_R of every (env, axis) ((num_envs, 2) each, within
        [1 - perturbation, 1 + perturbation]) from each instance's next episode on."""

    def clear_overrides(self) -> None:
        """Drops every fixed draw: from each instance's next episode on it draws again."""

    @property
    def inv_inertia(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_J of the current episode."""

    @property
    def back_emf(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_E of the current episode."""

    @property
    def resistance(self) -> NDArray[np.float64]:
        """(num_envs, 2) s_R of the current episode."""

    @property
    def sim(self) -> SimulatorView:
        """Read-only Simulator-like view of the plant."""

@final
class SimulatorView:
    """Read-only view of the simulator inside an EnvBatch (live zero-copy arrays)."""

    @property
    def num_envs(self) -> int:
        """Number of instances."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def num_threads(self) -> int:
        """Worker threads used by step."""

    @property
    def u_max(self) -> float | None:
        """Voltage limit in V."""

    @property
    def rate(self) -> NDArray[np.float64]:
        """Inertial rate x1, rad/s, (num_envs, 2)."""

    @property
    def torque(self) -> NDArray[np.float64]:
        """Motor torque x2, N·m, (num_envs, 2)."""

    @property
    def relative_rate(self) -> NDArray[np.float64]:
        """Relative rate v = x1 + w, rad/s, (num_envs, 2)."""

    @property
    def friction_mode(self) -> NDArray[np.int8]:
        """0 stuck, -1/+1 slipping, (num_envs, 2)."""

    @property
    def angle(self) -> NDArray[np.float64] | None:
        """Coupled gimbal angles [theta, psi], rad, (num_envs, 2) copy; None if decoupled."""

    @property
    def gimbal_inertia(self) -> dict[str, float] | None:
        """Coupled gimbal moments "A_x" ... "E_z", kg·m²; None if decoupled."""

    @property
    def time(self) -> NDArray[np.float64]:
        """Seconds since each instance's last reset, (num_envs,)."""

    def param_scale(self, name: str) -> NDArray[np.float64]:
        """A (num_envs, 2) copy of one set of multipliers."""

    def plant_params(self, axis: int) -> dict[str, float]:
        """The Table 1 parameters of ``axis`` by symbol."""

# Reference policies, rollouts and metrics (crates/gimbal-py/src/policies.rs, metrics.rs).

@final
class PpcPolicy:
    """The paper's PPC on (num_envs, obs_dim) observations; use gimbal_gym.policies.PPC."""

    def __new__(
        cls, num_envs: int, obs_dim: int = 15, params: dict[str, float] | None = None
    ) -> PpcPolicy:
        """Core hand-designed defaults replaced by ``params`` (section 2 names)."""

    @property
    def num_envs(self) -> int:
        """Environments per call."""

    @property
    def obs_dim(self) -> int:
        """Entries per observation."""

    @property
    def params(self) -> dict[str, float]:
        """The parameters by section 2 name."""

    def set_params(self, params: dict[str, float]) -> None:
        """Replace the named parameters (checked first)."""

    def act(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Normalized actions (num_envs, 2) for observations (num_envs, obs_dim)."""

@final
class PidPolicy:
    """The rate-error PID on (num_envs, obs_dim) observations; use gimbal_gym.policies.PID."""

    def __new__(
        cls,
        num_envs: int,
        obs_dim: int = 15,
        dt: float = 1e-3,
        params: dict[str, float] | None = None,
    ) -> PidPolicy:
        """Core defaults replaced by ``params`` (kp, ki, kd, derivative_filter, u_max)."""

    @property
    def num_envs(self) -> int:
        """Environments per call."""

    @property
    def obs_dim(self) -> int:
        """Entries per observation."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def params(self) -> dict[str, float]:
        """The parameters by name."""

    @property
    def integral(self) -> NDArray[np.float64]:
        """Integral term per (env, axis), V, (num_envs, 2)."""

    def set_params(self, params: dict[str, float]) -> None:
        """Replace the named parameters (checked first); clears the state."""

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Clear the state of all environments or where ``mask`` is True."""

    def act(
        self,
        obs: ArrayLike,
        reset_mask: ArrayLike | None = None,
        detect_episode_starts: bool = True,
    ) -> NDArray[np.float64]:
        """One period: normalized actions (num_envs, 2); resets where masked or t == 0."""

@final
class AdrcPolicy:
    """Linear ADRC on (num_envs, obs_dim) observations; use gimbal_gym.policies.ADRC."""

    def __new__(
        cls,
        num_envs: int,
        obs_dim: int = 15,
        dt: float = 1e-3,
        params: dict[str, float] | None = None,
    ) -> AdrcPolicy:
        """Core defaults replaced by ``params`` (omega_o, omega_c, b0, u_max)."""

    @property
    def num_envs(self) -> int:
        """Environments per call."""

    @property
    def obs_dim(self) -> int:
        """Entries per observation."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def params(self) -> dict[str, float]:
        """The parameters by name."""

    def set_params(self, params: dict[str, float]) -> None:
        """Replace the named parameters (checked first); clears the state."""

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Clear the state of all environments or where ``mask`` is True."""

    def act(
        self,
        obs: ArrayLike,
        reset_mask: ArrayLike | None = None,
        detect_episode_starts: bool = True,
    ) -> NDArray[np.float64]:
        """One period: normalized actions (num_envs, 2); resets where masked or t == 0."""

@final
class PidFfPolicy:
    """PID with friction feed-forward on privileged (num_envs, obs_dim) observations; use
    gimbal_gym.policies.PIDFF."""

    def __new__(
        cls,
        num_envs: int,
        obs_dim: int = 17,
        dt: float = 1e-3,
        params: dict[str, float] | None = None,
    ) -> PidFfPolicy:
        """Core defaults replaced by ``params`` (the PID names, friction_smoothing,
        friction_anticipation)."""

    @property
    def num_envs(self) -> int:
        """Environments per call."""

    @property
    def obs_dim(self) -> int:
        """Entries per observation."""

    @property
    def dt(self) -> float:
        """Control period, s."""

    @property
    def params(self) -> dict[str, float]:
        """The parameters by name."""

    def set_params(self, params: dict[str, float]) -> None:
        """Replace the named parameters (checked first); clears the state."""

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Clear the state of all environments or where ``mask`` is True."""

    def act(
        self,
        obs: ArrayLike,
        reset_mask: ArrayLike | None = None,
        detect_episode_starts: bool = True,
    ) -> NDArray[np.float64]:
        """One period: normalized actions (num_envs, 2); resets where masked or t == 0."""

@final
class MlpPolicy:
    """A bank of small MLPs on (N, obs_dim) observations, weights from numpy; use
    gimbal_gym.policies.MLP."""

    def __new__(
        cls,
        weights: Any,
        biases: Any,
        input_mean: ArrayLike | None = None,
        input_scale: ArrayLike | None = None,
    ) -> MlpPolicy:
        """Weights (in, out) or (count, in, out) and biases (out,) or (count, out) per
        layer; tanh hidden layers of at most 64 units, output clipped to [-1, 1]."""

    @property
    def sizes(self) -> list[int]:
        """Layer widths: the observation size, the hidden layers, then 2."""

    @property
    def count(self) -> int:
        """Networks in the bank."""

    @property
    def params_per_network(self) -> int:
        """Weights and biases of one network."""

    def act(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Actions (N, 2) of observations (N, obs_dim); instance i runs network
        i // (N // count)."""

def rollout(
    scenario_text: str,
    overrides: dict[str, Any] | None,
    policy: PpcPolicy | PidPolicy | AdrcPolicy | PidFfPolicy | MlpPolicy,
    num_envs: int,
    seed: int = 0,
    num_threads: int | None = None,
    params: dict[str, ArrayLike] | None = None,
    stop_at_first_end: bool = False,
    fields: list[str] | None = None,
    seeds: ArrayLike | None = None,
) -> dict[str, Any]:
    """One closed-loop episode in Rust; (T, num_envs, 2) signals, each instance's
    episode_return (num_envs,) and scenario facts."""

def run_metrics(
    dt: float,
    reference: ArrayLike,
    rate: ArrayLike,
    voltage: ArrayLike,
    carrier_rate: ArrayLike | None = None,
    *,
    kappa1: float,
    theta1: float,
    h_inf1: float,
    delta1: float,
    amplitude: float,
    step: bool = True,
    final_window: float = 1.0,
    settling_threshold: float = 0.02,
    disturbance_omega: float | None = None,
    isolation_periods: int = 1,
    isolation_signal: str = "rate",
) -> dict[str, Any]:
    """Section 5 metrics of (T,) or (T, *batch) time-major series."""

def step_info(
    response: ArrayLike,
    dt: float,
    final_value: float | None = None,
    settling_threshold: float = 0.02,
) -> dict[str, float]:
    """python-control's step_info on a (T,) response."""

def tracking_errors(error: ArrayLike, dt: float) -> dict[str, float]:
    """IAE, ISE, ITAE, RMSE and max |e| of a (T,) rate error."""

def disturbance_isolation(
    response: ArrayLike, disturbance: ArrayLike, dt: float, omega: float, periods: int = 1
) -> dict[str, float]:
    """Isolation and DIR at ``omega`` over the last ``periods`` whole periods."""

def envelope_breaches(
    error: ArrayLike, dt: float, *, kappa1: float, theta1: float, h_inf1: float, delta1: float
) -> dict[str, float]:
    """Breach count, rate, first time, max normalized error and the late (t >=
    TRANSIENT_SECONDS) breach rate and max normalized error of a (T,) rate error."""

def control_effort(voltage: ArrayLike) -> dict[str, float]:
    """RMS and peak voltage of a (T,) series."""

def steady_state_error(error: ArrayLike, dt: float, window: float, amplitude: float) -> float:
    """Max |error| over the last ``window`` s, % of |amplitude|."""
