"""One benchmark run: the model of its algorithm with the hyperparameter file's values,
its training and evaluation, and its directory moved into place in one rename."""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.experiments.benchmark.budget import Budget, sb3_checkpoints
from gimbal_gym.experiments.benchmark.protocol import (
    ALGOS,
    CHECKPOINTS,
    DEFAULT_NUM_ENVS,
    LAGRANGIANS,
    SEARCH_ALGOS,
    VALIDATION_INSTANCES,
    VALIDATION_SEED_BASE,
    RunSpec,
    evaluate_policy,
    evaluation_seeds,
    hyperparameters,
    training_seeds,
)
from gimbal_gym.experiments.settings import SettingsError, write_atomic
from gimbal_gym.sbx_learners import SBX_ALGOS, sbx_class, torch_twin


def _policy_kwargs(algo: str, hp: dict[str, Any]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"net_arch": list(hp.pop("net_arch"))}
    if algo == "recurrent-ppo":
        kwargs["lstm_hidden_size"] = int(hp.pop("lstm_hidden_size"))
    return kwargs


def late_sample(dt: float) -> int:
    """The first sample of an episode at t >= TRANSIENT_SECONDS (sample k is at t = k dt),
    as the late breach rate counts them."""
    from gimbal_gym.metrics import TRANSIENT_SECONDS

    k = math.ceil(TRANSIENT_SECONDS / dt)
    return k - 1 if (k - 1) * dt >= TRANSIENT_SECONDS else k


def _family_kwargs(algo: str, hp: dict[str, Any], policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The arguments that a family of algorithms (torch or SBX) takes beyond the file's
    plain values: TD3's exploration noise, TQC's critics (into ``policy_kwargs``)."""
    family = torch_twin(algo)
    if family == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(hp.pop("action_noise_std"))
        return {"action_noise": NormalActionNoise(np.zeros(2), np.full(2, std))}
    if family == "tqc":
        policy_kwargs["n_critics"] = int(hp.pop("n_critics"))
        policy_kwargs["n_quantiles"] = int(hp.pop("n_quantiles"))
    return {}


def make_model(spec: RunSpec, env: Any, episode_steps: int, dt: float) -> Any:
    """The untrained model of ``spec`` on ``env`` with the hyperparameter file's values."""
    hp = hyperparameters(spec.algo, spec.num_envs)
    # SB3 seeds the VecEnv with the algorithm's seed (instance i: seed + i), so the
    # algorithm's seed is the first of the run's training instance seeds.
    seed = int(training_seeds(spec.seed, spec.num_envs)[0])
    common: dict[str, Any] = {"seed": seed, "device": "cpu", "verbose": 0, "gamma": 0.99}
    policy_kwargs = _policy_kwargs(spec.algo, hp)
    extra = _family_kwargs(spec.algo, hp, policy_kwargs)
    if spec.algo in SBX_ALGOS:
        cls = sbx_class(spec.algo)
        return cls("MlpPolicy", env, policy_kwargs=policy_kwargs, **extra, **hp, **common)
    if spec.algo == "ppo":
        from stable_baselines3 import PPO

        return PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo in LAGRANGIANS:
        from gimbal_gym.lagrangian import PPOLagrangian, PPOPIDLagrangian

        if spec.cost_limit is None:
            raise SettingsError(f"--algo {spec.algo} needs --cost-limit")
        late = bool(hp.pop("cost_after_transient", False))
        cls = PPOLagrangian if spec.algo == "ppo-lagrangian" else PPOPIDLagrangian
        return cls(
            "MlpPolicy",
            env,
            cost_limit=spec.cost_limit,
            cost_window=episode_steps,
            cost_start=late_sample(dt) if late else 0,
            policy_kwargs=policy_kwargs,
            **hp,
            **common,
        )
    if spec.algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO("MlpLstmPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "td3":
        from stable_baselines3 import TD3

        return TD3("MlpPolicy", env, policy_kwargs=policy_kwargs, **extra, **hp, **common)
    if spec.algo == "sac":
        from stable_baselines3 import SAC

        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "tqc":
        from sb3_contrib import TQC

        return TQC("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "crossq":
        from sb3_contrib import CrossQ

        return CrossQ("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    raise SettingsError(f"--algo {spec.algo!r}: choose one of {', '.join(ALGOS)}")


def search_and_evaluate(
    spec: RunSpec,
    out: Path,
    eval_instances: int,
    show: bool = False,
    checkpoints: int = CHECKPOINTS,
) -> dict[str, Any]:
    """``cma-es`` / ``ars``: the policy search of :mod:`gimbal_gym.search` on the run's
    training instances, selected on the validation instances, into ``out`` (policy.npz,
    train.json, learning_curve.csv/png), then the same evaluation as every run."""
    from gimbal_gym.experiments.train import (
        POLICY_FILE,
        search_provenance,
        write_search_curve,
    )
    from gimbal_gym.policies import MLP
    from gimbal_gym.search import as_settings, describe, search

    hp = hyperparameters(spec.algo, spec.num_envs)
    settings = as_settings(spec.algo, hp)
    seeds = training_seeds(spec.seed, spec.num_envs)
    progress = None
    if show:
        from tqdm import tqdm

        progress = tqdm
    budget = Budget(spec.task, spec.overrides, eval_instances, spec.timesteps, checkpoints)

    def checkpoint(timesteps: int, policy: MLP) -> None:
        if checkpoints and budget.is_due(timesteps):
            budget.record(timesteps, lambda: policy)

    result = search(
        spec.task,
        spec.overrides,
        settings,
        seeds,
        # The validation set of the protocol (evaluate_policy's): its first instances.
        evaluation_seeds(min(VALIDATION_INSTANCES, eval_instances), VALIDATION_SEED_BASE),
        spec.timesteps,
        seed=int(seeds[0]),
        num_threads=1,
        progress=progress,
        on_validation=checkpoint,
    )
    if checkpoints:
        budget.record(result.timesteps, lambda: result.policy)
    budget.stop()
    result.policy.save(out / POLICY_FILE)
    files = {"policy": POLICY_FILE}
    write_search_curve(
        result.curve, out, f"{spec.algo} {spec.variant} on {spec.task}, seed {spec.seed}"
    )
    train = {
        "timesteps": result.timesteps,
        "hyperparameters": describe(settings),
        "sizes": result.policy.sizes,
        "iterations": result.iterations,
        "best_iteration": result.best_iteration,
        **search_provenance(out, files),
    }
    return _record_run(
        spec,
        out,
        budget,
        seeds,
        files,
        train,
        lambda: MLP.load(out / POLICY_FILE),
        eval_instances,
        lagrangian=None,
        # (environment steps, mean training return of the candidates) per validated
        # iteration: the learning curves' axes.
        curve=[[c[1], c[2]] for c in result.curve[1:]],
    )


def _record_run(
    spec: RunSpec,
    out: Path,
    budget: Budget,
    seeds: NDArray[np.uint64],
    files: dict[str, str],
    train: dict[str, Any],
    load: Callable[[], Any],
    eval_instances: int,
    lagrangian: list[list[float]] | None,
    curve: list[list[float]],
) -> dict[str, Any]:
    """The tail of every run: train.json (the run's settings, ``train``'s entries and the
    training's clocks), the trained policy read back by ``load`` and evaluated by the
    protocol, and the run record."""
    from gimbal_gym.experiments.train import TRAIN_FILE

    train_seconds = round(budget.train_seconds(), 1)
    train_cpu_seconds = round(budget.train_cpu_seconds(), 1)
    record = {
        "command": f"gimbal-gym benchmark --task {spec.task} --algo {spec.algo} "
        f"--variant {spec.variant} --seeds 1 --first-seed {spec.seed} --timesteps {spec.timesteps}"
        + ("" if spec.num_envs == DEFAULT_NUM_ENVS else f" --num-envs {spec.num_envs}"),
        "algo": spec.algo,
        "scenario": spec.task,
        "overrides": spec.overrides,
        "num_envs": spec.num_envs,
        "seed": spec.seed,
        "instance_seeds": [int(seeds[0]), int(seeds[-1])],
        **train,
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "files": files,
    }
    (out / TRAIN_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    started = time.perf_counter()
    evaluation = evaluate_policy(load(), spec.task, spec.overrides, eval_instances)
    validation = evaluation.pop("validation")
    return {
        "meta": spec.meta(),
        "train_seconds": train_seconds,
        "train_cpu_seconds": train_cpu_seconds,
        "eval_seconds": round(time.perf_counter() - started, 1),
        "timesteps": train["timesteps"],
        "evaluation": evaluation,
        "validation": validation,
        "lagrangian": lagrangian,
        "curve": curve,
        "budget": budget.points,
    }


def train_and_evaluate(
    spec: RunSpec,
    out: Path,
    eval_instances: int,
    show: bool = False,
    checkpoints: int = CHECKPOINTS,
) -> dict[str, Any]:
    """Trains ``spec`` into ``out`` (model.zip, vecnormalize.pkl, train.json,
    learning_curve.csv/png) and evaluates it; returns the run record, with ``checkpoints``
    budget checkpoints (:mod:`~gimbal_gym.experiments.benchmark.budget`). Module-level so
    that Ray workers import it."""
    if spec.algo in SEARCH_ALGOS:
        return search_and_evaluate(spec, out, eval_instances, show, checkpoints)
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from gimbal_gym.agents import load_agent
    from gimbal_gym.experiments.train import (
        MODEL_FILE,
        NORMALIZATION_FILE,
        _progress_callback,
        _write_curve,
        provenance,
    )
    from gimbal_gym.sb3 import GimbalSB3VecEnv

    torch.set_num_threads(1)
    seeds = training_seeds(spec.seed, spec.num_envs)
    base = GimbalSB3VecEnv(
        spec.task, num_envs=spec.num_envs, seed=int(seeds[0]), num_threads=1, **spec.overrides
    )
    episode_steps = int(base.batch.episode_steps)
    env = VecNormalize(VecMonitor(base), norm_obs=True, norm_reward=False, gamma=0.99)
    model = make_model(spec, env, episode_steps, float(base.batch.dt))
    callback = _progress_callback(spec.timesteps, show)
    budget = Budget(spec.task, spec.overrides, eval_instances, spec.timesteps, checkpoints)
    callbacks = [callback, sb3_checkpoints(budget, spec.algo)] if checkpoints else [callback]
    model.learn(total_timesteps=spec.timesteps, callback=CallbackList(callbacks))
    # On a shared machine the wall time also counts other processes' turns; the process's
    # CPU time is the budget that a rerun on one free core would take.
    budget.stop()
    drawn = np.asarray(base.batch.seeds)
    if not np.array_equal(np.sort(drawn), seeds):
        raise SettingsError(f"training instances drew seeds {drawn}, not {seeds}")
    model.save(out / MODEL_FILE)
    env.save(os.fspath(out / NORMALIZATION_FILE))
    _write_curve(
        callback.episodes, out, f"{spec.algo} {spec.variant} on {spec.task}, seed {spec.seed}"
    )
    files = {"model": MODEL_FILE, "normalization": NORMALIZATION_FILE}
    lagrangian = getattr(model, "history", None)
    train = {
        "timesteps": int(model.num_timesteps),
        "hyperparameters": hyperparameters(spec.algo, spec.num_envs),
        "cost_limit": spec.cost_limit,
        "observation_shape": list(env.observation_space.shape or ()),
        "field_names": list(base.batch.field_names),
        "episodes": len(callback.episodes),
        **provenance(out, files, spec.algo),
    }
    env.close()
    return _record_run(
        spec,
        out,
        budget,
        seeds,
        files,
        train,
        lambda: load_agent(out),
        eval_instances,
        lagrangian=[list(h) for h in lagrangian] if lagrangian is not None else None,
        curve=[list(e) for e in callback.episodes],
    )


#: The prefix of a run's temporary directory (``.NAME.`` then random characters).
TMP_PREFIX = "."


def remove_leftovers(runs_dir: Path) -> list[Path]:
    """Removes the temporary directories of runs that were killed before they moved into
    place (a finished run is a directory without the leading dot); returns them."""
    stale = [p for p in runs_dir.glob(f"{TMP_PREFIX}*") if p.is_dir()]
    for path in stale:
        shutil.rmtree(path, ignore_errors=True)
    return stale


def compute_run(
    spec: RunSpec,
    runs_dir: str,
    eval_instances: int,
    show: bool = False,
    checkpoints: int = CHECKPOINTS,
) -> dict[str, Any]:
    """Trains and evaluates ``spec`` in a temporary directory under ``runs_dir`` and moves
    it into place in one rename, ``run.json`` last inside it."""
    final = Path(runs_dir) / spec.name
    tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{spec.name}.", dir=runs_dir))
    try:
        record = train_and_evaluate(spec, tmp, eval_instances, show, checkpoints)
        write_atomic(tmp / "run.json", (json.dumps(record, indent=1) + "\n").encode())
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return record
