"""``gimbal-gym benchmark``: learned controllers trained, evaluated by a fixed protocol and
aggregated over training seeds (docs/benchmark.md is the protocol).

    gimbal-gym benchmark --task paper-sine-dr --algo ppo --algo sac --variant plain \\
        --variant residual --seeds 5 --timesteps 300000 --out DIR [--backend ray]

Each (task, algo, variant, seed) run trains in a temporary directory, is evaluated on the
task's held-out instances and is then moved into ``DIR/runs/<task>__<algo>__<variant>__s<seed>``
in one rename, with its ``run.json`` (settings, evaluation, timings); a rerun with the same
settings skips finished runs, as ``gimbal-gym sweep`` skips finished cells. The reference
rows of each task (the zero action and the tuned PID, ADRC and PID-FF) are stored the same
way in ``DIR/references``.
``DIR`` then receives ``results.csv`` (one row per run), ``results.md`` (IQM and
stratified-bootstrap 95 % CIs over seeds with rliable, and the primary figures),
``performance_profile.png``, ``learning_curves.png`` and, for PPO-Lagrangian,
``lagrangian_cost.png`` (its episode cost against the limit).

Seeds: training run ``s`` seeds its instances ``s * TRAIN_SEED_STRIDE + i`` (i < num_envs),
which are always below ``VALIDATION_SEED_BASE < EVAL_SEED_BASE``; evaluation uses instances
``EVAL_SEED_BASE + i`` for i < 1000, one episode each, and the choice of the best
configuration uses only ``VALIDATION_SEED_BASE + i`` (i < 200).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import platform
import shlex
import shutil
import tempfile
import time
import tomllib
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import __version__
from gimbal_gym.cli._common import positive_int, require
from gimbal_gym.cli.settings import SettingsError, check_output_dir, check_scenario, write_atomic

__all__ = [
    "ALGOS",
    "EVAL_INSTANCES",
    "EVAL_SEED_BASE",
    "TRAIN_SEED_STRIDE",
    "VALIDATION_SEED_BASE",
    "VARIANTS",
    "BenchmarkConfig",
    "RunSpec",
    "add_benchmark",
    "evaluation_seeds",
    "run",
    "training_seeds",
]

#: ``--algo`` names and the class each trains.
ALGOS = ("ppo", "sac", "td3", "recurrent-ppo", "tqc", "crossq", "ppo-lagrangian")
#: ``--variant`` names: scenario overrides on top of the task.
VARIANTS: dict[str, dict[str, Any]] = {
    "plain": {},
    "residual": {"residual": "pid", "residual_scale": 0.1},
    "residual-integral": {"residual": "pid", "residual_scale": 0.1, "integral_error": True},
    "increment": {"action_mode": "increment"},
}
#: Instance seeds of training run s: s * TRAIN_SEED_STRIDE + i, i < num_envs <= stride.
TRAIN_SEED_STRIDE = 2**16
#: Training seeds s must be below this, so every training instance seed is < 2**31.
MAX_TRAIN_SEED = 2**15
#: First instance seed of the validation set (model selection only) and its size (or
#: the evaluation's, if that is smaller).
VALIDATION_SEED_BASE = 2**39
VALIDATION_INSTANCES = 200
#: First instance seed of the held-out evaluation set.
EVAL_SEED_BASE = 2**40
EVAL_INSTANCES = 1000
HYPERPARAMETERS_PATH = Path(__file__).resolve().parent.parent / "hyperparameters.toml"
REFERENCES = ("zero", "pid", "adrc", "pid-ff")
#: Their rows in the tables: the zero action and PID anchor the score, the other tuned
#: classical controllers are what a learned one has to beat.
REFERENCE_LABELS = {
    "zero": "zero action",
    "pid": "PID (tuned)",
    "adrc": "ADRC (tuned)",
    "pid-ff": "PID-FF (tuned)",
}
#: The figures each evaluation reports (means over instances and axes).
FIGURES = ("late_breach_rate", "rmse", "rms_voltage")


def training_seeds(seed: int, num_envs: int) -> NDArray[np.uint64]:
    """Instance seeds of training run ``seed`` (the batch's seed and the algorithm's).

    Raises:
        SettingsError: ``seed`` outside [0, MAX_TRAIN_SEED) or ``num_envs`` outside
            [1, TRAIN_SEED_STRIDE]: then the ranges could overlap.
    """
    if not 0 <= seed < MAX_TRAIN_SEED:
        raise SettingsError(f"training seed must be in [0, {MAX_TRAIN_SEED}), got {seed}")
    if not 1 <= num_envs <= TRAIN_SEED_STRIDE:
        raise SettingsError(f"num_envs must be in [1, {TRAIN_SEED_STRIDE}], got {num_envs}")
    first = seed * TRAIN_SEED_STRIDE
    return np.arange(first, first + num_envs, dtype=np.uint64)


def evaluation_seeds(count: int = EVAL_INSTANCES, base: int = EVAL_SEED_BASE) -> NDArray[np.uint64]:
    """Instance seeds of the held-out evaluation (or, with VALIDATION_SEED_BASE, validation) set."""
    return np.arange(base, base + count, dtype=np.uint64)


def hyperparameters(algo: str, path: Path = HYPERPARAMETERS_PATH) -> dict[str, Any]:
    """The ``[algo]`` table of the hyperparameter file."""
    with open(path, "rb") as f:
        table = tomllib.load(f)
    if algo not in table:
        raise SettingsError(f"{path}: no [{algo}] table")
    return dict(table[algo])


@dataclass(frozen=True)
class RunSpec:
    """One training run."""

    task: str
    algo: str
    variant: str
    seed: int
    timesteps: int
    num_envs: int
    cost_limit: float | None

    @property
    def name(self) -> str:
        return f"{self.task}__{self.algo}__{self.variant}__s{self.seed}"

    @property
    def overrides(self) -> dict[str, Any]:
        return dict(VARIANTS[self.variant])

    def meta(self) -> dict[str, Any]:
        """What decides the run's result (a stored run with other meta is redone)."""
        return {
            **asdict(self),
            "hyperparameters": hyperparameters(self.algo),
            "overrides": self.overrides,
            "eval_seeds": [EVAL_SEED_BASE, EVAL_INSTANCES],
            "validation_seeds": [VALIDATION_SEED_BASE, VALIDATION_INSTANCES],
        }


@dataclass
class BenchmarkConfig:
    """What ``gimbal-gym benchmark`` does (see the module docs)."""

    tasks: list[str]
    algos: list[str]
    variants: list[str]
    seeds: int
    timesteps: int
    out: Path
    first_seed: int = 0
    num_envs: int = 16
    cost_limit: float | None = None
    eval_instances: int = EVAL_INSTANCES
    backend: str = "local"
    ray_address: str | None = None
    plots: bool = True
    command: str = "gimbal-gym benchmark"


# ---------------------------------------------------------------------------------------
# Evaluation


def evaluate_policy(
    policy: Callable[[NDArray[np.float32]], Any],
    task: str,
    overrides: Mapping[str, Any],
    eval_instances: int,
) -> dict[str, Any]:
    """One episode of ``policy`` on each evaluation instance and, in the same batch (the
    instances are independent), each validation instance: per set, the mean episode
    return J under the task's reward and the primary figures (means over instances and
    axes). The validation figures are under ``"validation"``."""
    from gimbal_gym.agents import python_rollout
    from gimbal_gym.cli.stats import instance_metrics

    validation = min(VALIDATION_INSTANCES, eval_instances)
    seeds = np.concatenate(
        [evaluation_seeds(eval_instances), evaluation_seeds(validation, VALIDATION_SEED_BASE)]
    )
    returns = np.zeros(len(seeds))
    rollout = python_rollout(
        policy, task, seeds=seeds, num_threads=1, episode_return=returns, **overrides
    )
    values = instance_metrics(rollout)

    def figures(rows: slice) -> dict[str, Any]:
        result: dict[str, Any] = {"J": float(returns[rows].mean()), "instances": len(returns[rows])}
        for key in FIGURES:
            result[key] = float(np.mean(values[key][rows]))
        late = values["late_breach_rate"][rows]
        result["breach_free_fraction"] = float(np.mean(np.all(late == 0, axis=1)))
        return result

    return {**figures(slice(0, eval_instances)), "validation": figures(slice(eval_instances, None))}


def _reference_policy(name: str, dt: float) -> Callable[[NDArray[np.float32]], Any]:
    if name == "zero":
        return lambda obs: np.zeros((len(obs), 2), dtype=np.float32)
    from gimbal_gym.policies import ADRC, PID, PIDFF

    return {"pid": PID, "adrc": ADRC, "pid-ff": PIDFF}[name](dt=dt)


def reference_record(task: str, instances: int) -> dict[str, Any]:
    """The reference controllers on the task's evaluation and validation instances."""
    scenario, _ = check_scenario(task, {})
    record: dict[str, Any] = {"task": task, "scenario_in_effect": scenario}
    for name in REFERENCES:
        policy = _reference_policy(name, float(scenario["dt"]))
        # PID-FF reads the privileged carrier rate; the plants and seeds stay the same.
        overrides = getattr(policy, "scenario_overrides", {})
        record[name] = evaluate_policy(policy, task, overrides, instances)
    return record


def normalized_score(j: float, reference: Mapping[str, Any]) -> float:
    """(J - J_zero) / (J_PID - J_zero)."""
    zero, pid = reference["zero"]["J"], reference["pid"]["J"]
    return (j - zero) / (pid - zero)


# ---------------------------------------------------------------------------------------
# Training


def _policy_kwargs(algo: str, hp: dict[str, Any]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"net_arch": list(hp.pop("net_arch"))}
    if algo == "recurrent-ppo":
        kwargs["lstm_hidden_size"] = int(hp.pop("lstm_hidden_size"))
    return kwargs


def make_model(spec: RunSpec, env: Any, episode_steps: int) -> Any:
    """The untrained model of ``spec`` on ``env`` with the hyperparameter file's values."""
    hp = hyperparameters(spec.algo)
    # SB3 seeds the VecEnv with the algorithm's seed (instance i: seed + i), so the
    # algorithm's seed is the first of the run's training instance seeds.
    seed = int(training_seeds(spec.seed, spec.num_envs)[0])
    common: dict[str, Any] = {"seed": seed, "device": "cpu", "verbose": 0, "gamma": 0.99}
    policy_kwargs = _policy_kwargs(spec.algo, hp)
    if spec.algo == "ppo":
        from stable_baselines3 import PPO

        return PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "ppo-lagrangian":
        from gimbal_gym.lagrangian import PPOLagrangian

        if spec.cost_limit is None:
            raise SettingsError("--algo ppo-lagrangian needs --cost-limit")
        return PPOLagrangian(
            "MlpPolicy",
            env,
            cost_limit=spec.cost_limit,
            cost_window=episode_steps,
            policy_kwargs=policy_kwargs,
            **hp,
            **common,
        )
    if spec.algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO("MlpLstmPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "td3":
        from stable_baselines3 import TD3
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(hp.pop("action_noise_std"))
        noise = NormalActionNoise(np.zeros(2), np.full(2, std))
        return TD3(
            "MlpPolicy", env, action_noise=noise, policy_kwargs=policy_kwargs, **hp, **common
        )
    if spec.algo == "sac":
        from stable_baselines3 import SAC

        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "tqc":
        from sb3_contrib import TQC

        policy_kwargs["n_critics"] = int(hp.pop("n_critics"))
        policy_kwargs["n_quantiles"] = int(hp.pop("n_quantiles"))
        return TQC("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    if spec.algo == "crossq":
        from sb3_contrib import CrossQ

        return CrossQ("MlpPolicy", env, policy_kwargs=policy_kwargs, **hp, **common)
    raise SettingsError(f"--algo {spec.algo!r}: choose one of {', '.join(ALGOS)}")


def train_and_evaluate(
    spec: RunSpec, out: Path, eval_instances: int, show: bool = False
) -> dict[str, Any]:
    """Trains ``spec`` into ``out`` (model.zip, vecnormalize.pkl, train.json,
    learning_curve.csv/png) and evaluates it; returns the run record. Module-level so that
    Ray workers import it."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from gimbal_gym.agents import load_agent
    from gimbal_gym.cli.train import (
        MODEL_FILE,
        NORMALIZATION_FILE,
        TRAIN_FILE,
        _progress_callback,
        _write_curve,
        file_sha256,
    )
    from gimbal_gym.sb3 import GimbalSB3VecEnv

    torch.set_num_threads(1)
    seeds = training_seeds(spec.seed, spec.num_envs)
    base = GimbalSB3VecEnv(
        spec.task, num_envs=spec.num_envs, seed=int(seeds[0]), num_threads=1, **spec.overrides
    )
    episode_steps = int(base.batch.episode_steps)
    env = VecNormalize(VecMonitor(base), norm_obs=True, norm_reward=False, gamma=0.99)
    model = make_model(spec, env, episode_steps)
    callback = _progress_callback(spec.timesteps, show)
    started, started_cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=spec.timesteps, callback=callback)
    train_seconds = time.perf_counter() - started
    # On a shared machine the wall time also counts other processes' turns; the process's
    # CPU time is the budget that a rerun on one free core would take.
    train_cpu_seconds = time.process_time() - started_cpu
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
    record = {
        "command": f"gimbal-gym benchmark --task {spec.task} --algo {spec.algo} "
        f"--variant {spec.variant} --seeds 1 --first-seed {spec.seed} --timesteps {spec.timesteps}",
        "algo": spec.algo,
        "scenario": spec.task,
        "overrides": spec.overrides,
        "timesteps": int(model.num_timesteps),
        "num_envs": spec.num_envs,
        "seed": spec.seed,
        "instance_seeds": [int(seeds[0]), int(seeds[-1])],
        "hyperparameters": hyperparameters(spec.algo),
        "cost_limit": spec.cost_limit,
        "observation_shape": list(env.observation_space.shape or ()),
        "field_names": list(base.batch.field_names),
        "train_seconds": round(train_seconds, 1),
        "train_cpu_seconds": round(train_cpu_seconds, 1),
        "episodes": len(callback.episodes),
        "files": files,
        "sha256": {key: file_sha256(out / name) for key, name in files.items()},
        "versions": {
            "gimbal_gym": __version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
        "machine": f"{os.cpu_count()} CPUs, {platform.machine()}",
    }
    (out / TRAIN_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    env.close()
    started = time.perf_counter()
    agent = load_agent(out)
    evaluation = evaluate_policy(agent, spec.task, spec.overrides, eval_instances)
    validation = evaluation.pop("validation")
    return {
        "meta": spec.meta(),
        "train_seconds": round(train_seconds, 1),
        "train_cpu_seconds": round(train_cpu_seconds, 1),
        "eval_seconds": round(time.perf_counter() - started, 1),
        "timesteps": int(model.num_timesteps),
        "evaluation": evaluation,
        "validation": validation,
        "lagrangian": [list(h) for h in lagrangian] if lagrangian is not None else None,
        "curve": [list(e) for e in callback.episodes],
    }


def compute_run(
    spec: RunSpec, runs_dir: str, eval_instances: int, show: bool = False
) -> dict[str, Any]:
    """Trains and evaluates ``spec`` in a temporary directory under ``runs_dir`` and moves
    it into place in one rename, ``run.json`` last inside it."""
    final = Path(runs_dir) / spec.name
    tmp = Path(tempfile.mkdtemp(prefix=f".{spec.name}.", dir=runs_dir))
    try:
        record = train_and_evaluate(spec, tmp, eval_instances, show)
        write_atomic(tmp / "run.json", (json.dumps(record, indent=1) + "\n").encode())
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return record


def _read_json(path: Path, meta: dict[str, Any]) -> dict[str, Any] | None:
    try:
        record = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("meta") != json.loads(json.dumps(meta)):
        return None
    return record


# ---------------------------------------------------------------------------------------
# Orchestration


def validate(config: BenchmarkConfig) -> list[RunSpec]:
    """Every check before any training: names, sizes, seeds, tasks, the output directory.

    Raises:
        SettingsError, UnknownNameError, ScenarioError.
    """
    if not config.tasks or not config.algos or not config.variants:
        raise SettingsError("give at least one --task, --algo and --variant")
    for algo in config.algos:
        if algo not in ALGOS:
            raise SettingsError(f"--algo {algo!r}: choose one of {', '.join(ALGOS)}")
    for variant in config.variants:
        if variant not in VARIANTS:
            raise SettingsError(f"--variant {variant!r}: choose one of {', '.join(VARIANTS)}")
    if config.seeds < 1 or config.timesteps < 1 or config.eval_instances < 1:
        raise SettingsError("--seeds, --timesteps and --eval-instances must be >= 1")
    if "ppo-lagrangian" in config.algos and config.cost_limit is None:
        raise SettingsError("--algo ppo-lagrangian needs --cost-limit (mean episode cost)")
    if config.cost_limit is not None and not config.cost_limit >= 0:
        raise SettingsError(f"--cost-limit must be >= 0, got {config.cost_limit}")
    if config.backend not in ("local", "ray"):
        raise SettingsError(f"--backend {config.backend!r}: choose local or ray")
    training_seeds(config.first_seed + config.seeds - 1, config.num_envs)
    training_seeds(config.first_seed, config.num_envs)
    for task in config.tasks:
        for variant in config.variants:
            check_scenario(task, VARIANTS[variant])
    check_output_dir(config.out)
    return [
        RunSpec(
            task,
            algo,
            variant,
            seed,
            config.timesteps,
            config.num_envs,
            config.cost_limit if algo == "ppo-lagrangian" else None,
        )
        for task in config.tasks
        for algo in config.algos
        for variant in config.variants
        for seed in range(config.first_seed, config.first_seed + config.seeds)
    ]


def _references(config: BenchmarkConfig, log: Callable[[str], Any]) -> dict[str, dict[str, Any]]:
    ref_dir = Path(config.out) / "references"
    ref_dir.mkdir(exist_ok=True)
    refs = {}
    for task in config.tasks:
        path = ref_dir / f"{task}.json"
        meta = {
            "task": task,
            "instances": config.eval_instances,
            "references": list(REFERENCES),
            "gimbal_gym": __version__,
        }
        record = _read_json(path, meta)
        if record is None:
            log(f"evaluating the references on {task} ({config.eval_instances} instances)")
            record = {"meta": meta, **reference_record(task, config.eval_instances)}
            write_atomic(path, (json.dumps(record, indent=1) + "\n").encode())
        refs[task] = record
    return refs


def _run_ray(
    todo: Sequence[RunSpec],
    runs_dir: Path,
    config: BenchmarkConfig,
    done: Callable[[RunSpec, dict[str, Any]], None],
) -> None:
    import ray

    started = False
    if not ray.is_initialized():
        ray.init(address=config.ray_address, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(compute_run)
        pending = {
            remote.remote(spec, os.fspath(runs_dir), config.eval_instances): spec for spec in todo
        }
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                done(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()


def run(
    config: BenchmarkConfig,
    progress: Callable[..., Any] | None = None,
    log: Callable[[str], Any] = print,
) -> list[dict[str, Any]]:
    """Validates, runs what is not on disk yet, aggregates and writes the results; returns
    the rows of results.csv."""
    specs = validate(config)
    out = Path(config.out)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    refs = _references(config, log)
    for path in sorted((out / "references").glob("*.json")):
        refs.setdefault(path.stem, json.loads(path.read_text("utf-8")))
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for spec in specs:
        record = _read_json(runs_dir / spec.name / "run.json", spec.meta())
        if record is None or record["evaluation"]["instances"] != config.eval_instances:
            todo.append(spec)
        else:
            records[spec.name] = record
    if records:
        log(f"resuming: {len(records)} of {len(specs)} runs already done in {runs_dir}")
    bar = progress(total=len(todo), desc="benchmark", unit="run") if progress and todo else None

    def done(spec: RunSpec, record: dict[str, Any]) -> None:
        records[spec.name] = record
        if bar is not None:
            bar.set_postfix_str(spec.name, refresh=False)
            bar.update(1)

    try:
        if config.backend == "ray" and todo:
            _run_ray(todo, runs_dir, config, done)
        else:
            for spec in todo:
                if bar is not None:
                    bar.set_postfix_str(spec.name)
                done(
                    spec,
                    compute_run(
                        spec,
                        os.fspath(runs_dir),
                        config.eval_instances,
                        show=bar is None and progress is not None,
                    ),
                )
    finally:
        if bar is not None:
            bar.close()
    return write_results(out, refs, stored_runs(runs_dir), config, log)


def stored_runs(runs_dir: Path) -> list[dict[str, Any]]:
    """Every finished run in ``runs_dir`` (a run.json whose meta matches its current
    settings), in name order: the results cover all of them, so that invocations with
    different budgets or cost limits per task add to one directory."""
    records = []
    for path in sorted(runs_dir.glob("*/run.json")):
        try:
            record = json.loads(path.read_text("utf-8"))
            spec = RunSpec(**{k: record["meta"][k] for k in RunSpec.__dataclass_fields__})
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if path.parent.name == spec.name and _read_json(path, spec.meta()) is not None:
            records.append(record)
    return records


# ---------------------------------------------------------------------------------------
# Aggregation


def result_rows(
    refs: Mapping[str, Mapping[str, Any]], records: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """One row per run (and per reference policy): settings, J, normalized score, figures."""
    rows = []
    for task, ref in refs.items():
        for name in REFERENCES:
            e = ref[name]
            rows.append(
                {
                    "task": task,
                    "algo": name,
                    "variant": "reference",
                    "seed": "",
                    "timesteps": 0,
                    "train_seconds": 0.0,
                    "train_cpu_seconds": 0.0,
                    "J": e["J"],
                    "score": normalized_score(e["J"], ref),
                    "validation_score": normalized_score(
                        e["validation"]["J"],
                        {"zero": ref["zero"]["validation"], "pid": ref["pid"]["validation"]},
                    ),
                    **{k: e[k] for k in FIGURES},
                    "breach_free_fraction": e["breach_free_fraction"],
                }
            )
    for r in records:
        meta, ref = r["meta"], refs[r["meta"]["task"]]
        e, v = r["evaluation"], r["validation"]
        rows.append(
            {
                "task": meta["task"],
                "algo": meta["algo"],
                "variant": meta["variant"],
                "seed": meta["seed"],
                "timesteps": r["timesteps"],
                "train_seconds": r["train_seconds"],
                "train_cpu_seconds": r["train_cpu_seconds"],
                "J": e["J"],
                "score": normalized_score(e["J"], ref),
                "validation_score": normalized_score(
                    v["J"], {"zero": ref["zero"]["validation"], "pid": ref["pid"]["validation"]}
                ),
                **{k: e[k] for k in FIGURES},
                "breach_free_fraction": e["breach_free_fraction"],
            }
        )
    return rows


def _groups(
    rows: Sequence[Mapping[str, Any]],
) -> dict[tuple[str, str, str], list[Mapping[str, Any]]]:
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row["variant"] != "reference":
            groups.setdefault((row["task"], row["algo"], row["variant"]), []).append(row)
    return groups


def interval_estimates(scores: Sequence[float], reps: int = 2000) -> tuple[float, float, float]:
    """IQM of ``scores`` (one per training seed) and its stratified-bootstrap 95 % CI
    (rliable), with a fixed bootstrap seed so that the same runs give the same tables."""
    from rliable import library as rly
    from rliable import metrics

    data = {"x": np.asarray(scores, dtype=np.float64).reshape(-1, 1)}
    with warnings.catch_warnings():
        # rliable 1.2 takes only a RandomState, which its bootstrap library (arch) deprecates.
        warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
        point, interval = rly.get_interval_estimates(
            data,
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            random_state=np.random.RandomState(0),
        )
    return float(point["x"][0]), float(interval["x"][0][0]), float(interval["x"][1][0])


def _fmt(value: float, spec: str = ".3f") -> str:
    return "n/a" if value is None or not math.isfinite(value) else format(value, spec)


def summary_markdown(
    refs: Mapping[str, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    config: BenchmarkConfig | None = None,
) -> str:
    """results.md: per task, the references and every (algo, variant) over its seeds."""
    lines = [
        "# gimbal-gym benchmark results",
        "",
        "Generated by `gimbal-gym benchmark` from the runs in this directory (do not edit by "
        "hand). Protocol: docs/benchmark.md. Score = (J - J_zero) / (J_PID - J_zero) on the "
        f"task's default reward over {EVAL_INSTANCES if config is None else config.eval_instances} "
        "held-out instances (seeds from 2^40); IQM and stratified-bootstrap 95 % CI over "
        "training seeds (rliable). Breach rate after 0.5 s, RMSE and RMS voltage are means "
        "over instances and axes, then the median over seeds.",
        "",
    ]
    groups = _groups(rows)
    for task in refs:
        lines += [f"## {task}", ""]
        lines.append(
            "| controller | seeds | steps per run | train CPU min per run | score IQM [95 % CI] "
            "| best seed score | breach rate after 0.5 s | RMSE (rad/s) | RMS voltage (V) |"
        )
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            if row["task"] == task and row["variant"] == "reference":
                label = REFERENCE_LABELS[row["algo"]]
                lines.append(
                    f"| {label} | - | - | - | {_fmt(row['score'])} | - | "
                    f"{_fmt(row['late_breach_rate'], '.4f')} | {_fmt(row['rmse'], '.4g')} | "
                    f"{_fmt(row['rms_voltage'], '.3f')} |"
                )
        for (t, algo, variant), members in groups.items():
            if t != task:
                continue
            scores = [m["score"] for m in members]
            iqm, low, high = (
                interval_estimates(scores) if len(scores) > 1 else (scores[0], math.nan, math.nan)
            )
            med = {k: float(np.median([m[k] for m in members])) for k in FIGURES}
            label = algo if variant == "plain" else f"{algo} ({variant})"
            lines.append(
                f"| {label} | {len(members)} | {members[0]['timesteps']} | "
                f"{np.median([m['train_cpu_seconds'] for m in members]) / 60:.1f} | "
                f"{_fmt(iqm)} [{_fmt(low)}, {_fmt(high)}] | {_fmt(max(scores))} | "
                f"{_fmt(med['late_breach_rate'], '.4f')} | {_fmt(med['rmse'], '.4g')} | "
                f"{_fmt(med['rms_voltage'], '.3f')} |"
            )
        lines.append("")
        best = best_run(rows, task)
        if best is not None:
            pid = next(r for r in rows if r["task"] == task and r["algo"] == "pid")
            lines += [target_line(task, best, pid), ""]
    return "\n".join(lines)


#: The benchmark's target per task: (what, check(agent row, PID row)).
TARGETS: dict[str, tuple[str, Callable[[Mapping[str, Any], Mapping[str, Any]], bool]]] = {
    "paper-sine-dr": (
        "breach rate after 0.5 s <= half PID's at RMS voltage <= 2x PID's",
        lambda a, p: (
            a["late_breach_rate"] <= 0.5 * p["late_breach_rate"]
            and a["rms_voltage"] <= 2.0 * p["rms_voltage"]
        ),
    ),
    "paper-step-dr": (
        "no breach after 0.5 s and RMSE <= 1.5x PID's",
        lambda a, p: a["late_breach_rate"] == 0.0 and a["rmse"] <= 1.5 * p["rmse"],
    ),
}


def best_run(rows: Sequence[Mapping[str, Any]], task: str) -> Mapping[str, Any] | None:
    """The task's learned run with the highest validation score (never the evaluation's)."""
    runs = [r for r in rows if r["task"] == task and r["variant"] != "reference"]
    return max(runs, key=lambda r: r["validation_score"], default=None)


def target_line(task: str, best: Mapping[str, Any], pid: Mapping[str, Any]) -> str:
    """The best run (by validation score) on the held-out figures against the target."""
    name = f"{best['algo']} ({best['variant']}) seed {best['seed']}"
    text = (
        f"Best run by validation score: **{name}**: score {_fmt(best['score'])}, breach rate "
        f"after 0.5 s {_fmt(best['late_breach_rate'], '.4f')} (PID "
        f"{_fmt(pid['late_breach_rate'], '.4f')}), RMSE {_fmt(best['rmse'], '.4g')} (PID "
        f"{_fmt(pid['rmse'], '.4g')}), RMS voltage {_fmt(best['rms_voltage'], '.3f')} V (PID "
        f"{_fmt(pid['rms_voltage'], '.3f')} V)."
    )
    if task in TARGETS:
        what, check = TARGETS[task]
        text += f" Target ({what}): **{'met' if check(best, pid) else 'not met'}**."
    return text


def export_best(runs_dir: Path, rows: Sequence[Mapping[str, Any]], dest: Path) -> list[Path]:
    """Copies each task's best run (validation score) to ``dest/<algo>-<variant>-<task>``:
    model, normalization, train.json and learning curve, loadable as ``sb3:PATH``."""
    written = []
    for task in sorted({r["task"] for r in rows}):
        best = best_run(rows, task)
        if best is None:
            continue
        source = runs_dir / f"{task}__{best['algo']}__{best['variant']}__s{best['seed']}"
        target = dest / f"{best['algo']}-{best['variant']}-{task}"
        target.mkdir(parents=True, exist_ok=True)
        for name in (
            "model.zip",
            "vecnormalize.pkl",
            "train.json",
            "learning_curve.csv",
            "learning_curve.png",
        ):
            shutil.copy2(source / name, target / name)
        written.append(target)
    return written


def write_results(
    out: Path,
    refs: Mapping[str, Mapping[str, Any]],
    records: Sequence[Mapping[str, Any]],
    config: BenchmarkConfig | None,
    log: Callable[[str], Any] = print,
    plots: bool = True,
) -> list[dict[str, Any]]:
    """results.csv, results.md and the plots from the references and run records."""
    rows = result_rows(refs, records)
    buffer = []
    columns = list(rows[0]) if rows else []
    with tempfile.NamedTemporaryFile("w", delete=False, dir=out, suffix=".csv", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
        buffer.append(f.name)
    os.replace(buffer[0], out / "results.csv")
    text = summary_markdown(refs, rows, config)
    write_atomic(out / "results.md", (text + "\n").encode())
    if plots and (config is None or config.plots) and records:
        plot_performance_profile(rows, out / "performance_profile.png")
        plot_learning_curves(records, out / "learning_curves.png")
        if any(r["meta"]["algo"] == "ppo-lagrangian" for r in records):
            plot_lagrangian(records, out / "lagrangian_cost.png")
    log(text)
    log(f"wrote {out / 'results.md'}, results.csv and the plots")
    return rows


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_performance_profile(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """rliable performance profiles of the normalized score, one panel per task: the
    fraction of runs scoring above tau, with stratified-bootstrap 95 % bands."""
    from rliable import library as rly

    plt = _pyplot()
    groups = _groups(rows)
    tasks = sorted({t for t, _, _ in groups})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        data = {
            (algo if variant == "plain" else f"{algo} ({variant})"): np.array(
                [[m["score"]] for m in members]
            )
            for (t, algo, variant), members in groups.items()
            if t == task
        }
        all_scores = np.concatenate([v.ravel() for v in data.values()])
        low = min(0.0, float(np.nanmin(all_scores)))
        high = max(1.2, float(np.nanmax(all_scores)))
        taus = np.linspace(low, high, 101)
        profiles, cis = rly.create_performance_profile(data, taus, reps=500)
        for i, (name, profile) in enumerate(profiles.items()):
            ax.plot(taus, profile, label=name, color=f"C{i % 10}")
            ax.fill_between(taus, cis[name][0], cis[name][1], alpha=0.15, color=f"C{i % 10}")
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_title(f"{task}: runs with score > tau (PID = 1, dashed)", fontsize=9)
        ax.set_xlabel("normalized score tau")
        ax.set_ylabel("fraction of runs")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_learning_curves(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Episode return against environment steps, median over seeds per configuration."""
    plt = _pyplot()
    tasks = sorted({r["meta"]["task"] for r in records})
    fig, axes = plt.subplots(1, len(tasks), figsize=(6 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        configs: dict[str, list[Any]] = {}
        for r in records:
            m = r["meta"]
            if m["task"] == task and r["curve"]:
                label = m["algo"] if m["variant"] == "plain" else f"{m['algo']} ({m['variant']})"
                configs.setdefault(label, []).append(np.asarray(r["curve"], dtype=np.float64))
        for i, (label, curves) in enumerate(sorted(configs.items())):
            for j, c in enumerate(curves):
                ax.plot(
                    c[:, 0],
                    c[:, 1],
                    ".-",
                    ms=2,
                    lw=0.6,
                    alpha=0.6,
                    color=f"C{i % 10}",
                    label=label if j == 0 else None,
                )
        ax.set_title(f"{task}: training episode return (each seed)", fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return")
        ax.grid(alpha=0.3)
        if configs:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no training episode finished", ha="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_lagrangian(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    """PPO-Lagrangian: episode cost J_c against its limit, and the multiplier, per seed."""
    plt = _pyplot()
    lag = [r for r in records if r["meta"]["algo"] == "ppo-lagrangian" and r["lagrangian"]]
    tasks = sorted({r["meta"]["task"] for r in lag})
    fig, axes = plt.subplots(
        2, len(tasks), figsize=(6 * len(tasks), 6), squeeze=False, sharex="col"
    )
    for col, task in enumerate(tasks):
        top, bottom = axes[0][col], axes[1][col]
        limit = None
        for i, r in enumerate(x for x in lag if x["meta"]["task"] == task):
            h = np.asarray(r["lagrangian"], dtype=np.float64)
            limit = r["meta"]["cost_limit"]
            top.plot(h[:, 0], h[:, 1], color=f"C{i}", lw=1, label=f"seed {r['meta']['seed']}")
            bottom.plot(h[:, 0], h[:, 2], color=f"C{i}", lw=1)
        if limit is not None:
            top.axhline(limit, color="k", ls="--", lw=1, label=f"limit {limit:g}")
        top.set_title(f"{task}: PPO-Lagrangian episode cost (breached axis-samples)", fontsize=9)
        top.set_ylabel("mean episode cost J_c")
        top.set_yscale("symlog", linthresh=10)
        top.grid(alpha=0.3)
        top.legend(fontsize=7)
        bottom.set_ylabel("Lagrange multiplier")
        bottom.set_xlabel("environment steps")
        bottom.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# Command line


def add_benchmark(subparsers: Any) -> None:
    """Registers ``gimbal-gym benchmark``."""
    parser = subparsers.add_parser(
        "benchmark",
        help="train, evaluate by the protocol and aggregate learned controllers",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--task", action="append", required=True, help="scenario (repeatable)")
    parser.add_argument("--algo", action="append", required=True, choices=ALGOS, help="repeatable")
    parser.add_argument(
        "--variant", action="append", choices=list(VARIANTS), help="repeatable (default plain)"
    )
    parser.add_argument(
        "--seeds", type=positive_int, required=True, help="training seeds per configuration"
    )
    parser.add_argument("--first-seed", type=int, default=0, help="first training seed (default 0)")
    parser.add_argument(
        "--timesteps", type=positive_int, required=True, help="environment steps per run"
    )
    parser.add_argument("--num-envs", type=positive_int, default=16, help="instances per run (16)")
    parser.add_argument(
        "--cost-limit", type=float, default=None, help="PPO-Lagrangian's mean episode cost limit"
    )
    parser.add_argument(
        "--eval-instances",
        type=positive_int,
        default=EVAL_INSTANCES,
        help=f"held-out instances (default {EVAL_INSTANCES}, the protocol's)",
    )
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--ray-address", default=None)
    parser.add_argument(
        "--export-best",
        type=Path,
        default=None,
        help="copy each task's best run (by validation score) into this directory",
    )
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--out", type=Path, required=True)

    def handler(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        modules = ["stable_baselines3", "torch", "rliable", "matplotlib"]
        if set(args.algo) & {"recurrent-ppo", "tqc", "crossq"}:
            modules.append("sb3_contrib")
        require("gimbal-gym benchmark", "benchmark", *modules)
        if args.backend == "ray":
            require("--backend ray", "ray", "ray", instead="--backend local")

        config = BenchmarkConfig(
            tasks=args.task,
            algos=args.algo,
            variants=args.variant or ["plain"],
            seeds=args.seeds,
            timesteps=args.timesteps,
            out=args.out,
            first_seed=args.first_seed,
            num_envs=args.num_envs,
            cost_limit=args.cost_limit,
            eval_instances=args.eval_instances,
            backend=args.backend,
            ray_address=args.ray_address,
            plots=not args.no_plots,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        rows = run(config, progress=None if args.no_progress else tqdm)
        if args.export_best is not None:
            for path in export_best(Path(args.out) / "runs", rows, args.export_best):
                print(f"best run copied to {path}")
        return 0

    parser.set_defaults(handler=handler)
