"""The coupled gimbal's knobs: its inertias as a scenario key, its angles [θ, ψ] readable
through the batch's view, and the raw Simulator in coupled mode (docs/physics.md,
docs/environment.md)."""

import numpy as np
import pytest

import gimbal_gym  # noqa: F401  (registers the environment)
from gimbal_gym import (
    GimbalEnv,
    NonFiniteError,
    OutOfRangeError,
    ScenarioError,
    ShapeError,
    Simulator,
    UnknownNameError,
)
from gimbal_gym._core import EnvBatch
from gimbal_gym.envs import load_scenario

FAST = {"episode_seconds": 0.05}
DEFAULT = {"A_x": 2e-4, "A_y": 2e-4, "A_z": 3e-4, "E_x": 6e-4, "E_y": 1.2e-3, "E_z": 9e-4}
#: A fixed carrier and start, no perturbation: an EnvBatch instance that a Simulator can
#: replay exactly.
CARRIER = {"amplitude": [0.2, 0.3, 0.25], "omega": [3.0, 4.0, 7.0], "phase": [0.1, 0.7, 1.3]}
FIXED = {
    "perturbation": 0.0,
    "carrier_amplitude": CARRIER["amplitude"],
    "carrier_omega": CARRIER["omega"],
    "carrier_phase": CARRIER["phase"],
    "elevation": -0.3,
    "azimuth": 0.4,
    "episode_seconds": 0.2,
}


def _rollout(env, steps=30):
    obs, _ = env.reset(seed=1)
    rows = [obs.copy()]
    for k in range(steps):
        obs, *_ = env.step(np.full(2, 0.5 if k % 7 < 4 else -0.5, np.float32))
        rows.append(obs.copy())
    return np.array(rows)


def test_gimbal_inertia_key_sets_the_plant_and_reads_back():
    heavy = GimbalEnv("coupled-step-dr", gimbal_inertia={"E_y": 1.4e-3}, **FAST)
    plain = GimbalEnv("coupled-step-dr", **FAST)
    assert heavy.sim.gimbal_inertia == {**DEFAULT, "E_y": 1.4e-3}
    assert plain.sim.gimbal_inertia == DEFAULT
    assert GimbalEnv("paper-step", **FAST).sim.gimbal_inertia is None
    a, b = _rollout(heavy), _rollout(plain)
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a, b)
    # Explicit defaults are the defaults, bit for bit.
    assert np.array_equal(_rollout(GimbalEnv("coupled-step-dr", gimbal_inertia=DEFAULT, **FAST)), b)


@pytest.mark.parametrize(
    ("moments", "words"),
    [
        ({"E_y": 0.0}, "gimbal_inertia.E_y: must be a finite inertia > 0"),
        ({"A_z": float("nan")}, "gimbal_inertia.A_z"),
        ({"E_y": 1.0}, "triangle inequality"),
        ({"J_L": 1e-3}, "unknown field `J_L`"),
    ],
)
def test_bad_gimbal_inertias_are_scenario_errors(moments, words):
    with pytest.raises(ScenarioError, match=words):
        GimbalEnv("coupled-step-dr", gimbal_inertia=moments)


def test_gimbal_inertia_without_the_coupled_gimbal_is_refused():
    with pytest.raises(ScenarioError, match="gimbal_inertia applies to the coupled gimbal only"):
        GimbalEnv("paper-step", gimbal_inertia={"E_y": 1e300})
    with pytest.raises(ScenarioError, match=r"gimbal_inertia\)"):
        GimbalEnv("coupled-step-dr", **{"pitch.J_L": 2e-3})


def test_the_azimuth_is_readable_through_the_view():
    env = GimbalEnv("coupled-step-dr", **FIXED)
    obs, _ = env.reset(seed=0)
    angle = env.sim.angle
    assert angle.shape == (1, 2) and angle[0, 1] == 0.4
    assert obs[-1] == np.float32(angle[0, 0]) == np.float32(-0.3)  # θ is observed
    for _ in range(50):
        env.step(np.zeros(2, np.float32))
    later = env.sim.angle
    assert later[0, 1] != 0.4 and angle[0, 1] == 0.4  # a copy, not a view
    assert GimbalEnv("paper-step").sim.angle is None


def _simulator_like(n, inertia, threads=1):
    sim = Simulator(n, dt=1e-3, num_threads=threads)
    sim.set_coupling(True, inertia=inertia)
    sim.u_max = 10.0
    sim.set_carrier(*(np.tile(CARRIER[k], (n, 1)) for k in ("amplitude", "omega", "phase")))
    sim.set_initial_angle(np.tile([FIXED["elevation"], FIXED["azimuth"]], (n, 1)))
    sim.reset()
    return sim


def test_the_coupled_simulator_is_the_env_batch_bit_for_bit():
    inertia = {"E_x": 5e-4, "A_z": 4e-4}
    batch = EnvBatch(
        load_scenario("coupled-step-dr"),
        {**FIXED, "gimbal_inertia": inertia},
        num_envs=2,
        num_threads=1,
        seed=0,
    )
    batch.reset()
    sim = _simulator_like(2, inertia)
    assert sim.gimbal_inertia == batch.sim.gimbal_inertia == {**DEFAULT, **inertia}
    rng = np.random.default_rng(4)
    for _ in range(150):
        for name in ("rate", "relative_rate", "torque", "angle"):
            assert np.array_equal(getattr(sim, name), getattr(batch.sim, name)), name
        action = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        batch.step(action)
        sim.step(action.astype(np.float64) * 10.0)
    assert np.abs(sim.angle - sim.angle[:, :1]).max() > 0  # it moved


def test_the_coupled_simulator_is_the_same_for_any_thread_count():
    runs = []
    for threads in (1, 2):
        sim = _simulator_like(9, None, threads)
        volts = np.linspace(-3, 3, 18).reshape(9, 2)
        for k in range(60):
            sim.step(volts * (1 if k % 10 < 5 else -1))
        runs.append((sim.rate.copy(), sim.angle, sim.torque.copy()))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def test_coupled_mode_switches_and_back():
    sim = Simulator(3)
    assert sim.angle is None and sim.gimbal_inertia is None
    sim.set_coupling(True)
    assert sim.gimbal_inertia == DEFAULT
    assert np.array_equal(sim.angle, np.zeros((3, 2)))
    sim.set_coupling(False)
    assert sim.angle is None
    sim.set_disturbance(np.ones((3, 2)), np.ones((3, 2)), np.zeros((3, 2)))


def test_bad_coupled_input_is_refused_before_any_change():
    sim = Simulator(2)
    with pytest.raises(ScenarioError, match="coupled mode only"):
        sim.set_carrier(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ScenarioError, match="coupled mode only"):
        sim.set_initial_angle(np.zeros((2, 2)))
    with pytest.raises(ScenarioError, match="coupled=True"):
        sim.set_coupling(False, inertia={"E_y": 1e-3})
    with pytest.raises(UnknownNameError, match="E_x, E_y, E_z"):
        sim.set_coupling(True, inertia={"J_L": 1e-3})
    with pytest.raises(OutOfRangeError, match="E_y"):
        sim.set_coupling(True, inertia={"E_y": -1.0})
    assert sim.gimbal_inertia is None  # still decoupled
    sim = _simulator_like(2, None)
    before = (sim.rate.copy(), sim.angle)
    bad = np.zeros((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match="omega"):
        sim.set_carrier(np.zeros((2, 3)), bad, np.zeros((2, 3)))
    with pytest.raises(ShapeError, match="amplitude"):
        sim.set_carrier(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="angle"):
        sim.set_initial_angle(np.array([[0.0, np.inf], [0.0, 0.0]]))
    with pytest.raises(ScenarioError, match="J_L applies to the independent axes"):
        sim.set_plant_params(0, {"J_L": 2e-3})
    with pytest.raises(ScenarioError, match="set_carrier"):
        sim.set_disturbance(np.ones((2, 2)), np.ones((2, 2)), np.zeros((2, 2)))
    sim.reset()  # the carrier and start angles are still the ones set before
    assert np.array_equal(sim.rate, before[0]) and np.array_equal(sim.angle, before[1])
