"""Train a PPO agent on the paper's perturbed step task, as `gimbal-gym train` does.

    python examples/train_agent.py                       # 1M steps, a few minutes
    python examples/train_agent.py --timesteps 20000 --out out/agent-quick

Writes model.zip, vecnormalize.pkl, train.json and learning_curve.png into --out and
prints the command that evaluates the agent against PPC and PID.
"""

import argparse
from pathlib import Path

from gimbal_gym.experiments.train import TrainConfig, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--out", type=Path, default=Path("out/agent"))
    parser.add_argument("--episode-seconds", type=float, default=None, help="shorter episodes")
    args = parser.parse_args()
    overrides = {} if args.episode_seconds is None else {"episode_seconds": args.episode_seconds}
    config = TrainConfig(
        algo="ppo",
        scenario=args.scenario,
        timesteps=args.timesteps,
        out=args.out,
        overrides=overrides,
        num_envs=32,  # instances stepped together in one Rust call
        learning_rate=3e-4,
        batch_size=1024,
        command="python examples/train_agent.py",
    )
    run(config)  # VecMonitor + VecNormalize(GimbalSB3VecEnv), a tqdm bar, then the files


if __name__ == "__main__":
    main()
