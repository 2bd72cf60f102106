"""Numerical faults through the Python API: extreme parameters that
drive a state out of its physical bounds never produce a silent NaN, are reported, and
leave every other instance bitwise identical to a run without them."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from conftest import bits
from gimbal_gym import ENV_ID, Simulator
from gimbal_gym.sb3 import GimbalSB3VecEnv

N, K = 6, 2


def test_absurd_plant_params_are_reported_and_reset_never_nan():
    sim = Simulator(3, num_threads=1)
    sim.set_plant_params(0, {"C_m": 1e200})  # finite and > 0: accepted, but absurd
    for _ in range(5):
        sim.step(np.full((3, 2), 2.0))
        assert sim.numerical_fault.all()
        assert np.isfinite(sim.rate).all() and np.isfinite(sim.torque).all()
        assert (sim.time == 0).all() and (sim.rate == 0).all()
    fault = sim.numerical_fault
    assert fault.dtype == bool and not fault.flags.writeable
    sim.set_plant_params(0, {"C_m": 0.625})
    for _ in range(50):
        sim.step(np.full((3, 2), 5.0))
    assert not fault.any() and (sim.rate[:, 0] > 0).all()  # live view, back to normal


@pytest.mark.parametrize("threads", [1, 2, 7])
def test_simulator_fault_of_one_instance_leaves_the_others_bitwise_identical(threads):
    def run(extreme):
        sim = Simulator(N, num_threads=threads)
        sim.perturb(0.5, 9)
        scale = sim.param_scale("back_emf")
        if extreme:
            scale[K] = 1e300
        sim.set_param_scale("back_emf", scale)
        rng = np.random.default_rng(0)
        trace, flags = [], []
        for _ in range(200):
            sim.step(rng.uniform(-5, 5, (N, 2)))
            trace.append((sim.rate.copy(), sim.torque.copy(), sim.time.copy()))
            flags.append(sim.numerical_fault.copy())
        return trace, np.array(flags)

    nominal, no_faults = run(False)
    extreme, faults = run(True)
    assert not no_faults.any()
    assert faults[:, K].any() and not np.delete(faults, K, axis=1).any()
    others = [i for i in range(N) if i != K]
    for a, b in zip(nominal, extreme, strict=True):
        for x, y in zip(a, b, strict=True):
            assert bits(x[others]) == bits(y[others])
            assert np.isfinite(y).all()


@pytest.mark.filterwarnings("ignore:.*not within the observation space")  # documented
def test_single_env_reports_the_fault_and_truncates():
    env = gym.make(ENV_ID, scenario="paper-step", **{"pitch.C_m": 1e200})
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array([0.5, 0.5]))
    assert info["numerical_fault"] is True
    assert truncated and not terminated and reward == 0.0
    env.reset()  # the episode ended: a new one starts
    *_, info = env.step(np.zeros(2))
    assert isinstance(info["numerical_fault"], bool)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_fault_of_one_instance_leaves_the_others_bitwise_identical(mode):
    # u_max = 1e300 V: a full action on instance K leaves every physical bound.
    def run(extreme):
        venv = gym.make_vec(
            ENV_ID,
            num_envs=N,
            vectorization_mode="vector_entry_point",
            scenario="paper-step-dr",
            autoreset_mode=mode,
            u_max=1e300,
            num_threads=2,
        )
        venv.reset(seed=5)
        rng = np.random.default_rng(1)
        trace, faults = [], []
        for k in range(300):
            a = rng.uniform(-4e-300, 4e-300, (N, 2))
            if extreme and k % 40 < 2:
                a[K] = 1.0
            obs, reward, terminated, truncated, info = venv.step(a)
            assert np.isfinite(reward).all()
            trace.append((obs, reward, terminated, truncated))
            # SAME_STEP: an instance that ended is restarted at once; the ending step's
            # keys (numerical_fault among them) are in final_info.
            src = info.get("final_info", info) if mode == AutoresetMode.SAME_STEP else info
            f = src.get("numerical_fault", np.zeros(N, bool)) & src.get(
                "_numerical_fault", np.zeros(N, bool)
            )
            faults.append(f)
            if f.any():
                assert truncated[f].all() and (reward[f] == 0).all()
        return trace, np.array(faults)

    nominal, none = run(False)
    extreme, faults = run(True)
    assert not none.any()
    assert faults[:, K].sum() >= 5 and not np.delete(faults, K, axis=1).any()
    others = [i for i in range(N) if i != K]
    for a, b in zip(nominal, extreme, strict=True):
        for x, y in zip(a, b, strict=True):
            assert bits(x[others]) == bits(y[others])


def test_sb3_vec_env_reports_faults_in_its_infos():
    venv = GimbalSB3VecEnv("paper-step", num_envs=2, seed=0, **{"yaw.L_a": 1e-300})
    venv.reset()
    _, rewards, dones, infos = venv.step(np.ones((2, 2)))
    assert dones.all() and np.isfinite(rewards).all()
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert venv.get_attr("numerical_fault") == [True, True]
