"""ADRC and PID-FF (gimbal_gym.policies.ADRC / PIDFF) through the public Python API: the
same properties PID is tested for in test_policies.py, plus what is their own."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import (
    OBS_DIM,
    PRIVILEGED_DIM,
    TIME,
    assert_bad_gain_refused,
    assert_policy_equals_rollout,
)
from gimbal_gym import OutOfRangeError, ShapeError, UnknownNameError
from gimbal_gym.policies import (
    ADRC,
    ADRC_PARAM_NAMES,
    PID,
    PID_FF_PARAM_NAMES,
    PIDFF,
    default_gains,
    rollout,
)


@pytest.mark.parametrize("cls", [ADRC, PIDFF])
@pytest.mark.parametrize("scenario", ["paper-step-dr", "paper-sine-dr"])
def test_policies_on_observations_equal_the_rust_rollout(cls, scenario):
    assert_policy_equals_rollout(cls, scenario, PRIVILEGED_DIM)


@pytest.mark.parametrize("cls", [ADRC, PIDFF])
def test_rust_rollouts_are_bitwise_identical_for_any_threads(cls):
    def run(n, threads, seed):
        r = rollout(
            cls(),
            "paper-sine-dr",
            num_envs=n,
            seed=seed,
            num_threads=threads,
            episode_seconds=0.05,
            gyro_noise=0.001,
        )
        return r.rate[:, [0, 1, 255, 299]].tobytes(), r.voltage[:, [0, 1, 255, 299]].tobytes()

    reference = run(300, 1, 8)
    assert run(700, 2, 8) == reference and run(300, 7, 8) == reference
    assert run(300, 2, 9) != reference


def test_params_names_defaults_and_overrides():
    gains = default_gains()
    assert tuple(ADRC().params) == ADRC_PARAM_NAMES
    assert tuple(PIDFF().params) == PID_FF_PARAM_NAMES
    # The tuned file covers every searched parameter.
    assert {"omega_o", "omega_c", "b0"} <= set(gains["adrc"])
    assert set(PID_FF_PARAM_NAMES) - {"u_max"} <= set(gains["pid-ff"])
    for cls, section in ((ADRC, "adrc"), (PIDFF, "pid-ff")):
        for name, value in gains[section].items():
            assert cls().params[name] == value
    assert ADRC(omega_c=123.0).params["omega_c"] == 123.0
    p = PIDFF()
    p.set_params(friction_smoothing=0.05)
    assert p.params["friction_smoothing"] == 0.05


@pytest.mark.parametrize(
    ("cls", "name", "value"),
    [
        (ADRC, "omega_o", 0.0),
        (ADRC, "omega_c", -1.0),
        (ADRC, "b0", math.nan),
        (ADRC, "b0", math.inf),
        (ADRC, "u_max", 0.0),
        (PIDFF, "friction_smoothing", 0.0),
        (PIDFF, "friction_anticipation", -1e-3),
        (PIDFF, "kp", -1.0),
        (PIDFF, "friction_anticipation", math.nan),
    ],
)
def test_bad_gains_raise_value_error_before_any_step(cls, name, value):
    assert_bad_gain_refused(cls, name, value)
    if name != "u_max":  # a rollout takes the scenario's u_max
        with pytest.raises(OutOfRangeError, match=name):
            rollout(cls(), "paper-step", params={name: np.array([value])}, episode_seconds=0.01)


def test_unknown_parameter_names():
    with pytest.raises(UnknownNameError, match="omega_o"):
        ADRC(omega=1.0)
    with pytest.raises(UnknownNameError, match="friction_smoothing"):
        PIDFF(kf=1.0)


def test_pid_ff_needs_the_privileged_observation():
    with pytest.raises(ShapeError, match="privileged"):
        PIDFF()(np.zeros(OBS_DIM, dtype=np.float32))
    with pytest.raises(OutOfRangeError, match="privileged = true"):
        rollout(PIDFF(), "paper-step", privileged=False, episode_seconds=0.01)
    # rollout turns it on for PIDFF, and the privileged fields leave the plant alone.
    plain = rollout(PID(), "paper-sine-dr", num_envs=2, episode_seconds=0.2)
    seen = rollout(PID(), "paper-sine-dr", num_envs=2, episode_seconds=0.2, privileged=True)
    np.testing.assert_array_equal(plain.rate, seen.rate)


def test_state_resets_on_episode_start_and_bad_observations_change_nothing():
    rng = np.random.default_rng(1)
    obs = rng.uniform(-0.5, 0.5, (2, PRIVILEGED_DIM)).astype(np.float32)
    for cls in (ADRC, PIDFF):
        obs[:, TIME] = 0.0
        fresh = cls(num_envs=2)(obs)
        policy, twin = cls(num_envs=2), cls(num_envs=2)
        running = obs.copy()
        for k in range(1, 30):
            running[:, TIME] = k * 1e-3
            policy(running)
            twin(running)
        np.testing.assert_array_equal(policy(obs), fresh)
        twin(obs)
        bad = running.copy()
        bad[1, 8] = np.nan  # yaw reference: both laws read it
        with pytest.raises(ValueError, match="not finite"):
            policy(bad)
        np.testing.assert_array_equal(policy(running), twin(running))


finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(st.lists(finite, min_size=PRIVILEGED_DIM, max_size=PRIVILEGED_DIM), st.integers(1, 20))
def test_actions_are_finite_and_within_limits_for_any_finite_observation(values, steps):
    obs = np.array(values, dtype=np.float32)
    obs[TIME] = abs(obs[TIME])
    for cls in (ADRC, PIDFF):
        policy = cls()
        for _ in range(steps):
            a = policy(obs)
            assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
