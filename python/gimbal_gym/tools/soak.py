"""Soak test: step a vector env for a very long time with reset churn and check that the
resident memory does not grow.

    python -m gimbal_gym.tools.soak                    # 10**9 environment steps (minutes)
    python -m gimbal_gym.tools.soak --steps 1e7 --num-envs 1024 --threads 2

It runs :class:`gimbal_gym.GimbalVectorEnv` (the public Gymnasium vector env) on a
domain-randomized scenario with short episodes, so instances end and autoreset all the
time, and adds churn of its own: every ``--churn-every`` steps a random subset of the
instances is reset through ``options={"reset_mask": ...}``, every tenth time with new
seeds, and a NaN action is stepped and refused (the error path). One environment step is
one instance advanced by one control period.

It prints the resident set size (from ``/proc/self/statm``) after a warm-up and at the
end, the growth in percent, and the throughput, and exits with status 1 if the growth
exceeds ``--max-growth`` percent (default 1).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from collections.abc import Sequence

import numpy as np


def rss_bytes() -> int:
    """Resident set size of this process now, bytes."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:  # not Linux: the peak is the best there is
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _count(text: str) -> int:
    value = float(text)
    if not (value >= 1 and value == int(value)):
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text}")
    return int(value)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gimbal_gym.tools.soak",
        description="Step a vector env with reset churn for --steps environment steps and "
        "report the resident memory at start and end.",
    )
    p.add_argument("--steps", type=_count, default=10**9, help="environment steps (1e9)")
    p.add_argument("--num-envs", type=_count, default=4096, help="instances (4096)")
    p.add_argument("--threads", type=_count, default=None, help="worker threads (all)")
    p.add_argument("--scenario", default="paper-step-dr")
    p.add_argument(
        "--episode-seconds", type=float, default=0.25, help="short episodes: autoreset churn"
    )
    p.add_argument("--churn-every", type=_count, default=50, help="batch steps between resets")
    p.add_argument("--warmup", type=_count, default=2000, help="batch steps before the start RSS")
    p.add_argument("--max-growth", type=float, default=1.0, help="allowed RSS growth, percent")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--report-every", type=float, default=30.0, help="seconds between reports")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import gymnasium as gym

    from gimbal_gym import ENV_ID, GimbalVectorEnv, NonFiniteError

    n = args.num_envs
    venv = gym.make_vec(
        ENV_ID,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        scenario=args.scenario,
        num_threads=args.threads,
        episode_seconds=args.episode_seconds,
        gyro_noise=0.001,
    )
    vector = venv.unwrapped
    assert isinstance(vector, GimbalVectorEnv)
    rng = np.random.default_rng(args.seed)
    pool = [rng.uniform(-1.2, 1.2, (n, 2)).astype(np.float32) for _ in range(16)]
    bad = pool[0].copy()
    bad[n // 2, 1] = np.nan
    venv.reset(seed=args.seed)
    batch_steps = -(-args.steps // n)
    churns = refused = 0
    ended = 0

    def churn(k: int) -> None:
        nonlocal churns, refused
        mask = rng.random(n) < 0.1
        mask[rng.integers(n)] = True
        if (k // args.churn_every) % 10 == 0:
            seeds = rng.integers(0, 2**62, n).tolist()
            venv.reset(seed=seeds, options={"reset_mask": mask})
        else:
            venv.reset(options={"reset_mask": mask})
        try:
            venv.step(bad)
        except NonFiniteError:
            refused += 1
        churns += 1

    def run(first: int, last: int, report: bool) -> None:
        nonlocal ended
        next_report = time.perf_counter() + args.report_every
        for k in range(first, last):
            _, _, terminated, truncated, _ = venv.step(pool[k % 16])
            ended += int(np.count_nonzero(terminated | truncated))
            if k % args.churn_every == args.churn_every - 1:
                churn(k)
            if report and time.perf_counter() > next_report:
                next_report += args.report_every
                done = (k + 1 - first) * n
                print(f"  {done:.3e} steps, rss {rss_bytes() / 2**20:.1f} MiB", flush=True)

    warmup = min(args.warmup, batch_steps)
    run(0, warmup, report=False)
    start_rss = rss_bytes()
    t0 = time.perf_counter()
    run(warmup, batch_steps, report=True)
    seconds = time.perf_counter() - t0
    end_rss = rss_bytes()
    measured = (batch_steps - warmup) * n
    growth = 100.0 * (end_rss - start_rss) / start_rss
    print(f"environment steps: {batch_steps * n} ({measured} after {warmup * n} of warm-up)")
    print(f"num_envs: {n}, threads: {vector.sim.num_threads}")
    print(f"episode ends: {ended}, reset churns: {churns}, refused NaN steps: {refused}")
    print(f"rss start: {start_rss / 2**20:.2f} MiB")
    print(f"rss end: {end_rss / 2**20:.2f} MiB")
    print(f"rss growth: {growth:+.3f} %")
    rate = measured / seconds if seconds > 0 else float("nan")
    print(f"throughput: {rate:.4g} env steps/s ({seconds:.1f} s)")
    venv.close()
    if growth > args.max_growth:
        print(f"FAIL: rss grew by {growth:.3f} % > {args.max_growth} %", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
