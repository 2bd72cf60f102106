"""TorchRL: the native vector env under `GymWrapper`, its specs checked, one rollout.

    python examples/torchrl_rollout.py                      # DISABLED, 64 instances, 2000 steps
    python examples/torchrl_rollout.py --autoreset-mode SameStep --steps 500

TorchRL accepts AutoresetMode.SAME_STEP and AutoresetMode.DISABLED (which it prefers: it
then restarts ended instances itself with `reset(options={"reset_mask": ...})`); it refuses
Gymnasium's default NEXT_STEP. A rollout that does not stop at the first end
(`break_when_any_done=False`) runs through several episodes of every instance.
"""

import argparse

import gymnasium as gym
import torch
from gymnasium.vector import AutoresetMode
from tensordict import TensorDict
from torchrl.envs import GymWrapper
from torchrl.envs.utils import check_env_specs

import gimbal_gym


def make_env(num_envs: int, mode: AutoresetMode, seed: int, **overrides) -> GymWrapper:
    venv = gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        num_threads=1,
        **overrides,
    )
    env = GymWrapper(venv)
    env.set_seed(seed)
    return env


def rollout(env: GymWrapper, steps: int) -> TensorDict:
    """`steps` steps of uniformly random normalized voltages, through episode ends."""
    generator = torch.Generator().manual_seed(0)

    def policy(td: TensorDict) -> TensorDict:
        shape = td.batch_size + env.action_spec.shape[-1:]
        td["action"] = 2 * torch.rand(shape, generator=generator, dtype=torch.float32) - 1
        return td

    return env.rollout(steps, policy, break_when_any_done=False)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--episode-seconds", type=float, default=0.5)
    parser.add_argument("--autoreset-mode", default="Disabled", choices=["Disabled", "SameStep"])
    args = parser.parse_args(argv)
    env = make_env(
        args.num_envs,
        AutoresetMode(args.autoreset_mode),
        seed=0,
        scenario=args.scenario,
        episode_seconds=args.episode_seconds,
    )
    check_env_specs(env)  # raises if a step or reset disagrees with the declared specs
    td = rollout(env, args.steps)
    ended = int(td["next", "done"].sum())
    print(
        f"rollout batch {tuple(td.batch_size)}: {ended} episode ends, "
        f"mean reward {td['next', 'reward'].mean().item():.4f}"
    )
    env.close()


if __name__ == "__main__":
    main()
