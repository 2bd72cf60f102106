"""Facts the Python package takes from the core instead of keeping its own copies: the
policies' parameter names, the base observation length and the observation bounds."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gimbal_gym import _core
from gimbal_gym.envs import load_scenario, observation_space, scenario_names
from gimbal_gym.policies import ADRC, PID, PIDFF, PPC

F32_MAX = float(np.finfo(np.float32).max)


def bounds_by_field_name(batch: _core.EnvBatch) -> tuple[np.ndarray, np.ndarray]:
    """The bounds as envs.py computed them before the core exported them."""
    s = batch.scenario
    low = np.full(batch.obs_dim, -F32_MAX, dtype=np.float64)
    high = np.full(batch.obs_dim, F32_MAX, dtype=np.float64)
    bound0 = s["delta1"] * (1.0 / np.sinh(s["theta1"]) + s["h_inf1"])
    amplitude = abs(s["reference_amplitude"])
    for i, name in enumerate(batch.field_names):
        field = name.rsplit(".", 1)[-1]
        if field == "previous_action":
            low[i], high[i] = -1.0, 1.0
        elif field == "time":
            low[i], high[i] = 0.0, (batch.episode_steps + 1) * batch.dt
        elif field == "envelope_bound":
            low[i], high[i] = 0.0, 1.001 * bound0
        elif field == "reference":
            low[i], high[i] = -amplitude, amplitude
    return low.astype(np.float32), high.astype(np.float32)


OVERRIDES: list[dict[str, Any]] = [
    {},
    {"privileged": True},
    {"theta1": 0.37, "h_inf1": 0.011, "delta1": 2.5, "reference_amplitude": 3.3},
    {"dt": 1e-4, "episode_seconds": 0.1234},
    # The history's copies are bounded like the fields they copy.
    {"privileged": True, "relative_rate": True, "adrc_states": True, "history": 2},
]


@pytest.mark.parametrize("scenario", scenario_names())
@pytest.mark.parametrize("overrides", OVERRIDES)
def test_observation_bounds_are_the_field_name_rules_bit_for_bit(
    scenario: str, overrides: dict[str, Any]
) -> None:
    batch = _core.EnvBatch(load_scenario(scenario), overrides)
    low, high = batch.observation_bounds()
    assert low.dtype == high.dtype == np.float32
    expect_low, expect_high = bounds_by_field_name(batch)
    np.testing.assert_array_equal(low.view(np.uint32), expect_low.view(np.uint32))
    np.testing.assert_array_equal(high.view(np.uint32), expect_high.view(np.uint32))
    space = observation_space(batch)
    np.testing.assert_array_equal(space.low, expect_low)
    np.testing.assert_array_equal(space.high, expect_high)


def test_base_observation_length_is_the_unprivileged_layout() -> None:
    batch = _core.EnvBatch(load_scenario("paper-step"), None)
    assert _core.OBS_BASE_DIM == batch.obs_dim == len(batch.field_names)
    privileged = _core.EnvBatch(load_scenario("paper-step"), {"privileged": True})
    assert privileged.obs_dim > _core.OBS_BASE_DIM


def test_parameter_names_are_the_policies_params() -> None:
    assert tuple(PPC().params) == _core.PPC_PARAM_NAMES
    assert tuple(PID().params) == _core.PID_PARAM_NAMES
    assert tuple(ADRC().params) == _core.ADRC_PARAM_NAMES
    assert tuple(PIDFF().params) == _core.PID_FF_PARAM_NAMES
    assert len(set(_core.PPC_PARAM_NAMES)) == len(_core.PPC_PARAM_NAMES) == 11
    assert len(set(_core.PID_PARAM_NAMES)) == len(_core.PID_PARAM_NAMES) == 6
    # PID-FF takes the PID's gains and limit, not its coupled-gimbal secant correction.
    assert _core.PID_FF_PARAM_NAMES[:5] == _core.PID_PARAM_NAMES[:5]
    assert "secant_limit" not in _core.PID_FF_PARAM_NAMES
