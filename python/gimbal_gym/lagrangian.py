"""PPO-Lagrangian: stable-baselines3's PPO with a cost critic and a Lagrange multiplier on
the mean episode cost (``info["cost"]``, Safety-Gymnasium's convention), as in Ray, Achiam
and Amodei, "Benchmarking Safe Exploration in Deep Reinforcement Learning" (2019) and
OmniSafe's ``PPOLag``.

Per rollout of ``n_steps`` steps on every instance:

* the cost critic V_c gives generalized advantage estimates A_c of the cost, like the value
  function does for the reward (same gamma and GAE lambda; at a time-limit truncation the
  cost is bootstrapped with V_c of the final observation, as SB3 does for the reward);
* the multiplier is updated by projected gradient ascent on the constraint,
  ``lambda <- max(0, lambda + lagrangian_lr (J_c - cost_limit))``, where J_c is the mean
  episode cost: the cost summed over the last ``cost_window`` steps of each instance
  (one episode length: a whole episode's worth even while episodes are long and still
  running), averaged over instances;
* the policy takes PPO's clipped step on the advantage ``(A_r - lambda A_c) / (1 + lambda)``;
* V_c is regressed on the cost returns for ``n_epochs`` epochs of ``batch_size`` samples.

Importing this module imports stable_baselines3 and torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["PPOLagrangian"]


class PPOLagrangian(PPO):
    """PPO under the constraint mean episode cost <= ``cost_limit`` (module docs).

    Args:
        cost_limit: the allowed mean episode cost (for gimbal_gym, breached axis-samples
            per episode).
        cost_window: steps per instance over which J_c sums the cost; set it to the
            episode length.
        lagrangian_lr: step size of the multiplier per unit of constraint violation.
        initial_lagrangian: the multiplier at the start (>= 0).
        cost_net_arch: hidden layers of the cost critic (tanh, like PPO's MLP default).
        **kwargs: PPO's arguments.

    ``lagrangian`` is the current multiplier, ``episode_cost`` the latest J_c (NaN until
    the window has filled), ``history`` one ``(timesteps, J_c, lagrangian)`` per update.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = 0.0,
        cost_window: int = 1000,
        lagrangian_lr: float = 0.05,
        initial_lagrangian: float = 0.0,
        cost_net_arch: tuple[int, ...] = (64, 64),
        **kwargs: Any,
    ) -> None:
        if not cost_limit >= 0.0 or cost_window < 1 or not lagrangian_lr > 0.0:
            raise ValueError(
                "PPOLagrangian: cost_limit must be >= 0, cost_window >= 1, lagrangian_lr > 0; "
                f"got {cost_limit}, {cost_window}, {lagrangian_lr}"
            )
        if not initial_lagrangian >= 0.0:
            raise ValueError(f"initial_lagrangian must be >= 0, got {initial_lagrangian}")
        self.cost_limit = float(cost_limit)
        self.cost_window = int(cost_window)
        self.lagrangian_lr = float(lagrangian_lr)
        self.lagrangian = float(initial_lagrangian)
        self.cost_net_arch = tuple(cost_net_arch)
        self.episode_cost = float("nan")
        self.history: list[tuple[int, float, float]] = []
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        size = int(np.prod(self.observation_space.shape or ()))
        layers: list[th.nn.Module] = []
        for width in self.cost_net_arch:
            layers += [th.nn.Linear(size, width), th.nn.Tanh()]
            size = width
        layers.append(th.nn.Linear(size, 1))
        self.cost_critic = th.nn.Sequential(*layers).to(self.device)
        self.cost_optimizer = th.optim.Adam(self.cost_critic.parameters(), lr=self.lr_schedule(1.0))
        self._cost_ring = np.zeros((self.cost_window, self.n_envs))
        self._ring_filled = 0
        self._step_costs: list[np.ndarray] = []
        self._terminal_obs: list[tuple[int, int, np.ndarray]] = []

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names, variables = super()._get_torch_save_params()
        return [*names, "cost_critic", "cost_optimizer"], variables

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "cost_critic",
            "cost_optimizer",
            "_cost_ring",
            "_step_costs",
            "_terminal_obs",
            "_cost_obs",
        ]

    def _update_info_buffer(
        self, infos: list[dict[str, Any]], dones: np.ndarray | None = None
    ) -> None:
        # Called once per environment step of collect_rollouts, with that step's infos.
        super()._update_info_buffer(infos, dones)
        step = len(self._step_costs)
        self._step_costs.append(np.array([float(info.get("cost", 0.0)) for info in infos]))
        if dones is None:
            return
        for env, done in enumerate(dones):
            info = infos[env]
            if done and info.get("TimeLimit.truncated", False) and "terminal_observation" in info:
                self._terminal_obs.append((step, env, info["terminal_observation"]))

    def _cost_values(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            x = th.as_tensor(obs, dtype=th.float32, device=self.device)
            return self.cost_critic(x).squeeze(-1).cpu().numpy().astype(np.float64)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        self._step_costs, self._terminal_obs = [], []
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):
            return False
        costs = np.stack(self._step_costs)  # (n_steps, n_envs)
        for row in costs:
            self._cost_ring[self._ring_filled % self.cost_window] = row
            self._ring_filled += 1
        if self._ring_filled >= self.cost_window:
            self.episode_cost = float(self._cost_ring.sum(axis=0).mean())
            violation = self.episode_cost - self.cost_limit
            self.lagrangian = max(0.0, self.lagrangian + self.lagrangian_lr * violation)
        self.history.append((self.num_timesteps, self.episode_cost, self.lagrangian))
        self.logger.record("lagrangian/multiplier", self.lagrangian)
        self.logger.record("lagrangian/episode_cost", self.episode_cost)
        shaped = costs.copy()
        for step, env_index, obs in self._terminal_obs:
            shaped[step, env_index] += self.gamma * self._cost_values(obs[np.newaxis])[0]
        n_steps, n_envs = costs.shape
        obs = rollout_buffer.observations.reshape(n_steps * n_envs, -1)
        # Kept here: PPO's minibatch generator later reorders the buffer's arrays.
        self._cost_obs = obs.copy()
        values = self._cost_values(obs).reshape(n_steps, n_envs)
        last_values = self._cost_values(np.asarray(self._last_obs).reshape(n_envs, -1))
        self._cost_advantages, self._cost_returns = gae(
            shaped,
            values,
            last_values,
            rollout_buffer.episode_starts,
            np.asarray(self._last_episode_starts),
            self.gamma,
            self.gae_lambda,
        )
        return True

    def train(self) -> None:
        buffer = self.rollout_buffer
        lam = self.lagrangian
        buffer.advantages = (
            (buffer.advantages - lam * self._cost_advantages) / (1.0 + lam)
        ).astype(np.float32)
        super().train()
        self._train_cost_critic()

    def _train_cost_critic(self) -> None:
        obs = th.as_tensor(self._cost_obs, dtype=th.float32, device=self.device)
        target = th.as_tensor(self._cost_returns.reshape(-1), dtype=th.float32, device=self.device)
        generator = np.random.default_rng(self.num_timesteps)
        batch = self.batch_size or len(target)
        for _ in range(self.n_epochs):
            order = generator.permutation(len(target))
            for start in range(0, len(target), batch):
                idx = th.as_tensor(order[start : start + batch], device=self.device)
                loss = th.nn.functional.mse_loss(
                    self.cost_critic(obs[idx]).squeeze(-1), target[idx]
                )
                self.cost_optimizer.zero_grad()
                loss.backward()
                self.cost_optimizer.step()
        self.logger.record("lagrangian/cost_value_loss", float(loss.item()))


def gae(
    costs: np.ndarray,
    values: np.ndarray,
    last_values: np.ndarray,
    episode_starts: np.ndarray,
    last_episode_starts: np.ndarray,
    gamma: float,
    gae_lambda: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalized advantage estimates and returns of per-step ``costs`` (n_steps, n_envs),
    exactly as SB3's ``RolloutBuffer.compute_returns_and_advantage`` computes them for the
    reward (``episode_starts[t]`` marks the first step of an episode)."""
    n_steps = costs.shape[0]
    advantages = np.zeros_like(costs)
    last = np.zeros(costs.shape[1])
    for t in reversed(range(n_steps)):
        if t == n_steps - 1:
            not_done = 1.0 - np.asarray(last_episode_starts, dtype=np.float64)
            next_values = last_values
        else:
            not_done = 1.0 - episode_starts[t + 1]
            next_values = values[t + 1]
        delta = costs[t] + gamma * next_values * not_done - values[t]
        last = delta + gamma * gae_lambda * not_done * last
        advantages[t] = last
    return advantages, advantages + values
