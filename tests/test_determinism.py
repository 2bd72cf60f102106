"""Determinism through the Python API: the same seed gives bitwise the
same trajectories for 1, 2 and 7 threads and for batch sizes that chunk differently
(chunks hold at least 256 instances, about four per thread), with the reference policies
acting from Python on observations and inside Rust rollouts; a different seed gives a
different run. (The core's own checks are in crates/gimbal-core/tests/determinism.rs; the
sweep's are in test_sweep.py.)"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from conftest import SENSORS
from gimbal_gym import ENV_ID
from gimbal_gym.policies import PID, PPC, rollout
from gimbal_gym.sb3 import GimbalSB3VecEnv

THREADS = [1, 2, 7]
SIZES = [300, 700]
WATCH = [0, 1, 255, 256, 299]
SCENARIO = {"scenario": "paper-sine-dr", "episode_seconds": 0.04, "gyro_noise": 0.001}


def closed_loop(
    make_policy, num_envs, threads, seed, mode=AutoresetMode.NEXT_STEP, scenario=SCENARIO
):
    venv = gym.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        num_threads=threads,
        autoreset_mode=mode,
        **scenario,
    )
    policy = make_policy()
    obs, _ = venv.reset(seed=seed)
    out = []
    for _ in range(100):  # 2.5 episodes: autoresets included
        action = policy(obs)
        obs, reward, terminated, truncated, _ = venv.step(action)
        out.append((obs[WATCH].tobytes(), reward[WATCH].tobytes(), (terminated | truncated)[WATCH]))
    return [(o, r, d.tobytes()) for o, r, d in out]


@pytest.mark.parametrize("make_policy", [PPC, PID], ids=["PPC", "PID"])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_with_python_policies_is_bitwise_identical(make_policy, mode):
    reference = closed_loop(make_policy, SIZES[0], 1, seed=5, mode=mode)
    for n in SIZES:
        for threads in THREADS:
            if (n, threads) != (SIZES[0], 1):
                assert closed_loop(make_policy, n, threads, 5, mode) == reference, (n, threads)
    assert closed_loop(make_policy, SIZES[0], 2, seed=6, mode=mode) != reference


@pytest.mark.parametrize("base", ["paper-sine-dr", "coupled-sine-dr"])
def test_sensor_and_amplifier_options_are_bitwise_identical(base):
    scenario = {**SCENARIO, **SENSORS, "scenario": base}
    reference = closed_loop(PID, SIZES[0], 1, seed=5, scenario=scenario)
    for threads in THREADS[1:]:
        assert closed_loop(PID, SIZES[1], threads, 5, scenario=scenario) == reference, threads
    assert closed_loop(PID, SIZES[0], 1, 5) != reference


def test_sb3_vec_env_is_bitwise_identical_for_any_threads():
    def run(threads, seed):
        venv = GimbalSB3VecEnv(num_envs=SIZES[1], num_threads=threads, seed=seed, **SCENARIO)
        obs = venv.reset()
        pid = PID()
        out = []
        for _ in range(60):
            obs, reward, done, _ = venv.step(pid(obs).astype(np.float32))
            out.append((obs[WATCH].tobytes(), reward[WATCH].tobytes(), done[WATCH].tobytes()))
        return out

    reference = run(1, 3)
    assert run(2, 3) == reference and run(7, 3) == reference
    assert run(1, 4) != reference


@pytest.mark.parametrize("make_policy", [PPC, PID], ids=["PPC", "PID"])
def test_rust_rollouts_are_bitwise_identical(make_policy):
    def run(n, threads, seed):
        r = rollout(make_policy(), num_envs=n, seed=seed, num_threads=threads, **SCENARIO)
        return [
            r.rate[:, WATCH].tobytes(),
            r.voltage[:, WATCH].tobytes(),
            r.ended[:, WATCH].tobytes(),
        ]

    reference = run(SIZES[0], 1, 8)
    for n in SIZES:
        for threads in THREADS:
            assert run(n, threads, 8) == reference, (n, threads)
    assert run(SIZES[0], 1, 9) != reference
