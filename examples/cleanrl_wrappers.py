"""CleanRL's wrapper chain (its PPO for continuous actions) on the native vector env.

    python examples/cleanrl_wrappers.py                   # 64 instances, 2000 steps
    python examples/cleanrl_wrappers.py --num-envs 8 --steps 300

Gymnasium's vector wrappers RecordEpisodeStatistics, ClipAction, NormalizeObservation
(with clipping) and NormalizeReward (with clipping), stacked as CleanRL stacks them, under
Gymnasium's default AutoresetMode.NEXT_STEP (NormalizeObservation accepts no other).
RecordEpisodeStatistics sits innermost, so its episode returns are the task's own rewards.
"""

import argparse

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import vector as wrappers

import gimbal_gym


def make_env(num_envs: int, gamma: float = 0.99, **overrides) -> gym.vector.VectorEnv:
    venv = gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        num_threads=1,
        **overrides,
    )
    venv = wrappers.RecordEpisodeStatistics(venv)
    venv = wrappers.ClipAction(venv)
    venv = wrappers.NormalizeObservation(venv)
    venv = wrappers.TransformObservation(
        venv, lambda obs: np.clip(obs, -10, 10), venv.observation_space
    )
    venv = wrappers.NormalizeReward(venv, gamma=gamma)
    return wrappers.TransformReward(venv, lambda reward: np.clip(reward, -10, 10))


def run(venv: gym.vector.VectorEnv, steps: int, seed: int) -> list[tuple[int, float, int]]:
    """Random actions (half outside the action bounds, for ClipAction) for `steps` steps;
    returns (instance, episode return, episode length) of every episode that ended."""
    rng = np.random.default_rng(seed)
    venv.reset(seed=seed)
    episodes = []
    for _ in range(steps):
        actions = rng.uniform(-2.0, 2.0, venv.action_space.shape).astype(np.float32)
        obs, reward, _, _, info = venv.step(actions)
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        if "episode" in info:
            stats = info["episode"]
            for i in np.flatnonzero(info["_episode"]):
                episodes.append((int(i), float(stats["r"][i]), int(stats["l"][i])))
    return episodes


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--episode-seconds", type=float, default=0.5)
    args = parser.parse_args(argv)
    venv = make_env(args.num_envs, scenario=args.scenario, episode_seconds=args.episode_seconds)
    episodes = run(venv, args.steps, seed=0)
    returns = [r for _, r, _ in episodes]
    print(
        f"{len(episodes)} episodes, mean return {np.mean(returns):.3f}, "
        f"mean length {np.mean([n for *_, n in episodes]):.0f} steps"
    )
    venv.close()


if __name__ == "__main__":
    main()
