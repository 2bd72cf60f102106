"""RL libraries that nobody here wrote, each in a short real run of its example script
(`examples/`): TorchRL, skrl, CleanRL's Gymnasium wrapper chain, sb3-contrib."""

import sys

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from conftest import ROOT
from gimbal_gym import GimbalVectorEnv

EXAMPLES = ROOT / "examples"
sys.path.insert(0, str(EXAMPLES))

import cleanrl_wrappers  # noqa: E402
import recurrent_ppo  # noqa: E402
import skrl_ppo  # noqa: E402
import torchrl_rollout  # noqa: E402


@pytest.fixture(autouse=True)
def one_torch_thread():
    # Small networks on a shared 2-core machine: more threads only contend.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# Episodes of 50 steps that random actions end early, at different times per instance.
STAGGERED = {
    "scenario": "paper-sine-dr",
    "episode_seconds": 0.05,
    "terminate_on_breach": True,
    "kappa1": 150.0,
    "gyro_noise": 0.01,
}


@pytest.mark.parametrize("mode", [AutoresetMode.DISABLED, AutoresetMode.SAME_STEP])
def test_torchrl_specs_and_a_rollout_that_replays_bit_for_bit(mode):
    from torchrl.envs.utils import check_env_specs

    check_env_specs(torchrl_rollout.make_env(3, mode, seed=1, **STAGGERED))
    env = torchrl_rollout.make_env(4, mode, seed=3, **STAGGERED)
    td = torchrl_rollout.rollout(env, 120)
    assert td.batch_size == (4, 120)
    done = td["next", "done"][..., 0].numpy()
    assert done.sum() >= 8 and done.any(axis=1).all()
    # TorchRL restarted every ended instance (DISABLED: by a masked reset) before its
    # next step; in SAME_STEP it read the episode's final observation from final_obs.
    t = GimbalVectorEnv(1, **STAGGERED).field_names.index("time")
    obs, next_obs = td["observation"].numpy(), td["next", "observation"].numpy()
    assert (obs[:, 1:, t][done[:, :-1]] == 0).all()
    assert (next_obs[..., t][done] > 0).all()
    # The same actions on the env itself, restarting what ended, give the same run.
    native = GimbalVectorEnv(4, autoreset_mode=AutoresetMode.DISABLED, **STAGGERED)
    native.reset(seed=3)  # TorchRL's set_seed
    o, _ = native.reset()  # the rollout's first reset
    for k in range(120):
        assert np.array_equal(o, obs[:, k]), k
        o, r, term, trunc, _ = native.step(td["action"][:, k].numpy())
        assert np.array_equal(o, next_obs[:, k]), k
        assert np.array_equal(r.astype(np.float32), td["next", "reward"][:, k, 0].numpy())
        assert np.array_equal(term, td["next", "terminated"][:, k, 0].numpy())
        assert np.array_equal(trunc, td["next", "truncated"][:, k, 0].numpy())
        if (term | trunc).any():
            o, _ = native.reset(options={"reset_mask": term | trunc})
    env.close()


def test_torchrl_refuses_next_step():
    with pytest.raises(RuntimeError, match="SAME_STEP or DISABLED"):
        torchrl_rollout.make_env(2, AutoresetMode.NEXT_STEP, seed=0, **STAGGERED)


def test_skrl_ppo_updates_the_policy(tmp_path):
    torch.manual_seed(0)
    initial = skrl_ppo.Policy(*spaces(), "cpu").state_dict()
    torch.manual_seed(0)
    agent = skrl_ppo.train(8, 96, 32, str(tmp_path), **STAGGERED)
    trained = agent.policy.state_dict()
    # Three updates moved every parameter from its (same-seed) initial value.
    assert all(not torch.equal(initial[k], trained[k]) for k in initial)
    assert all(torch.isfinite(v).all() for v in trained.values())
    assert agent.memory.memory_size == 32 and agent.memory.num_envs == 8


def spaces():
    venv = GimbalVectorEnv(1, **STAGGERED)
    return venv.single_observation_space, venv.single_action_space


def test_cleanrl_wrapper_chain_reports_the_tasks_own_episode_returns():
    venv = cleanrl_wrappers.make_env(4, **STAGGERED)
    episodes = cleanrl_wrappers.run(venv, 150, seed=5)
    assert len(episodes) >= 8
    # The same actions on the bare env (in bounds after ClipAction) give the same returns.
    bare = GimbalVectorEnv(4, **STAGGERED)
    bare.reset(seed=5)
    rng = np.random.default_rng(5)
    running, expected = np.zeros(4), []
    for _ in range(150):
        actions = np.clip(rng.uniform(-2.0, 2.0, (4, 2)).astype(np.float32), -1, 1)
        _, reward, term, trunc, _ = bare.step(actions)
        running += reward
        for i in np.flatnonzero(term | trunc):
            expected.append((int(i), float(running[i])))
            running[i] = 0.0
    assert [(i, r) for i, r, _ in episodes] == expected
    assert all(1 <= n <= 50 for *_, n in episodes)
    obs, _ = venv.reset(seed=0)
    assert np.abs(obs).max() <= 10


def test_sb3_contrib_recurrent_ppo(tmp_path):
    model = recurrent_ppo.train(4, 256, 32, seed=0, **STAGGERED)
    assert model.num_timesteps == 256
    assert np.isfinite(recurrent_ppo.evaluate(model, 60))
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = recurrent_ppo.RecurrentPPO.load(path, device="cpu")
    obs = model.get_env().reset()
    starts = np.ones(4, dtype=bool)
    a, state = model.predict(obs, episode_start=starts, deterministic=True)
    b, state_b = loaded.predict(obs, episode_start=starts, deterministic=True)
    assert np.array_equal(a, b) and np.array_equal(state[0], state_b[0])
    # The LSTM state matters: the same observation with another state acts otherwise.
    c, _ = model.predict(obs, state=state, episode_start=~starts, deterministic=True)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(
    ("example", "argv"),
    [
        (torchrl_rollout, ["--num-envs", "4", "--steps", "60", "--episode-seconds", "0.02"]),
        (skrl_ppo, ["--num-envs", "4", "--timesteps", "40", "--rollouts", "20"]),
        (cleanrl_wrappers, ["--num-envs", "4", "--steps", "60", "--episode-seconds", "0.02"]),
        (recurrent_ppo, ["--num-envs", "2", "--timesteps", "64", "--n-steps", "16"]),
    ],
)
def test_example_commands(example, argv, capsys):
    example.main(argv)
    assert capsys.readouterr().out.strip()
