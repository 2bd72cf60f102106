"""One owner for the tuned gains: the core's gains file, the same from every entry point."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gimbal_gym
from gimbal_gym import _core
from gimbal_gym.envs import load_scenario
from gimbal_gym.policies import (
    DEFAULT_GAINS_PATH,
    PID,
    POLICIES,
    default_gains,
    gain_tasks,
    rollout,
)

SCENARIO = "paper-sine-dr"
STEPS = 300
SEEDS = np.array([11, 12, 13], dtype=np.uint64)
RESIDUAL = {"residual": "pid", "episode_seconds": STEPS * 1e-3}


def test_the_compiled_in_gains_are_the_source_trees_file():
    assert DEFAULT_GAINS_PATH.read_text(encoding="utf-8") == _core.DEFAULT_GAINS_TOML
    assert default_gains() == default_gains(DEFAULT_GAINS_PATH)
    for name, cls in POLICIES.items():
        assert default_gains()[name], name
        # Each policy's constructor starts from that table.
        params = cls().params
        assert {k: params[k] for k in default_gains()[name]} == default_gains()[name]


def _gains(scenario: dict) -> dict[str, float]:
    return dict(scenario["residual_pid"])


def test_every_entry_point_has_the_tuned_residual_pid():
    tuned = {k: v for k, v in default_gains()["pid"].items() if k != "u_max"}
    hand_designed = _core.PidPolicy(1).params
    assert tuned["kp"] != hand_designed["kp"]  # the test would see a fallback
    text = load_scenario(SCENARIO)
    batch = _core.EnvBatch(text, dict(RESIDUAL), num_envs=1, num_threads=1, seed=0)
    env = gym.make(gimbal_gym.ENV_ID, scenario=SCENARIO, **RESIDUAL)
    venv = gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        scenario=SCENARIO,
        **RESIDUAL,
    )
    for scenario in (batch.scenario, env.unwrapped.scenario, venv.unwrapped.scenario):
        assert _gains(scenario) == tuned


def _drive(step, obs, n: int) -> np.ndarray:
    """Voltages of STEPS periods driven by a fresh tuned PID on the observations."""
    pid = PID()
    out = []
    for _ in range(STEPS):
        obs, voltage = step(pid(obs.reshape(n, -1)))
        out.append(np.array(voltage).reshape(n, 2))
    return np.stack(out)


def test_envbatch_gym_make_and_the_rust_rollout_give_the_same_residual_pid_bit_for_bit():
    # The Rust rollout: PID's actions on top of the residual PID, no Python per step.
    run = rollout(PID(), SCENARIO, num_envs=len(SEEDS), seeds=SEEDS, num_threads=1, **RESIDUAL)
    expected = run.signals["voltage"]
    assert expected.shape == (STEPS, len(SEEDS), 2)

    batch = _core.EnvBatch(
        load_scenario(SCENARIO),
        dict(RESIDUAL),
        num_envs=len(SEEDS),
        num_threads=1,
        autoreset="same_step",
        seed=0,
    )
    batch.reset(seeds=SEEDS)

    def batch_step(action):
        batch.step(np.asarray(action, np.float64))
        return batch.obs, batch.voltage

    assert np.array_equal(_drive(batch_step, batch.obs, len(SEEDS)), expected)

    for i, seed in enumerate(SEEDS):
        env = gym.make(gimbal_gym.ENV_ID, scenario=SCENARIO, **RESIDUAL)
        obs, _ = env.reset(seed=int(seed))

        def env_step(action, env=env):
            obs, *_ = env.step(np.asarray(action[0], np.float32))
            return obs, env.unwrapped.batch.voltage

        # gym.make's actions are float32: the PID's float64 actions round, so compare a
        # float32-rounded rollout of the same instance.
        run32 = []
        pid = PID()
        batch32 = _core.EnvBatch(
            load_scenario(SCENARIO), dict(RESIDUAL), num_envs=1, num_threads=1, seed=0
        )
        batch32.reset(seeds=np.array([seed], np.uint64))
        o = batch32.obs
        for _ in range(STEPS):
            batch32.step(pid(o).astype(np.float32))
            o = batch32.obs
            run32.append(batch32.voltage.copy())
        got = _drive(env_step, obs, 1)
        assert np.array_equal(got[:, 0], np.stack(run32)[:, 0]), seed
        assert np.allclose(got[:, 0], expected[:, i], atol=1e-5)


def test_a_task_table_replaces_the_default_gains_name_by_name(tmp_path):
    path = tmp_path / "gains.toml"
    path.write_text(
        "[pid]\nkp = 2.0\nki = 100.0\n[tasks.fast.pid]\nkp = 3.0\n"
        "[tasks.fast.results.pid]\ncommand = 'x'\n",
        encoding="utf-8",
    )
    assert default_gains(path)["pid"] == {"kp": 2.0, "ki": 100.0}
    assert default_gains(path, task="fast")["pid"] == {"kp": 3.0, "ki": 100.0}
    assert default_gains(path, task="other")["pid"] == {"kp": 2.0, "ki": 100.0}
    assert gain_tasks(path) == ["fast"]
    path.write_text("[pid]\nkp = 2.0\n[tasks.fast.pid]\ngain = 3.0\n", encoding="utf-8")
    with pytest.raises(gimbal_gym.UnknownNameError, match=r"tasks\.fast\.pid"):
        default_gains(path, task="fast")


@pytest.mark.parametrize("task", gain_tasks())
def test_each_tasks_own_gains_reach_the_constructors(task):
    for name, cls in POLICIES.items():
        own = default_gains(task=task)[name]
        params = cls(task=task).params
        assert {k: params[k] for k in own} == own, (task, name)
