"""Summary statistics of per-instance metrics for ``gimbal-gym evaluate`` and ``sweep``.

A metric of a run is one value per (instance, axis), as
:func:`gimbal_gym.metrics.rollout_metrics` computes it (the one definition, in the core).
The two axes of an instance are independent plant draws facing the same reference and
disturbance, exactly like two instances, so the samples of a summary are the N x 2
(instance, axis) values. :func:`describe` gives their count, mean, standard deviation,
worst case and a 95 % confidence interval of the mean (normal approximation: mean +- 1.96
s / sqrt(n)), ignoring NaN (a value that does not exist: never settled, never breached, no
isolation window, no sample after the transient), whose share it reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.metrics import TRANSIENT_SECONDS, rollout_metrics
from gimbal_gym.policies import Rollout

__all__ = ["METRICS", "TRANSIENT_SECONDS", "Metric", "describe", "instance_metrics"]
#: z quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Metric:
    """One row of the tables: key, heading, unit, number format, which way is worse
    ("max": larger is worse, "min": smaller is worse), what a NaN means where it means
    something, whether that is good (never breached) or bad (never settled), and whether
    it exists only for a step reference."""

    key: str
    heading: str
    unit: str
    spec: str
    worst: str
    nan_means: str = ""
    nan_is_good: bool = False
    step_only: bool = False


#: The metrics of the tables, in order (docs/design.md section 5).
METRICS: tuple[Metric, ...] = (
    Metric("iae", "IAE", "rad", ".4g", "max"),
    Metric("ise", "ISE", "rad²/s", ".4g", "max"),
    Metric("itae", "ITAE", "rad·s", ".4g", "max"),
    Metric("rmse", "RMSE", "rad/s", ".4g", "max"),
    Metric("max_abs_error", "max abs(e)", "rad/s", ".4g", "max"),
    Metric("overshoot", "overshoot", "%", ".4g", "max", step_only=True),
    Metric(
        "settling_time", "settling time (2 %)", "s", ".4g", "max", "never settle", step_only=True
    ),
    Metric("steady_state_error", "steady-state error", "% of amplitude", ".4g", "max"),
    Metric("isolation_pct", "isolation", "%", ".4g", "min"),
    Metric("dir_db", "DIR", "dB", ".4g", "max"),
    Metric("breach_rate", "breach rate", "fraction of samples", ".3g", "max"),
    Metric(
        "late_breach_rate",
        f"breach rate after {TRANSIENT_SECONDS:g} s",
        "fraction of samples",
        ".3g",
        "max",
    ),
    Metric("first_breach_time", "first breach", "s", ".4g", "min", "never breach", True),
    Metric("max_normalized_error", "max abs(e)/bound", "-", ".4g", "max"),
    Metric("rms_voltage", "RMS voltage", "V", ".4g", "max"),
    Metric("peak_voltage", "peak voltage", "V", ".4g", "max"),
)


def instance_metrics(run: Rollout) -> dict[str, NDArray[np.float64]]:
    """Every metric of :data:`METRICS` per (instance, axis) of ``run``, (N, 2) arrays.

    The scenario's specification applies (see :func:`rollout_metrics`, which gives every
    one of them).
    """
    m = rollout_metrics(run)
    return {metric.key: np.asarray(m[metric.key], dtype=np.float64) for metric in METRICS}


def describe(values: Any, worst: str = "max") -> dict[str, float]:
    """Count, mean, std (ddof 1), worst, 95 % CI of the mean and NaN share of ``values``.

    Returns a dict with ``n``, ``mean``, ``std``, ``worst``, ``ci95_low``, ``ci95_high``,
    ``nan_fraction``; NaN entries where there is no finite value (and std/CI NaN for n = 1).
    """
    flat = np.asarray(values, dtype=np.float64).ravel()
    finite = flat[np.isfinite(flat)]
    n = int(finite.size)
    nan_fraction = 1.0 - n / flat.size if flat.size else math.nan
    if n == 0:
        return {
            "n": 0,
            "mean": math.nan,
            "std": math.nan,
            "worst": math.nan,
            "ci95_low": math.nan,
            "ci95_high": math.nan,
            "nan_fraction": nan_fraction,
        }
    mean = float(finite.mean())
    std = float(finite.std(ddof=1)) if n > 1 else math.nan
    half = Z95 * std / math.sqrt(n) if n > 1 else math.nan
    return {
        "n": n,
        "mean": mean,
        "std": std,
        "worst": float(finite.max() if worst == "max" else finite.min()),
        "ci95_low": mean - half,
        "ci95_high": mean + half,
        "nan_fraction": nan_fraction,
    }
