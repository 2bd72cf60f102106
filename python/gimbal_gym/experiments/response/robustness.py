"""``gimbal-gym robustness``: the worst plant in the task's randomization box for each
policy (:mod:`gimbal_gym.robustness`), found by CMA-ES, beside the worst of as many
random draws.

Into ``out``: ``robustness.md`` (per policy: the worst figure found by the search, its
plant, the evaluations it took, and the worst and median of the random draws with the
worst draw's plant), ``robustness.json`` (the command, the box, every figure) and
``state-<policy>.pkl``, the search's state after every generation: the same command
resumes an interrupted search from it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import __version__, provenance, robustness
from gimbal_gym.experiments.comparison import parse_policies
from gimbal_gym.experiments.response import factory_of, run_overrides
from gimbal_gym.experiments.settings import SettingsError, check_output_dir, check_scenario
from gimbal_gym.response import scenario_in_effect

__all__ = ["RobustnessConfig", "run"]


@dataclass
class RobustnessConfig:
    """``gimbal-gym robustness``'s settings (its options, parsed)."""

    scenario: str
    policies: list[str]
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    metric: str = "late_max_normalized_error"
    evaluations: int = 1000
    population: int = 20
    seed: int = 0
    num_threads: int | None = None
    command: str = "gimbal-gym robustness"


def _plant(names: list[str], point: np.ndarray) -> str:
    short = {"inv_inertia": "s_J", "back_emf": "s_E", "resistance": "s_R"}
    return ", ".join(f"{short.get(n, n)} {v:.3g}" for n, v in zip(names, point, strict=True))


def run(
    config: RobustnessConfig,
    log: Callable[[str], Any] = print,
    progress: Callable[..., Any] | None = None,
) -> Path:
    """Searches every policy's worst plant and writes the files into ``config.out``;
    returns robustness.md's path. Every input is checked before any work."""
    if config.seed < 0:
        raise SettingsError(f"--seed must be >= 0, got {config.seed}")
    if config.metric not in robustness.METRICS:
        raise SettingsError(
            f"--metric {config.metric!r}: choose one of {', '.join(robustness.METRICS)}"
        )
    overrides = dict(config.overrides)
    _, obs_dim = check_scenario(config.scenario, overrides)
    specs = parse_policies(config.policies, obs_dim, config.scenario, False, overrides, config.seed)
    out = check_output_dir(config.out)
    rows, record = [], []
    for spec in specs:
        own = run_overrides(spec, overrides)
        scenario = scenario_in_effect(config.scenario, own)
        box = robustness.box_of(scenario)
        make = factory_of(spec, scenario)

        def points(
            x: np.ndarray, own: dict[str, Any] = own, make: Any = make, box: Any = box
        ) -> Any:
            return robustness.evaluate(
                make, config.scenario, own, box, x, config.metric, config.seed, config.num_threads
            )

        slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", spec.label).strip("-").lower()
        found = robustness.search(
            points,
            box,
            config.evaluations,
            config.seed,
            config.population,
            state=out / f"state-{slug}.pkl",
            progress=progress,
        )
        worst_point, worst = found.worst()
        at = int(np.nanargmax(found.values)) + 1
        draws, values = robustness.random_draws(points, box, config.evaluations, config.seed)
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
        log(rows[-1])
    table = (
        f"{provenance.line(config.command)}\n\n"
        f"Metric: `{config.metric}` ({robustness.METRICS[config.metric]}), the worse axis of "
        f"one episode of `{config.scenario}` per plant, every plant on the instance seed "
        f"{config.seed}. CMA-ES (population {config.population}, generation 0 the box's "
        f"vertices, at most {config.evaluations} plants) beside {config.evaluations} uniform "
        "random draws of the same box.\n\n"
        "| policy | worst found | its plant | found at evaluation | worst random draw "
        "| its plant | median random draw |\n|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )
    (out / "robustness.md").write_text(table + "\n", encoding="utf-8")
    (out / "robustness.json").write_text(
        json.dumps(
            {
                "command": config.command,
                "gimbal_gym": __version__,
                "metric": config.metric,
                "policies": record,
            },
            indent=1,
        )
        + "\n",
        encoding="utf-8",
    )
    log(table)
    log(f"wrote robustness.md, robustness.json into {out}")
    return out / "robustness.md"
