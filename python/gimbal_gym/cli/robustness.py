"""``gimbal-gym robustness``: the worst plant in the task's randomization box for each
policy (:mod:`gimbal_gym.robustness`), found by CMA-ES, beside the worst of as many
random draws.

    gimbal-gym robustness --scenario paper-step-dr --policy pid --policy adrc \\
        [--metric late_max_normalized_error] [--evaluations 1000] [--population 20] \\
        [--seed S] --out DIR

Into ``DIR``: ``robustness.md`` (per policy: the worst figure found by the search, its
plant, the evaluations it took, and the worst and median of the random draws with the
worst draw's plant), ``robustness.json`` (the command, the box, every figure) and
``state-<policy>.pkl``, the search's state after every generation: the same command
resumes an interrupted search from it.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
from typing import Any

import numpy as np

from gimbal_gym import __version__, provenance, robustness
from gimbal_gym.cli._common import add_run_arguments, positive_int, progress_bar
from gimbal_gym.cli.response import factory_of, run_overrides
from gimbal_gym.experiments.comparison import parse_policies
from gimbal_gym.experiments.extras import require_all
from gimbal_gym.experiments.settings import (
    SettingsError,
    check_output_dir,
    check_scenario,
    parse_overrides,
)
from gimbal_gym.response import scenario_in_effect

__all__ = ["add_robustness"]


def _plant(names: list[str], point: np.ndarray) -> str:
    short = {"inv_inertia": "s_J", "back_emf": "s_E", "resistance": "s_R"}
    return ", ".join(f"{short.get(n, n)} {v:.3g}" for n, v in zip(names, point, strict=True))


def add_robustness(subparsers: Any) -> None:
    """``gimbal-gym robustness``: the parser and its handler."""
    p = subparsers.add_parser(
        "robustness",
        help="the worst plant in the task's randomization box (CMA-ES) beside the worst of "
        "as many random draws",
        description="For every --policy, search the scenario's box (s_J, s_E, s_R and the "
        "drawn disturbance keys) for the plant that maximizes --metric, by seeded, "
        "resumable CMA-ES (at most --evaluations plants), and compare with the worst of "
        "--evaluations random draws.",
    )
    add_run_arguments(p, num_envs=None, seeds="evaluate", policies=True)
    p.add_argument(
        "--metric",
        default="late_max_normalized_error",
        choices=list(robustness.METRICS),
        help="the figure to maximize (the worse axis)",
    )
    p.add_argument("--evaluations", type=positive_int, default=1000, help="plants searched")
    p.add_argument("--population", type=positive_int, default=20, help="CMA-ES population")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def handler(args: argparse.Namespace) -> int:
        require_all("gimbal-gym robustness", [("response", ["cmaes"], "")])
        if args.seed < 0:
            raise SettingsError(f"--seed must be >= 0, got {args.seed}")
        overrides = parse_overrides(args.overrides)
        _, obs_dim = check_scenario(args.scenario, overrides)
        specs = parse_policies(args.policies, obs_dim, args.scenario, False, overrides, args.seed)
        out = check_output_dir(args.out)
        command = "gimbal-gym " + shlex.join(args.argv)
        progress = progress_bar(not args.no_progress)
        rows, record = [], []
        for spec in specs:
            own = run_overrides(spec, overrides)
            scenario = scenario_in_effect(args.scenario, own)
            box = robustness.box_of(scenario)
            make = factory_of(spec, scenario)

            def points(
                x: np.ndarray, own: dict[str, Any] = own, make: Any = make, box: Any = box
            ) -> Any:
                return robustness.evaluate(
                    make, args.scenario, own, box, x, args.metric, args.seed, args.num_threads
                )

            slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", spec.label).strip("-").lower()
            found = robustness.search(
                points,
                box,
                args.evaluations,
                args.seed,
                args.population,
                state=out / f"state-{slug}.pkl",
                progress=progress,
            )
            worst_point, worst = found.worst()
            at = int(np.nanargmax(found.values)) + 1
            draws, values = robustness.random_draws(points, box, args.evaluations, args.seed)
            i = int(np.nanargmax(values))
            rows.append(
                f"| {spec.label} | {worst:.4g} | {_plant(box.names, worst_point)} | {at} of "
                f"{found.evaluations} | {values[i]:.4g} | {_plant(box.names, draws[i])} | "
                f"{float(np.nanmedian(values)):.4g} |"
            )
            record.append(
                {
                    "policy": spec.text,
                    "label": spec.label,
                    "box": {
                        n: [float(lo), float(hi)]
                        for n, lo, hi in zip(box.names, box.low, box.high, strict=True)
                    },
                    "search": {"points": found.points, "values": found.values},
                    "random": {"points": draws.tolist(), "values": values.tolist()},
                }
            )
            print(rows[-1])
        table = (
            f"{provenance.line(command)}\n\n"
            f"Metric: `{args.metric}` ({robustness.METRICS[args.metric]}), the worse axis of "
            f"one episode of `{args.scenario}` per plant, every plant on the instance seed "
            f"{args.seed}. CMA-ES (population {args.population}, generation 0 the box's "
            f"vertices, at most {args.evaluations} plants) beside {args.evaluations} uniform "
            "random draws of the same box.\n\n"
            "| policy | worst found | its plant | found at evaluation | worst random draw "
            "| its plant | median random draw |\n|---|---|---|---|---|---|---|\n" + "\n".join(rows)
        )
        (out / "robustness.md").write_text(table + "\n", encoding="utf-8")
        (out / "robustness.json").write_text(
            json.dumps(
                {
                    "command": command,
                    "gimbal_gym": __version__,
                    "metric": args.metric,
                    "policies": record,
                },
                indent=1,
            )
            + "\n",
            encoding="utf-8",
        )
        print(table)
        print(f"wrote robustness.md, robustness.json into {out}")
        return 0

    p.set_defaults(handler=handler)
