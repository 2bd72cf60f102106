"""skrl: the native vector env under skrl's Gymnasium wrapper, trained by skrl's PPO.

    python examples/skrl_ppo.py                    # 64 instances, 32k steps, seconds
    python examples/skrl_ppo.py --timesteps 2000   # 4 PPO updates

skrl never resets a vector env itself: it takes each step's observation as the next one.
With AutoresetMode.SAME_STEP that is the new episode's first observation after an end, as
skrl expects; NEXT_STEP would feed it the ignored reset step as a transition.
"""

import argparse
import tempfile

import gymnasium as gym
import torch
from gymnasium.vector import AutoresetMode
from skrl.agents.torch.ppo import PPO, PPO_CFG
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.trainers.torch import SequentialTrainer
from torch import nn

import gimbal_gym


class Policy(GaussianMixin, Model):
    """A Gaussian policy: an MLP mean and a learned state-independent log std."""

    def __init__(self, observation_space, action_space, device):
        Model.__init__(
            self, observation_space=observation_space, action_space=action_space, device=device
        )
        GaussianMixin.__init__(self, clip_actions=True)
        self.net = nn.Sequential(
            nn.Linear(self.num_observations, 64), nn.Tanh(), nn.Linear(64, self.num_actions)
        )
        self.log_std = nn.Parameter(torch.full((self.num_actions,), -0.5))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    def __init__(self, observation_space, action_space, device):
        Model.__init__(
            self, observation_space=observation_space, action_space=action_space, device=device
        )
        DeterministicMixin.__init__(self)
        self.net = nn.Sequential(nn.Linear(self.num_observations, 64), nn.Tanh(), nn.Linear(64, 1))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {}


def train(num_envs: int, timesteps: int, rollouts: int, logdir: str, **overrides) -> PPO:
    """skrl PPO for `timesteps` vector steps (one update per `rollouts` of them)."""
    venv = gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        num_threads=1,
        **overrides,
    )
    env = wrap_env(venv, wrapper="gymnasium", verbose=False)
    device = env.device
    models = {
        "policy": Policy(env.observation_space, env.action_space, device),
        "value": Value(env.observation_space, env.action_space, device),
    }
    cfg = PPO_CFG(rollouts=rollouts, learning_epochs=4, mini_batches=4, learning_rate=3e-4)
    cfg.experiment.directory = logdir
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    agent = PPO(
        models=models,
        memory=RandomMemory(memory_size=rollouts, num_envs=num_envs, device=device),
        observation_space=env.observation_space,
        action_space=env.action_space,
        device=device,
        cfg=cfg,
    )
    trainer_cfg = {
        "timesteps": timesteps,
        "headless": True,
        "disable_progressbar": True,
        "close_environment_at_exit": False,
    }
    SequentialTrainer(env=env, agents=agent, cfg=trainer_cfg).train()
    return agent


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--timesteps", type=int, default=500, help="vector steps")
    parser.add_argument("--rollouts", type=int, default=500 // 4)
    parser.add_argument("--episode-seconds", type=float, default=0.2)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as logdir:
        agent = train(
            args.num_envs,
            args.timesteps,
            args.rollouts,
            logdir,
            scenario=args.scenario,
            episode_seconds=args.episode_seconds,
        )
    updates = args.timesteps // args.rollouts
    std = agent.policy.log_std.exp().tolist()
    print(
        f"skrl PPO: {updates} updates on {args.timesteps * args.num_envs} steps; policy std {std}"
    )


if __name__ == "__main__":
    main()
