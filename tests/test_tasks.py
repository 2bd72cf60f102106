"""The benchmark's headline tasks: a reference whose frequency and phase are drawn per
(instance, episode), the same from every entry point, and the fixed reference unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gimbal_gym import ScenarioError, _core
from gimbal_gym.agents import python_rollout
from gimbal_gym.envs import GimbalVectorEnv, load_scenario
from gimbal_gym.policies import ADRC, rollout

DRAWN = {
    "reference": "sine",
    "reference_frequency": {"min": 0.2, "max": 1.0},
    "reference_phase": {"min": -math.pi, "max": math.pi},
    "episode_seconds": 0.2,
}


def _batch(overrides, n=6, seed=0):
    text = load_scenario("paper-sine-dr")
    batch = _core.EnvBatch(text, overrides, num_envs=n, num_threads=1, seed=seed)
    batch.reset()
    return batch


def test_each_instance_and_episode_draws_its_own_reference_keyed_by_its_seed():
    batch = _batch(DRAWN)
    draws = np.array(batch.reference_draws)
    f, phase = draws[:, 0], draws[:, 1]
    assert np.all((f >= 0.2) & (f <= 1.0)) and np.all(np.abs(phase) <= math.pi)
    assert len(set(f)) == len(f) and len(set(phase)) == len(phase)
    # Instance i of a batch seeded s is a single instance seeded s + i.
    single = _batch(DRAWN, n=1, seed=3)
    assert np.array_equal(single.reference_draws[0], draws[3])
    # The next episode draws anew; reseeding repeats the first.
    batch.reset()
    assert not np.array_equal(batch.reference_draws, draws)
    batch.reset(seeds=np.arange(6, dtype=np.uint64))
    assert np.array_equal(batch.reference_draws, draws)
    # The observation's reference (index 1 and 8) follows each instance's own sine.
    for _ in range(37):
        batch.step(np.zeros((6, 2)))
    t = batch.sim.time
    x_d = np.sin(2.0 * math.pi * f * t + phase)
    assert np.array_equal(batch.obs[:, 1], x_d.astype(np.float32))
    assert np.array_equal(batch.obs[:, 8], x_d.astype(np.float32))


def test_a_fixed_reference_draws_nothing_new():
    fixed = _batch({"episode_seconds": 0.2})
    assert np.array_equal(fixed.reference_draws, np.tile([0.5, 0.0], (6, 1)))
    # A range of zero width draws the same value as the number (same outputs bit for bit).
    same = _batch({**DRAWN, "reference_frequency": {"min": 0.5, "max": 0.5}, "reference_phase": 0})
    for _ in range(50):
        fixed.step(np.full((6, 2), 0.3))
        same.step(np.full((6, 2), 0.3))
        assert np.array_equal(fixed.obs, same.obs) and np.array_equal(fixed.reward, same.reward)


def test_the_rust_rollout_the_python_rollout_and_the_vector_env_agree_on_drawn_references():
    seeds = np.arange(100, 108, dtype=np.uint64)
    run = rollout(ADRC(), "sine-random", num_envs=8, seeds=seeds, episode_seconds=0.3)
    by_python = python_rollout(
        ADRC(num_envs=8), "sine-random", seeds=seeds, episode_seconds=0.3, num_threads=1
    )
    for name in ("reference", "rate", "voltage"):
        assert np.array_equal(run.signals[name], by_python.signals[name]), name
    venv = GimbalVectorEnv(8, scenario="sine-random", episode_seconds=0.3)
    obs, _ = venv.reset(seed=100)
    assert np.array_equal(obs[:, 1], run.signals["reference"][0, :, 0].astype(np.float32))


def test_a_drawn_reference_needs_a_sine():
    with pytest.raises(ScenarioError, match="sine"):
        _batch({**DRAWN, "reference": "step"})
    with pytest.raises(ScenarioError, match="reference_frequency"):
        _batch({**DRAWN, "reference_frequency": {"min": -1.0, "max": 1.0}})
    with pytest.raises(ScenarioError, match="reference_phase"):
        _batch({**DRAWN, "reference_phase": {"min": 1.0, "max": -1.0}})


@pytest.mark.parametrize("task", ["sine-random", "step-random"])
def test_the_headline_tasks_draw_their_timing(task):
    s = GimbalVectorEnv(1, scenario=task).scenario
    for key in ("disturbance_amplitude", "disturbance_omega", "disturbance_phase"):
        assert isinstance(s[key], dict), key
    assert s["perturbation"] == 0.5
    if task == "sine-random":
        assert isinstance(s["reference_frequency"], dict)
        assert isinstance(s["reference_phase"], dict)


def _exploit_module():
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location("exploit", ROOT / "benchmarks" / "exploit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pulse_schedule_adds_one_pulse_per_instant_and_tells_the_observer():
    exploit = _exploit_module()
    params = ADRC().params
    plain = exploit.PulsedADRC(params, 1e-3)
    pulsed = exploit.PulsedADRC(params, 1e-3, [0.010, 0.020], [1.0, -1.0], 4.0, 0.002)
    t = np.arange(30) * 1e-3
    pulse = pulsed.pulse(t)
    assert np.flatnonzero(pulse).tolist() == [8, 18]
    assert pulse[8] == 4.0 and pulse[18] == -4.0
    # Without pulses the law is ADRC's (to rounding); with them the observer is fed the
    # applied voltage, so the next action differs from ADRC's.
    batch = _batch({"episode_seconds": 0.05}, n=2)
    reference = ADRC()
    for k in range(30):
        obs = batch.obs.copy()
        a, b, c = reference(obs), plain(obs), pulsed(obs)
        assert np.allclose(a, b, rtol=0, atol=1e-12)
        if k == 8:
            assert np.allclose(c, np.clip(b + 0.4, -1, 1), rtol=0, atol=1e-12)
        if k == 9:
            assert not np.allclose(c, b, rtol=0, atol=1e-6)
        batch.step(a)
