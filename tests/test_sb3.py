"""Tests of gimbal_gym.sb3.GimbalSB3VecEnv with stable-baselines3."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from conftest import SENSORS, bits
from gimbal_gym import ClosedEnvironmentError, GimbalEnv, NonFiniteError, ResetNeededError
from gimbal_gym.sb3 import GimbalSB3VecEnv

FAST = {"episode_seconds": 0.05}
STAGGERED = {**FAST, "terminate_on_breach": True, "kappa1": 150.0, "gyro_noise": 0.01}


def test_import_gimbal_gym_does_not_import_torch():
    code = (
        "import sys, gimbal_gym; "
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    "overrides",
    [
        FAST,
        {**STAGGERED, "privileged": True},
        {**STAGGERED, "residual": "pid", "action_mode": "increment", "integral_error": True},
        {**STAGGERED, "residual": "adrc", "residual_scale": 1.0},
        {**STAGGERED, **SENSORS},
        {**STAGGERED, "relative_rate": True, "relative_rate_noise": 0.01, "history": 2},
        {**STAGGERED, "residual": "adrc", "adrc_states": True, "history": 1},
    ],
)
def test_sb3_check_env_passes_without_warnings(overrides, strict_warnings):
    check_env(GimbalEnv("paper-sine-dr", **overrides), warn=True)


def test_is_a_vec_env_with_sb3_spaces():
    venv = GimbalSB3VecEnv("paper-step-dr", num_envs=6, seed=0, **FAST)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 6
    assert venv.observation_space.shape == (15,) and venv.observation_space.dtype == np.float32
    assert venv.action_space.shape == (2,)
    assert venv.render_mode is None
    obs = venv.reset()
    assert obs.shape == (6, 15) and obs.dtype == np.float32
    obs, rewards, dones, infos = venv.step(np.zeros((6, 2), np.float32))
    assert rewards.dtype == np.float32 and rewards.shape == (6,)
    assert dones.dtype == np.bool_ and not dones.any()
    assert isinstance(infos, list) and len(infos) == 6
    assert all(set(i) == {"cost", "TimeLimit.truncated"} for i in infos)
    assert all(type(i["cost"]) is float for i in infos)
    assert set(venv.step_info) == {
        "cost",
        "normalized_error",
        "breach",
        "numerical_fault",
        "inv_inertia",
        "back_emf",
        "resistance",
    }
    assert venv.sim.rate.shape == (6, 2)


def dummy_of_singles(num_envs, scenario, overrides):
    return DummyVecEnv([lambda: GimbalEnv(scenario, **overrides) for _ in range(num_envs)])


@settings(max_examples=6, deadline=None)
@given(num_envs=st.integers(1, 5), seed=st.integers(0, 2**40))
def test_equals_dummy_vec_env_of_single_envs(num_envs, seed):
    """Same observations, rewards, dones, terminal observations and TimeLimit flags as SB3's
    DummyVecEnv over single envs, bit for bit, across episode ends."""
    ours = GimbalSB3VecEnv(
        "paper-sine-dr", num_envs=num_envs, seed=seed, num_threads=1, **STAGGERED
    )
    theirs = dummy_of_singles(num_envs, "paper-sine-dr", STAGGERED)
    theirs.seed(seed)
    assert bits(ours.reset()) == bits(theirs.reset())
    rng = np.random.default_rng(seed)
    done_count = 0
    for _ in range(130):
        actions = rng.uniform(-2, 2, (num_envs, 2)).astype(np.float32)
        obs_a, rew_a, done_a, info_a = ours.step(actions)
        obs_b, rew_b, done_b, info_b = theirs.step(actions.copy())
        assert bits(obs_a) == bits(obs_b)
        assert bits(rew_a) == bits(rew_b)
        assert bits(done_a) == bits(done_b)
        for a, b in zip(info_a, info_b, strict=True):
            assert a["cost"] == b["cost"]
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                assert bits(a["terminal_observation"]) == bits(b["terminal_observation"])
        for i in np.flatnonzero(done_a):
            for name in ("inv_inertia", "back_emf", "resistance"):
                assert bits(ours.reset_infos[i][name]) == bits(theirs.reset_infos[i][name])
        done_count += int(done_a.sum())
    assert done_count >= num_envs


def test_old_name_warns_and_is_the_same_class():
    import gimbal_gym.sb3

    with pytest.warns(DeprecationWarning, match="GimbalSB3VecEnv"):
        from gimbal_gym.sb3 import GimbalVecEnv
    assert GimbalVecEnv is GimbalSB3VecEnv
    old = GimbalVecEnv("paper-step-dr", num_envs=2, seed=5, **FAST)
    new = GimbalSB3VecEnv("paper-step-dr", num_envs=2, seed=5, **FAST)
    actions = np.full((2, 2), 0.3, np.float32)
    assert bits(old.reset()) == bits(new.reset())
    assert bits(old.step(actions)[0]) == bits(new.step(actions)[0])
    with pytest.raises(AttributeError, match="GimbalVecEnvv"):
        gimbal_gym.sb3.GimbalVecEnvv  # noqa: B018  (a typo still fails)


def test_terminal_observation_and_time_limit_flag():
    venv = GimbalSB3VecEnv("paper-step", num_envs=3, seed=0, **FAST)
    t = venv.field_names.index("time")
    venv.reset()
    for _ in range(venv.episode_steps):
        obs, _, dones, infos = venv.step(np.zeros((3, 2)))
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"][t] == np.float32(0.05)
        assert obs[i, t] == 0.0  # already the next episode's first observation
    breach = GimbalSB3VecEnv("paper-step", num_envs=2, seed=0, **FAST, terminate_on_breach=True)
    breach.reset()
    for _ in range(breach.episode_steps):
        _, _, dones, infos = breach.step(np.full((2, 2), -1.0))
        if dones.any():
            break
    assert dones.all() and all(not i["TimeLimit.truncated"] for i in infos)
    assert all(i["cost"] > 0 for i in infos)


def test_seed_applies_at_the_next_reset_as_in_sb3():
    def episode_scales(venv):
        venv.reset()
        return bits(venv.get_attr("back_emf")[0]), bits(venv.step_info["back_emf"])

    a = GimbalSB3VecEnv("paper-step-dr", num_envs=4, seed=3)
    b = GimbalSB3VecEnv("paper-step-dr", num_envs=4)
    assert b.seed(3) == [3, 4, 5, 6]
    first = episode_scales(a)
    assert episode_scales(b) == first
    # Without a new seed, the next reset draws the next episodes.
    assert episode_scales(a) != first
    a.seed(3)
    a.step(np.zeros((4, 2)))  # seeding takes effect at reset, not now
    assert episode_scales(a) == first
    assert [int(s) for s in a.get_attr("seed")] == [3, 4, 5, 6]


def test_get_attr_set_attr_env_method_env_is_wrapped():
    venv = GimbalSB3VecEnv("paper-step-dr", num_envs=4, seed=0, **FAST)
    venv.reset()
    venv.step(np.full((4, 2), 0.2))
    assert venv.get_attr("render_mode") == [None] * 4
    assert venv.get_attr("scenario", indices=[1])[0]["perturbation"] == 0.5
    assert venv.get_attr("episode_steps", indices=2) == [50]
    costs = venv.get_attr("cost")
    assert [float(c) for c in costs] == venv.step_info["cost"].tolist()
    err = venv.get_attr("normalized_error", indices=[0, 3])
    assert len(err) == 2 and err[0].shape == (2,)
    assert venv.has_attr("inv_inertia") and not venv.has_attr("no_such_thing")
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_thing")
    venv.set_attr("curriculum_level", 3, indices=[0, 2])
    assert venv.get_attr("curriculum_level", indices=[0, 2]) == [3, 3]
    with pytest.raises(AttributeError):
        venv.get_attr("curriculum_level", indices=[1])
    for read_only in ("cost", "sim", "step_info"):
        with pytest.raises(AttributeError, match="read-only"):
            venv.set_attr(read_only, 1)
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 4
    assert venv.env_is_wrapped(Monitor, indices=[1]) == [False]
    assert venv.env_method("get_wrapper_attr", "episode_steps", indices=[3]) == [50]
    assert venv.env_method("has_wrapper_attr", "cost") == [True] * 4
    time_before = venv.sim.time.copy()
    results = venv.env_method("reset", indices=[1, 2], seed=9)
    assert [obs.shape for obs, _ in results] == [(15,), (15,)]
    assert set(results[0][1]) == {"inv_inertia", "back_emf", "resistance"}
    assert (venv.sim.time[[1, 2]] == 0).all()
    assert (venv.sim.time[[0, 3]] == time_before[[0, 3]]).all()
    # reset(seed=9) on two instances gives them the same episode, as on two single envs.
    assert bits(results[0][1]["back_emf"]) == bits(results[1][1]["back_emf"])
    with pytest.raises(AttributeError, match="env_method supports"):
        venv.env_method("render")
    with pytest.raises(NotImplementedError, match="does not render"):
        venv.render()
    with pytest.raises(NotImplementedError):
        venv.get_images()


def test_bad_actions_and_lifecycle():
    venv = GimbalSB3VecEnv("paper-step", num_envs=2, **FAST)
    with pytest.raises(ResetNeededError):
        venv.step(np.zeros((2, 2)))
    venv.reset()
    with pytest.raises(NonFiniteError):
        venv.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        venv.step(np.zeros((3, 2)))
    venv.step(np.zeros((2, 2)))
    venv.close()
    venv.close()
    with pytest.raises(ClosedEnvironmentError):
        venv.step(np.zeros((2, 2)))


def test_vec_monitor_and_vec_normalize():
    venv = VecNormalize(
        VecMonitor(GimbalSB3VecEnv("paper-step-dr", num_envs=4, seed=0, **FAST)), gamma=0.99
    )
    obs = venv.reset()
    assert obs.shape == (4, 15) and np.isfinite(obs).all()
    episodes = []
    for _ in range(120):
        obs, rewards, dones, infos = venv.step(np.random.default_rng(0).uniform(-1, 1, (4, 2)))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        for done, info in zip(dones, infos, strict=True):
            if done:
                episodes.append(info["episode"])
                terminal = info["terminal_observation"]
                assert terminal.shape == (15,) and np.isfinite(terminal).all()
    assert len(episodes) == 8
    assert all(e["l"] == 50 for e in episodes)
    assert all(0 < e["r"] <= 50 for e in episodes)  # the envelope reward is at most 1
    assert venv.obs_rms.count > 100


def test_ppo_learns_briefly_on_the_batch():
    venv = VecMonitor(GimbalSB3VecEnv("paper-step-dr", num_envs=8, seed=0, num_threads=1, **FAST))
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=64,
        batch_size=128,
        n_epochs=2,
        policy_kwargs={"net_arch": [16]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    assert len(model.ep_info_buffer) > 0
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (8, 2)


def mean_episode_cost(venv, policy, episodes_per_env=1):
    """Mean cost (envelope breaches summed over an episode) per episode."""
    obs = venv.reset()
    totals = np.zeros(venv.num_envs)
    finished = []
    while len(finished) < episodes_per_env * venv.num_envs:
        obs, _, dones, infos = venv.step(policy(obs))
        totals += [i["cost"] for i in infos]
        for i in np.flatnonzero(dones):
            finished.append(totals[i])
            totals[i] = 0.0
    return float(np.mean(finished))


@pytest.mark.slow
def test_ppo_lowers_the_episode_cost_against_zero_action(record_property):
    overrides = {"episode_seconds": 0.5}
    train = VecNormalize(
        GimbalSB3VecEnv("paper-step", num_envs=16, seed=0, **overrides), norm_reward=False
    )
    model = PPO(
        "MlpPolicy",
        train,
        n_steps=256,
        batch_size=512,
        learning_rate=1e-3,
        ent_coef=0.0,
        policy_kwargs={"net_arch": [64, 64]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=120_000)
    train.training = False
    evaluate = GimbalSB3VecEnv("paper-step", num_envs=16, seed=100, **overrides)
    zero = mean_episode_cost(evaluate, lambda obs: np.zeros((len(obs), 2), np.float32))
    evaluate.seed(100)
    learned = mean_episode_cost(
        evaluate, lambda obs: model.predict(train.normalize_obs(obs), deterministic=True)[0]
    )
    record_property("zero_action_cost", zero)
    record_property("ppo_cost", learned)
    print(f"mean episode cost: zero action {zero:.1f}, PPO {learned:.1f}")
    assert learned < 0.5 * zero
