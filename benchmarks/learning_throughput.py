"""Learning throughput: environment steps per CPU-second and per wall-second of the
benchmark's gradient learners on ``GimbalSB3VecEnv``, with the wall time split into the
simulator, the rest of the rollout collection (policy inference, wrappers, buffers) and
the gradient updates; every configuration measured side by side in one process,
``--rounds`` rounds in turn, medians reported.

    python benchmarks/learning_throughput.py [--task paper-sine-dr] [--rounds 3]
                                             [--out docs/benchmark]

The configurations (:data:`CONFIGS`) are today's benchmark settings (the hyperparameter
file's ``[ppo]`` and ``[sac]`` tables at 16 instances) beside the same algorithms on large
batches, each in SB3's torch implementation and in SBX's JAX one (``sbx-ppo``,
``sbx-sac``: the ``[sbx-*]`` tables, equal to the torch ones, and the same changes for the
large batches). Large-batch PPO follows Rudin et al., "Learning to Walk in Minutes Using
Massively Parallel Deep Reinforcement Learning" (CoRL 2021, legged_gym's PPO settings:
thousands of instances, a short rollout of 24 steps per instance, 4 minibatches, 5 epochs):
here 1024 instances x 32 steps, 4 minibatches of 8192, 5 epochs. Large-batch SAC keeps
one gradient step per vector step (SB3's ``train_freq = 1``, ``gradient_steps = 1``), so
each gradient step comes with 256 transitions instead of 16. One torch thread and one
simulator thread throughout, as in the benchmark; jax keeps its own thread pool
(:mod:`gimbal_gym.sbx_learners`), so an SBX row may use more than one core, which its
CPU-second figure counts.

Each measurement builds a fresh model and first learns for a start-up of one update (PPO:
one rollout of ``n_steps`` per instance and its epochs; SAC: ``learning_starts`` plus 4
vector steps), timed on its own: for SBX it includes jax's compilation of the update and
of the policy, which every new model pays again (its jitted functions close over its own
networks), in every round. The steady-state figures are the learning that follows
(``learn(..., reset_num_timesteps=False)``), compilation excluded; the start-up column is
the median of the rounds' start-ups.

The simulator time is the Rust step and its numpy outputs (``step_wait`` of the
environment itself, inside VecMonitor and VecNormalize); the update time is the
algorithm's ``train``; collection is the rest of ``learn`` (policy forward passes,
wrappers, the rollout or replay buffer). The CPU time is the process's (all threads).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor, VecNormalize

from gimbal_gym import provenance
from gimbal_gym.experiments.benchmark.protocol import hyperparameters
from gimbal_gym.sb3 import GimbalSB3VecEnv
from gimbal_gym.sbx_learners import SBX_ALGOS, sbx_class, torch_twin

ROOT = Path(__file__).resolve().parent.parent

#: (label, algo, instances, environment steps per measurement after the start-up); the
#: settings are the hyperparameter file's for that algorithm and batch size (its
#: [batch.1024.ppo] table: the large-batch PPO of the module docs).
CONFIGS: list[tuple[str, str, int, int]] = [
    ("PPO, 16 instances (benchmark)", "ppo", 16, 4 * 4096),
    ("PPO, 1024 instances (large batch)", "ppo", 1024, 3 * 32768),
    ("SAC, 16 instances (benchmark)", "sac", 16, 8000),
    ("SAC, 256 instances (large batch)", "sac", 256, 256 * 120),
    ("SBX PPO, 16 instances (benchmark)", "sbx-ppo", 16, 4 * 4096),
    ("SBX PPO, 1024 instances (large batch)", "sbx-ppo", 1024, 3 * 32768),
    ("SBX SAC, 16 instances (benchmark)", "sbx-sac", 16, 8000),
    ("SBX SAC, 256 instances (large batch)", "sbx-sac", 256, 256 * 120),
]


def model_class(algo: str) -> Any:
    """SB3's PPO or SAC, or SBX's."""
    if algo in SBX_ALGOS:
        return sbx_class(algo)
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def startup_steps(algo: str, hp: dict[str, Any], instances: int) -> int:
    """Environment steps of the start-up: one PPO update, or SAC's warm-up and its first
    gradient steps."""
    if torch_twin(algo) == "ppo":
        return int(hp["n_steps"]) * instances
    return int(hp["learning_starts"]) + 4 * instances


class Timed(VecEnvWrapper):
    """Wall time spent in the wrapped environment's ``step_wait`` and ``reset``."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self) -> Any:
        started = time.perf_counter()
        obs = self.venv.reset()
        self.seconds += time.perf_counter() - started
        return obs

    def step_wait(self) -> Any:
        started = time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.perf_counter() - started
        return out


def measure(algo: str, instances: int, steps: int, task: str) -> dict:
    """One measurement: a fresh model's start-up, then ``steps`` environment steps of
    learning (see the module docs)."""
    hp = hyperparameters(algo, instances)
    net_arch = list(hp.pop("net_arch"))
    base = GimbalSB3VecEnv(task, num_envs=instances, seed=0, num_threads=1)
    timed = Timed(base)
    env = VecNormalize(VecMonitor(timed), norm_obs=True, norm_reward=False, gamma=0.99)
    model = model_class(algo)(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": net_arch},
        gamma=0.99,
        seed=0,
        device="cpu",
        verbose=0,
        **hp,
    )
    update = [0.0]
    train = model.train

    def timed_train(*args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        result = train(*args, **kwargs)
        update[0] += time.perf_counter() - started
        return result

    model.train = timed_train  # type: ignore[method-assign]
    startup = time.perf_counter()
    model.learn(total_timesteps=startup_steps(algo, hp, instances))
    startup = time.perf_counter() - startup
    first = int(model.num_timesteps)
    timed.seconds, update[0] = 0.0, 0.0
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    done = int(model.num_timesteps) - first
    env.close()
    return {
        "steps": done,
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "steps_per_cpu_second": done / cpu,
        "steps_per_wall_second": done / wall,
        "simulator_share": timed.seconds / wall,
        "update_share": update[0] / wall,
        "collection_share": (wall - timed.seconds - update[0]) / wall,
        "startup_seconds": startup,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="paper-sine-dr")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmark")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    results: dict[str, list[dict]] = {label: [] for label, *_ in CONFIGS}
    load_before = os.getloadavg()
    for r in range(args.rounds):
        for label, algo, instances, steps in CONFIGS:
            m = measure(algo, instances, steps, args.task)
            results[label].append(m)
            print(
                f"round {r}: {label}: {m['steps_per_cpu_second']:,.0f} steps/CPU-s, "
                f"{m['steps_per_wall_second']:,.0f} steps/wall-s",
                flush=True,
            )
    load_after = os.getloadavg()
    rows = []
    for label, algo, instances, _ in CONFIGS:
        ms = results[label]
        row = {"configuration": label, "algo": algo, "instances": instances}
        for key in ms[0]:
            row[key] = statistics.median(m[key] for m in ms)
        rows.append(row)
    base_cpu = rows[0]["steps_per_cpu_second"]
    command = "python benchmarks/learning_throughput.py " + shlex.join(
        [str(a) for a in (argv if argv is not None else sys.argv[1:])]
    )
    lines = [
        "# Learning throughput",
        "",
        provenance.line(command.strip()) + " Do not edit by hand; what it measures: the "
        "script's docstring.",
        "",
        f"Task `{args.task}`; {platform.machine()} {platform.processor() or ''}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; load average "
        f"{load_before[0]:.1f} before and {load_after[0]:.1f} after (the machine was shared "
        "with other jobs: the CPU-second figures are the robust ones). Medians of "
        f"{args.rounds} rounds, the configurations in turn in each round. Steps per second "
        "and the shares are the steady state after each model's start-up (one update), jax's "
        "compilation excluded; the start-up column is its wall time (median of the rounds), "
        "compilation included for SBX.",
        "",
        "| configuration | steps per CPU-second | x benchmark PPO | steps per wall-second "
        "| simulator | collection (policy, wrappers, buffer) | updates | start-up (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['configuration']} | {row['steps_per_cpu_second']:,.0f} | "
            f"{row['steps_per_cpu_second'] / base_cpu:.1f} | "
            f"{row['steps_per_wall_second']:,.0f} | {100 * row['simulator_share']:.0f} % | "
            f"{100 * row['collection_share']:.0f} % | {100 * row['update_share']:.0f} % | "
            f"{row['startup_seconds']:.1f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "learning_throughput.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with open(args.out / "learning_throughput.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    provenance.write_sidecar(args.out / "learning_throughput.csv", command.strip())
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
