"""Tests of gimbal_gym.Simulator through its public Python API."""

import gc
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gimbal_gym
from gimbal_gym import (
    DTypeError,
    GimbalError,
    NonFiniteError,
    OutOfRangeError,
    PanicError,
    ShapeError,
    Simulator,
    UnknownNameError,
)

# Table 1 of the paper.
TABLE_1 = {
    "J_L": 0.0012,
    "C_m": 0.625,
    "L_a": 0.062,
    "R_a": 5.1,
    "k_PWM": 3.75,
    "C_e": 0.75,
    "F_c": 0.2,
    "F_s": 0.3,
    "B_v": 0.017,
    "v_s": 0.2,
}
SCALES = ("inv_inertia", "back_emf", "resistance")
N = 16


def busy_simulator(n=N, num_threads=1, seed=3):
    """A simulator with perturbed plants, a disturbance and a non-trivial state."""
    sim = Simulator(n, num_threads=num_threads)
    sim.perturb(0.5, seed)
    rng = np.random.default_rng(seed)
    sim.set_disturbance(
        rng.uniform(0.0, 1.0, (n, 2)), rng.uniform(0.5, 5.0, (n, 2)), rng.uniform(-3, 3, (n, 2))
    )
    for _ in range(50):
        sim.step(rng.uniform(-3.0, 3.0, (n, 2)))
    return sim


def snapshot(sim):
    """Everything observable about a simulator's state and configuration."""
    return {
        "rate": sim.rate.copy(),
        "torque": sim.torque.copy(),
        "relative_rate": sim.relative_rate.copy(),
        "friction_mode": sim.friction_mode.copy(),
        "time": sim.time.copy(),
        "u_max": sim.u_max,
        "plant": [sim.plant_params(0), sim.plant_params(1)],
        **{name: sim.param_scale(name) for name in SCALES},
    }


def assert_same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype, key
            assert np.array_equal(a[key].view(np.uint8), b[key].view(np.uint8)), key
        else:
            assert a[key] == b[key], key


def bounded_state(sim, bound=1e9):
    """Finite, and far below what an unstable integration reaches in a few steps."""
    state = (sim.rate, sim.torque, sim.relative_rate)
    return np.isfinite(sim.time).all() and all((np.abs(x) < bound).all() for x in state)


# --- construction, shapes, dtypes -------------------------------------------------------


def test_defaults_and_read_only_properties():
    sim = Simulator(5)
    assert sim.num_envs == 5
    assert sim.dt == 1e-3
    assert sim.num_threads >= 1
    assert sim.u_max is None
    assert Simulator(5, dt=5e-4, num_threads=2).num_threads == 2
    assert Simulator(5, num_threads=1).num_threads == 1
    for name in ("num_envs", "dt", "num_threads", "rate", "torque", "time"):
        with pytest.raises(AttributeError):
            setattr(sim, name, 1)
    assert repr(Simulator(3, num_threads=1)) == "Simulator(num_envs=3, dt=0.001, num_threads=1)"


def test_output_shapes_and_dtypes():
    sim = busy_simulator()
    for name in ("rate", "torque", "relative_rate"):
        a = getattr(sim, name)
        assert (a.shape, a.dtype) == ((N, 2), np.float64), name
        assert a.flags.c_contiguous
    assert (sim.friction_mode.shape, sim.friction_mode.dtype) == ((N, 2), np.int8)
    assert set(np.unique(sim.friction_mode)) <= {-1, 0, 1}
    assert (sim.time.shape, sim.time.dtype) == ((N,), np.float64)
    for name in SCALES:
        s = sim.param_scale(name)
        assert (s.shape, s.dtype) == ((N, 2), np.float64)
        assert ((s >= 0.5) & (s <= 1.5)).all()


def test_fresh_simulator_is_nominal_and_at_rest():
    sim = Simulator(N)
    for a in (sim.rate, sim.torque, sim.relative_rate, sim.time):
        assert not a.any()
    assert not sim.friction_mode.any()
    for name in SCALES:
        assert (sim.param_scale(name) == 1.0).all()
    for axis in (0, 1):
        assert sim.plant_params(axis) == TABLE_1
        assert list(sim.plant_params(axis)) == list(TABLE_1)


def test_param_scale_returns_a_copy():
    sim = Simulator(N)
    s = sim.param_scale("back_emf")
    s[:] = 7.0
    assert (sim.param_scale("back_emf") == 1.0).all()


# --- zero-copy read-only views ----------------------------------------------------------


@pytest.mark.parametrize("name", ["rate", "torque", "relative_rate", "friction_mode", "time"])
def test_views_are_zero_copy_read_only_and_live(name):
    sim = Simulator(N, num_threads=1)
    first, second = getattr(sim, name), getattr(sim, name)
    assert np.shares_memory(first, second)
    assert first.ctypes.data == second.ctypes.data
    assert not first.flags.writeable and not first.flags.owndata
    with pytest.raises(ValueError, match="read-only"):
        first[0] = 1
    with pytest.raises(ValueError, match="WRITEABLE"):
        first.setflags(write=True)
    before = first.copy()
    # 5 V breaks the axes away from stiction within a few steps.
    for _ in range(20):
        sim.step(np.full((N, 2), 5.0))
    assert not np.array_equal(first, before)
    assert np.array_equal(first, getattr(sim, name))


def test_view_keeps_simulator_alive():
    rate = Simulator(4, num_threads=1).rate
    gc.collect()
    assert isinstance(rate.base, Simulator)
    for _ in range(20):
        rate.base.step(np.full((4, 2), 5.0))
    assert (rate > 0).all()


# --- stepping -----------------------------------------------------------------------------


def test_thread_count_does_not_change_results():
    n, steps = 3000, 150
    rng = np.random.default_rng(11)
    volts = rng.uniform(-4.0, 4.0, (steps, n, 2))
    amplitude = rng.uniform(0.0, 1.5, (n, 2, 2))
    omega = rng.uniform(0.5, 20.0, (n, 2, 2))
    phase = rng.uniform(-np.pi, np.pi, (n, 2, 2))
    runs = []
    for threads in (1, 2, 3):
        sim = Simulator(n, num_threads=threads)
        sim.perturb(0.5, 2024)
        sim.set_disturbance(amplitude, omega, phase)
        trace = []
        for k in range(steps):
            sim.step(volts[k])
            if k % 10 == 0:
                trace.append(snapshot(sim))
        runs.append(trace)
    stuck = np.mean([s["friction_mode"] == 0 for s in runs[0]])
    assert 0.05 < stuck < 0.95, "the runs should mix stick and slip"
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert_same(a, b)


def test_small_voltage_sticks_exactly():
    # Stuck, x2 -> C_m k_PWM u / R_a = 0.23 N·m < F_s = 0.3 N·m: the axis never moves.
    sim = Simulator(N, num_threads=1)
    u = 0.5
    for _ in range(2000):
        sim.step(np.full((N, 2), u))
        assert not sim.rate.any()
    p = TABLE_1
    np.testing.assert_allclose(sim.torque, p["C_m"] * p["k_PWM"] * u / p["R_a"], rtol=1e-12)
    assert not sim.friction_mode.any()


def test_large_voltage_settles_at_analytic_equilibrium():
    # In slip with v >> v_s the Stribeck term vanishes and the equilibrium is
    # x1 = (g u - c F_c) / (b + c B_v), g = C_m k_PWM/L_a, b = s_E C_m C_e/L_a, c = s_R R_a/L_a.
    p = TABLE_1
    s_e = np.array([[1.0, 1.0], [0.6, 1.4], [1.3, 0.7], [1.0, 1.2]])
    s_r = np.array([[1.0, 1.0], [1.4, 0.5], [0.8, 1.1], [1.0, 0.9]])
    s_j = np.array([[1.0, 1.5], [0.5, 1.0], [1.2, 1.2], [0.7, 1.0]])
    sim = Simulator(4, num_threads=1)
    sim.set_param_scale("inv_inertia", s_j)
    sim.set_param_scale("back_emf", s_e)
    sim.set_param_scale("resistance", s_r)
    u = np.array([[5.0, -5.0], [8.0, 4.0], [-6.0, 7.0], [10.0, -3.0]])
    for _ in range(3000):
        sim.step(u)
    g = p["C_m"] * p["k_PWM"] / p["L_a"]
    b = s_e * p["C_m"] * p["C_e"] / p["L_a"]
    c = s_r * p["R_a"] / p["L_a"]
    expected = np.sign(u) * (g * np.abs(u) - c * p["F_c"]) / (b + c * p["B_v"])
    assert (np.abs(expected) > 10 * p["v_s"]).all()
    np.testing.assert_allclose(sim.rate, expected, rtol=1e-9)
    np.testing.assert_array_equal(sim.friction_mode, np.sign(u))
    np.testing.assert_allclose(sim.time, 3.0, rtol=1e-12)


def test_non_contiguous_and_aliased_voltages_match_contiguous():
    rng = np.random.default_rng(5)
    volts = rng.uniform(-4, 4, (30, N, 2))
    reference, strided, fortran, flipped = (busy_simulator() for _ in range(4))
    for v in volts:
        reference.step(np.ascontiguousarray(v))
        wide = np.zeros((N, 4))
        wide[:, ::2] = v
        strided.step(wide[:, ::2])
        fortran.step(np.asfortranarray(v))
        flipped.step(np.ascontiguousarray(v[::-1, ::-1])[::-1, ::-1])
    for other in (strided, fortran, flipped):
        assert_same(snapshot(reference), snapshot(other))
    # The simulator's own (read-only) buffers as input.
    a, b = busy_simulator(), busy_simulator()
    for _ in range(10):
        b.step(b.torque.copy())
        a.step(a.torque)
    assert_same(snapshot(a), snapshot(b))


def test_voltage_limit_clamps_and_can_be_removed():
    limited, reference = Simulator(N, num_threads=1), Simulator(N, num_threads=1)
    limited.u_max = 2.0
    assert limited.u_max == 2.0
    for _ in range(100):
        limited.step(np.full((N, 2), 50.0))
        reference.step(np.full((N, 2), 2.0))
    assert np.array_equal(limited.rate, reference.rate)
    limited.u_max = None
    limited.step(np.full((N, 2), 50.0))
    reference.step(np.full((N, 2), 2.0))
    assert (limited.torque > reference.torque).all()


def test_disturbance_moves_a_stuck_axis_with_the_carrier():
    sim = Simulator(N, num_threads=1)
    ones = np.ones((N, 2))
    sim.set_disturbance(0.1 * ones, 3.0 * ones, -0.5 * ones)  # the paper's sin(3t - 0.5), scaled
    for _ in range(200):
        sim.step(np.zeros((N, 2)))
    t = np.broadcast_to(sim.time[:, None], (N, 2))
    assert not sim.friction_mode.any()
    np.testing.assert_allclose(sim.rate, -0.1 * np.sin(3.0 * t - 0.5), atol=1e-14)
    np.testing.assert_allclose(sim.relative_rate, 0.0, atol=1e-14)


def test_disturbance_components_sum():
    rng = np.random.default_rng(8)
    a, w, p = (rng.uniform(0.1, 1.0, (N, 2, 2)) for _ in range(3))
    single, double, silent, none = (Simulator(N, num_threads=1) for _ in range(4))
    single.set_disturbance(a[..., 0], w[..., 0], p[..., 0])
    zero_second = a.copy()
    zero_second[..., 1] = 0.0
    double.set_disturbance(zero_second, w, p)
    silent.set_disturbance(np.zeros((N, 2, 0)), np.zeros((N, 2, 0)), np.zeros((N, 2, 0)))
    for _ in range(100):
        for sim in (single, double, silent, none):
            sim.step(np.full((N, 2), 1.0))
    np.testing.assert_allclose(single.rate, double.rate, rtol=1e-12, atol=1e-15)
    assert_same(snapshot(silent), snapshot(none))
    assert not np.allclose(single.rate, none.rate)


# --- reset, perturbation, plant parameters --------------------------------------------------


def test_masked_reset_zeroes_only_masked_instances():
    sim = busy_simulator()
    mask = np.zeros(N, dtype=bool)
    mask[[1, 4, 5, 15]] = True
    before = snapshot(sim)
    sim.reset(mask)
    after = snapshot(sim)
    for key in ("rate", "torque", "time"):
        assert not after[key][mask].any(), key
        assert np.array_equal(after[key][~mask], before[key][~mask]), key
    assert np.array_equal(after["friction_mode"][~mask], before["friction_mode"][~mask])
    for name in SCALES:
        assert np.array_equal(after[name], before[name])
    sim.reset(list(~mask))  # a list of bools is accepted too
    assert not sim.time.any() and not sim.rate.any() and not sim.torque.any()
    busy = busy_simulator()
    busy.reset()
    assert not busy.time.any() and not busy.rate.any() and not busy.torque.any()


def test_perturb_is_seeded_masked_and_keyed_by_episode():
    a, b = Simulator(N), Simulator(N)
    a.perturb(0.5, 7)
    b.perturb(0.5, 7, episode=np.zeros(N, dtype=np.uint64))
    for name in SCALES:
        assert np.array_equal(a.param_scale(name), b.param_scale(name))
        s = a.param_scale(name)
        assert ((s >= 0.5) & (s <= 1.5)).all() and len(np.unique(s)) == 2 * N
    episode = np.arange(N)
    b.perturb(0.5, 7, episode=episode)
    assert np.array_equal(a.param_scale("inv_inertia")[0], b.param_scale("inv_inertia")[0])
    assert not np.array_equal(a.param_scale("inv_inertia")[1:], b.param_scale("inv_inertia")[1:])
    mask = np.arange(N) % 2 == 0
    c = Simulator(N)
    c.perturb(0.5, 7, mask=mask)
    s = c.param_scale("resistance")
    assert np.array_equal(s[mask], a.param_scale("resistance")[mask])
    assert (s[~mask] == 1.0).all()
    c.perturb(0.0, 1)
    assert (c.param_scale("back_emf") == 1.0).all()


def test_set_and_get_plant_params():
    sim = Simulator(N, num_threads=1)
    sim.set_plant_params(1, {"J_L": 0.002, "F_c": 0.0})
    assert sim.plant_params(1) == {**TABLE_1, "J_L": 0.002, "F_c": 0.0}
    assert sim.plant_params(0) == TABLE_1
    # A heavier yaw axis accelerates more slowly under the same voltage.
    for _ in range(30):
        sim.step(np.full((N, 2), 5.0))
    assert (sim.rate[:, 1] < sim.rate[:, 0]).all()


def test_panic_becomes_panic_error():
    with pytest.raises(PanicError, match="boom"):
        gimbal_gym._core._panic_for_tests("boom")


def test_exception_hierarchy():
    expected = {
        "ShapeError": ValueError,
        "NonFiniteError": ValueError,
        "OutOfRangeError": ValueError,
        "UnknownNameError": ValueError,
        "ScenarioError": ValueError,
        "DTypeError": TypeError,
        "ThreadPoolError": RuntimeError,
        "PanicError": RuntimeError,
    }
    assert issubclass(GimbalError, Exception)
    for name, builtin in expected.items():
        cls = getattr(gimbal_gym, name)
        assert issubclass(cls, GimbalError) and issubclass(cls, builtin), name
        assert cls.__module__ == "gimbal_gym" and cls.__name__ == name
        assert cls is getattr(gimbal_gym._core, name)


# --- bad input: the right class, a useful message, no state change ------------------------

NAN_2 = np.full((N, 2), np.nan)
ONES = np.ones((N, 2))


def with_value(value, index=(3, 1), base=ONES):
    a = base.copy()
    a[index] = value
    return a


BAD_CALLS = [
    (
        "step wrong shape",
        lambda s: s.step(np.ones(N)),
        ShapeError,
        ["voltage", f"({N}, 2)", f"({N},)"],
    ),
    ("step transposed", lambda s: s.step(np.ones((2, N))), ShapeError, [f"(2, {N})"]),
    (
        "step float32",
        lambda s: s.step(np.ones((N, 2), np.float32)),
        DTypeError,
        ["float64", "float32"],
    ),
    ("step int", lambda s: s.step(np.ones((N, 2), np.int64)), DTypeError, ["int64"]),
    ("step list", lambda s: s.step(ONES.tolist()), DTypeError, ["voltage", "list"]),
    (
        "step NaN",
        lambda s: s.step(with_value(np.nan)),
        NonFiniteError,
        ["voltage", "index 7", "NaN"],
    ),
    ("step inf", lambda s: s.step(with_value(-np.inf)), NonFiniteError, ["voltage", "inf"]),
    (
        "scale name",
        lambda s: s.set_param_scale("inertia", ONES),
        UnknownNameError,
        ['"inertia"', "inv_inertia"],
    ),
    ("scale name get", lambda s: s.param_scale("J"), UnknownNameError, ["back_emf"]),
    (
        "scale zero",
        lambda s: s.set_param_scale("back_emf", with_value(0.0)),
        OutOfRangeError,
        ["back_emf", "> 0"],
    ),
    (
        "scale negative",
        lambda s: s.set_param_scale("resistance", -ONES),
        OutOfRangeError,
        ["resistance", "> 0"],
    ),
    (
        "scale NaN",
        lambda s: s.set_param_scale("inv_inertia", NAN_2),
        NonFiniteError,
        ["inv_inertia"],
    ),
    (
        "scale shape",
        lambda s: s.set_param_scale("inv_inertia", np.ones((N, 3))),
        ShapeError,
        [f"({N}, 3)"],
    ),
    ("scale scalar", lambda s: s.set_param_scale("inv_inertia", 1.0), ShapeError, ["shape ()"]),
    (
        "scale strings",
        lambda s: s.set_param_scale("inv_inertia", np.full((N, 2), "a")),
        DTypeError,
        ["<U1"],
    ),
    (
        "scale ragged",
        lambda s: s.set_param_scale("inv_inertia", [[1.0], [1.0, 2.0]]),
        ShapeError,
        ["inv_inertia"],
    ),
    (
        "disturbance shapes",
        lambda s: s.set_disturbance(ONES, np.ones((N, 2, 1)), ONES),
        ShapeError,
        ["omega", f"({N}, 2)"],
    ),
    (
        "disturbance axes",
        lambda s: s.set_disturbance(*(np.ones((N, 3)),) * 3),
        ShapeError,
        ["amplitude", f"({N}, 2, K)"],
    ),
    (
        "disturbance NaN",
        lambda s: s.set_disturbance(ONES, ONES, with_value(np.nan)),
        NonFiniteError,
        ["phase"],
    ),
    (
        "disturbance inf",
        lambda s: s.set_disturbance(with_value(np.inf), ONES, ONES),
        NonFiniteError,
        ["amplitude"],
    ),
    (
        "mask length",
        lambda s: s.reset(np.ones(N + 1, dtype=bool)),
        ShapeError,
        ["mask", f"({N},)", f"({N + 1},)"],
    ),
    ("mask 2-D", lambda s: s.reset(np.ones((N, 1), dtype=bool)), ShapeError, ["mask", f"({N}, 1)"]),
    (
        "mask dtype",
        lambda s: s.reset(np.ones(N, dtype=np.int64)),
        DTypeError,
        ["mask", "bool", "int64"],
    ),
    ("mask ints", lambda s: s.reset([1] * N), DTypeError, ["mask", "bool"]),
    ("perturbation 1", lambda s: s.perturb(1.0, 0), OutOfRangeError, ["perturbation", "[0, 1)"]),
    ("perturbation 1.5", lambda s: s.perturb(1.5, 0), OutOfRangeError, ["perturbation"]),
    ("perturbation negative", lambda s: s.perturb(-0.1, 0), OutOfRangeError, ["perturbation"]),
    ("perturbation NaN", lambda s: s.perturb(math.nan, 0), OutOfRangeError, ["perturbation"]),
    (
        "perturb mask",
        lambda s: s.perturb(0.5, 0, mask=np.ones(3, dtype=bool)),
        ShapeError,
        ["mask"],
    ),
    (
        "episode negative",
        lambda s: s.perturb(0.5, 0, episode=np.arange(N) - 1),
        OutOfRangeError,
        ["episode", ">= 0", "-1"],
    ),
    (
        "episode float",
        lambda s: s.perturb(0.5, 0, episode=np.zeros(N)),
        DTypeError,
        ["episode", "integer", "float64"],
    ),
    (
        "episode length",
        lambda s: s.perturb(0.5, 0, episode=np.zeros(2, dtype=int)),
        ShapeError,
        ["episode"],
    ),
    (
        "plant axis",
        lambda s: s.set_plant_params(2, {"J_L": 1.0}),
        OutOfRangeError,
        ["axis", "got 2"],
    ),
    ("plant axis get", lambda s: s.plant_params(-1), OutOfRangeError, ["axis", "got -1"]),
    (
        "plant symbol",
        lambda s: s.set_plant_params(0, {"J_L": 0.002, "J": 1.0}),
        UnknownNameError,
        ['"J"', "J_L"],
    ),
    ("plant range", lambda s: s.set_plant_params(0, {"L_a": 0.0}), OutOfRangeError, ["L_a", "> 0"]),
    (
        "plant friction",
        lambda s: s.set_plant_params(1, {"F_s": -0.1}),
        OutOfRangeError,
        ["F_s", ">= 0"],
    ),
    ("plant NaN", lambda s: s.set_plant_params(1, {"R_a": math.nan}), OutOfRangeError, ["R_a"]),
    ("plant value", lambda s: s.set_plant_params(0, {"C_m": "big"}), DTypeError, ["C_m", "str"]),
    ("plant key", lambda s: s.set_plant_params(0, {1: 1.0}), DTypeError, ["int"]),
    ("u_max zero", lambda s: setattr(s, "u_max", 0.0), OutOfRangeError, ["u_max", "> 0"]),
    ("u_max inf", lambda s: setattr(s, "u_max", math.inf), OutOfRangeError, ["u_max"]),
]


@pytest.mark.parametrize(
    ("call", "error", "fragments"),
    [case[1:] for case in BAD_CALLS],
    ids=[case[0] for case in BAD_CALLS],
)
def test_bad_input_raises_and_changes_nothing(call, error, fragments):
    sim, twin = busy_simulator(), busy_simulator()
    sim.u_max = twin.u_max = 8.0
    before = snapshot(sim)
    with pytest.raises(error) as info:
        call(sim)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert_same(before, snapshot(sim))
    # No hidden change either (e.g. the disturbance): both evolve identically.
    rng = np.random.default_rng(1)
    for _ in range(20):
        v = rng.uniform(-5, 5, (N, 2))
        sim.step(v)
        twin.step(v)
    assert_same(snapshot(twin), snapshot(sim))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": -3}, "num_envs"),
        ({"num_envs": 2**50}, "allocated"),
        ({"num_envs": 4, "dt": 0.0}, "dt"),
        ({"num_envs": 4, "dt": -1e-3}, "dt"),
        ({"num_envs": 4, "dt": math.nan}, "dt"),
        ({"num_envs": 4, "dt": math.inf}, "dt"),
        ({"num_envs": 4, "num_threads": 0}, "num_threads"),
        ({"num_envs": 4, "num_threads": -1}, "num_threads"),
    ],
)
def test_bad_construction_raises_out_of_range(kwargs, fragment):
    with pytest.raises(OutOfRangeError, match=fragment):
        Simulator(**kwargs)


# --- random call sequences ------------------------------------------------------------------

# Within these ranges (plant parameters 1/4 to 4 times Table 1, multipliers up to 3) the
# core's integrator is stable at dt = 1 ms; far outside them (e.g. L_a = 1e-6 H, or
# s_J = 1000) it is not, which is the core's to decide.
HN = 8
floats = st.floats(-1e3, 1e3, allow_nan=False)
bad_floats = st.sampled_from([np.nan, np.inf, -np.inf])


def arrays(shape, elements):
    return st.lists(elements, min_size=math.prod(shape), max_size=math.prod(shape)).map(
        lambda v: np.array(v, dtype=np.float64).reshape(shape)
    )


def spoiled(shape, elements):
    """A mostly valid array with one non-finite entry."""
    return st.tuples(arrays(shape, elements), st.integers(0, math.prod(shape) - 1), bad_floats).map(
        lambda t: np.where(np.arange(t[0].size).reshape(shape) == t[1], t[2], t[0])
    )


masks = st.lists(st.booleans(), min_size=HN, max_size=HN).map(np.array)
calls = st.one_of(
    st.tuples(st.just("step"), st.tuples(arrays((HN, 2), floats), st.integers(1, 60))),
    st.tuples(st.just("step"), st.tuples(spoiled((HN, 2), floats), st.just(1))),
    st.tuples(st.just("step"), st.tuples(arrays((HN,), floats), st.just(1))),
    st.tuples(st.just("reset"), st.one_of(st.none(), masks, st.just(np.ones(HN + 1, bool)))),
    st.tuples(
        st.just("perturb"), st.tuples(st.floats(-0.5, 1.5), st.integers(0, 2**64 - 1), masks)
    ),
    st.tuples(
        st.just("scale"),
        st.tuples(
            st.sampled_from([*SCALES, "nope"]),
            st.one_of(arrays((HN, 2), st.floats(0.1, 3.0)), arrays((HN, 2), st.floats(-1.0, 3.0))),
        ),
    ),
    st.tuples(
        st.just("disturbance"),
        st.tuples(
            st.integers(1, 3).flatmap(
                lambda k: st.tuples(
                    arrays((HN, 2, k), st.floats(0.0, 10.0)),
                    arrays((HN, 2, k), st.floats(0.0, 100.0)),
                    st.one_of(
                        arrays((HN, 2, k), st.floats(-7.0, 7.0)), spoiled((HN, 2, k), floats)
                    ),
                )
            )
        ),
    ),
    st.tuples(st.just("u_max"), st.one_of(st.none(), st.floats(-1.0, 50.0))),
    st.tuples(
        st.just("plant"),
        st.tuples(
            st.integers(-1, 2),
            st.sampled_from(list(TABLE_1)),
            st.one_of(st.floats(0.25, 4.0), st.sampled_from([0.0, -1.0, np.nan, np.inf])),
        ),
    ),
)


def apply(sim, name, arg):
    if name == "step":
        voltage, periods = arg
        for _ in range(periods):
            sim.step(voltage)
    elif name == "reset":
        sim.reset(arg)
    elif name == "perturb":
        sim.perturb(arg[0], arg[1], mask=arg[2])
    elif name == "scale":
        sim.set_param_scale(*arg)
    elif name == "disturbance":
        sim.set_disturbance(*arg[0])
    elif name == "u_max":
        sim.u_max = arg
    elif name == "plant":
        axis, symbol, factor = arg
        sim.set_plant_params(axis, {symbol: TABLE_1[symbol] * factor})


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(calls, min_size=5, max_size=40), st.sampled_from([1, 2]))
def test_random_call_sequences_never_crash_or_diverge(sequence, threads):
    sim = Simulator(HN, num_threads=threads)
    for name, arg in sequence:
        before = snapshot(sim)
        try:
            apply(sim, name, arg)
        except GimbalError as error:
            assert not isinstance(error, PanicError)
            assert_same(before, snapshot(sim))
        assert bounded_state(sim), (name, arg)
        assert set(np.unique(sim.friction_mode)) <= {-1, 0, 1}
