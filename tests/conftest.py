"""What several test modules share: the repository root, bitwise comparison of arrays, a
fixture that turns warnings into errors, and the reference policies' harness (observations
rebuilt from a rollout, the policy on them against the Rust rollout bit for bit, bad gains
refused)."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from gimbal_gym import GimbalError, OutOfRangeError
from gimbal_gym.policies import rollout

ROOT = Path(__file__).resolve().parents[1]
"""The root of the source checkout."""

OBS_DIM, PRIVILEGED_DIM, TIME = 15, 17, 14
"""Observation lengths without and with the privileged fields; the index of time."""


# Every gyro and amplifier option on at once (each defaults to off).
SENSORS = {
    "gyro_omega_n": 800.0,
    "gyro_zeta": 0.5,
    "gyro_bias": {"min": -0.02, "max": 0.02},
    "gyro_quantization": 1e-3,
    "gyro_delay": 2,
    "amplifier_dead_zone": 0.2,
    "amplifier_slew_rate": 5000.0,
}


def bits(*arrays):
    """The dtype, shape and bytes of each array: equal only where the arrays are bit for bit
    equal (so -0.0 != 0.0, and a NaN equals the same NaN)."""
    return tuple(
        (a.dtype, a.shape, a.view(np.uint8).tobytes()) for a in map(np.ascontiguousarray, arrays)
    )


@pytest.fixture
def strict_warnings():
    """Every warning raised inside the test is an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def observations_of(run, k, dim=PRIVILEGED_DIM):
    """The observations (num_envs, dim) of every instance at sample k, rebuilt from the
    true signals (the paper scenarios have no gyro noise; 15-entry policies ignore the
    privileged carrier rate)."""
    obs = np.zeros((run.num_envs, dim), dtype=np.float32)
    for axis in range(2):
        obs[:, 7 * axis] = run.rate_error[k, :, axis]
        obs[:, 7 * axis + 1] = run.reference[k, :, axis]
        obs[:, 7 * axis + 2] = run.rate[k, :, axis]
        obs[:, 7 * axis + 3] = run.torque[k, :, axis]
        if dim == PRIVILEGED_DIM:
            obs[:, OBS_DIM + axis] = run.carrier_rate[k, :, axis]
    obs[:, TIME] = run.time[k]
    return obs


def assert_policy_equals_rollout(cls, scenario, dim):
    """``cls`` called from Python on the observations of a Rust rollout of ``cls`` returns
    that rollout's actions bit for bit, at every sample."""
    n = 3
    run = rollout(cls(), scenario, num_envs=n, seed=11, episode_seconds=0.4)
    assert run.rate_error.shape == (400, n, 2)
    policy = cls(num_envs=n)
    for k in range(run.steps):
        obs = observations_of(run, k, dim)
        np.testing.assert_array_equal(policy(obs), run.action[k], err_msg=f"sample {k}")


def assert_bad_gain_refused(cls, name, value):
    """The gain ``name = value`` raises OutOfRangeError (a ValueError and a GimbalError)
    naming it, from the constructor and from set_params, which then changes nothing."""
    with pytest.raises(OutOfRangeError, match=name) as info:
        cls(**{name: value})
    assert isinstance(info.value, ValueError) and isinstance(info.value, GimbalError)
    policy = cls()
    before = policy.params
    with pytest.raises(OutOfRangeError, match=name):
        policy.set_params(**{name: value})
    assert policy.params == before
