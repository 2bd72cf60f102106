"""Compare a trained agent with PPC and PID on exactly the same perturbed plants.

    python examples/compare_policies.py --agent agents/ppo-paper-step-dr
    python examples/compare_policies.py --agent out/agent --num-envs 50 --out out/compare

Every policy faces the same 1000 instances (seeds 0..999: the same plant multipliers and
disturbances); PPC and PID run inside Rust, the agent batched from Python. Writes
metrics.md/.csv and overlay plots into --out and prints, per metric, who wins.
"""

import argparse
from pathlib import Path

from gimbal_gym.experiments.evaluate import EvaluateConfig, best, run
from gimbal_gym.experiments.stats import METRICS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", type=Path, default=Path("agents/ppo-paper-step-dr"))
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=Path("out/compare"))
    parser.add_argument("--episode-seconds", type=float, default=None, help="shorter episodes")
    args = parser.parse_args()
    overrides = {} if args.episode_seconds is None else {"episode_seconds": args.episode_seconds}
    config = EvaluateConfig(
        scenario=args.scenario,
        policies=["ppc", "pid", f"sb3:{args.agent}"],
        out=args.out,
        overrides=overrides,
        num_envs=args.num_envs,
        command="python examples/compare_policies.py",
    )
    results = run(config, log=lambda _: None)
    for metric in METRICS:
        if any(r.summary[metric.key]["n"] for r in results):
            print(f"{metric.heading:>24}: {best(results, metric)}")
    print(f"tables and plots: {args.out}")


if __name__ == "__main__":
    main()
