"""Closed-loop rollout throughput: simulator and policy together, in environment steps per
CPU-second of this process, for the Rust MLP (a linear policy and two tanh layers of 64),
the Rust PID beside them, and the benchmark's PPO configuration (SB3, its hyperparameter
file's [ppo] table, 16 instances, one torch thread) learning on the same task, measured
side by side in one run.

    python benchmarks/rollout_throughput.py --out docs/benchmark/rollout_throughput.md

Each Rust row runs `gimbal_gym.policies.rollout` on one physics thread (the policy runs on
the calling thread), recording no per-axis signal (``fields=[]``: only what a policy
search reads, the episode returns), best of ``--repeats``. CPU-seconds are
``time.process_time`` (user + system of this process), so other processes on a shared
machine do not count; wall seconds are given too.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from gimbal_gym import provenance
from gimbal_gym.policies import MLP, PID, mlp_param_count, rollout

TASK = "sine-random"


def timed(fn) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def rust_rows(num_envs: int, seconds: float, repeats: int) -> list[tuple[str, int, float, float]]:
    rng = np.random.default_rng(0)
    rows = []
    policies = [("Rust PID (reference)", PID())]
    for hidden, label in (((), "Rust MLP, linear"), ((64, 64), "Rust MLP, 2 x 64 tanh")):
        sizes = [15, *hidden, 2]
        theta = rng.standard_normal(mlp_param_count(sizes)) * 0.1
        policies.append((label, MLP.from_vectors(sizes, theta)))
    for label, policy in policies:
        best = None
        for _ in range(repeats):
            wall, cpu = timed(
                lambda p=policy: rollout(
                    p, TASK, num_envs=num_envs, num_threads=1, fields=[], episode_seconds=seconds
                )
            )
            if best is None or cpu < best[1]:
                best = (wall, cpu)
        steps = num_envs * round(seconds / 1e-3)
        rows.append((label, steps, steps / best[1], steps / best[0]))
    return rows


def ppo_row(timesteps: int) -> tuple[str, int, float, float]:
    import torch
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from gimbal_gym.experiments.benchmark.protocol import RunSpec
    from gimbal_gym.experiments.benchmark.training import make_model
    from gimbal_gym.sb3 import GimbalSB3VecEnv

    torch.set_num_threads(1)
    spec = RunSpec(TASK, "ppo", "plain", 0, timesteps, 16, None)
    base = GimbalSB3VecEnv(TASK, num_envs=16, seed=0, num_threads=1)
    env = VecNormalize(VecMonitor(base), norm_obs=True, norm_reward=False, gamma=0.99)
    model = make_model(spec, env, int(base.batch.episode_steps), float(base.batch.dt))
    wall, cpu = timed(lambda: model.learn(total_timesteps=timesteps))
    steps = int(model.num_timesteps)
    return (
        "SB3 PPO learning (the benchmark's [ppo], 16 instances)",
        steps,
        steps / cpu,
        steps / wall,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--seconds", type=float, default=1.0, help="episode length, s")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ppo-timesteps", type=int, default=16384)
    args = parser.parse_args()
    rows = rust_rows(args.num_envs, args.seconds, args.repeats)
    rows.append(ppo_row(args.ppo_timesteps))
    ppo = rows[-1][2]
    lines = [
        "# Closed-loop rollout throughput",
        "",
        provenance.line(f"python benchmarks/rollout_throughput.py --out {os.fspath(args.out)}")
        + f" On {TASK}: each Rust row is one rollout of {args.num_envs} instances for "
        f"{args.seconds:g} s episodes on one physics thread, best of {args.repeats}; the PPO "
        "row learns for "
        f"{args.ppo_timesteps} steps. Steps per CPU-second count this process's CPU time "
        "only; the machine "
        f"({os.cpu_count()} CPUs, {platform.machine()}) was shared with other work, so wall "
        "rates are lower than CPU rates and vary between runs.",
        "",
        "| configuration | environment steps | steps per CPU-second | steps per wall-second "
        "| vs PPO (CPU) |",
        "|---|---|---|---|---|",
    ]
    for label, steps, cpu_rate, wall_rate in rows:
        lines.append(
            f"| {label} | {steps:,} | {cpu_rate:,.0f} | {wall_rate:,.0f} | {cpu_rate / ppo:,.0f}x |"
        )
    text = "\n".join(lines) + "\n"
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
