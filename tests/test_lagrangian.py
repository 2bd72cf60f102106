"""PPO-Lagrangian: the multiplier rises while the episode cost is above the limit, and the
cost falls under it; the cost advantages are SB3's GAE."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from gimbal_gym.lagrangian import PPOLagrangian, PPOPIDLagrangian, gae

EPISODE = 16


class Tempted(gym.Env[np.ndarray, np.ndarray]):
    """Reward a, cost 1 whenever a > 0: the reward alone drives the policy into the cost."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        obs = np.array([self.t / EPISODE], np.float32)
        return obs, a, False, self.t >= EPISODE, {"cost": float(a > 0.0)}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("cls", "gain"),
    [(PPOLagrangian, {"lagrangian_lr": 0.05}), (PPOPIDLagrangian, {"pid_ki": 0.05})],
)
def test_multiplier_rises_while_cost_is_above_the_limit_and_the_cost_falls(cls, gain) -> None:
    import torch

    torch.set_num_threads(1)
    env = DummyVecEnv([Tempted for _ in range(4)])
    limit = 2.0
    model = cls(
        "MlpPolicy",
        env,
        cost_limit=limit,
        cost_window=EPISODE,
        n_steps=64,
        batch_size=64,
        learning_rate=3e-3,
        seed=0,
        device="cpu",
        **gain,
    )
    model.learn(12_000)
    history = np.array(model.history)
    costs, multipliers = history[:, 1], history[:, 2]
    if cls is PPOLagrangian:
        # Each update moves the multiplier by lagrangian_lr times the violation, floored at 0.
        for k in range(1, len(history)):
            if np.isfinite(costs[k]):
                expected = max(0.0, multipliers[k - 1] + 0.05 * (costs[k] - limit))
                assert multipliers[k] == pytest.approx(expected)
        above = np.isfinite(costs[1:]) & (costs[1:] > limit)
        assert above.sum() >= 5
        assert np.all(np.diff(multipliers)[above] > 0)
    # The reward alone pushes a > 0 (cost up to 16 per episode); under the constraint the
    # cost ends far below its peak and close to the limit.
    peak = np.nanmax(costs)
    final = np.nanmean(costs[-10:])
    assert peak > 6.0
    assert final < 0.5 * peak and final < 2.5 * limit
    assert multipliers.max() > 0.5


def test_cost_gae_matches_sb3_reward_gae() -> None:
    rng = np.random.default_rng(0)
    n_steps, n_envs = 9, 3
    space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    buffer = RolloutBuffer(n_steps, space, space, n_envs=n_envs, gamma=0.97, gae_lambda=0.9)
    rewards = rng.normal(size=(n_steps, n_envs))
    values = rng.normal(size=(n_steps, n_envs))
    starts = rng.random((n_steps, n_envs)) < 0.3
    import torch as th

    for t in range(n_steps):
        buffer.add(
            np.zeros((n_envs, 1)),
            np.zeros((n_envs, 1)),
            rewards[t],
            starts[t].astype(np.float32),
            th.as_tensor(values[t]),
            th.zeros(n_envs),
        )
    last_values = rng.normal(size=n_envs)
    dones = rng.random(n_envs) < 0.5
    buffer.compute_returns_and_advantage(th.as_tensor(last_values), dones)
    adv, ret = gae(rewards, values, last_values, starts.astype(np.float64), dones, 0.97, 0.9)
    np.testing.assert_allclose(adv, buffer.advantages, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, buffer.returns, rtol=1e-5, atol=1e-5)


class Costly(Tempted):
    """Cost 1 on every step, whatever the action."""

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, _ = super().step(action)
        return obs, reward, terminated, truncated, {"cost": 1.0}


@pytest.mark.parametrize("cost_start", [0, 1, 5, 16])
def test_cost_start_counts_only_the_samples_after_it(cost_start: int) -> None:
    # Samples 1..EPISODE of each episode cost 1; those before cost_start count 0, so any
    # window of one episode length holds EPISODE - (cost_start - 1) counted samples.
    env = DummyVecEnv([Costly for _ in range(3)])
    model = PPOLagrangian(
        "MlpPolicy",
        env,
        cost_limit=1.0,
        cost_window=EPISODE,
        cost_start=cost_start,
        n_steps=EPISODE + 5,
        batch_size=EPISODE + 5,
        n_epochs=1,
        seed=0,
        device="cpu",
    )
    model.learn(3 * (EPISODE + 5))
    assert model.episode_cost == EPISODE - max(cost_start - 1, 0)


def _pid_model(**gains: float) -> PPOPIDLagrangian:
    env = DummyVecEnv([Tempted])
    return PPOPIDLagrangian(
        "MlpPolicy", env, cost_limit=10.0, n_steps=16, batch_size=16, device="cpu", **gains
    )


def test_pid_multiplier_integral_term_is_projected_gradient_ascent() -> None:
    # With kp = kd = 0 the PID multiplier is the plain Lagrangian's update with step ki.
    model = _pid_model(pid_kp=0.0, pid_kd=0.0, pid_ki=0.2, initial_lagrangian=0.0)
    lam = 0.0
    for cost in (30.0, 12.0, 0.0, 0.0, 0.0, 25.0):
        got = model._update_multiplier(cost)
        lam = max(0.0, lam + 0.2 * (cost - 10.0))
        assert got == pytest.approx(lam)


def test_pid_multiplier_proportional_and_derivative_terms() -> None:
    # kp acts on the smoothed violation, both signs; kd only on a rise of the smoothed
    # cost against its value pid_d_delay updates ago.
    p = _pid_model(pid_kp=1.0, pid_ki=0.0, pid_kd=0.0, pid_delta_p_ema_alpha=0.5)
    assert p._update_multiplier(30.0) == pytest.approx(0.5 * 20.0)
    assert p._update_multiplier(30.0) == pytest.approx(0.75 * 20.0)
    assert p._update_multiplier(0.0) == pytest.approx(max(0.0, 0.5 * 15.0 - 5.0))
    assert p._update_multiplier(0.0) == 0.0  # a negative output is projected to 0
    d = _pid_model(pid_kp=0.0, pid_ki=0.0, pid_kd=1.0, pid_delta_d_ema_alpha=0.0, pid_d_delay=2)
    assert d._update_multiplier(20.0) == pytest.approx(20.0)  # against the initial 0
    assert d._update_multiplier(25.0) == pytest.approx(25.0)  # still the initial 0
    assert d._update_multiplier(25.0) == pytest.approx(5.0)  # against 20, two updates ago
    assert d._update_multiplier(10.0) == 0.0  # falling cost: no derivative term
    capped = _pid_model(pid_ki=1.0, penalty_max=3.0)
    assert capped._update_multiplier(1000.0) == 3.0


def test_pid_lagrangian_refuses_bad_gains() -> None:
    with pytest.raises(ValueError, match="pid_d_delay"):
        _pid_model(pid_kd=-1.0)
    with pytest.raises(ValueError, match="EMA"):
        _pid_model(pid_delta_p_ema_alpha=1.0)
