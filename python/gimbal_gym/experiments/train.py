"""``gimbal-gym train``: a stable-baselines3 agent (PPO or SAC, or SBX's JAX version of
PPO, SAC, TD3, TQC or CrossQ) on :class:`GimbalSB3VecEnv`, or a policy search (CMA-ES,
ARS) over the weights of the Rust MLP.

    gimbal-gym train --algo ppo --scenario paper-step-dr --timesteps 1000000 --out DIR
    gimbal-gym train --algo sbx-ppo --scenario paper-step-dr --timesteps 1000000 --out DIR
    gimbal-gym train --algo ars --scenario sine-random --timesteps 20000000 --out DIR

``--algo sbx-*`` (:mod:`gimbal_gym.sbx_learners`, the ``[sbx]`` extra) takes the same
options and writes the same files as its torch twin (sbx-ppo as ppo; the off-policy ones as
sac); ``train.json`` records the algorithm, which is how ``--policy sb3:DIR`` loads it.

``--algo cma-es`` and ``--algo ars`` (:mod:`gimbal_gym.search`) train on the instances
``seed + i`` (i < num_envs), select on the benchmark's validation instances, and write
``policy.npz`` (:class:`gimbal_gym.policies.MLP`), ``train.json`` and ``learning_curve.csv``
and ``.png`` (validation return against environment steps); ``--policy mlp:DIR`` evaluates
it.

The batch is ``VecNormalize(VecMonitor(GimbalSB3VecEnv(...)))``: observations are normalized
with running statistics (rates, torques and the envelope bound span orders of magnitude;
time runs to 5 s), rewards are left as they are by default (the envelope reward is already
in [-effort_penalty, 1]). ``DIR`` receives:

* ``model.zip``: the SB3 model (``PPO.load`` / ``SAC.load``; ``sbx.PPO.load`` ...);
* ``vecnormalize.pkl``: the observation statistics (``VecNormalize.load``); evaluation
  freezes them (``training = False``);
* ``train.json``: the exact command, scenario, overrides, hyperparameters, timesteps,
  wall time, package versions and SHA-256 of both files;
* ``learning_curve.csv`` and ``learning_curve.png``: return and cost (breached axis-samples)
  of every finished training episode against environment steps.

``gimbal-gym evaluate --policy sb3:DIR`` loads the directory. Importing this module does
not import torch; :func:`run` does.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gimbal_gym import __version__
from gimbal_gym.envs import new_env_batch
from gimbal_gym.experiments.extras import require
from gimbal_gym.experiments.settings import SettingsError, check_output_dir, check_scenario
from gimbal_gym.figures import pyplot
from gimbal_gym.sbx_learners import SBX_ALGOS, SBX_EXTRA, SBX_MODULES, sbx_class, torch_twin
from gimbal_gym.sbx_learners import versions as sbx_versions
from gimbal_gym.seeds import DEFAULT_SEEDS

__all__ = [
    "ALGOS",
    "MODEL_FILE",
    "NORMALIZATION_FILE",
    "POLICY_FILE",
    "SEARCH_ALGOS",
    "TRAIN_FILE",
    "TrainConfig",
    "file_sha256",
    "run",
    "validate",
]

#: Algorithms ``--algo`` accepts: SB3's (continuous actions), the policy searches, and
#: SBX's JAX learners (:mod:`gimbal_gym.sbx_learners`, the ``[sbx]`` extra).
ALGOS = ("ppo", "sac", "cma-es", "ars", *SBX_ALGOS)
#: The policy searches of :mod:`gimbal_gym.search`, which train an MLP and need no torch.
SEARCH_ALGOS = ("cma-es", "ars")
#: The file of a searched MLP (:meth:`gimbal_gym.policies.MLP.save`).
POLICY_FILE = "policy.npz"
#: Files written into the output directory.
MODEL_FILE = "model.zip"
NORMALIZATION_FILE = "vecnormalize.pkl"
TRAIN_FILE = "train.json"


@dataclass
class TrainConfig:
    """What ``gimbal-gym train`` does.

    Attributes:
        algo: "ppo" or "sac".
        scenario: a name in ``envs/`` or a path to a ``.toml`` file.
        timesteps: environment steps to train for (one instance, one 1 ms period each).
        out: output directory.
        overrides: scenario keys replacing the file's values.
        num_envs: instances stepped together.
        seed: seed of the batch (instance i: seed + i) and of the algorithm.
        num_threads: physics threads (None: all cores).
        torch_threads: torch's intra-op threads (1 keeps a shared machine responsive and
            the run reproducible).
        net_arch: hidden layer sizes of the policy and value (or Q) networks.
        learning_rate: Adam step size.
        gamma: discount per control period (0.99: a horizon of about 0.1 s).
        n_steps: PPO steps per instance per update.
        batch_size: minibatch size.
        normalize: wrap in VecNormalize (observations).
        norm_reward: VecNormalize also scales rewards.
        log_std_init: initial log standard deviation of the Gaussian policy (None: the
            algorithm's default, 0 for PPO: a standard deviation of a whole u_max, -3 for
            SAC); lower values explore with smaller voltage noise per 1 ms period.
        command: the command line, recorded in train.json.
    """

    algo: str
    scenario: str
    timesteps: int
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 16
    seed: int = DEFAULT_SEEDS["train"]
    num_threads: int | None = None
    torch_threads: int = 1
    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 1e-3
    gamma: float = 0.99
    n_steps: int = 256
    batch_size: int = 512
    normalize: bool = True
    norm_reward: bool = False
    log_std_init: float | None = None
    #: The policy search's settings (cma-es, ars; None: gimbal_gym.search's defaults; the
    #: command line starts from the hyperparameter file's table).
    search: Any = None
    command: str = "gimbal-gym train"


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def provenance(out: Path, files: Mapping[str, str], algo: str = "") -> dict[str, Any]:
    """The end of a train.json: the SHA-256 of each of ``files`` (key to name in ``out``),
    the package versions (sbx's and jax's too for an SBX ``algo``) and the machine."""
    import stable_baselines3
    import torch

    return {
        "sha256": {key: file_sha256(out / name) for key, name in files.items()},
        "versions": {
            "gimbal_gym": __version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            **(sbx_versions() if algo in SBX_ALGOS else {}),
            "python": platform.python_version(),
        },
        "machine": f"{os.cpu_count()} CPUs, {platform.machine()}",
    }


def validate(config: TrainConfig) -> dict[str, Any]:
    """Checks everything before training; returns the scenario in effect.

    Raises:
        SettingsError: unknown algorithm, bad sizes, unwritable output directory.
        UnknownNameError, ScenarioError: a bad scenario, key or value.
    """
    if config.algo not in ALGOS:
        raise SettingsError(f"--algo {config.algo!r}: choose one of {', '.join(ALGOS)}")
    if config.algo in SBX_ALGOS:
        require(
            f"gimbal-gym train --algo {config.algo}",
            SBX_EXTRA,
            *SBX_MODULES,
            "stable_baselines3",
            "torch",
            "matplotlib",
        )
    if config.log_std_init is not None and torch_twin(config.algo) == "td3":
        raise SettingsError("--log-std-init: TD3's policy is deterministic (no log std)")
    for name in ("timesteps", "num_envs", "torch_threads", "n_steps", "batch_size"):
        if getattr(config, name) < 1:
            raise SettingsError(f"{name} must be >= 1, got {getattr(config, name)}")
    if not config.net_arch or min(config.net_arch) < 1:
        raise SettingsError(f"net_arch must be positive layer sizes, got {config.net_arch}")
    if not 0.0 < config.gamma <= 1.0 or not config.learning_rate > 0.0:
        raise SettingsError("gamma must be in (0, 1] and learning_rate > 0")
    scenario, _ = check_scenario(config.scenario, config.overrides)
    check_output_dir(config.out)
    return scenario


def short_budget_warning(config: TrainConfig) -> str | None:
    """A warning when ``config.timesteps`` is shorter than one episode of every instance
    (episode steps times num_envs), so that no episode may finish and the learning curve
    stays empty; None otherwise."""
    batch = new_env_batch(
        config.scenario, config.overrides, num_envs=1, num_threads=1, autoreset="same_step", seed=0
    )
    one_episode = int(batch.episode_steps) * config.num_envs
    if config.timesteps >= one_episode:
        return None
    return (
        f"warning: --timesteps {config.timesteps} is shorter than one episode of the "
        f"{config.num_envs} instances ({batch.episode_steps} steps each, {one_episode} in "
        "all): episodes end only early (a breach with terminate_on_breach, a fault), so "
        "the learning curve may stay empty"
    )


def _progress_callback(total: int, show: bool) -> Any:
    """An SB3 callback: a tqdm bar over environment steps, and every finished episode's
    return, length and cost (the sum of ``info["cost"]``) in ``.episodes``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes: list[tuple[int, float, int, float]] = []
            self._cost: Any = None
            self._bar: Any = None

        def _on_training_start(self) -> None:
            self._cost = np.zeros(self.training_env.num_envs)
            if show:
                from tqdm import tqdm

                self._bar = tqdm(total=total, desc="train", unit="step", unit_scale=True)

        def _on_step(self) -> bool:
            infos = self.locals["infos"]
            dones = self.locals["dones"]
            self._cost += [info.get("cost", 0.0) for info in infos]
            for i in np.flatnonzero(dones):
                episode = infos[i].get("episode")
                if episode is not None:
                    self.episodes.append(
                        (self.num_timesteps, float(episode["r"]), int(episode["l"]), self._cost[i])
                    )
                self._cost[i] = 0.0
            if self._bar is not None:
                self._bar.update(min(self.training_env.num_envs, total - self._bar.n))
                if dones.any():
                    recent = self.episodes[-self.training_env.num_envs :]
                    self._bar.set_postfix(
                        episode_return=f"{np.mean([e[1] for e in recent]):.4g}",
                        episode_cost=f"{np.mean([e[3] for e in recent]):.4g}",
                        refresh=False,
                    )
            return True

        def _on_training_end(self) -> None:
            if self._bar is not None:
                self._bar.close()

    return Progress()


def _make_model(config: TrainConfig, env: Any) -> Any:
    """PPO or SAC from the command line's settings; an SBX algorithm with the settings of
    its torch twin (sbx-ppo as ppo; sbx-td3, sbx-tqc and sbx-crossq as sac: the same
    options, the rest each class's defaults)."""
    from stable_baselines3 import PPO, SAC

    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch)}
    if config.log_std_init is not None:
        policy_kwargs["log_std_init"] = config.log_std_init
    common: dict[str, Any] = {
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "batch_size": config.batch_size,
        "policy_kwargs": policy_kwargs,
        "device": "cpu",
        "seed": config.seed,
        "verbose": 0,
    }
    cls = sbx_class(config.algo) if config.algo in SBX_ALGOS else None
    if torch_twin(config.algo) == "ppo":
        return (cls or PPO)("MlpPolicy", env, n_steps=config.n_steps, ent_coef=0.0, **common)
    learning_starts = min(1000, config.timesteps // 2)
    return (cls or SAC)("MlpPolicy", env, learning_starts=learning_starts, **common)


def _hyperparameters(config: TrainConfig) -> dict[str, Any]:
    names = [
        "net_arch",
        "learning_rate",
        "gamma",
        "batch_size",
        "normalize",
        "norm_reward",
        "log_std_init",
    ]
    if torch_twin(config.algo) == "ppo":
        names.append("n_steps")
    values = {name: getattr(config, name) for name in names}
    values["net_arch"] = list(config.net_arch)
    return values


def _write_curve(episodes: list[tuple[int, float, int, float]], out: Path, title: str) -> None:
    with open(out / "learning_curve.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["timesteps", "episode_return", "episode_length", "episode_cost"])
        writer.writerows(episodes)
    plt = pyplot()

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if episodes:
        steps = np.array([e[0] for e in episodes], dtype=np.float64)
        returns = np.array([e[1] for e in episodes])
        costs = np.array([e[3] for e in episodes])
        for ax, values, label in (
            (top, returns, "episode return"),
            (bottom, costs, "episode cost\n(breached axis-samples)"),
        ):
            ax.plot(steps, values, ".", markersize=3, alpha=0.4, color="C0")
            window = max(1, len(values) // 20)
            smooth = np.convolve(values, np.ones(window) / window, mode="valid")
            ax.plot(steps[window - 1 :], smooth, color="C1", label=f"mean of {window}")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    else:
        top.text(0.5, 0.5, "no episode finished", ha="center", transform=top.transAxes)
    bottom.set_xlabel("environment steps")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=80)
    plt.close(fig)


def search_provenance(out: Path, files: Mapping[str, str]) -> dict[str, Any]:
    """:func:`provenance` of a searched MLP (no torch)."""
    import cmaes

    return {
        "sha256": {key: file_sha256(out / name) for key, name in files.items()},
        "versions": {
            "gimbal_gym": __version__,
            "cmaes": cmaes.__version__ if hasattr(cmaes, "__version__") else "unknown",
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        "machine": f"{os.cpu_count()} CPUs, {platform.machine()}",
    }


def write_search_curve(curve: list[tuple[int, int, float, float]], out: Path, title: str) -> None:
    """``learning_curve.csv`` and ``.png`` of a policy search: the mean training return of
    each validated iteration's candidates and the validation return, per environment step."""
    with open(out / "learning_curve.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["iteration", "timesteps", "train_return", "validation_return"])
        writer.writerows(curve)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if curve:
        steps = [c[1] for c in curve]
        ax.plot(steps, [c[2] for c in curve], ".-", label="training candidates (mean)")
        ax.plot(steps, [c[3] for c in curve], ".-", label="validation")
        ax.legend(fontsize=8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=80)
    plt.close(fig)


def run_search(
    config: TrainConfig, progress: bool = True, log: Callable[[str], Any] = print
) -> Path:
    """``--algo cma-es`` / ``ars``: the search of :mod:`gimbal_gym.search` on the instances
    ``seed + i`` (i < num_envs), selected on the benchmark's validation instances; writes
    policy.npz, train.json and the learning curve. Returns the path of policy.npz."""
    from gimbal_gym.experiments.benchmark.protocol import (
        VALIDATION_INSTANCES,
        VALIDATION_SEED_BASE,
        evaluation_seeds,
    )
    from gimbal_gym.experiments.extras import progress_bar
    from gimbal_gym.search import SearchSettings, describe, search

    settings = config.search or SearchSettings(config.algo)
    out = Path(config.out)
    seeds = np.arange(config.seed, config.seed + config.num_envs, dtype=np.uint64)
    started, started_cpu = time.perf_counter(), time.process_time()
    result = search(
        config.scenario,
        config.overrides,
        settings,
        seeds,
        evaluation_seeds(VALIDATION_INSTANCES, VALIDATION_SEED_BASE),
        config.timesteps,
        seed=config.seed,
        num_threads=config.num_threads,
        progress=progress_bar(progress),
    )
    seconds = time.perf_counter() - started
    cpu_seconds = time.process_time() - started_cpu
    result.policy.save(out / POLICY_FILE)
    files = {"policy": POLICY_FILE}
    write_search_curve(
        result.curve, out, f"{config.algo} on {config.scenario}, {config.num_envs} instances"
    )
    record = {
        "command": config.command,
        "algo": config.algo,
        "scenario": os.fspath(config.scenario),
        "overrides": config.overrides,
        "timesteps": result.timesteps,
        "num_envs": config.num_envs,
        "seed": config.seed,
        "hyperparameters": describe(settings),
        "sizes": result.policy.sizes,
        "iterations": result.iterations,
        "best_iteration": result.best_iteration,
        "validation_seeds": [VALIDATION_SEED_BASE, VALIDATION_INSTANCES],
        "train_seconds": round(seconds, 1),
        "train_cpu_seconds": round(cpu_seconds, 1),
        "files": files,
        **search_provenance(out, files),
    }
    (out / TRAIN_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    log(
        f"searched {config.algo} for {result.timesteps} steps in {seconds:.0f} s "
        f"(best validation at iteration {result.best_iteration} of {result.iterations}); "
        f"wrote {out / POLICY_FILE}, {TRAIN_FILE}, learning_curve.png"
    )
    return out / POLICY_FILE


def run(config: TrainConfig, progress: bool = True, log: Callable[[str], Any] = print) -> Path:
    """Validates, trains and writes the output directory (see the module docs); returns
    the path of ``model.zip`` (``policy.npz`` for a policy search)."""
    validate(config)
    if config.algo in SEARCH_ALGOS:
        return run_search(config, progress, log)
    if (warning := short_budget_warning(config)) is not None:
        log(warning)
    import torch
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from gimbal_gym.sb3 import GimbalSB3VecEnv

    out = Path(config.out)
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        env: Any = VecMonitor(
            GimbalSB3VecEnv(
                config.scenario,
                num_envs=config.num_envs,
                seed=config.seed,
                num_threads=config.num_threads,
                **config.overrides,
            )
        )
        if config.normalize:
            env = VecNormalize(
                env, norm_obs=True, norm_reward=config.norm_reward, gamma=config.gamma
            )
        model = _make_model(config, env)
        callback = _progress_callback(config.timesteps, progress)
        started = time.perf_counter()
        model.learn(total_timesteps=config.timesteps, callback=callback)
        seconds = time.perf_counter() - started
    finally:
        torch.set_num_threads(torch_threads)
    model.save(out / MODEL_FILE)
    files = {"model": MODEL_FILE}
    if config.normalize:
        env.save(out / NORMALIZATION_FILE)
        files["normalization"] = NORMALIZATION_FILE
    else:
        (out / NORMALIZATION_FILE).unlink(missing_ok=True)
    _write_curve(
        callback.episodes,
        out,
        f"{config.algo.upper()} on {config.scenario}, {config.num_envs} instances",
    )
    record = {
        "command": config.command,
        "algo": config.algo,
        "scenario": os.fspath(config.scenario),
        "overrides": config.overrides,
        "timesteps": int(model.num_timesteps),
        "num_envs": config.num_envs,
        "seed": config.seed,
        "hyperparameters": _hyperparameters(config),
        "observation_shape": list(env.observation_space.shape),
        "field_names": env.get_attr("field_names", [0])[0],
        "train_seconds": round(seconds, 1),
        "episodes": len(callback.episodes),
        "final_episode_return_mean": _tail_mean([e[1] for e in callback.episodes]),
        "final_episode_cost_mean": _tail_mean([e[3] for e in callback.episodes]),
        "files": files,
        **provenance(out, files, config.algo),
    }
    (out / TRAIN_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    log(
        f"trained {config.algo.upper()} for {model.num_timesteps} steps in {seconds:.0f} s; "
        f"wrote {out / MODEL_FILE}, {', '.join(n for n in files.values() if n != MODEL_FILE)}"
        f"{', ' if len(files) > 1 else ''}{TRAIN_FILE}, learning_curve.png"
    )
    override_args = "".join(f" --set {k}={_toml(v)}" for k, v in config.overrides.items())
    log(
        "evaluate it against PPC and PID with:\n"
        f"  gimbal-gym evaluate --scenario {config.scenario}{override_args} --policy ppc "
        f"--policy pid --policy sb3:{out} --out {out / 'evaluate'}"
    )
    return out / MODEL_FILE


def _tail_mean(values: list[float]) -> float | None:
    """Mean of the last tenth of ``values`` (at least one), None when empty."""
    if not values:
        return None
    tail = values[-max(1, len(values) // 10) :]
    return round(float(np.mean(tail)), 6)


def _toml(value: Any) -> str:
    """A value as ``--set`` takes it back."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "'{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}'"
    if isinstance(value, str):
        return value
    return repr(value)
