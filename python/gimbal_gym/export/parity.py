"""Parity of an export with its original, in the simulator.

* Open loop (:func:`record`, :func:`open_loop`): the original runs in closed loop on some
  instances while every observation and the normalized voltage it applied are recorded;
  the export is then fed the same observations in the same order and its outputs compared.
* Closed loop (:func:`original_run`, :func:`exported_run`, :func:`compare`): the original
  and the export each run on the same instances (same seeds), the original as ``gimbal-gym
  evaluate`` runs it (a classical law in Rust, an agent from Python on the task it was
  trained on), the export through :func:`gimbal_gym.agents.python_rollout` on the plain
  task; the figures of the evaluate table are compared.
* Calibration (:func:`calibrate`): the full scale of each stored quantity of the q15/int8
  exports, the power of two at or above its largest magnitude on a closed-loop run of the
  double export on calibration instances (seeds from :data:`CALIBRATION_SEED`, apart from
  the evaluation seeds).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.agents import SIGNALS, python_rollout
from gimbal_gym.export.c import generate_c, input_indices, state_fields
from gimbal_gym.export.compiled import CompiledController, compile_c
from gimbal_gym.export.controllers import PREVIOUS_ACTION, TIME, Classical, Controller, Mlp
from gimbal_gym.policies import Rollout, rollout

__all__ = [
    "CALIBRATION_SEED",
    "Recording",
    "calibrate",
    "compare",
    "exported_run",
    "open_loop",
    "original_run",
    "record",
]

#: First seed of the calibration instances (2^41: apart from evaluation's 0.. and the
#: benchmark's held-out 2^40..).
CALIBRATION_SEED = 2**41


@dataclass(frozen=True)
class Recording:
    """Observations (T, N, obs_dim) float32 and the voltages (T, N, 2) that the original
    applied after each (V, u_max times the normalized voltage)."""

    obs: NDArray[np.float32]
    voltage: NDArray[np.float64]
    u_max: float

    def difference(self, actions: NDArray[np.float64]) -> float:
        """The largest difference of normalized ``actions`` (T, N, 2) from the original's,
        compared in volts (u_max a against the applied voltage) and given in units of u_max."""
        return float(np.abs(actions * self.u_max - self.voltage).max() / self.u_max)


def _overrides(ctrl: Controller) -> dict[str, Any]:
    return dict(ctrl.train_overrides if isinstance(ctrl, Mlp) else ctrl.overrides)


def record(
    ctrl: Controller, scenario: str | os.PathLike[str], seeds: NDArray[Any], **overrides: Any
) -> Recording:
    """A closed-loop run of the original on ``seeds``, recording what it saw and applied."""
    n = len(seeds)
    obs: list[NDArray[np.float32]] = []
    if isinstance(ctrl, Classical):
        policy: Any = ctrl.original()

        def act(o: NDArray[np.float32]) -> Any:
            obs.append(np.array(o, dtype=np.float32))
            return policy(o)
    else:
        agent = ctrl.agent

        def act(o: NDArray[np.float32]) -> Any:
            obs.append(np.array(o, dtype=np.float32))
            return agent(o)

    run = python_rollout(act, scenario, seeds=seeds, **{**_overrides(ctrl), **overrides})
    return Recording(np.stack(obs).reshape(-1, n, obs[0].shape[1]), run.voltage, run.u_max)


def open_loop(
    ctrl: Controller,
    rec: Recording,
    precision: str = "f64",
    scales: Mapping[str, float] | None = None,
) -> NDArray[np.float64]:
    """The outputs of the C export of ``ctrl`` at ``precision`` on the recorded
    observations, (T, N, 2). An agent's export reads its previous command from the
    recorded observation here (the residual task shows it there), so that every call sees
    exactly the original's inputs."""
    code = generate_c(ctrl, "gg_open_loop", precision, 0, scales, command_from_obs=True)
    return replay(compile_c(code).policy(rec.obs.shape[1]), rec)


def replay(policy: Callable[[NDArray[np.float32]], Any], rec: Recording) -> NDArray[np.float64]:
    """``policy``'s outputs on the recorded observations, in order, (T, N, 2)."""
    return np.stack([np.asarray(policy(rec.obs[k]), dtype=np.float64) for k in range(len(rec.obs))])


def original_run(
    ctrl: Controller,
    scenario: str | os.PathLike[str],
    seeds: NDArray[Any],
    num_threads: int | None = None,
    **overrides: Any,
) -> Rollout:
    """The original on ``seeds`` as ``gimbal-gym evaluate`` runs it."""
    merged = {**_overrides(ctrl), **overrides}
    if isinstance(ctrl, Classical):
        return rollout(
            ctrl.original(),
            scenario,
            num_envs=len(seeds),
            seeds=seeds,
            num_threads=num_threads,
            fields=SIGNALS,
            **merged,
        )
    return python_rollout(
        ctrl.agent, scenario, seeds=seeds, num_threads=num_threads, label=ctrl.label, **merged
    )


def exported_run(
    ctrl: Controller,
    policy: Callable[[NDArray[np.float32]], Any],
    scenario: str | os.PathLike[str],
    seeds: NDArray[Any],
    num_threads: int | None = None,
    **overrides: Any,
) -> Rollout:
    """An export's batched ``policy`` (a :class:`CompiledPolicy` or an ONNX policy for
    ``len(seeds)`` instances) on ``seeds``, on the plain task (an agent's residual PID is in
    the export)."""
    merged = {**(ctrl.overrides if isinstance(ctrl, Classical) else {}), **overrides}
    return python_rollout(
        policy, scenario, seeds=seeds, num_threads=num_threads, label=ctrl.label, **merged
    )


def relative_difference(a: float, b: float) -> float:
    """|a - b| / max(|a|, |b|), 0 where both are equal (NaN alike, or 0)."""
    if (math.isnan(a) and math.isnan(b)) or a == b:
        return 0.0
    if math.isnan(a) or math.isnan(b):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b))


def compare(original: Mapping[str, float], exported: Mapping[str, float]) -> tuple[float, str]:
    """The largest relative difference between two tables of figures and its key ("" where
    every figure is equal)."""
    worst, key = 0.0, ""
    for k, a in original.items():
        d = relative_difference(float(a), float(exported[k]))
        if d > worst:
            worst, key = d, k
    return worst, key


def _pow2(x: float) -> float:
    """The power of two at or above |x| (1 for 0)."""
    return 2.0 ** math.ceil(math.log2(x)) if x > 0 and math.isfinite(x) else 1.0


def calibrate(
    ctrl: Controller,
    scenario: str | os.PathLike[str],
    num_envs: int = 16,
    **overrides: Any,
) -> dict[str, float]:
    """The full scale of every stored quantity of the q15/int8 exports of ``ctrl``: inputs
    ``obs<i>``, state fields, MLP weights ``weight<k>`` and activations ``act<k>``."""
    lib = compile_c(generate_c(ctrl, "gg_calibration", "f64"))
    seeds = np.arange(CALIBRATION_SEED, CALIBRATION_SEED + num_envs, dtype=np.uint64)
    policy = lib.policy(num_envs)
    obs: list[NDArray[np.float32]] = []
    states: list[NDArray[np.float64]] = []

    def act(o: NDArray[np.float32]) -> Any:
        obs.append(np.array(o, dtype=np.float32))
        states.append(policy.state_values())
        return policy(o)

    merged = {**(ctrl.overrides if isinstance(ctrl, Classical) else {}), **overrides}
    python_rollout(act, scenario, seeds=seeds, **merged)
    o = np.concatenate(obs)
    st = np.concatenate(states)
    scales: dict[str, float] = {}
    for i in input_indices(ctrl):
        scales[f"obs{i}"] = _pow2(float(np.abs(o[:, i]).max()))
    fields = state_fields(ctrl)
    for k, f in enumerate(fields):
        scales[f] = _pow2(float(np.abs(st[:, 2 * k : 2 * k + 2]).max()))
    if isinstance(ctrl, Mlp):
        x = o.astype(np.float64)
        start = x[:, TIME] == 0.0
        for a, idx in enumerate(PREVIOUS_ACTION):
            prev = np.where(start, 0.0, st[:, a]).astype(np.float32)
            x[:, idx] = prev
        if ctrl.obs_mean is not None and ctrl.obs_std is not None:
            x = np.clip((x - ctrl.obs_mean) / ctrl.obs_std, -ctrl.clip_obs, ctrl.clip_obs)
        h = x.astype(np.float32)
        for k, (w, b) in enumerate(ctrl.layers):
            scales[f"act{k}"] = _pow2(float(np.abs(h).max()))
            scales[f"weight{k}"] = _pow2(float(np.abs(w).max()))
            h = h @ w.T + b
            if k < len(ctrl.layers) - 1:
                h = np.tanh(h) if ctrl.activation == "tanh" else np.maximum(h, 0.0)
    return scales


def scales_note(scales: Mapping[str, float]) -> str:
    """The full scales as a comment block for the generated header."""
    if not scales:
        return ""
    items = ", ".join(f"{k} {v:g}" for k, v in sorted(scales.items()))
    return "   Full scales (a stored value v is round(v / fs * QMAX), saturated): " + items


def export(
    ctrl: Controller,
    name: str,
    precision: str,
    delay: int,
    scenario: str | os.PathLike[str],
    scales: Mapping[str, float] | None = None,
) -> CompiledController:
    """Generates (calibrating q15/int8 on ``scenario`` unless ``scales`` are given) and
    compiles the export."""
    if precision in ("q15", "int8") and scales is None:
        scales = calibrate(ctrl, scenario)
    code = generate_c(ctrl, name, precision, delay, scales, note=scales_note(scales or {}))
    return compile_c(code)


#: Summarizes a rollout into named figures (the CLI passes the evaluate table's).
Summarize = Callable[[Rollout], Mapping[str, float]]
#: Makes a batched policy for a number of instances.
PolicyFactory = Callable[[int], Callable[[NDArray[np.float32]], Any]]


@dataclass(frozen=True)
class Report:
    """Open- and closed-loop parity of an export with its original."""

    open_loop_observations: int
    open_loop_max_abs: float
    closed_loop_instances: int
    closed_loop_max_relative: float
    closed_loop_worst_figure: str
    original: dict[str, float]
    exported: dict[str, float]


def check(
    ctrl: Controller,
    exported: PolicyFactory,
    replayed: PolicyFactory,
    scenario: str | os.PathLike[str],
    summarize: Summarize,
    *,
    num_envs: int = 1000,
    open_loop_envs: int = 20,
    seed: int = 0,
    **overrides: Any,
) -> Report:
    """Open loop: ``replayed(n)`` (the export reading its inputs from the recording) on
    the observations of the original on ``open_loop_envs`` instances; closed loop:
    ``exported(n)`` and the original on ``num_envs`` instances seeded ``seed + i``, each
    summarized by ``summarize``."""
    rec = record(ctrl, scenario, np.arange(open_loop_envs, dtype=np.uint64) + seed, **overrides)
    diff = rec.difference(replay(replayed(open_loop_envs), rec))
    seeds = np.arange(seed, seed + num_envs, dtype=np.uint64)
    a = dict(summarize(original_run(ctrl, scenario, seeds, **overrides)))
    b = dict(summarize(exported_run(ctrl, exported(num_envs), scenario, seeds, **overrides)))
    worst, key = compare(a, b)
    return Report(int(rec.obs.shape[0] * rec.obs.shape[1]), diff, num_envs, worst, key, a, b)
