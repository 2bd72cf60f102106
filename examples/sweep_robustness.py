"""Sweep robustness over randomized plants: perturbation x disturbance frequency.

    python examples/sweep_robustness.py --agent agents/ppo-paper-step-dr
    python examples/sweep_robustness.py --num-envs 20 --out out/sweep-quick --backend ray

Each grid cell runs --num-envs instances per policy in the Rust batch; finished cells are
kept in --out/cells, so rerunning after an interruption resumes. Writes results.csv,
results.parquet, summary.md and sweep.png (heatmaps) into --out.
"""

import argparse
from pathlib import Path

from gimbal_gym.experiments.sweep import SweepConfig, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", type=Path, default=None, help="also sweep this agent")
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=Path("out/sweep"))
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--episode-seconds", type=float, default=None, help="shorter episodes")
    args = parser.parse_args()
    overrides = {} if args.episode_seconds is None else {"episode_seconds": args.episode_seconds}
    policies = ["ppc", "pid"] + ([f"sb3:{args.agent}"] if args.agent else [])
    config = SweepConfig(
        scenario="paper-step-dr",
        policies=policies,
        grid={"perturbation": [0.0, 0.25, 0.5], "disturbance_omega": [1.0, 3.0, 10.0, 30.0]},
        out=args.out,
        overrides=overrides,
        num_envs=args.num_envs,
        backend=args.backend,
        command="python examples/sweep_robustness.py",
    )
    from tqdm import tqdm

    rows = run(config, progress=tqdm, log=lambda _: None)
    # The tidy rows: where does each policy leave the envelope after the transient?
    for row in rows:
        if row["metric"] == "late_breach_rate":
            print(
                f"perturbation {row['perturbation']:<4} omega {row['disturbance_omega']:>4} rad/s"
                f"  {row['policy']:<28} breach rate after 0.5 s {row['mean']:.3f}"
            )
    print(f"tables and heatmaps: {args.out}")


if __name__ == "__main__":
    main()
