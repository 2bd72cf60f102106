"""The gain search shared by every reference policy (``benchmarks/tune.py`` and the PPC
feasibility map of ``gimbal-gym reproduce --feasibility`` use it).

The cost of a candidate on one plant is, averaged over the two axes,

    J = ITAE + BREACH_PENALTY * (number of samples outside the envelope)

with ITAE = sum_k t_k |e1_k| dt in rad·s and BREACH_PENALTY = 1 rad·s per breached
sample: a single breached sample costs more than the whole ITAE of a well-tuned loop
(~0.02 rad·s), so the search first minimizes envelope breaches (the task's specification,
docs/design.md section 3) and then the tracking error. A candidate's objective is the mean of J
over the nominal plant of the scenario and ``robust_draws`` perturbed plants (50 %
perturbation as in ``paper-step-dr``, seeds 1000001, 1000002, ..., the same plants for
every candidate and none of them an evaluation instance).

The search is a seeded cross-entropy method with a diagonal Gaussian in log10 coordinates:
generation 0 holds the core's hand-designed gains and ``candidates - 1`` log-uniform draws
in the bounds; every later generation draws ``candidates`` points from the Gaussian fitted
(mean and per-coordinate standard deviation, floored at ``STD_FLOOR`` decades) to the best
``ELITE`` fraction of all candidates evaluated so far, clipped to the bounds. Each
generation is one batched Rust rollout with one instance per candidate on the nominal plant
and one with one instance per (candidate, perturbed plant).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import _core
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import ADRC, PID, PIDFF, PPC, ReferencePolicy, rollout

__all__ = [
    "BREACH_PENALTY",
    "ELITE",
    "PERTURBATION",
    "ROBUST_SEED",
    "SEARCHES",
    "STD_FLOOR",
    "Search",
    "objective",
    "search",
]

#: Cost of one breached sample, rad·s (see the module docs).
BREACH_PENALTY = 1.0
#: Fraction of all candidates so far that the next generation's Gaussian is fitted to.
ELITE = 1.0 / 8.0
#: Smallest standard deviation of the search Gaussian, decades.
STD_FLOOR = 0.03
#: Perturbation of the robustness draws (paper-step-dr's).
PERTURBATION = 0.5
#: Seed of the first robustness draw; draw d (1-based) is seeded ROBUST_SEED + d.
ROBUST_SEED = 1_000_000

_PID_BOUNDS: dict[str, tuple[float, float]] = {
    "kp": (0.1, 100.0),  # V per rad/s
    "ki": (1.0, 1e4),  # V per rad
    "kd": (1e-5, 0.1),  # V·s per rad/s
    "derivative_filter": (1e-4, 0.05),  # s
}


@dataclass(frozen=True)
class Search:
    """What is searched for one policy: its hand-designed start and the bounds (low,
    high, SI units) of the parameters searched; the others keep the start's values."""

    hand_designed: Callable[[], ReferencePolicy]
    bounds: Mapping[str, tuple[float, float]]


def _core_defaults(policy: ReferencePolicy, core: Any) -> ReferencePolicy:
    """``policy`` with every parameter set to the core's default (those of ``core``, a
    freshly built ``gimbal_gym._core`` policy)."""
    policy.set_params(**core.params)
    return policy


#: The search of each reference policy, by its ``--policy`` name. Each starts from the
#: core's hand-designed parameters, not from a previous tuning's file.
SEARCHES: dict[str, Search] = {
    "ppc": Search(
        lambda: _core_defaults(PPC(), _core.PpcPolicy(1)),
        {
            "k1": (1e-3, 10.0),  # N·m of virtual torque per unit of transformed rate error
            "k2": (1e-2, 100.0),  # V per unit of transformed torque error
            "kappa2": (0.5, 200.0),  # 1/s
            "theta2": (0.01, 3.0),
            "h_inf2": (1e-3, 10.0),  # N·m
            "delta2": (0.1, 10.0),
        },
    ),
    "pid": Search(lambda: _core_defaults(PID(), _core.PidPolicy(1)), _PID_BOUNDS),
    "adrc": Search(
        lambda: _core_defaults(ADRC(), _core.AdrcPolicy(1)),
        {
            "omega_o": (20.0, 2e4),  # rad/s
            "omega_c": (5.0, 3000.0),  # rad/s
            "b0": (3e3, 3e5),  # rad/s³ per V (nominal b ≈ 3.15e4)
        },
    ),
    "pid-ff": Search(
        lambda: _core_defaults(PIDFF(), _core.PidFfPolicy(1, 17)),
        {
            **_PID_BOUNDS,
            "friction_smoothing": (1e-3, 0.5),  # rad/s
            "friction_anticipation": (1e-4, 0.02),  # s
        },
    ),
}


def objective(
    design: ReferencePolicy,
    params: Mapping[str, NDArray[np.float64]],
    *,
    scenario: str,
    robust_draws: int,
    seed: int,
    overrides: Mapping[str, Any],
    num_threads: int | None,
    shared_nominal: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(J, ITAE, breaches) per candidate, each averaged over both axes and all plants.

    ``shared_nominal``: the nominal plant of every candidate is one instance seeded
    ``ROBUST_SEED`` at perturbation 0, for a task whose draws (reference and disturbance
    timing) would otherwise differ between candidates seeded ``seed + i``."""
    fields = ("reference", "rate", "voltage", "breach")
    candidates = len(next(iter(params.values())))
    nominal_seeds: dict[str, Any] = {}
    if shared_nominal:
        nominal_seeds = {
            "seeds": np.full(candidates, ROBUST_SEED, np.uint64),
            "perturbation": 0.0,
        }
    nominal = rollout(
        design,
        scenario,
        num_envs=candidates,
        seed=seed,
        num_threads=num_threads,
        params=params,
        fields=fields,
        **{**overrides, **nominal_seeds},
    )
    m = rollout_metrics(nominal, disturbance_omega=None)
    itae = [m["itae"].mean(axis=1)]
    breaches = [m["breaches"].mean(axis=1)]
    if robust_draws > 0:
        # Instance c * robust_draws + d: candidate c on plant d.
        tiled = {k: np.repeat(v, robust_draws) for k, v in params.items()}
        seeds = np.tile(ROBUST_SEED + 1 + np.arange(robust_draws), candidates)
        run = rollout(
            design,
            scenario,
            num_envs=candidates * robust_draws,
            seed=seed,
            num_threads=num_threads,
            params=tiled,
            fields=fields,
            seeds=seeds,
            **{**overrides, "perturbation": PERTURBATION},
        )
        m = rollout_metrics(run, disturbance_omega=None)
        itae.append(m["itae"].mean(axis=1).reshape(candidates, robust_draws).T)
        breaches.append(m["breaches"].mean(axis=1).reshape(candidates, robust_draws).T)
    itae_mean = np.vstack(itae).mean(axis=0)
    breaches_mean = np.vstack(breaches).mean(axis=0)
    return itae_mean + BREACH_PENALTY * breaches_mean, itae_mean, breaches_mean


def search(
    spec: Search,
    *,
    scenario: str,
    candidates: int,
    generations: int,
    robust_draws: int,
    seed: int,
    overrides: Mapping[str, Any] | None = None,
    num_threads: int | None = None,
    progress: Callable[[str], None] | None = None,
    shared_nominal: bool = False,
) -> dict[str, Any]:
    """The cross-entropy search of the module docs; returns the best candidate's
    ``params`` (the searched ones), its ``objective``, ``itae`` and ``breaches``, the same
    three for the hand-designed start (``design_...``) and the number of ``evaluations``."""
    rng = np.random.default_rng(seed)
    names = list(spec.bounds)
    lo = np.log10([spec.bounds[n][0] for n in names])
    hi = np.log10([spec.bounds[n][1] for n in names])
    design = spec.hand_designed()
    start = np.log10([design.params[n] for n in names])
    if np.any(start < lo) or np.any(start > hi):
        raise ValueError(f"the hand-designed gains {design.params} are outside {spec.bounds}")
    history_x: list[NDArray[np.float64]] = []
    history_j: list[NDArray[np.float64]] = []
    history_parts: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    for g in range(generations):
        if g == 0:
            x = rng.uniform(lo, hi, size=(candidates, len(names)))
            x[0] = start
        else:
            all_x = np.concatenate(history_x)
            all_j = np.concatenate(history_j)
            elite = all_x[np.argsort(all_j, kind="stable")[: max(2, int(ELITE * all_x.shape[0]))]]
            mean = elite.mean(axis=0)
            std = np.maximum(elite.std(axis=0), STD_FLOOR)
            x = np.clip(rng.normal(mean, std, size=(candidates, len(names))), lo, hi)
        params = {n: 10.0 ** x[:, i] for i, n in enumerate(names)}
        j, itae, breaches = objective(
            design,
            params,
            scenario=scenario,
            robust_draws=robust_draws,
            seed=seed,
            overrides=overrides or {},
            num_threads=num_threads,
            shared_nominal=shared_nominal,
        )
        history_x.append(x)
        history_j.append(j)
        history_parts.append((itae, breaches))
        if progress is not None:
            progress(
                f"  generation {g + 1}/{generations}: best J so far "
                f"{np.concatenate(history_j).min():.5g} rad·s"
            )
    all_x = np.concatenate(history_x)
    all_j = np.concatenate(history_j)
    itae_all = np.concatenate([p[0] for p in history_parts])
    breaches_all = np.concatenate([p[1] for p in history_parts])
    best = int(np.argmin(all_j))
    return {
        "params": {n: float(10.0 ** all_x[best, i]) for i, n in enumerate(names)},
        "objective": float(all_j[best]),
        "itae": float(itae_all[best]),
        "breaches": float(breaches_all[best]),
        "design_objective": float(history_j[0][0]),
        "design_itae": float(history_parts[0][0][0]),
        "design_breaches": float(history_parts[0][1][0]),
        "evaluations": int(all_j.size),
    }
