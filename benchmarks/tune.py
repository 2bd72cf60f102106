"""Choose the default gains of PPC and PID with the same search and the same budget.

    python benchmarks/tune.py [--candidates 128] [--generations 12] [--robust-draws 8]
                              [--seed 0] [--check-envs 1000]
                              [--out python/gimbal_gym/default_gains.toml]

What it optimizes: the ``paper-step`` task (unit rate step on both axes, carrier
disturbance sin(3t - 0.5) rad/s, u_max = 10 V, 5 s at the paper's 1 ms period). The cost
of a candidate on one plant is, averaged over the two axes,

    J = ITAE + BREACH_PENALTY * (number of samples outside the envelope)

with ITAE = sum_k t_k |e1_k| dt in rad·s (``gimbal_gym.metrics``) and BREACH_PENALTY = 1
rad·s per breached 1 ms sample: a single breached millisecond costs more than the whole
ITAE of a well-tuned loop (~0.02 rad·s), so the search first minimizes envelope breaches
(the task's specification, docs/design.md section 3) and then the tracking error. A
candidate's objective is the mean of J over the nominal plant and ``--robust-draws``
perturbed plants (50 % perturbation as in ``paper-step-dr``, seeds 1000001, 1000002, ...,
the same plants for every candidate, none of them among the check's instances). With
``--robust-draws 0`` the search uses the nominal plant alone; with ``--candidates 256`` it
then picked a PID (kp = 5.96, ki = 2313, kd = 0.0335, filter 0.48 ms) that breached the
envelope on 12 % of the samples of ``paper-step-dr`` (85 % on its worst instance) where
the hand-designed one breaches 0.5 %: an overfit to the nominal plant, hence the default
of 8 perturbed draws.

What it searches: PPC's k1, k2 and torque envelope (kappa2, theta2, h_inf2, delta2) (its
rate envelope is the scenario's), PID's kp, ki, kd and derivative filter, each within the
bounds below, in log10 coordinates. The search is a seeded cross-entropy method with a
diagonal Gaussian: generation 0 holds the core's hand-designed gains (``PpcParams::default``
/ ``PidParams::default``) and ``candidates - 1`` log-uniform draws in the bounds; every
later generation draws ``candidates`` points from the Gaussian fitted (mean and per
coordinate standard deviation, floored at ``STD_FLOOR`` decades) to the best ``ELITE``
fraction of all candidates evaluated so far, clipped to the bounds. Both policies get the
same generations, candidates per generation and seed, so the same number of evaluations
(``candidates * generations``) of the same objective. Each generation is one batched Rust
rollout with one instance per candidate (``gimbal_gym.policies.rollout(params=...)``).

Each generation evaluates ``candidates * (1 + robust_draws)`` instances in two rollouts.
The winners are then checked on ``paper-step-dr`` (50 % perturbation of 1/J_L, C_m C_e /
L_a and R_a / L_a, redrawn per instance) over ``--check-envs`` instances seeded 0, 1, ...
(held out from the search), and the gains,
the search settings and both results are written to ``--out``, which
``gimbal_gym.policies`` loads as the defaults of PPC() and PID(). On two cores the default
budget runs in about three minutes.
"""

from __future__ import annotations

import argparse
import datetime
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import _core
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import DEFAULT_GAINS_PATH, PID, PPC, rollout

#: Cost of one breached sample, rad·s (see the module docs).
BREACH_PENALTY = 1.0
#: Fraction of all candidates so far that the next generation's Gaussian is fitted to.
ELITE = 1.0 / 8.0
#: Smallest standard deviation of the search Gaussian, decades.
STD_FLOOR = 0.03

#: Search bounds (low, high) per parameter, SI units.
PPC_BOUNDS: dict[str, tuple[float, float]] = {
    "k1": (1e-3, 10.0),  # N·m of virtual torque per unit of transformed rate error
    "k2": (1e-2, 100.0),  # V per unit of transformed torque error
    "kappa2": (0.5, 200.0),  # 1/s
    "theta2": (0.01, 3.0),
    "h_inf2": (1e-3, 10.0),  # N·m
    "delta2": (0.1, 10.0),
}
PID_BOUNDS: dict[str, tuple[float, float]] = {
    "kp": (0.1, 100.0),  # V per rad/s
    "ki": (1.0, 1e4),  # V per rad
    "kd": (1e-5, 0.1),  # V·s per rad/s
    "derivative_filter": (1e-4, 0.05),  # s
}

SCENARIO = "paper-step"
CHECK_SCENARIO = "paper-step-dr"
#: Perturbation of the robustness draws (paper-step-dr's).
PERTURBATION = 0.5
#: Seed of the first robustness draw; draw d (1-based) is seeded ROBUST_SEED + d.
ROBUST_SEED = 1_000_000


def objective(
    design: PPC | PID,
    params: dict[str, NDArray[np.float64]],
    robust_draws: int,
    seed: int,
    overrides: dict[str, Any],
    num_threads: int | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(J, ITAE, breaches) per candidate, each averaged over both axes and all plants."""
    fields = ("reference", "rate", "voltage", "breach")
    candidates = len(next(iter(params.values())))
    nominal = rollout(
        design,
        SCENARIO,
        num_envs=candidates,
        seed=seed,
        num_threads=num_threads,
        params=params,
        fields=fields,
        **overrides,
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
            SCENARIO,
            num_envs=candidates * robust_draws,
            seed=seed,
            num_threads=num_threads,
            params=tiled,
            fields=fields,
            seeds=seeds,
            perturbation=PERTURBATION,
            **overrides,
        )
        m = rollout_metrics(run, disturbance_omega=None)
        itae.append(m["itae"].mean(axis=1).reshape(candidates, robust_draws).T)
        breaches.append(m["breaches"].mean(axis=1).reshape(candidates, robust_draws).T)
    itae_mean = np.vstack(itae).mean(axis=0)
    breaches_mean = np.vstack(breaches).mean(axis=0)
    return itae_mean + BREACH_PENALTY * breaches_mean, itae_mean, breaches_mean


def search(
    make: Callable[[], PPC | PID],
    bounds: dict[str, tuple[float, float]],
    *,
    candidates: int,
    generations: int,
    robust_draws: int,
    seed: int,
    seconds: float | None,
    num_threads: int | None,
    progress: Callable[[str], None],
) -> dict[str, Any]:
    """The cross-entropy search of the module docs; returns the best candidate."""
    rng = np.random.default_rng(seed)
    names = list(bounds)
    lo = np.log10([bounds[n][0] for n in names])
    hi = np.log10([bounds[n][1] for n in names])
    design = make()
    start = np.log10([design.params[n] for n in names])
    if np.any(start < lo) or np.any(start > hi):
        raise ValueError(f"the hand-designed gains {design.params} are outside {bounds}")
    overrides: dict[str, Any] = {} if seconds is None else {"episode_seconds": seconds}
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
        j, itae, breaches = objective(design, params, robust_draws, seed, overrides, num_threads)
        history_x.append(x)
        history_j.append(j)
        history_parts.append((itae, breaches))
        best = int(np.argmin(np.concatenate(history_j)))
        progress(
            f"  generation {g + 1}/{generations}: best J so far "
            f"{np.concatenate(history_j)[best]:.5g} rad·s"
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


def check(
    policy: PPC | PID, num_envs: int, seed: int, seconds: float | None, num_threads: int | None
) -> dict[str, float]:
    """Mean and worst ITAE, breach rate and steady-state error on the randomized task."""
    overrides: dict[str, Any] = {} if seconds is None else {"episode_seconds": seconds}
    run = rollout(
        policy,
        CHECK_SCENARIO,
        num_envs=num_envs,
        seed=seed,
        num_threads=num_threads,
        fields=("reference", "rate", "voltage", "carrier_rate"),
        **overrides,
    )
    m = rollout_metrics(run, disturbance_omega=None)
    return {
        "itae_mean": float(m["itae"].mean()),
        "itae_worst": float(m["itae"].max()),
        "breach_rate_mean": float(m["breach_rate"].mean()),
        "breach_rate_worst": float(m["breach_rate"].max()),
        "steady_state_error_mean": float(m["steady_state_error"].mean()),
        "steady_state_error_worst": float(m["steady_state_error"].max()),
    }


def toml_table(name: str, values: dict[str, Any]) -> str:
    """A flat TOML table of numbers and strings."""
    lines = [f"[{name}]"]
    for k, v in values.items():
        if isinstance(v, str):
            lines.append(f'{k} = "{v}"')
        elif isinstance(v, bool):
            lines.append(f"{k} = {str(v).lower()}")
        elif isinstance(v, int):
            lines.append(f"{k} = {v}")
        else:
            lines.append(f"{k} = {float(v)!r}" if math.isfinite(v) else f"{k} = nan")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--candidates", type=int, default=128, help="per generation")
    parser.add_argument("--generations", type=int, default=12)
    parser.add_argument(
        "--robust-draws", type=int, default=8, help="perturbed plants besides the nominal"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check-envs", type=int, default=1000)
    parser.add_argument(
        "--seconds", type=float, default=None, help="episode length override (tests)"
    )
    parser.add_argument("--num-threads", type=int, default=None)
    parser.add_argument("--out", type=Path, default=DEFAULT_GAINS_PATH)
    args = parser.parse_args(argv)
    if args.candidates < 2 or args.generations < 1 or args.check_envs < 1:
        parser.error("need --candidates >= 2, --generations >= 1, --check-envs >= 1")
    if args.robust_draws < 0:
        parser.error("need --robust-draws >= 0")

    def say(line: str) -> None:
        print(line, flush=True)

    started = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    checks: dict[str, dict[str, float]] = {}
    policies: dict[str, tuple[Callable[[], PPC | PID], dict[str, tuple[float, float]]]] = {
        # Start from the core's hand-designed gains, not from a previous tuning's file.
        "ppc": (lambda: PPC(**_core.PpcPolicy(1).params), PPC_BOUNDS),
        "pid": (lambda: PID(**_core.PidPolicy(1).params), PID_BOUNDS),
    }
    for name, (make, bounds) in policies.items():
        say(f"{name.upper()}: {args.generations} generations x {args.candidates} candidates")
        results[name] = search(
            make,
            bounds,
            candidates=args.candidates,
            generations=args.generations,
            robust_draws=args.robust_draws,
            seed=args.seed,
            seconds=args.seconds,
            num_threads=args.num_threads,
            progress=say,
        )
        tuned = make()
        tuned.set_params(**results[name]["params"])
        checks[name] = check(tuned, args.check_envs, args.seed, args.seconds, args.num_threads)
        design = check(make(), args.check_envs, args.seed, args.seconds, args.num_threads)
        checks[name].update({f"design_{k}": v for k, v in design.items()})
    elapsed = time.perf_counter() - started

    header = (
        "# Default gains of gimbal_gym.policies.PPC and PID, written by benchmarks/tune.py\n"
        "# (do not edit by hand: rerun it). Only the [ppc] and [pid] tables are read; the\n"
        "# rest records how they were chosen. PPC's rate envelope and u_max keep the core\n"
        "# defaults (the paper scenarios' envelope, 10 V).\n"
        f"# Command: python benchmarks/tune.py {' '.join(sys.argv[1:] if argv is None else argv)}\n"
        f"# Written {datetime.date.today().isoformat()}, in {elapsed:.0f} s.\n\n"
    )
    search_table = {
        "method": "cross-entropy search, diagonal Gaussian in log10 coordinates, seeded",
        "scenario": SCENARIO,
        "objective": "mean over axes and plants of ITAE [rad s] + 1 rad s per breached sample",
        "plants": "nominal + robust_draws perturbed (perturbation 0.5, seeds 1000001...)",
        "robust_draws": args.robust_draws,
        "seed": args.seed,
        "candidates_per_generation": args.candidates,
        "generations": args.generations,
        "evaluations_per_policy": args.candidates * args.generations,
        "episode_seconds": 5.0 if args.seconds is None else args.seconds,
        "check_scenario": CHECK_SCENARIO,
        "check_instances": args.check_envs,
    }
    text = header + toml_table("search", search_table)
    for name in ("ppc", "pid"):
        text += "\n" + toml_table(name, results[name]["params"])
    for name in ("ppc", "pid"):
        summary = {k: v for k, v in results[name].items() if k != "params"}
        text += "\n" + toml_table(f"results.{name}", {**summary, **checks[name]})
    args.out.write_text(text, encoding="utf-8")

    say("")
    say(
        f"| policy | J (rad·s) | ITAE (rad·s) | breached samples per axis and plant |"
        f" {CHECK_SCENARIO}: mean / worst ITAE | mean / worst breach rate |"
        f" mean / worst steady-state error (%) |"
    )
    say("|---|---|---|---|---|---|---|")
    for name in ("ppc", "pid"):
        r, c = results[name], checks[name]
        for label, prefix, j, itae, br in (
            ("tuned", "", r["objective"], r["itae"], r["breaches"]),
            (
                "hand-designed",
                "design_",
                r["design_objective"],
                r["design_itae"],
                r["design_breaches"],
            ),
        ):
            say(
                f"| {name.upper()} {label} | {j:.5g} | {itae:.4g} | {br:.0f} | "
                f"{c[prefix + 'itae_mean']:.4g} / {c[prefix + 'itae_worst']:.4g} | "
                f"{c[prefix + 'breach_rate_mean']:.4f} / {c[prefix + 'breach_rate_worst']:.4f} | "
                f"{c[prefix + 'steady_state_error_mean']:.3g} / "
                f"{c[prefix + 'steady_state_error_worst']:.3g} |"
            )
    for name in ("ppc", "pid"):
        gains = ", ".join(f"{k} = {v:.5g}" for k, v in results[name]["params"].items())
        say(f"{name.upper()} gains: {gains}")
    say(
        f"wrote {args.out} ({elapsed:.0f} s, {results['ppc']['evaluations']} evaluations per "
        "policy)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
