"""Policy search over the weights of the Rust MLP (:class:`gimbal_gym.policies.MLP`):
CMA-ES (the ``cmaes`` package) and Augmented Random Search (ARS).

    from gimbal_gym.search import SearchSettings, search

    result = search("sine-random", {}, SearchSettings("ars"), train_seeds, validation_seeds)
    result.policy(obs)                  # the network of the best validation return

Every candidate is scored by its mean episode return under the task's reward on the same
block of training instances (common random numbers), all candidates of an iteration in
one Rust rollout (:func:`gimbal_gym.policies.rollout` of a bank of networks, no Python per
step). Iteration j uses the block j of ``instances`` consecutive seeds of the training
seeds (cycling), so the search meets every training plant in turn and never a validation
or evaluation one. Every ``validate_every`` iterations the current solution (CMA-ES: the
distribution's mean; ARS: theta) is run on the validation instances, and the one with the
highest validation return is the result (model selection on the validation set only).

The network reads the observation centred and scaled by fixed statistics, the mean and
standard deviation of every entry over one episode of the tuned PID on the first training
instances (entries that do not vary there keep scale 1), so that one step size fits
every weight.

* **CMA-ES** (Hansen 2016, "The CMA Evolution Strategy: A Tutorial"): ``cmaes.CMA`` with
  the full covariance for at most :data:`FULL_COVARIANCE_MAX` parameters, else
  ``cmaes.SepCMA`` (diagonal; Ros and Hansen 2008), from mean 0 and step size
  ``noise``; ``population`` candidates per iteration (None: the package's default,
  4 + 3 ln P).
* **ARS** (Mania, Guy and Recht 2018, "Simple random search provides a competitive
  approach to reinforcement learning", Algorithm 1, V1-t): a linear policy (``hidden``
  must be empty); per iteration ``population`` directions δ_k ~ N(0, I), candidates θ ±
  ``noise`` δ_k, the ``top`` directions by max(r+, r-) kept, and θ += ``step_size`` /
  (top sigma_R) Σ (r+_k - r-_k) δ_k with sigma_R the standard deviation of their 2 ``top``
  returns. The observation statistics stay fixed (V1 with a fixed normalization): V2's
  running statistics are not implemented.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import OutOfRangeError
from gimbal_gym.envs import new_env_batch
from gimbal_gym.policies import MLP, PID, mlp_param_count, rollout, task_of

__all__ = [
    "FULL_COVARIANCE_MAX",
    "METHODS",
    "SearchResult",
    "SearchSettings",
    "as_settings",
    "describe",
    "observation_statistics",
    "search",
]

#: The methods, by ``--algo`` name.
METHODS = ("cma-es", "ars")
#: CMA-ES keeps a full covariance up to this many parameters, a diagonal one beyond.
FULL_COVARIANCE_MAX = 400


@dataclass(frozen=True)
class SearchSettings:
    """One search's settings (every field in train.json).

    Attributes:
        method: "cma-es" or "ars".
        hidden: hidden layer widths (ARS: none).
        population: candidates per iteration (CMA-ES; None: the package's default) or
            directions per iteration (ARS, each evaluated at + and -).
        top: ARS's b, the directions kept (<= population).
        noise: CMA-ES's initial step size sigma0, ARS's exploration noise nu.
        step_size: ARS's alpha.
        instances: training instances per candidate and iteration.
        validate_every: iterations between validation runs.
    """

    method: str
    hidden: tuple[int, ...] = ()
    population: int | None = None
    top: int = 8
    noise: float = 0.05
    step_size: float = 0.02
    instances: int = 8
    validate_every: int = 5

    def check(self) -> None:
        """Raises OutOfRangeError for settings the search cannot run."""
        if self.method not in METHODS:
            raise OutOfRangeError(
                f"method: choose one of {', '.join(METHODS)}, got {self.method!r}"
            )
        if self.method == "ars" and self.hidden:
            raise OutOfRangeError("hidden: ARS searches linear policies (no hidden layers)")
        if any(w < 1 or w > 64 for w in self.hidden) or len(self.hidden) > 4:
            raise OutOfRangeError(f"hidden: at most 4 layers of 1 to 64 units, got {self.hidden}")
        population = 16 if self.population is None else self.population
        if population < 2 if self.method == "cma-es" else population < 1:
            raise OutOfRangeError(f"population: too small, got {self.population}")
        if self.method == "ars" and not 1 <= self.top <= population:
            raise OutOfRangeError(f"top: must be in [1, population], got {self.top}")
        for name in ("noise", "step_size"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise OutOfRangeError(f"{name}: must be finite and > 0, got {value}")
        if self.instances < 1 or self.validate_every < 1:
            raise OutOfRangeError("instances and validate_every must be >= 1")


@dataclass
class SearchResult:
    """What :func:`search` returns.

    Attributes:
        policy: the network of the best validation return.
        curve: one row per validation run: (iteration, environment steps so far, mean
            training return of that iteration's candidates, validation return), from
            iteration 0, the start (no candidates: NaN).
        best_iteration: the iteration whose solution is ``policy`` (0: the start).
        timesteps: environment steps of training (validation runs not counted).
        iterations: iterations run.
    """

    policy: MLP
    curve: list[tuple[int, int, float, float]] = field(default_factory=list)
    best_iteration: int = 0
    timesteps: int = 0
    iterations: int = 0


def observation_statistics(
    task: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    seeds: NDArray[np.uint64],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Mean and 1 / standard deviation of each observation entry over one episode of the
    tuned PID on the instances ``seeds`` (scale 1 where an entry does not vary)."""
    batch = new_env_batch(
        task, dict(overrides), num_envs=len(seeds), num_threads=1, autoreset="same_step", seed=0
    )
    batch.reset(seeds=np.asarray(seeds, dtype=np.uint64))
    pid = PID(dt=float(batch.dt), task=task_of(task))
    total = np.zeros(batch.obs.shape[1])
    square = np.zeros_like(total)
    count = 0
    for _ in range(int(batch.episode_steps)):
        obs = batch.obs.astype(np.float64)
        total += obs.sum(axis=0)
        square += (obs * obs).sum(axis=0)
        count += len(obs)
        batch.step(pid(batch.obs).astype(np.float32))
    mean = total / count
    std = np.sqrt(np.maximum(square / count - mean * mean, 0.0))
    scale = np.where(std > 1e-6, 1.0 / np.maximum(std, 1e-6), 1.0)
    return mean.astype(np.float32), scale.astype(np.float32)


def _returns(
    bank: MLP,
    task: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    seeds: NDArray[np.uint64],
    num_threads: int | None,
) -> NDArray[np.float64]:
    """Mean episode return of each network of ``bank`` on the instances ``seeds``, all in
    one rollout: (count,)."""
    tiled = np.tile(seeds, bank.count)
    run = rollout(
        bank,
        task,
        num_envs=len(tiled),
        seeds=tiled,
        num_threads=num_threads,
        fields=[],
        **overrides,
    )
    assert run.episode_return is not None
    return run.episode_return.reshape(bank.count, len(seeds)).mean(axis=1)


def search(
    task: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    settings: SearchSettings,
    train_seeds: NDArray[np.uint64],
    validation_seeds: NDArray[np.uint64],
    timesteps: int,
    *,
    seed: int = 0,
    num_threads: int | None = 1,
    progress: Callable[..., Any] | None = None,
    on_validation: Callable[[int, MLP], None] | None = None,
) -> SearchResult:
    """Searches the weights of an MLP on ``task`` with ``overrides`` for ``timesteps``
    environment steps (at least one iteration); see the module docs. ``seed`` seeds the
    method's own random numbers; ``progress`` is a tqdm-like bar class (None: none);
    ``on_validation(timesteps, policy)``, if given, is called after each validation run
    (the start's included) with the training steps so far and the best policy so far.

    Raises:
        OutOfRangeError: bad settings. The scenario's errors for a bad task.
    """
    settings.check()
    probe = new_env_batch(
        task, dict(overrides), num_envs=1, num_threads=1, autoreset="same_step", seed=0
    )
    episode_steps = int(probe.episode_steps)
    sizes = [int(probe.obs.shape[1]), *settings.hidden, 2]
    p = mlp_param_count(sizes)
    mean, scale = observation_statistics(task, overrides, train_seeds[: settings.instances])
    rng = np.random.default_rng(seed)

    def bank(thetas: NDArray[np.float64]) -> MLP:
        return MLP.from_vectors(sizes, thetas, mean, scale)

    def block(iteration: int) -> NDArray[np.uint64]:
        at = (iteration * settings.instances + np.arange(settings.instances)) % len(train_seeds)
        return train_seeds[at]

    if settings.method == "cma-es":
        import cmaes

        cls = cmaes.CMA if p <= FULL_COVARIANCE_MAX else cmaes.SepCMA
        optimizer = cls(
            mean=np.zeros(p),
            sigma=settings.noise,
            population_size=settings.population,
            seed=seed,
        )
        candidates = int(optimizer.population_size)
    else:
        theta = np.zeros(p)
        candidates = 2 * int(settings.population or 16)
    per_iteration = candidates * settings.instances * episode_steps
    iterations = max(1, math.ceil(timesteps / per_iteration))
    # The start (all weights 0: the zero action, or the classical controller alone under
    # a residual) is validated too, so the search never returns worse than it began.
    result = SearchResult(policy=bank(np.zeros(p)))
    best = float(_returns(result.policy, task, overrides, validation_seeds, num_threads)[0])
    result.curve.append((0, 0, math.nan, best))
    if on_validation is not None:
        on_validation(0, result.policy)
    bar = (
        progress(
            total=iterations * per_iteration, desc=settings.method, unit="step", unit_scale=True
        )
        if progress
        else None
    )
    for it in range(iterations):
        seeds = block(it)
        if settings.method == "cma-es":
            xs = np.stack([optimizer.ask() for _ in range(candidates)])
            returns = _returns(bank(xs), task, overrides, seeds, num_threads)
            optimizer.tell([(x, -r) for x, r in zip(xs, returns, strict=True)])
            current = np.asarray(optimizer.mean, dtype=np.float64)
        else:
            n = candidates // 2
            deltas = rng.standard_normal((n, p))
            xs = np.concatenate([theta + settings.noise * deltas, theta - settings.noise * deltas])
            returns = _returns(bank(xs), task, overrides, seeds, num_threads)
            plus, minus = returns[:n], returns[n:]
            keep = np.argsort(-np.maximum(plus, minus), kind="stable")[: settings.top]
            sigma = float(np.std(np.concatenate([plus[keep], minus[keep]])))
            if sigma > 0:
                step = (plus[keep] - minus[keep]) @ deltas[keep]
                theta = theta + settings.step_size / (settings.top * sigma) * step
            current = theta
        result.timesteps += per_iteration
        result.iterations = it + 1
        if bar is not None:
            bar.update(per_iteration)
            bar.set_postfix(train_return=f"{float(np.mean(returns)):.4g}", refresh=False)
        if (it + 1) % settings.validate_every == 0 or it + 1 == iterations:
            validation = float(
                _returns(bank(current), task, overrides, validation_seeds, num_threads)[0]
            )
            result.curve.append((it + 1, result.timesteps, float(np.mean(returns)), validation))
            if validation > best:
                best = validation
                result.policy = bank(np.array(current))
                result.best_iteration = it + 1
            if bar is not None:
                bar.set_postfix(validation_return=f"{validation:.4g}", refresh=False)
            if on_validation is not None:
                on_validation(result.timesteps, result.policy)
    if bar is not None:
        bar.close()
    return result


def describe(settings: SearchSettings) -> dict[str, Any]:
    """The settings as train.json records them."""
    return {
        "method": settings.method,
        "hidden": list(settings.hidden),
        "population": settings.population,
        "top": settings.top,
        "noise": settings.noise,
        "step_size": settings.step_size,
        "instances": settings.instances,
        "validate_every": settings.validate_every,
    }


def as_settings(method: str, values: Mapping[str, Any]) -> SearchSettings:
    """Settings of ``method`` from a table (the hyperparameter file's), unknown keys refused.

    Raises:
        OutOfRangeError: an unknown key or a bad value.
    """
    known = set(SearchSettings.__dataclass_fields__) - {"method"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise OutOfRangeError(f"{method}: unknown setting(s) {unknown}; known: {sorted(known)}")
    kwargs = dict(values)
    if kwargs.get("population") == 0:
        kwargs["population"] = None  # the file's spelling of "the package's default"
    if "hidden" in kwargs:
        kwargs["hidden"] = tuple(int(w) for w in kwargs["hidden"])
    settings = SearchSettings(method, **kwargs)
    settings.check()
    return settings
