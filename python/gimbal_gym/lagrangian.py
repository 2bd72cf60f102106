"""PPO-Lagrangian: stable-baselines3's PPO with a cost critic and a Lagrange multiplier on
the mean episode cost (``info["cost"]``, Safety-Gymnasium's convention), as in Ray, Achiam
and Amodei, "Benchmarking Safe Exploration in Deep Reinforcement Learning" (2019) and
OmniSafe's ``PPOLag``; and PPO-PID-Lagrangian, the same with the multiplier set by a PID
controller on the constraint violation (Stooke, Achiam and Abbeel, "Responsive Safety in
Reinforcement Learning by PID Lagrangian Methods", ICML 2020; OmniSafe's ``CPPOPID``).

Per rollout of ``n_steps`` steps on every instance:

* the cost critic V_c gives generalized advantage estimates A_c of the cost, like the value
  function does for the reward (same gamma and GAE lambda; at a time-limit truncation the
  cost is bootstrapped with V_c of the final observation, as SB3 does for the reward);
* J_c is the mean episode cost: the cost summed over the last ``cost_window`` steps of
  each instance (one episode length: a whole episode's worth even while episodes are long
  and still running), averaged over instances. With ``cost_start = k`` a step's cost
  counts only from the k-th sample of its episode on (the samples after a transient):
  the cost of a step is that of the observation it returns, sample 1 being the first
  after a reset, so ``k = TRANSIENT_SECONDS / dt`` counts exactly the samples that the
  late breach rate counts, and any window of one episode length holds the same number of
  them;
* PPO-Lagrangian updates the multiplier by projected gradient ascent on the constraint,
  ``lambda <- max(0, lambda + lagrangian_lr (J_c - cost_limit))``;
  PPO-PID-Lagrangian sets it from the violation ``delta = J_c - cost_limit`` (Stooke et
  al., Algorithm 2, as OmniSafe's ``PIDLagrangian`` computes it):
  ``I <- max(0, I + ki delta)``, ``P <- EMA_p(delta)``, ``D = max(0, EMA_d(J_c) -
  EMA_d(J_c) d_delay updates ago)``, ``lambda = min(penalty_max, max(0, kp P + I + kd D))``
  (OmniSafe applies ``penalty_max`` only without the ``1 + lambda`` normalization below,
  so its default here is no cap);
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

__all__ = ["PPOLagrangian", "PPOPIDLagrangian"]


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
        cost_start: the first sample of an episode whose cost counts (module docs); 0 and
            1 count them all.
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
        cost_start: int = 0,
        **kwargs: Any,
    ) -> None:
        if cost_start < 0:
            raise ValueError(f"PPOLagrangian: cost_start must be >= 0, got {cost_start}")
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
        self.cost_start = int(cost_start)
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
        # Samples of each instance's current episode so far (the reset's is sample 0).
        self._episode_samples = np.zeros(self.n_envs, dtype=np.int64)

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
            "_episode_samples",
        ]

    def _update_info_buffer(
        self, infos: list[dict[str, Any]], dones: np.ndarray | None = None
    ) -> None:
        # Called once per environment step of collect_rollouts, with that step's infos.
        super()._update_info_buffer(infos, dones)
        step = len(self._step_costs)
        cost = np.array([float(info.get("cost", 0.0)) for info in infos])
        self._episode_samples += 1
        cost[self._episode_samples < self.cost_start] = 0.0
        self._step_costs.append(cost)
        if dones is None:
            return
        self._episode_samples[np.asarray(dones, dtype=bool)] = 0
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
            self.lagrangian = self._update_multiplier(self.episode_cost)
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

    def _update_multiplier(self, episode_cost: float) -> float:
        """The multiplier after an update on the mean episode cost J_c (gradient ascent)."""
        violation = episode_cost - self.cost_limit
        return max(0.0, self.lagrangian + self.lagrangian_lr * violation)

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


class PPOPIDLagrangian(PPOLagrangian):
    """PPO-Lagrangian with the multiplier set by a PID controller on the violation
    J_c - ``cost_limit`` (module docs; Stooke, Achiam and Abbeel 2020). The defaults are
    OmniSafe's ``CPPOPID`` configuration.

    Args:
        pid_kp, pid_ki, pid_kd: the gains on the smoothed violation, its integral and the
            rise of the smoothed cost.
        pid_d_delay: the derivative compares the smoothed cost with its value this many
            updates ago.
        pid_delta_p_ema_alpha, pid_delta_d_ema_alpha: the exponential moving averages'
            weight of the old value, for the proportional and the derivative term.
        penalty_max: the largest multiplier (module docs).
        initial_lagrangian: the multiplier before the first update.
        **kwargs: PPOLagrangian's arguments (``lagrangian_lr`` is not used).
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        pid_kp: float = 0.1,
        pid_ki: float = 0.01,
        pid_kd: float = 0.01,
        pid_d_delay: int = 10,
        pid_delta_p_ema_alpha: float = 0.95,
        pid_delta_d_ema_alpha: float = 0.95,
        penalty_max: float = float("inf"),
        initial_lagrangian: float = 0.001,
        **kwargs: Any,
    ) -> None:
        gains = (pid_kp, pid_ki, pid_kd, penalty_max)
        if not all(g >= 0.0 for g in gains) or pid_d_delay < 1:
            raise ValueError(
                "PPOPIDLagrangian: pid_kp, pid_ki, pid_kd and penalty_max must be >= 0 and "
                f"pid_d_delay >= 1; got {gains[:3]}, {penalty_max}, {pid_d_delay}"
            )
        if not (0.0 <= pid_delta_p_ema_alpha < 1.0 and 0.0 <= pid_delta_d_ema_alpha < 1.0):
            raise ValueError(
                "PPOPIDLagrangian: the EMA alphas must be in [0, 1); got "
                f"{pid_delta_p_ema_alpha}, {pid_delta_d_ema_alpha}"
            )
        self.pid_kp, self.pid_ki, self.pid_kd = float(pid_kp), float(pid_ki), float(pid_kd)
        self.pid_d_delay = int(pid_d_delay)
        self.pid_delta_p_ema_alpha = float(pid_delta_p_ema_alpha)
        self.pid_delta_d_ema_alpha = float(pid_delta_d_ema_alpha)
        self.penalty_max = float(penalty_max)
        self.pid_integral = 0.0
        self.pid_delta_p = 0.0
        self.pid_cost_d = 0.0
        # The smoothed cost of the last pid_d_delay updates, oldest first.
        self.pid_cost_history = [0.0]
        super().__init__(policy, env, initial_lagrangian=initial_lagrangian, **kwargs)

    def _update_multiplier(self, episode_cost: float) -> float:
        delta = episode_cost - self.cost_limit
        self.pid_integral = max(0.0, self.pid_integral + self.pid_ki * delta)
        a_p, a_d = self.pid_delta_p_ema_alpha, self.pid_delta_d_ema_alpha
        self.pid_delta_p = a_p * self.pid_delta_p + (1.0 - a_p) * delta
        self.pid_cost_d = a_d * self.pid_cost_d + (1.0 - a_d) * episode_cost
        rise = max(0.0, self.pid_cost_d - self.pid_cost_history[0])
        self.pid_cost_history = [*self.pid_cost_history, self.pid_cost_d][-self.pid_d_delay :]
        raw = self.pid_kp * self.pid_delta_p + self.pid_integral + self.pid_kd * rise
        return min(self.penalty_max, max(0.0, raw))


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
