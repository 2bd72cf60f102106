"""The export's parity experiment: the tolerances an export is held to and the figures of
the closed-loop comparison (``gimbal-gym export --check``, docs/export.md)."""

from __future__ import annotations

import math

from gimbal_gym.experiments.stats import METRICS, describe, instance_metrics
from gimbal_gym.export.controllers import Controller, Mlp
from gimbal_gym.policies import Rollout

__all__ = [
    "CLOSED_LOOP_TOLERANCE",
    "OPEN_LOOP_TOLERANCE",
    "evaluate_figures",
    "open_loop_tolerance",
]

#: Relative tolerance of the closed-loop figures (the evaluate table's).
CLOSED_LOOP_TOLERANCE = 1e-4
#: Open-loop tolerance, in units of u_max: a double export to 1e-12 (the classical ones give
#: the Rust bits), float arithmetic to 1e-4 (float32 rounding, amplified by the cancellations
#: of ADRC's observer to 1e-5 and by PPC's barrier transforms near the envelope to 2e-5).
OPEN_LOOP_TOLERANCE = {"f64": 1e-12, "f32": 1e-4, "onnx": 1e-4}


def open_loop_tolerance(ctrl: Controller, key: str) -> float:
    """The open-loop tolerance of an export (``key`` its precision or "onnx"): an agent's
    original computes in float32 (torch), so its double export is held to float's."""
    if key not in OPEN_LOOP_TOLERANCE:
        return math.inf
    return OPEN_LOOP_TOLERANCE["f32" if isinstance(ctrl, Mlp) else key]


def evaluate_figures(run: Rollout) -> dict[str, float]:
    """Every figure of the evaluate table: per metric its mean, std, worst, 95 % CI and
    NaN share over (instance, axis)."""
    values = instance_metrics(run)
    figures = {}
    for metric in METRICS:
        for k, v in describe(values[metric.key], metric.worst).items():
            if k != "n":
                figures[f"{metric.key}.{k}"] = float(v)
    return figures
