"""The throughput ratio of the gimbal env to Gymnasium's numpy CartPole, measured from
outside: a check on ``gimbal-gym bench`` that shares none of its code.

    python benchmarks/outside_harness.py [--num-envs 4096] [--threads 2] [--seconds 1.5] \\
        [--rounds 3] [--csv PATH] [--with-bench]

One ``gym.make_vec`` of each env (the gimbal env in ``vector_entry_point`` mode with
``num_threads``, CartPole-v1 in ``vector_entry_point`` mode), both alive for the whole
run, each reset once and then stepped for ``--seconds`` in turn with random actions drawn
before the clock starts (64 batches from each env's own action space, cycled), for
``--rounds`` rounds in one process. Prints each round's steps/s of both and their ratio,
then the medians, with the load average (``os.getloadavg``) at the start and the end:
other processes on the machine shift every figure.

``--with-bench`` also builds ``gimbal-gym bench``'s own two configurations (its make_vec
vector-env row at ``--threads`` and its CartPole row, from ``gimbal_gym._throughput.throughput``)
and measures them in each round right after the harness's pair, with the bench's own
``measure`` and round window, so that both ratios share one sitting of the machine.
"""

from __future__ import annotations

import argparse
import csv
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym

import gimbal_gym  # noqa: F401  (registers the environment)
from gimbal_gym import provenance

BATCHES = 64


def stepper(env: gym.vector.VectorEnv, seed: int):
    """A function that steps ``env`` for a given wall time and returns its calls per
    second, with actions sampled from the env's own space before the clock starts."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(BATCHES)]

    def run(seconds: float) -> float:
        k = 0
        start = time.perf_counter()
        while True:
            env.step(actions[k % BATCHES])
            k += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                return k / elapsed

    return run


def _shown(row: dict[str, float]) -> str:
    """Steps/s in M and the ratios of one round (or of the medians)."""
    return ", ".join(
        f"{key} {value:.2f}x" if "ratio" in key else f"{key} {value / 1e6:.2f} M"
        for key, value in row.items()
        if key != "round"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--threads", type=int, default=2, help="the gimbal env's num_threads")
    p.add_argument("--seconds", type=float, default=1.5, help="window per env and round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument(
        "--csv", type=Path, default=None, help="also write the rounds here (with a sidecar)"
    )
    p.add_argument("--with-bench", action="store_true", help="also measure the bench's own pair")
    args = p.parse_args()
    command = shlex.join(["python", "benchmarks/outside_harness.py", *sys.argv[1:]])
    n = args.num_envs
    envs = {
        "gimbal": gym.make_vec(
            "gimbal_gym/Gimbal-v0",
            num_envs=n,
            vectorization_mode="vector_entry_point",
            num_threads=args.threads,
        ),
        "cartpole": gym.make_vec(
            "CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point"
        ),
    }
    runs = {name: stepper(env, seed=0) for name, env in envs.items()}
    if args.with_bench:
        from gimbal_gym._throughput import throughput

        bench = {
            "bench_gimbal": throughput._gimbal_vector(args.threads)(n),
            "bench_cartpole": throughput._cartpole_vector(n),
        }
        for name, step in bench.items():
            runs[name] = lambda seconds, step=step: throughput.measure(
                step, throughput.ROUND_SECONDS, 1
            )[0]
    load = os.getloadavg()[0]
    rows = []
    for k in range(args.rounds):
        rates = {name: run(args.seconds) * n for name, run in runs.items()}
        row = {"round": k + 1, **rates, "ratio": rates["gimbal"] / rates["cartpole"]}
        if args.with_bench:
            row["bench_ratio"] = rates["bench_gimbal"] / rates["bench_cartpole"]
        rows.append(row)
        print(f"round {k + 1}: " + _shown(row))
    med = {key: statistics.median(r[key] for r in rows) for key in rows[0] if key != "round"}
    print(
        f"median over {args.rounds} rounds: {_shown(med)}; load average (1 min) "
        f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )
    if args.csv is not None:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        provenance.write_sidecar(args.csv, command)
    for env in envs.values():
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
