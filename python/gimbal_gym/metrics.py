"""Run metrics of docs/design.md section 5, computed in Rust (``gimbal-core``'s ``metrics.rs``).

Every series is sampled every ``dt`` seconds from t = 0 (sample k at k dt). Integrals are
rectangle sums: IAE = sum |e| dt (rad), ISE = sum e^2 dt (rad^2/s), ITAE = sum t |e| dt
(rad·s); RMSE and max |e| in rad/s. Step metrics (overshoot %, settling time s, rise time
s, peak) follow python-control's ``step_info`` exactly (2 % settling band, 10-90 % rise).
The steady-state error is max |e| over the final window (default 1 s) as % of the step.
Disturbance isolation at the disturbance frequency w_d uses a single-frequency DFT over a
whole number of disturbance periods ending at the last sample: DIR = 20 log10(|X(w_d)| /
|W(w_d)|) dB and isolation % = 100 (1 - |X(w_d)| / |W(w_d)|), with X the rate x1 or the
rate error x1 - x_d. Envelope breaches count samples with |e| / (delta1 h1(t)) >= 1 (the
environments' rule and the rollout's ``breach`` signal); the late breach rate and the late
max |e|/bound count only the samples at t >= :data:`TRANSIENT_SECONDS` and are NaN for a
run with no such sample (not measured, never "no breach"). Effort is the RMS and peak
voltage (V). These are the one definition of every figure that ``evaluate``, ``sweep``,
``reproduce`` and its feasibility map print.

:func:`run_metrics` takes time-major arrays, (T,) for one run or (T, *batch) for many (the
(T, N, 2) arrays of a :class:`gimbal_gym.policies.Rollout`), and returns a dict of floats
or of arrays of shape ``batch``, NaN where a value does not exist (unsettled, never
breached, no isolation). :func:`rollout_metrics` does it for a rollout with the
specification of its scenario.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gimbal_gym import _core
from gimbal_gym._core import (
    control_effort,
    disturbance_isolation,
    envelope_breaches,
    steady_state_error,
    step_info,
    tracking_errors,
)
from gimbal_gym.policies import Rollout

__all__ = [
    "METRIC_NAMES",
    "TRANSIENT_SECONDS",
    "control_effort",
    "disturbance_isolation",
    "envelope_breaches",
    "isolation_periods_for",
    "rollout_metrics",
    "run_metrics",
    "steady_state_error",
    "step_info",
    "summarize",
    "tracking_errors",
]

#: Keys of :func:`run_metrics`' result.
METRIC_NAMES = (
    "iae",
    "ise",
    "itae",
    "rmse",
    "max_abs_error",
    "steady_state_error",
    "overshoot",
    "settling_time",
    "rise_time",
    "peak",
    "peak_time",
    "breaches",
    "breach_rate",
    "first_breach_time",
    "max_normalized_error",
    "late_breach_rate",
    "late_max_normalized_error",
    "rms_voltage",
    "peak_voltage",
    "isolation_pct",
    "dir_db",
    "response_amplitude",
    "disturbance_amplitude",
)

#: The transient, s (the core's ``TRANSIENT_SECONDS``): the late breach rate and late
#: max |e|/bound count the samples at t >= this, and :func:`rollout_metrics` keeps it out of
#: the isolation window.
TRANSIENT_SECONDS: float = _core.TRANSIENT_SECONDS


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
    """Every section 5 metric of one run ((T,) arrays) or a batch ((T, *batch) arrays).

    Args:
        dt: sample period, s.
        reference, rate, voltage: x_d (rad/s), x1 (rad/s), applied voltage (V).
        carrier_rate: w (rad/s); needed for isolation.
        kappa1, theta1, h_inf1, delta1: the task's rate envelope.
        amplitude: reference amplitude (the step height), rad/s.
        step: compute step metrics with final value ``amplitude``.
        final_window: steady-state error window, s.
        settling_threshold: settling band (fraction of the final value).
        disturbance_omega: disturbance frequency for isolation (rad/s) or None.
        isolation_periods: whole disturbance periods in the isolation window.
        isolation_signal: "rate" (x1) or "rate_error" (x1 - x_d).

    Returns:
        A dict with the keys of :data:`METRIC_NAMES`.
    """
    return dict(
        _core.run_metrics(
            dt,
            reference,
            rate,
            voltage,
            carrier_rate,
            kappa1=kappa1,
            theta1=theta1,
            h_inf1=h_inf1,
            delta1=delta1,
            amplitude=amplitude,
            step=step,
            final_window=final_window,
            settling_threshold=settling_threshold,
            disturbance_omega=disturbance_omega,
            isolation_periods=isolation_periods,
            isolation_signal=isolation_signal,
        )
    )


def isolation_periods_for(duration: float, omega: float) -> int:
    """Whole periods of ``omega`` (rad/s) that fit in a run of ``duration`` seconds after
    the first :data:`TRANSIENT_SECONDS` (at least 1)."""
    return max(1, math.floor((duration - TRANSIENT_SECONDS) * omega / (2.0 * math.pi)))


def rollout_metrics(run: Rollout, **spec: Any) -> dict[str, NDArray[Any]]:
    """:func:`run_metrics` of every (instance, axis) of ``run``, arrays (num_envs, 2): every
    figure of the ``evaluate``, ``sweep`` and ``reproduce`` tables (the keys of
    :data:`METRIC_NAMES`, ``late_breach_rate`` included).

    The specification is the scenario's: its envelope and reference amplitude, step
    metrics for a step reference, isolation at its disturbance frequency (if fixed) over
    the whole disturbance periods after the first 0.5 s (none, NaN, in a run shorter than
    one period), measured on the rate for a step
    reference and on the rate error x1 - x_d for a sine one (whose frequency, 0.5 Hz = pi
    rad/s in the paper's Fig. 7, is too close to the disturbance's 3 rad/s to separate in
    a 5 s run; the tracking error left at the reference frequency then counts against
    isolation, so it is a lower bound). The steady-state window is the last 1 s (half
    the run if it is shorter than 2 s). Keyword arguments override any of it.
    """
    needed = ("reference", "rate", "voltage")
    missing = [k for k in needed if k not in run.signals]
    if missing:
        raise _core.OutOfRangeError(f"rollout_metrics: the rollout did not record {missing}")
    if run.ended[:-1].any():
        raise _core.OutOfRangeError(
            "rollout_metrics: an instance restarted before the last sample; its samples "
            "are not one episode"
        )
    omega = run.disturbance_omega
    if omega is not None and omega <= 0.0:
        omega = None
    if "carrier_rate" not in run.signals:
        omega = None
    if omega is not None and run.steps * run.dt < 2.0 * math.pi / omega:
        omega = None  # shorter than one disturbance period: isolation is not measured
    defaults: dict[str, Any] = {
        **run.envelope,
        "amplitude": run.reference_amplitude,
        "step": run.reference_kind == "step",
        "final_window": min(1.0, 0.5 * run.steps * run.dt),
        "disturbance_omega": omega,
        "isolation_periods": 1
        if omega is None
        else isolation_periods_for(run.steps * run.dt, omega),
        "isolation_signal": "rate" if run.reference_kind == "step" else "rate_error",
    }
    defaults.update(spec)
    return run_metrics(
        run.dt,
        run.signals["reference"],
        run.signals["rate"],
        run.signals["voltage"],
        run.signals.get("carrier_rate"),
        **defaults,
    )


def summarize(values: NDArray[np.float64], worst: str = "max") -> dict[str, float]:
    """Mean and worst case of a metric over instances, ignoring NaN; a metric that is NaN
    everywhere gives NaN. ``worst`` is "max" (larger is worse) or "min"."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    finite = flat[~np.isnan(flat)]
    if finite.size == 0:
        return {"mean": math.nan, "worst": math.nan, "nan_fraction": 1.0}
    return {
        "mean": float(finite.mean()),
        "worst": float(finite.max() if worst == "max" else finite.min()),
        "nan_fraction": float(1.0 - finite.size / flat.size),
    }
