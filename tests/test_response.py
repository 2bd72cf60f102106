"""gimbal_gym.response against theory: with friction off, the measured isolation, tracking
and loop-gain curves of PID and ADRC match python-control's responses of the same
discretized loop (zero-order hold, the 1 ms period, the motor's electrical pole) to
0.1 dB and 1 degree at every sweep frequency below 0.4 x Nyquist; plus the refusals of the
fixed draws and of the measurement."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg

import gimbal_gym
from gimbal_gym import response
from gimbal_gym._core import EnvBatch
from gimbal_gym.envs import load_scenario
from gimbal_gym.policies import ADRC, PID

SCENARIO = "paper-step-dr"
DT = 1e-3
#: Below 0.4 x Nyquist (200 Hz at 1 ms), the top two above the 110 Hz where one RK4 step
#: per period drifted off the exact loop.
FREQUENCIES = [1.0, 5.0, 20.0, 60.0, 125.0, 190.0]
PLANTS = 2  # the scenario's draws for seeds 0 and 1 (50 % perturbation)


def _plant(scales: np.ndarray, axis: int) -> tuple[np.ndarray, ...]:
    """Continuous (A, B_u, B_w) of one axis without friction: x = [x1, x2]."""
    p = gimbal_gym.Simulator(1).plant_params(axis)
    s_j, s_e, s_r = scales[:, axis]
    back = s_e * p["C_m"] * p["C_e"] / p["L_a"]
    a = np.array([[0.0, s_j / p["J_L"]], [-back, -s_r * p["R_a"] / p["L_a"]]])
    b_u = np.array([[0.0], [p["C_m"] * p["k_PWM"] / p["L_a"]]])
    b_w = np.array([[0.0], [-back]])
    return a, b_u, b_w


def _pid(params: dict[str, float]) -> control.StateSpace:
    """u = C(z) (x_d - x1): kp + ki T z/(z-1) + kd (z-1)/((tau+T) z - tau)."""
    kp, ki, kd, tau = (params[k] for k in ("kp", "ki", "kd", "derivative_filter"))
    z = control.tf([1.0, 0.0], [1.0], DT)
    c = kp + ki * DT * z / (z - 1) + kd * (z - 1) / ((tau + DT) * z - tau)
    # inputs (r, y): u = C (r - y)
    cs = control.ss(c)
    both = np.array([[1.0, -1.0]])
    return control.ss(cs.A, cs.B @ both, cs.C, cs.D @ both, DT)


def _adrc(params: dict[str, float]) -> control.StateSpace:
    """The linear ADRC of control/adrc.rs as a discrete system from (r, y) to u, state
    [z1, z2, z3, u_prev, r_prev]."""
    wo, wc, b0 = params["omega_o"], params["omega_c"], params["b0"]
    beta = math.exp(-wo * DT)
    m = 1.0 - beta
    gains = np.array([1.0 - beta**3, 1.5 * m * m * (1.0 + beta) / DT, m**3 / DT**2])
    ad = np.array([[1.0, DT, 0.5 * DT * DT], [0.0, 1.0, DT], [0.0, 0.0, 1.0]])
    bd = np.array([0.5 * DT * DT, DT, 0.0]) * b0
    ic = np.eye(3) - np.outer(gains, [1.0, 0.0, 0.0])
    # z_k = M x + L y, x = [z_{k-1}, u_{k-1}, r_{k-1}]
    mz = np.hstack([ic @ ad, (ic @ bd)[:, None], np.zeros((3, 1))])
    g = np.array([wc * wc, 2.0 * wc, 1.0]) / b0
    kr, kprev = (wc * wc + 2.0 * wc / DT) / b0, -2.0 * wc / DT / b0
    cu = -g @ mz + kprev * np.eye(5)[4]
    dy, dr = -g @ gains, kr
    a = np.vstack([mz, cu, np.zeros(5)])
    b = np.zeros((5, 2))
    b[:3, 1] = gains
    b[3] = [dr, dy]
    b[4, 0] = 1.0
    return control.ss(a, b, cu[None, :], np.array([[dr, dy]]), DT)


def _theory(controller: control.StateSpace, scales: np.ndarray, axis: int, f: np.ndarray):
    """(isolation X1/W, tracking X1/X_d, loop gain L) of the sampled loop at f Hz."""
    a, b_u, b_w = _plant(scales, axis)
    plant = control.c2d(control.ss(a, b_u, [[1.0, 0.0]], 0.0), DT, method="zoh")
    phi, gam, cp = (np.asarray(m) for m in (plant.A, plant.B, plant.C))
    ac, bc, cc, dc = (
        np.asarray(m) for m in (controller.A, controller.B, controller.C, controller.D)
    )
    br, by, dr, dy = bc[:, :1], bc[:, 1:], dc[:, :1], dc[:, 1:]
    acl = np.block([[phi + gam @ dy @ cp, gam @ cc], [by @ cp, ac]])
    bcl = np.vstack([gam @ dr, br])
    ccl = np.hstack([cp, np.zeros((1, ac.shape[0]))])
    closed = control.ss(acl, bcl, ccl, 0.0, DT)
    omega = 2 * np.pi * f
    tracking = control.frequency_response(closed, omega).complex.reshape(-1)
    k_y = control.ss(ac, by, cc, dy, DT)
    loop = control.frequency_response(-k_y * plant, omega).complex.reshape(-1)
    # The carrier is a continuous sine, not held: its exact input over one period is
    # (A - i w)^-1 (e^{AT} - e^{i w T}) B_w per unit phasor.
    e_at = scipy.linalg.expm(a * DT)
    isolation = []
    for w in omega:
        gw = np.linalg.solve(a - 1j * w * np.eye(2), (e_at - np.exp(1j * w * DT) * np.eye(2)) @ b_w)
        bw = np.vstack([gw, np.zeros((ac.shape[0], 1))])
        z = np.exp(1j * w * DT)
        isolation.append((ccl @ np.linalg.solve(z * np.eye(acl.shape[0]) - acl, bw))[0, 0])
    return np.array(isolation), tracking, loop


@pytest.mark.parametrize("name", ["pid", "adrc"])
def test_measured_loop_matches_the_discretized_theory(name: str) -> None:
    cls = {"pid": PID, "adrc": ADRC}[name]
    scenario = load_scenario(SCENARIO)
    assert "perturbation = 0.5" in scenario
    overrides = response.friction_off()
    params = cls().params
    make = response.reference_factory(name, {}, None, {"u_max": 10.0})
    controller = _pid(params) if name == "pid" else _adrc(params)
    f = np.array(FREQUENCIES)
    measured = {
        kind: response.measure(
            kind,
            make,
            SCENARIO,
            overrides,
            frequencies=f,
            amplitudes=[amplitude],
            plants=PLANTS,
            num_threads=1,
        )
        for kind, amplitude in (("isolation", 1.0), ("tracking", 0.1), ("loop", 0.5))
    }
    scales = measured["isolation"].scales
    assert not np.allclose(scales[0], scales[1])  # two different plants
    for kind, m in measured.items():
        assert np.array_equal(m.scales, scales)
        for plant in range(PLANTS):
            for axis in range(2):
                theory = _theory(controller, scales[plant], axis, f)[response.KINDS.index(kind)]
                got = m.value[:, 0, plant, axis]
                db = 20 * np.log10(np.abs(got) / np.abs(theory))
                deg = np.degrees(np.angle(got / theory))
                where = f"{name} {kind} plant {plant} axis {axis}"
                assert np.abs(db).max() <= 0.1, (where, f, db)
                assert np.abs(deg).max() <= 1.0, (where, f, deg)


def test_margins_and_bandwidth_read_off_a_known_curve() -> None:
    # An integrator with a delay: L = K e^{-i w tau} / (i w).
    f = np.geomspace(0.1, 400.0, 400)
    w = 2 * np.pi * f
    k, tau = 100.0, 1e-3
    loop = k * np.exp(-1j * w * tau) / (1j * w)
    m = response.margins(f, loop)
    assert m["gain_crossover_hz"] == pytest.approx(k / (2 * np.pi), rel=2e-3)
    assert m["phase_margin_deg"] == pytest.approx(90 - np.degrees(k * tau), abs=0.1)
    wp = np.pi / 2 / tau
    assert m["phase_crossover_hz"] == pytest.approx(wp / (2 * np.pi), rel=2e-3)
    assert m["gain_margin_db"] == pytest.approx(-20 * np.log10(k / wp), abs=0.05)
    first_order = 20 * np.log10(np.abs(1 / (1 + 1j * f / 10.0)))
    bandwidth, peak, at = response.tracking_bandwidth(f, first_order)
    assert bandwidth == pytest.approx(10.0, rel=5e-3)
    assert peak == pytest.approx(first_order[0]) and at == f[0]


def _batch(n: int = 2, threads: int = 1, **overrides: object) -> EnvBatch:
    text = load_scenario("paper-sine-dr")
    own = {
        "disturbance_amplitude": {"min": 0.0, "max": 2.0},
        "disturbance_omega": {"min": 1.0, "max": 100.0},
        "reference_frequency": {"min": 0.1, "max": 5.0},
        "reference_phase": {"min": -1.0, "max": 1.0},
        "disturbance_phase": 0.0,
        **overrides,
    }
    return EnvBatch(text, own, num_envs=n, num_threads=threads, autoreset="same_step", seed=3)


def test_fixed_draws_hold_from_the_next_episode_and_are_deterministic() -> None:
    b = _batch(3)
    b.reset()
    f, phase = np.array([0.2, 1.0, 4.0]), np.array([0.0, 0.1, -0.1])
    b.set_reference_timing(f, phase)
    scales = np.array([[0.5, 1.5], [1.0, 1.2], [0.7, 0.9]])
    b.set_plant_scales(scales, scales[::-1], np.ones((3, 2)))
    amplitude, omega = np.full((3, 2), 0.5), np.array([[2.0, 3.0], [10.0, 20.0], [50.0, 99.0]])
    b.set_disturbance(amplitude, omega, np.zeros((3, 2)))
    assert not np.array_equal(b.reference_draws[:, 0], f)  # not before the next episode
    b.reset()
    assert np.array_equal(b.reference_draws, np.stack([f, phase], axis=1))
    assert np.array_equal(b.inv_inertia, scales) and np.array_equal(b.back_emf, scales[::-1])
    first = []
    for _ in range(50):
        b.step(np.zeros((3, 2)))
        first.append(b.sim.relative_rate - b.sim.rate)
    carrier = np.array(first)
    t = (np.arange(50) + 1) * 1e-3
    expected = 0.5 * np.sin(omega[None] * t[:, None, None])
    assert np.allclose(carrier, expected, atol=1e-12)
    # Another thread count and a second batch give the same bits.
    c = _batch(3, threads=2)
    c.reset()
    c.set_reference_timing(f, phase)
    c.set_plant_scales(scales, scales[::-1], np.ones((3, 2)))
    c.set_disturbance(amplitude, omega, np.zeros((3, 2)))
    c.reset()
    for _ in range(50):
        c.step(np.zeros((3, 2)))
    assert np.array_equal(c.sim.rate, b.sim.rate)
    b.clear_overrides()
    b.reset()
    assert not np.array_equal(b.inv_inertia, scales)


@pytest.mark.parametrize(
    ("call", "error"),
    [
        (
            lambda b: b.set_disturbance(np.ones((3, 2)), np.ones((3, 2)), np.zeros((3, 2))),
            "ShapeError",
        ),
        (
            lambda b: b.set_disturbance(np.ones((2, 2)), np.full((2, 2), np.nan), np.zeros((2, 2))),
            "NonFiniteError",
        ),
        (
            lambda b: b.set_disturbance(np.ones((2, 2)), np.full((2, 2), 500.0), np.zeros((2, 2))),
            "OutOfRangeError",
        ),
        (
            lambda b: b.set_disturbance(np.ones((2, 2)), np.ones((2, 2)), np.ones((2, 2))),
            "OutOfRangeError",
        ),
        (lambda b: b.set_disturbance("x", np.ones((2, 2)), np.zeros((2, 2))), "DTypeError"),
        (lambda b: b.set_reference_timing(np.ones(2), np.zeros(3)), "ShapeError"),
        (lambda b: b.set_reference_timing(np.full(2, 9.0), np.zeros(2)), "OutOfRangeError"),
        (
            lambda b: b.set_plant_scales(np.full((2, 2), 1.6), np.ones((2, 2)), np.ones((2, 2))),
            "OutOfRangeError",
        ),
        (
            lambda b: b.set_plant_scales(np.ones((2, 2)), np.ones((2, 2)), np.full((2, 2), np.inf)),
            "NonFiniteError",
        ),
    ],
)
def test_bad_fixed_draws_are_refused_before_anything_changes(call, error: str) -> None:
    b = _batch(2)
    b.reset()
    before = (b.reference_draws.copy(), b.inv_inertia.copy())
    with pytest.raises(getattr(gimbal_gym, error)):
        call(b)
    b.reset()  # a refused call left no fixed draw behind: the next episode draws
    assert not np.array_equal(b.reference_draws, before[0]) or not np.array_equal(
        b.inv_inertia, before[1]
    )


def test_coupled_gimbal_refuses_a_fixed_disturbance() -> None:
    text = load_scenario("coupled-step-dr")
    b = EnvBatch(text, {}, num_envs=1, num_threads=1, autoreset="same_step", seed=0)
    with pytest.raises(gimbal_gym.ScenarioError):
        b.set_disturbance(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)))


def test_measure_refuses_bad_sweeps() -> None:
    make = response.reference_factory("pid", {}, None, {"u_max": 10.0})
    cases = [
        ({"kind": "bode"}, "kind"),
        ({"frequencies": [600.0]}, "Nyquist"),
        ({"frequencies": [-1.0]}, "Nyquist"),
        ({"amplitudes": [0.0]}, "amplitudes"),
        ({"plants": 0}, "plants"),
    ]
    for bad, word in cases:
        args = {"kind": "isolation", "frequencies": [1.0], "amplitudes": [1.0], "plants": 1, **bad}
        kind = args.pop("kind")
        with pytest.raises(gimbal_gym.OutOfRangeError, match=word):
            response.measure(kind, make, SCENARIO, **args)


def test_margins_of_the_measured_linear_pid_loop_match_python_control() -> None:
    f = response.log_frequencies(20.0, 400.0, 48)
    make = response.reference_factory("pid", {}, None, {"u_max": 10.0})
    measured = response.measure(
        "loop",
        make,
        "paper-step",
        response.friction_off(),
        frequencies=f,
        amplitudes=[0.5],
        num_threads=1,
    )
    got = response.margins(f, measured.value[:, 0, 0, 0])
    a, b_u, _ = _plant(np.ones((3, 2)), 0)
    plant = control.c2d(control.ss(a, b_u, [[1.0, 0.0]], 0.0), DT, method="zoh")
    k = _pid(PID().params)
    k_y = control.ss(k.A, k.B[:, 1:], k.C, k.D[:, 1:], DT)
    gm, pm, _, w_phase, w_gain, _ = control.stability_margins(-k_y * plant)
    assert got["gain_margin_db"] == pytest.approx(20 * np.log10(gm), abs=0.1)
    assert got["phase_margin_deg"] == pytest.approx(pm, abs=0.5)
    assert got["phase_crossover_hz"] == pytest.approx(w_phase / (2 * np.pi), rel=0.01)
    assert got["gain_crossover_hz"] == pytest.approx(w_gain / (2 * np.pi), rel=0.01)


def test_committed_sweep_recomputes() -> None:
    # The shortest batch of PID's isolation in docs/response/sweep, rerun from the recorded
    # settings on its longest cell alone (so the same length and window), gives the
    # committed figures of that frequency.
    import json

    from conftest import ROOT

    record = json.loads((ROOT / "docs" / "response" / "sweep" / "response.json").read_text())
    settings = record["settings"]["PID"]["isolation"]
    curve = record["results"]["PID"]["isolation"]
    batch = min(settings["batches"], key=lambda b: b["samples"])
    f = min(batch["frequencies"])
    i = curve["frequency_hz"].index(f)
    scenario = response.scenario_in_effect(record["scenario"], record["overrides"])
    again = response.measure(
        "isolation",
        response.reference_factory("pid", {}, None, scenario),
        record["scenario"],
        record["overrides"],
        frequencies=[f],
        amplitudes=curve["amplitude"][:1],
        plants=record["plants"],
        seed=record["seed"],
    )
    assert again.settings["batches"][0]["samples"] == batch["samples"]
    s = response.summarize(again)
    assert np.round(s["mean_percent"][0, 0], 4) == curve["mean_percent"][i][0]
    assert np.round(s["worst_db"][0, 0], 4) == curve["worst_db"][i][0]
