"""Choose the default gains of the reference policies with the same search and budget.

    python benchmarks/tune.py [--policy ppc --policy pid --policy adrc --policy pid-ff]
                              [--task NAME] [--candidates 128] [--generations 12]
                              [--robust-draws 8] [--seed 0] [--check-envs 1000]
                              [--out crates/gimbal-core/default_gains.toml]

What it optimizes: the ``paper-step`` task (unit rate step on both axes, carrier
disturbance sin(3t - 0.5) rad/s, u_max = 10 V, 5 s at the paper's 1 ms period) with the
cost and the seeded cross-entropy search of :mod:`gimbal_gym.tuning` (ITAE plus 1 rad·s
per breached sample, averaged over the nominal plant and ``--robust-draws`` fixed perturbed
plants). With ``--robust-draws 0`` the search uses the nominal plant alone; with
``--candidates 256`` it then picked a PID (kp = 5.96, ki = 2313, kd = 0.0335, filter
0.48 ms) that breached the envelope on 12 % of the samples of ``paper-step-dr`` (85 % on its
worst instance) where the hand-designed one breaches 0.5 %: an overfit to the nominal
plant, hence the default of 8 perturbed draws.

What it searches (bounds in :data:`gimbal_gym.tuning.SEARCHES`): PPC's k1, k2 and torque
envelope (kappa2, theta2, h_inf2, delta2; its rate envelope is the scenario's), PID's kp,
ki, kd and derivative filter, ADRC's omega_o, omega_c and b0, and PID-FF's PID gains and
friction feed-forward shape (friction_smoothing, friction_anticipation; it reads the
privileged carrier rate). Every policy gets the same generations, candidates per
generation and seed, so the same number of evaluations (``candidates * generations``) of
the same objective, starting from the core's hand-designed parameters.

The winners are then checked on ``paper-step-dr`` (50 % perturbation of 1/J_L,
C_m C_e / L_a and R_a / L_a, redrawn per instance) over ``--check-envs`` instances seeded
0, 1, ... (held out from the search), and the gains, the search settings and the results
are written to ``--out``: the core's gains file, compiled into the extension (rebuild it
for new gains to take effect), which the core's residual PID and ``gimbal_gym.policies``
read as the defaults. With ``--policy`` given, only those policies are tuned and the
file's other tables are kept (the search settings must then match the file's). On two
cores each policy takes one to a few minutes.

``--task NAME`` tunes for one task of ``envs/`` instead, into its own tables
(``[tasks.NAME.POLICY]``, with ``[tasks.NAME.search]`` and ``[tasks.NAME.results.POLICY]``;
everything else in the file is kept): the same search and budget on that task, every
candidate facing the same training instances (the task's draws at perturbation 0 seeded
``ROBUST_SEED``, and its 50 %-perturbed draws seeded ``ROBUST_SEED + 1, ...``, all in the
training seed range of :data:`gimbal_gym.seeds.SEED_RANGES`), checked on ``--check-envs``
instances of the task itself seeded ``--seed``, ``--seed + 1``, ....
"""

from __future__ import annotations

import argparse
import datetime
import math
import shlex
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from gimbal_gym.envs import scenario_names
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import DEFAULT_GAINS_PATH, ReferencePolicy, rollout
from gimbal_gym.tuning import PERTURBATION, ROBUST_SEED, SEARCHES, search

SCENARIO = "paper-step"
CHECK_SCENARIO = "paper-step-dr"
HEADER = (
    "# The tuned gains of the reference policies (PPC, PID, ADRC, PID-FF): the core's own\n"
    "# defaults, compiled into gimbal-core (task::gains) and read by gimbal_gym.policies and\n"
    "# the residual PID alike. Written by benchmarks/tune.py (do not edit by hand: rerun it).\n"
    "# Read: the [ppc], [pid], [adrc] and [pid-ff] tables (the defaults) and\n"
    "# [tasks.NAME.POLICY] (a task's own gains, replacing the defaults name by name). The\n"
    "# [search] and [results.*] tables record how they were chosen (each names the command\n"
    "# that wrote it). PPC's rate envelope and u_max keep the core defaults.\n\n"
)


def check(
    policy: ReferencePolicy,
    num_envs: int,
    seed: int,
    seconds: float | None,
    num_threads: int | None,
    scenario: str = CHECK_SCENARIO,
) -> dict[str, float]:
    """Mean and worst ITAE, breach rate and steady-state error on the randomized task."""
    overrides: dict[str, Any] = {} if seconds is None else {"episode_seconds": seconds}
    run = rollout(
        policy,
        scenario,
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
            lines.append(f"{k} = {v!r}" if '"' in v else f'{k} = "{v}"')
        elif isinstance(v, bool):
            lines.append(f"{k} = {str(v).lower()}")
        elif isinstance(v, int):
            lines.append(f"{k} = {v}")
        else:
            lines.append(f"{k} = {float(v)!r}" if math.isfinite(v) else f"{k} = nan")
    return "\n".join(lines) + "\n"


def gains_text(tables: dict[str, Any], prefix: str) -> str:
    """The search settings, policy tables and results of one level of the gains file
    (``prefix`` "" or ``tasks.NAME.``), in a fixed order."""
    parts = []
    if "search" in tables:
        parts.append(toml_table(f"{prefix}search", tables["search"]))
    parts += [toml_table(f"{prefix}{name}", tables[name]) for name in SEARCHES if name in tables]
    results = tables.get("results", {})
    parts += [
        toml_table(f"{prefix}results.{name}", results[name]) for name in SEARCHES if name in results
    ]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--policy",
        action="append",
        choices=list(SEARCHES),
        help="policies to tune (repeat; default all, the file's other tables are kept)",
    )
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
    parser.add_argument(
        "--task",
        default=None,
        help="tune for this task of envs/ (its own [tasks.NAME.*] tables) instead of paper-step",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_GAINS_PATH)
    args = parser.parse_args(argv)
    if args.task is not None and args.task not in scenario_names():
        parser.error(f"--task {args.task!r}: expected one of {scenario_names()}")
    scenario = SCENARIO if args.task is None else args.task
    check_scenario = CHECK_SCENARIO if args.task is None else args.task
    if args.candidates < 2 or args.generations < 1 or args.check_envs < 1:
        parser.error("need --candidates >= 2, --generations >= 1, --check-envs >= 1")
    if args.robust_draws < 0:
        parser.error("need --robust-draws >= 0")
    names = list(dict.fromkeys(args.policy or SEARCHES))
    search_table = {
        "method": "cross-entropy search, diagonal Gaussian in log10 coordinates, seeded",
        "scenario": scenario,
        "objective": "mean over axes and plants of ITAE [rad s] + 1 rad s per breached sample",
        "plants": (
            f"nominal + robust_draws perturbed (perturbation {PERTURBATION:g}, seeds "
            f"{ROBUST_SEED + 1}...)"
        ),
        "robust_draws": args.robust_draws,
        "seed": args.seed,
        "candidates_per_generation": args.candidates,
        "generations": args.generations,
        "evaluations_per_policy": args.candidates * args.generations,
        "episode_seconds": 5.0 if args.seconds is None else args.seconds,
        "check_scenario": check_scenario,
        "check_instances": args.check_envs,
    }
    if args.task is not None:
        search_table["plants"] = (
            f"the task's draws at perturbation 0 (seed {ROBUST_SEED}) + robust_draws at its "
            f"perturbation (seeds {ROBUST_SEED + 1}...), the same for every candidate"
        )
    whole: dict[str, Any] = {}
    if args.out.exists():
        text = args.out.read_text(encoding="utf-8")
        whole = tomllib.loads(text)
    tasks: dict[str, Any] = dict(whole.get("tasks", {}))
    kept: dict[str, Any] = {}
    if args.task is not None:
        kept = dict(tasks.get(args.task, {}))
    elif set(names) != set(SEARCHES):
        kept = {k: v for k, v in whole.items() if k != "tasks"}
    if set(names) != set(SEARCHES) and kept and kept.get("search") != search_table:
        parser.error(
            f"{args.out} was written with other search settings: tune every policy "
            "(no --policy) or use the same settings"
        )

    def say(line: str) -> None:
        print(line, flush=True)

    command = shlex.join(
        ["python", "benchmarks/tune.py", *(sys.argv[1:] if argv is None else argv)]
    )
    gains = {k: kept[k] for k in SEARCHES if k in kept}
    results = {k: v for k, v in kept.get("results", {}).items() if k in SEARCHES}
    for name in names:
        started = time.perf_counter()
        say(f"{name.upper()}: {args.generations} generations x {args.candidates} candidates")
        spec = SEARCHES[name]
        found = search(
            spec,
            scenario=scenario,
            candidates=args.candidates,
            generations=args.generations,
            robust_draws=args.robust_draws,
            seed=args.seed,
            overrides={} if args.seconds is None else {"episode_seconds": args.seconds},
            num_threads=args.num_threads,
            progress=say,
            shared_nominal=args.task is not None,
        )
        tuned = spec.hand_designed()
        tuned.set_params(**found["params"])
        checked = check(
            tuned, args.check_envs, args.seed, args.seconds, args.num_threads, check_scenario
        )
        design = check(
            spec.hand_designed(),
            args.check_envs,
            args.seed,
            args.seconds,
            args.num_threads,
            check_scenario,
        )
        gains[name] = found.pop("params")
        results[name] = {
            **found,
            **checked,
            **{f"design_{k}": v for k, v in design.items()},
            "command": command,
            "date": datetime.date.today().isoformat(),
            "seconds": round(time.perf_counter() - started, 1),
        }

    own = {"search": search_table, **gains, "results": results}
    if args.task is None:
        top = own
    else:
        top = {k: v for k, v in whole.items() if k != "tasks"}
        tasks[args.task] = own
    text = HEADER + gains_text(top, "")
    for task in sorted(tasks):
        text += "\n" + gains_text(tasks[task], f"tasks.{task}.")
    args.out.write_text(text, encoding="utf-8")

    say("")
    say(
        f"| policy | J (rad·s) | ITAE (rad·s) | breached samples per axis and plant |"
        f" {check_scenario}: mean / worst ITAE | mean / worst breach rate |"
        f" mean / worst steady-state error (%) |"
    )
    say("|---|---|---|---|---|---|---|")
    for name in names:
        r = results[name]
        for label, prefix in (("tuned", ""), ("hand-designed", "design_")):
            j = r["design_objective"] if prefix else r["objective"]
            itae = r["design_itae"] if prefix else r["itae"]
            br = r["design_breaches"] if prefix else r["breaches"]
            say(
                f"| {name.upper()} {label} | {j:.5g} | {itae:.4g} | {br:.0f} | "
                f"{r[prefix + 'itae_mean']:.4g} / {r[prefix + 'itae_worst']:.4g} | "
                f"{r[prefix + 'breach_rate_mean']:.4f} / {r[prefix + 'breach_rate_worst']:.4f} | "
                f"{r[prefix + 'steady_state_error_mean']:.3g} / "
                f"{r[prefix + 'steady_state_error_worst']:.3g} |"
            )
    for name in names:
        text = ", ".join(f"{k} = {v:.5g}" for k, v in gains[name].items())
        say(f"{name.upper()} gains: {text}")
    say(f"wrote {args.out} ({args.candidates * args.generations} evaluations per policy)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
