"""sb3-contrib's RecurrentPPO (an LSTM policy) on the stable-baselines3 VecEnv.

    python examples/recurrent_ppo.py                       # 16 instances, 20k steps
    python examples/recurrent_ppo.py --timesteps 2048

The LSTM's state is carried across steps and cleared where an episode starts
(`episode_start`), so an evaluation loop hands it back on every `predict`.
"""

import argparse

import numpy as np
from sb3_contrib import RecurrentPPO

from gimbal_gym.sb3 import GimbalSB3VecEnv


def train(num_envs: int, timesteps: int, n_steps: int, seed: int, **overrides) -> RecurrentPPO:
    venv = GimbalSB3VecEnv(num_envs=num_envs, seed=seed, num_threads=1, **overrides)
    model = RecurrentPPO(
        "MlpLstmPolicy",
        venv,
        n_steps=n_steps,
        batch_size=n_steps * num_envs // 4,
        n_epochs=2,
        policy_kwargs={"lstm_hidden_size": 32, "net_arch": [32]},
        seed=seed,
        device="cpu",
    )
    return model.learn(timesteps)


def evaluate(model: RecurrentPPO, steps: int) -> float:
    """Mean reward of the deterministic policy over `steps` steps of the model's env."""
    venv = model.get_env()
    obs = venv.reset()
    state, starts = None, np.ones(venv.num_envs, dtype=bool)
    total = 0.0
    for _ in range(steps):
        action, state = model.predict(obs, state=state, episode_start=starts, deterministic=True)
        obs, reward, starts, _ = venv.step(action)
        total += float(reward.mean())
    return total / steps


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--n-steps", type=int, default=128)
    parser.add_argument("--episode-seconds", type=float, default=0.2)
    args = parser.parse_args(argv)
    model = train(
        args.num_envs,
        args.timesteps,
        args.n_steps,
        seed=0,
        scenario=args.scenario,
        episode_seconds=args.episode_seconds,
    )
    print(
        f"RecurrentPPO: {model.num_timesteps} steps, "
        f"mean reward (deterministic) {evaluate(model, 400):.4f}"
    )


if __name__ == "__main__":
    main()
