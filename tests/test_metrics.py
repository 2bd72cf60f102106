"""gimbal_gym.metrics cross-checked against python-control and by hand."""

import math

import control
import numpy as np
import pytest

from gimbal_gym import OutOfRangeError, ShapeError
from gimbal_gym.metrics import (
    METRIC_NAMES,
    control_effort,
    disturbance_isolation,
    envelope_breaches,
    rollout_metrics,
    run_metrics,
    steady_state_error,
    step_info,
    summarize,
    tracking_errors,
)
from gimbal_gym.policies import PID, PPC, rollout

DT = 1e-3
ENVELOPE = {"kappa1": 10.0, "theta1": 0.1, "h_inf1": 0.03, "delta1": 1.0}


def second_order(t, zeta, omega):
    wd = omega * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * omega * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )


def signals():
    """Step responses: analytic ones and closed-loop rate responses of both policies."""
    t = np.arange(3001) * DT
    out = {
        "first order": 1 - np.exp(-t / 0.1),
        "underdamped": second_order(t, 0.3, 20.0),
        "negative": -2.0 * second_order(t, 0.5, 30.0),
    }
    for policy in (PID(), PPC()):
        run = rollout(policy, "paper-step", num_envs=1, episode_seconds=3.0)
        out[type(policy).__name__] = run.rate[:, 0, 0].copy()
    return out


@pytest.mark.parametrize(("name", "y"), list(signals().items()))
def test_step_info_matches_python_control(name, y):
    t = np.arange(y.size) * DT
    final = -2.0 if name == "negative" else 1.0
    ours = step_info(y, DT, final_value=final)
    theirs = control.step_info(y, t, yfinal=final)
    assert ours["overshoot"] == pytest.approx(theirs["Overshoot"], rel=1e-12, abs=1e-12)
    assert ours["rise_time"] == pytest.approx(theirs["RiseTime"], abs=1e-12)
    assert ours["peak"] == pytest.approx(theirs["Peak"], rel=1e-12)
    assert ours["peak_time"] == pytest.approx(theirs["PeakTime"], abs=1e-12)
    if math.isnan(theirs["SettlingTime"]):
        assert math.isnan(ours["settling_time"]), name
    else:
        assert ours["settling_time"] == pytest.approx(theirs["SettlingTime"], abs=1e-12)
    # The batched metrics give the same step numbers.
    m = run_metrics(DT, np.full_like(y, final), y, np.zeros_like(y), amplitude=final, **ENVELOPE)
    assert m["overshoot"] == pytest.approx(theirs["Overshoot"], rel=1e-12, abs=1e-12)
    assert m["rise_time"] == pytest.approx(theirs["RiseTime"], abs=1e-12)


def test_unsettled_response_is_nan_like_python_control():
    y = np.linspace(0.0, 1.5, 200)
    t = np.arange(200) * DT
    assert math.isnan(control.step_info(y, t, yfinal=1.0)["SettlingTime"])
    assert math.isnan(step_info(y, DT, final_value=1.0)["settling_time"])


def test_tracking_effort_and_envelope_by_hand():
    e = np.array([1.0, -2.0, 0.5])
    m = tracking_errors(e, 0.5)
    assert m["iae"] == pytest.approx(1.75)
    assert m["ise"] == pytest.approx(2.625)
    assert m["itae"] == pytest.approx((0.5 * 2.0 + 1.0 * 0.5) * 0.5)
    assert m["rmse"] == pytest.approx(math.sqrt(5.25 / 3))
    c = control_effort([3.0, -4.0, 0.0, 0.0])
    assert (c["rms_voltage"], c["peak_voltage"]) == (2.5, 4.0)
    bound = lambda t: 1 / math.sinh(10 * t + 0.1) + 0.03  # noqa: E731
    err = np.zeros(1000)
    err[600] = bound(0.6)
    err[800] = -2 * bound(0.8)
    b = envelope_breaches(err, DT, **ENVELOPE)
    assert b["breaches"] == 2 and b["first_breach_time"] == pytest.approx(0.6)
    assert steady_state_error(np.r_[np.ones(10), 0.02 * np.ones(100)], DT, 0.1, 2.0) == (
        pytest.approx(1.0)
    )
    w = np.sin(3 * np.arange(5000) * DT)
    iso = disturbance_isolation(0.05 * w, w, DT, 3.0, 2)
    assert iso["isolation_pct"] == pytest.approx(95.0, abs=1e-6)


def test_batched_equals_one_by_one_and_shapes():
    run = rollout(PID(), "paper-step-dr", num_envs=3, seed=5, episode_seconds=2.5)
    m = rollout_metrics(run)
    assert set(m) == set(METRIC_NAMES)
    assert all(np.shape(v) == (3, 2) for v in m.values())
    for env in range(3):
        for axis in range(2):
            one = run_metrics(
                run.dt,
                run.reference[:, env, axis],
                run.rate[:, env, axis],
                run.voltage[:, env, axis],
                run.carrier_rate[:, env, axis],
                **run.envelope,
                amplitude=1.0,
                disturbance_omega=3.0,
                isolation_periods=1,
            )
            for key in METRIC_NAMES:
                np.testing.assert_equal(one[key], m[key][env, axis])
            assert one["breaches"] == run.breach[:, env, axis].sum()
    assert m["isolation_pct"].min() > 90.0


def test_bad_metric_input_is_an_error():
    y = np.ones(10)
    with pytest.raises(ShapeError):
        run_metrics(DT, y, y[:5], y, amplitude=1.0, **ENVELOPE)
    with pytest.raises(ValueError, match="not finite"):
        run_metrics(DT, y, np.r_[y[:9], np.nan], y, amplitude=1.0, **ENVELOPE)
    with pytest.raises(OutOfRangeError):
        run_metrics(-1.0, y, y, y, amplitude=1.0, **ENVELOPE)
    with pytest.raises(OutOfRangeError):
        run_metrics(DT, y, y, y, amplitude=0.0, **ENVELOPE)
    with pytest.raises(OutOfRangeError):
        run_metrics(DT, y, y, y, amplitude=1.0, isolation_signal="x", **ENVELOPE)
    with pytest.raises(ShapeError):
        step_info(np.ones((3, 3)), DT)


def test_summarize():
    s = summarize(np.array([[1.0, np.nan], [3.0, 2.0]]))
    assert s == {"mean": 2.0, "worst": 3.0, "nan_fraction": 0.25}
    assert summarize(np.array([5.0, 1.0]), "min")["worst"] == 1.0
    assert math.isnan(summarize(np.array([np.nan]))["mean"])
