"""The worst plant in a task's randomization box, for one controller (docs/response.md).

The box is what the scenario draws: the plant multipliers s_J, s_E, s_R in
U[1 - p, 1 + p] (``perturbation``) and each disturbance key given as a range
(``disturbance_amplitude``, ``disturbance_omega``, ``disturbance_phase``). A point of the
box is one plant, the same on both axes, fixed on an instance by
``EnvBatch.set_plant_scales`` and ``set_disturbance``; every other draw (gyro noise, a
drawn reference) is that of one seed, the same for every point. A point costs one
episode of the scenario, and its figure is a metric of :func:`gimbal_gym.metrics.rollout_metrics`
(the worse of the two axes).

:func:`search` maximizes the figure by CMA-ES (the ``cmaes`` package) in the box scaled
to the unit cube, one batched episode per generation; it is seeded and resumable (the
optimizer's state is pickled to a file after every generation). :func:`random_draws`
gives the same number of uniform draws of the box beside it.
"""

from __future__ import annotations

import itertools
import os
import pickle
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import OutOfRangeError
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import python_rollout

__all__ = ["METRICS", "Box", "Search", "box_of", "evaluate", "random_draws", "search"]

#: Figures a search can maximize (keys of rollout_metrics), with what they measure.
METRICS = {
    "late_max_normalized_error": "peak |e1| / envelope after the transient",
    "late_breach_rate": "fraction of samples outside the envelope after the transient",
    "rmse": "RMS rate error, rad/s",
    "max_abs_error": "peak |e1|, rad/s",
}

_SCALES = ("inv_inertia", "back_emf", "resistance")
#: Boxes of up to this many dimensions start with their 2**d vertices.
MAX_VERTEX_DIMENSIONS = 6
_DISTURBANCE = ("disturbance_amplitude", "disturbance_omega", "disturbance_phase")


@dataclass
class Box:
    """The searched box: one (name, low, high) per dimension, and the fixed values of
    the disturbance keys that are not searched."""

    names: list[str]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    fixed: dict[str, float] = field(default_factory=dict)

    def scale(self, unit: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points (n, d) of the unit cube as points of the box."""
        return self.low + (self.high - self.low) * np.clip(unit, 0.0, 1.0)


def box_of(scenario: Mapping[str, Any]) -> Box:
    """The randomization box of a scenario in effect (``EnvBatch.scenario``).

    Raises:
        OutOfRangeError: the scenario draws nothing (no perturbation, no drawn
            disturbance), or it is the coupled gimbal (its carrier has other keys).
    """
    if scenario.get("coupling", "none") != "none":
        raise OutOfRangeError("robustness: the coupled gimbal's box is not searched")
    names, low, high, fixed = [], [], [], {}
    p = float(scenario["perturbation"])
    if p > 0:
        for name in _SCALES:
            names.append(name)
            low.append(1.0 - p)
            high.append(1.0 + p)
    for key in _DISTURBANCE:
        value = scenario[key]
        if isinstance(value, Mapping):
            names.append(key)
            low.append(float(value["min"]))
            high.append(float(value["max"]))
        else:
            fixed[key] = float(value)
    if not names:
        raise OutOfRangeError(
            "robustness: the scenario draws nothing to search (perturbation = 0 and a fixed "
            "disturbance); give it a box, e.g. --set perturbation=0.5"
        )
    return Box(names, np.array(low), np.array(high), fixed)


def evaluate(
    make_policy: Callable[[], Any],
    scenario: str,
    overrides: Mapping[str, Any],
    box: Box,
    points: NDArray[np.float64],
    metric: str,
    seed: int,
    num_threads: int | None = None,
) -> NDArray[np.float64]:
    """The figure ``metric`` of every point (n, d) of ``box``: one episode each, batched,
    all on the instance seed ``seed``; (n,) the worse axis of each."""
    if metric not in METRICS:
        raise OutOfRangeError(f"metric: expected one of {list(METRICS)}, got {metric!r}")
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    n = points.shape[0]

    def column(name: str, default: float) -> NDArray[np.float64]:
        v = points[:, box.names.index(name)] if name in box.names else np.full(n, default)
        return np.repeat(v[:, None], 2, axis=1)

    def prepare(batch: Any) -> None:
        if any(s in box.names for s in _SCALES):
            batch.set_plant_scales(*(column(s, 1.0) for s in _SCALES))
        if any(k in box.names for k in _DISTURBANCE):
            batch.set_disturbance(*(column(k, box.fixed.get(k, 0.0)) for k in _DISTURBANCE))

    run = python_rollout(
        make_policy(),
        scenario,
        seeds=np.full(n, seed, dtype=np.uint64),
        num_threads=num_threads,
        fields=("reference", "rate", "voltage", "carrier_rate"),
        prepare=prepare,
        **dict(overrides),
    )
    values = np.asarray(rollout_metrics(run)[metric], dtype=np.float64)
    return np.nanmax(values, axis=1)


def random_draws(
    evaluate_points: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    box: Box,
    count: int,
    seed: int,
    batch: int = 1000,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``count`` uniform points of ``box`` (numpy's PCG64 seeded ``seed``) and their
    figures, in batches of ``batch``."""
    rng = np.random.default_rng(seed)
    points = box.scale(rng.random((count, len(box.names))))
    values = np.concatenate(
        [evaluate_points(points[i : i + batch]) for i in range(0, count, batch)]
    )
    return points, values


@dataclass
class Search:
    """A search's progress: every point evaluated and its figure, in order."""

    points: list[list[float]] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    optimizer: Any = None

    @property
    def evaluations(self) -> int:
        return len(self.values)

    def worst(self) -> tuple[NDArray[np.float64], float]:
        """The point with the largest figure and that figure."""
        v = np.array(self.values)
        i = int(np.nanargmax(v))
        return np.array(self.points[i]), float(v[i])


def search(
    evaluate_points: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    box: Box,
    evaluations: int,
    seed: int,
    population: int = 20,
    state: str | os.PathLike[str] | None = None,
    progress: Callable[..., Any] | None = None,
) -> Search:
    """CMA-ES maximizing the figure over ``box`` (scaled to the unit cube, bounds
    enforced), ``population`` points a generation, at most ``evaluations`` points in all.
    Generation 0 holds the box's 2**d vertices (d <= :data:`MAX_VERTEX_DIMENSIONS`): the
    extreme plants, where the worst case of a nearly linear loop lies; CMA-ES starts from
    the worst of them with step 0.25 (else from the centre). Started from the centre
    alone, on `paper-step-dr`'s box for PID, it settled at another vertex (figure 0.063
    against 4.8 at the worst one), below the worst of 1000 random draws (0.25). With
    ``state``, the search is pickled there after every generation and resumed from it
    when the file exists (same box and settings)."""
    from cmaes import CMA

    if evaluations < population or population < 2:
        raise OutOfRangeError(
            f"evaluations ({evaluations}) must be >= population ({population}) >= 2"
        )
    d = len(box.names)
    path = Path(state) if state is not None else None
    found = Search()
    if path is not None and path.exists():
        with path.open("rb") as f:
            saved = pickle.load(f)
        if saved.get("names") != box.names or saved.get("population") != population:
            raise OutOfRangeError(f"state {os.fspath(path)!r} belongs to another search")
        found = saved["search"]
    if not found.values and d <= MAX_VERTEX_DIMENSIONS:
        # Generation 0: the box's vertices, the extreme plants.
        unit = np.array(list(itertools.product([0.0, 1.0], repeat=d)))
        found.points += box.scale(unit).tolist()
        found.values += evaluate_points(box.scale(unit)).tolist()
        _save(path, box, population, found)
    if found.optimizer is None:
        start = np.full(d, 0.5)
        if found.values:
            worst, _ = found.worst()
            start = (worst - box.low) / np.where(box.high > box.low, box.high - box.low, 1.0)
        found.optimizer = CMA(
            mean=start,
            sigma=0.25,
            bounds=np.tile([0.0, 1.0], (d, 1)),
            population_size=population,
            # cmaes seeds numpy's legacy RandomState (32 bits).
            seed=seed % 2**32,
        )
    generations = (evaluations - found.evaluations) // population
    steps: Any = range(max(generations, 0))
    if progress is not None:
        steps = progress(steps, desc="cma-es", unit="generation")
    for _ in steps:
        unit = np.array([found.optimizer.ask() for _ in range(population)])
        values = evaluate_points(box.scale(unit))
        # CMA-ES minimizes; a NaN figure (not measured) counts as 0, never the worst.
        cost = np.nan_to_num(-values, nan=0.0)
        found.optimizer.tell([(u, float(c)) for u, c in zip(unit, cost, strict=True)])
        found.points += box.scale(unit).tolist()
        found.values += values.tolist()
        _save(path, box, population, found)
    return found


def _save(path: Path | None, box: Box, population: int, found: Search) -> None:
    """Pickles the search to ``path`` (if any) through a temporary file."""
    if path is None:
        return
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("wb") as f:
        pickle.dump({"names": box.names, "population": population, "search": found}, f)
    os.replace(tmp, path)
