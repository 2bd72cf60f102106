"""The bad-input catalog: every public entry point, every kind of bad input.

Each case must raise one documented ``gimbal_gym.GimbalError`` subclass (which also
derives from ValueError / TypeError / RuntimeError as natural) whose message names the
argument, and must leave the object exactly as it was: its observable state is unchanged
right after the failed call, and it then evolves bit for bit like a twin that never saw
the bad call. Numerical faults, concurrency, determinism and the command line's bad
arguments have their own files (test_faults.py, test_concurrency.py, test_determinism.py,
test_cli_errors.py); the raw Simulator's per-method cases are also in test_simulator.py.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import gimbal_gym
from conftest import bits
from gimbal_gym import (
    ENV_ID,
    ClosedEnvironmentError,
    DTypeError,
    GimbalError,
    NonFiniteError,
    OutOfRangeError,
    PanicError,
    ResetNeededError,
    ScenarioError,
    ShapeError,
    Simulator,
    UnknownNameError,
)
from gimbal_gym import metrics as gm
from gimbal_gym.policies import PID, PPC, rollout
from gimbal_gym.sb3 import GimbalSB3VecEnv

pytestmark = pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")

N = 4
SCALES = ("inv_inertia", "back_emf", "resistance")

# --- the objects under test: how to make one, snapshot it and move it on ------------------


def make_sim() -> Simulator:
    sim = Simulator(N, num_threads=1)
    sim.perturb(0.5, 7)
    rng = np.random.default_rng(0)
    sim.set_disturbance(*(rng.uniform(0.1, 3.0, (N, 2)) for _ in range(3)))
    sim.u_max = 8.0
    for _ in range(20):
        sim.step(rng.uniform(-5.0, 5.0, (N, 2)))
    return sim


def snap_sim(sim: Simulator) -> Any:
    return [
        *(bits(getattr(sim, k)) for k in ("rate", "torque", "relative_rate", "time")),
        bits(sim.friction_mode),
        *(bits(sim.param_scale(k)) for k in SCALES),
        sim.u_max,
        sim.plant_params(0),
        sim.plant_params(1),
    ]


def advance_sim(sim: Simulator) -> None:
    sim.step(np.full((N, 2), 1.5))


def make_env() -> Any:
    env = gym.make(ENV_ID, scenario="paper-step-dr")
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.array([0.3, -0.2], np.float32))
    return env


def snap_plant(sim: Any) -> Any:
    return [bits(getattr(sim, k)) for k in ("rate", "torque", "relative_rate", "time")] + [
        bits(sim.param_scale(k)) for k in SCALES
    ]


def snap_env(env: Any) -> Any:
    return snap_plant(env.unwrapped.sim)


def advance_env(env: Any) -> Any:
    return bits(env.step(np.array([0.1, 0.2], np.float32))[0])


def make_venv() -> Any:
    venv = gym.make_vec(
        ENV_ID, num_envs=N, vectorization_mode="vector_entry_point", scenario="paper-step-dr"
    )
    venv.reset(seed=3)
    for _ in range(5):
        venv.step(np.full((N, 2), 0.25, np.float32))
    return venv


def advance_venv(venv: Any) -> Any:
    obs, reward, *_ = venv.step(np.tile([0.1, -0.4], (N, 1)))
    return bits(obs), bits(reward)


def make_sb3() -> GimbalSB3VecEnv:
    venv = GimbalSB3VecEnv("paper-step-dr", num_envs=N, seed=3, num_threads=1)
    venv.reset()
    for _ in range(5):
        venv.step(np.full((N, 2), 0.25, np.float32))
    return venv


def advance_sb3(venv: GimbalSB3VecEnv) -> Any:
    obs, reward, *_ = venv.step(np.tile([0.1, -0.4], (N, 1)))
    return bits(obs), bits(reward)


OBS = np.random.default_rng(1).uniform(-0.5, 0.5, (N, 15)).astype(np.float32)
OBS[:, 14] = 0.25  # time > 0: no episode start


def make_pid() -> PID:
    pid = PID()
    for _ in range(3):
        pid(OBS)
    return pid


def snap_pid(pid: PID) -> Any:
    return [bits(pid.core.integral), pid.params]


def advance_pid(pid: PID) -> Any:
    return bits(pid(OBS))


def make_ppc() -> PPC:
    return PPC()


def snap_ppc(ppc: PPC) -> Any:
    return [ppc.params, bits(ppc(OBS))]


@dataclass
class Kind:
    make: Any
    snapshot: Any
    advance: Any


KINDS = {
    "sim": Kind(make_sim, snap_sim, advance_sim),
    "env": Kind(make_env, snap_env, advance_env),
    "venv": Kind(make_venv, lambda v: snap_plant(v.unwrapped.sim), advance_venv),
    "sb3": Kind(make_sb3, lambda v: snap_plant(v.sim), advance_sb3),
    "pid": Kind(make_pid, snap_pid, advance_pid),
    "ppc": Kind(make_ppc, snap_ppc, lambda p: bits(p(OBS))),
    "none": Kind(lambda: None, lambda _: None, lambda _: None),
}


def spoiled(shape, value, index=(2, 1), base=1.0, dtype=np.float64):
    a = np.full(shape, base, dtype=dtype)
    a[index] = value
    return a


def read_only(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.flags.writeable = False
    return a


def mk_env(**kw):
    return gym.make(ENV_ID, scenario="paper-step", **kw)


def mk_venv(num_envs=N, **kw):
    return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kw)


def metric(fn, **kw):
    """A call of a metrics function with valid defaults, ``kw`` replacing some."""
    t = np.arange(200) * 1e-3
    args = {
        "dt": 1e-3,
        "reference": np.ones(200),
        "rate": 1 - np.exp(-t / 0.02),
        "voltage": np.zeros(200),
        "kappa1": 10.0,
        "theta1": 0.1,
        "h_inf1": 0.03,
        "delta1": 1.0,
        "amplitude": 1.0,
    }
    args.update(kw)
    return lambda _: fn(**args)


# (id, kind, call, error, fragments of the message)
CASES: list[tuple[str, str, Any, type, list[str]]] = [
    # --- Simulator construction and scalar arguments ---
    ("sim num_envs float", "none", lambda _: Simulator(2.5), DTypeError, ["num_envs", "float"]),
    ("sim num_envs str", "none", lambda _: Simulator("4"), DTypeError, ["num_envs", "str"]),
    ("sim num_envs bool", "none", lambda _: Simulator(True), DTypeError, ["num_envs", "bool"]),
    ("sim num_envs 0", "none", lambda _: Simulator(0), OutOfRangeError, ["num_envs", ">= 1"]),
    ("sim num_envs huge", "none", lambda _: Simulator(2**70), OutOfRangeError, ["num_envs"]),
    ("sim dt str", "none", lambda _: Simulator(4, dt="1ms"), DTypeError, ["dt", "real"]),
    ("sim dt NaN", "none", lambda _: Simulator(4, dt=math.nan), OutOfRangeError, ["dt"]),
    ("sim dt 0", "none", lambda _: Simulator(4, dt=0.0), OutOfRangeError, ["dt"]),
    (
        "sim threads float",
        "none",
        lambda _: Simulator(4, num_threads=1.5),
        DTypeError,
        ["num_threads", "float"],
    ),
    (
        "sim threads 0",
        "none",
        lambda _: Simulator(4, num_threads=0),
        OutOfRangeError,
        ["num_threads"],
    ),
    # --- Simulator.step ---
    ("sim step 1-D", "sim", lambda s: s.step(np.ones(N)), ShapeError, ["voltage", f"({N}, 2)"]),
    ("sim step 3-D", "sim", lambda s: s.step(np.ones((N, 2, 1))), ShapeError, [f"({N}, 2, 1)"]),
    ("sim step rows", "sim", lambda s: s.step(np.ones((N + 1, 2))), ShapeError, [f"({N + 1}, 2)"]),
    ("sim step scalar", "sim", lambda s: s.step(np.float64(1.0)), DTypeError, ["voltage"]),
    (
        "sim step float32",
        "sim",
        lambda s: s.step(np.ones((N, 2), np.float32)),
        DTypeError,
        ["float32"],
    ),
    ("sim step int", "sim", lambda s: s.step(np.ones((N, 2), int)), DTypeError, ["int64"]),
    ("sim step list", "sim", lambda s: s.step([[1.0, 1.0]] * N), DTypeError, ["voltage", "list"]),
    ("sim step None", "sim", lambda s: s.step(None), DTypeError, ["voltage", "NoneType"]),
    (
        "sim step object",
        "sim",
        lambda s: s.step(np.full((N, 2), 1.0, dtype=object)),
        DTypeError,
        ["voltage", "object"],
    ),
    (
        "sim step NaN",
        "sim",
        lambda s: s.step(spoiled((N, 2), np.nan)),
        NonFiniteError,
        ["voltage", "index 5"],
    ),
    ("sim step +inf", "sim", lambda s: s.step(spoiled((N, 2), np.inf)), NonFiniteError, ["inf"]),
    ("sim step -inf", "sim", lambda s: s.step(spoiled((N, 2), -np.inf)), NonFiniteError, ["-inf"]),
    (
        "sim step NaN strided",
        "sim",
        lambda s: s.step(spoiled((N, 4), np.nan, (3, 2))[:, ::2]),
        NonFiniteError,
        ["voltage", "index 7"],
    ),
    (
        "sim step NaN read-only",
        "sim",
        lambda s: s.step(read_only(spoiled((N, 2), np.nan))),
        NonFiniteError,
        ["voltage"],
    ),
    # --- Simulator.reset / perturb / setters ---
    (
        "sim mask long",
        "sim",
        lambda s: s.reset(np.ones(N + 1, bool)),
        ShapeError,
        ["mask", f"({N},)"],
    ),
    ("sim mask 2-D", "sim", lambda s: s.reset(np.ones((N, 1), bool)), ShapeError, ["mask"]),
    ("sim mask int", "sim", lambda s: s.reset(np.ones(N, int)), DTypeError, ["mask", "bool"]),
    ("sim mask float", "sim", lambda s: s.reset(np.ones(N)), DTypeError, ["mask", "float64"]),
    ("sim mask str", "sim", lambda s: s.reset("all"), DTypeError, ["mask"]),
    (
        "sim seed negative",
        "sim",
        lambda s: s.perturb(0.5, -1),
        OutOfRangeError,
        ["seed", "2**64", "-1"],
    ),
    ("sim seed 2**64", "sim", lambda s: s.perturb(0.5, 2**64), OutOfRangeError, ["seed"]),
    ("sim seed float", "sim", lambda s: s.perturb(0.5, 1.0), DTypeError, ["seed", "float"]),
    ("sim seed str", "sim", lambda s: s.perturb(0.5, "1"), DTypeError, ["seed", "str"]),
    ("sim seed None", "sim", lambda s: s.perturb(0.5, None), DTypeError, ["seed", "NoneType"]),
    ("sim perturbation 1", "sim", lambda s: s.perturb(1.0, 0), OutOfRangeError, ["perturbation"]),
    (
        "sim perturbation NaN",
        "sim",
        lambda s: s.perturb(math.nan, 0),
        OutOfRangeError,
        ["perturbation"],
    ),
    ("sim perturbation str", "sim", lambda s: s.perturb("0.5", 0), DTypeError, ["perturbation"]),
    (
        "sim scale NaN",
        "sim",
        lambda s: s.set_param_scale("back_emf", spoiled((N, 2), np.nan)),
        NonFiniteError,
        ["back_emf"],
    ),
    (
        "sim scale inf",
        "sim",
        lambda s: s.set_param_scale("inv_inertia", spoiled((N, 2), np.inf)),
        NonFiniteError,
        ["inv_inertia"],
    ),
    (
        "sim scale 0",
        "sim",
        lambda s: s.set_param_scale("resistance", spoiled((N, 2), 0.0)),
        OutOfRangeError,
        ["resistance", "> 0"],
    ),
    (
        "sim scale name int",
        "sim",
        lambda s: s.set_param_scale(0, np.ones((N, 2))),
        DTypeError,
        ["name"],
    ),
    (
        "sim scale name unknown",
        "sim",
        lambda s: s.set_param_scale("J", np.ones((N, 2))),
        UnknownNameError,
        ['"J"', "inv_inertia"],
    ),
    (
        "sim disturbance NaN",
        "sim",
        lambda s: s.set_disturbance(np.ones((N, 2)), np.ones((N, 2)), spoiled((N, 2), np.nan)),
        NonFiniteError,
        ["phase"],
    ),
    (
        "sim plant NaN",
        "sim",
        lambda s: s.set_plant_params(0, {"C_m": math.nan}),
        OutOfRangeError,
        ["C_m"],
    ),
    (
        "sim plant inf",
        "sim",
        lambda s: s.set_plant_params(1, {"L_a": math.inf}),
        OutOfRangeError,
        ["L_a"],
    ),
    (
        "sim plant negative inertia",
        "sim",
        lambda s: s.set_plant_params(0, {"J_L": -0.001}),
        OutOfRangeError,
        ["J_L", "> 0"],
    ),
    (
        "sim plant list",
        "sim",
        lambda s: s.set_plant_params(0, [("J_L", 1.0)]),
        DTypeError,
        ["params", "dict"],
    ),
    ("sim plant axis 2", "sim", lambda s: s.set_plant_params(2, {}), OutOfRangeError, ["axis"]),
    ("sim plant axis float", "sim", lambda s: s.plant_params(0.0), DTypeError, ["axis", "float"]),
    ("sim u_max str", "sim", lambda s: setattr(s, "u_max", "10"), DTypeError, ["u_max", "str"]),
    ("sim u_max 0", "sim", lambda s: setattr(s, "u_max", 0.0), OutOfRangeError, ["u_max"]),
    ("sim u_max -1", "sim", lambda s: setattr(s, "u_max", -1.0), OutOfRangeError, ["u_max"]),
    ("sim u_max NaN", "sim", lambda s: setattr(s, "u_max", math.nan), OutOfRangeError, ["u_max"]),
    # --- single env ---
    (
        "env action (3,)",
        "env",
        lambda e: e.step(np.zeros(3)),
        ShapeError,
        ["action", "(2,)", "(3,)"],
    ),
    (
        "env action (1, 2)",
        "env",
        lambda e: e.step(np.zeros((1, 2))),
        ShapeError,
        ["action", "(1, 2)"],
    ),
    ("env action scalar", "env", lambda e: e.step(0.5), ShapeError, ["action", "()"]),
    (
        "env action str",
        "env",
        lambda e: e.step(np.array(["a", "b"])),
        DTypeError,
        ["action", "<U1"],
    ),
    (
        "env action NaN",
        "env",
        lambda e: e.step(np.array([0.1, np.nan])),
        NonFiniteError,
        ["action", "NaN"],
    ),
    (
        "env action inf",
        "env",
        lambda e: e.step(np.array([np.inf, 0.0])),
        NonFiniteError,
        ["action", "inf"],
    ),
    (
        "env action NaN float32 read-only",
        "env",
        lambda e: e.step(read_only(np.array([np.nan, 0.0], np.float32))),
        NonFiniteError,
        ["action"],
    ),
    ("env seed float", "env", lambda e: e.reset(seed=1.5), DTypeError, ["seed", "1.5"]),
    ("env seed str", "env", lambda e: e.reset(seed="1"), DTypeError, ["seed"]),
    ("env seed bool", "env", lambda e: e.reset(seed=True), DTypeError, ["seed"]),
    ("env seed negative", "env", lambda e: e.reset(seed=-1), OutOfRangeError, ["seed", "-1"]),
    ("env seed 2**64", "env", lambda e: e.reset(seed=2**64), OutOfRangeError, ["seed"]),
    (
        "env make unknown scenario",
        "none",
        lambda _: gym.make(ENV_ID, scenario="nope"),
        UnknownNameError,
        ["nope", "paper-step"],
    ),
    (
        "env make missing file",
        "none",
        lambda _: gym.make(ENV_ID, scenario="/nonexistent/x.toml"),
        ScenarioError,
        ["does not exist"],
    ),
    (
        "env make unknown key",
        "none",
        lambda _: mk_env(perturbaton=0.5),
        UnknownNameError,
        ["perturbaton", "perturbation"],
    ),
    (
        "env make unknown symbol",
        "none",
        lambda _: mk_env(**{"pitch.J": 1.0}),
        UnknownNameError,
        ['"J"'],
    ),
    (
        "env make perturbation 1",
        "none",
        lambda _: mk_env(perturbation=1.0),
        ScenarioError,
        ["perturbation"],
    ),
    (
        "env make perturbation 2",
        "none",
        lambda _: mk_env(perturbation=2.0),
        ScenarioError,
        ["perturbation"],
    ),
    ("env make u_max 0", "none", lambda _: mk_env(u_max=0.0), ScenarioError, ["u_max", "> 0"]),
    ("env make u_max negative", "none", lambda _: mk_env(u_max=-10.0), ScenarioError, ["u_max"]),
    ("env make u_max NaN", "none", lambda _: mk_env(u_max=math.nan), ScenarioError, ["u_max"]),
    (
        "env make episode 0",
        "none",
        lambda _: mk_env(episode_seconds=0.0),
        ScenarioError,
        ["episode_seconds"],
    ),
    (
        "env make episode negative",
        "none",
        lambda _: mk_env(episode_seconds=-1.0),
        ScenarioError,
        ["episode_seconds"],
    ),
    (
        "env make episode < dt",
        "none",
        lambda _: mk_env(episode_seconds=1e-4),
        ScenarioError,
        ["episode_seconds", "dt"],
    ),
    (
        "env make negative inertia",
        "none",
        lambda _: mk_env(**{"pitch.J_L": -0.0012}),
        ScenarioError,
        ["pitch", "J_L", "> 0"],
    ),
    (
        "env make NaN inertia",
        "none",
        lambda _: mk_env(**{"yaw.J_L": math.nan}),
        ScenarioError,
        ["yaw", "J_L"],
    ),
    (
        "env make wrong type",
        "none",
        lambda _: mk_env(perturbation="half"),
        ScenarioError,
        ["perturbation"],
    ),
    (
        "env make object",
        "none",
        lambda _: mk_env(perturbation=object()),
        DTypeError,
        ["perturbation", "object"],
    ),
    (
        "env make threads 0",
        "none",
        lambda _: mk_env(num_threads=0),
        OutOfRangeError,
        ["num_threads"],
    ),
    (
        "env make render",
        "none",
        lambda _: mk_env(render_mode="ansi"),
        OutOfRangeError,
        ["render_mode"],
    ),
    # --- vector env ---
    (
        "venv actions 1-D",
        "venv",
        lambda v: v.step(np.zeros(N)),
        ShapeError,
        ["actions", f"({N}, 2)", f"({N},)"],
    ),
    (
        "venv actions transposed",
        "venv",
        lambda v: v.step(np.zeros((2, N))),
        ShapeError,
        [f"(2, {N})"],
    ),
    (
        "venv actions rows",
        "venv",
        lambda v: v.step(np.zeros((N - 1, 2))),
        ShapeError,
        [f"({N - 1}, 2)"],
    ),
    (
        "venv actions str",
        "venv",
        lambda v: v.step(np.full((N, 2), "a")),
        DTypeError,
        ["actions", "<U1"],
    ),
    (
        "venv actions complex",
        "venv",
        lambda v: v.step(np.zeros((N, 2), complex)),
        DTypeError,
        ["complex"],
    ),
    ("venv actions None", "venv", lambda v: v.step(None), DTypeError, ["actions"]),
    (
        "venv actions NaN",
        "venv",
        lambda v: v.step(spoiled((N, 2), np.nan, base=0.0)),
        NonFiniteError,
        ["action", "index 5"],
    ),
    (
        "venv actions inf float32",
        "venv",
        lambda v: v.step(spoiled((N, 2), np.inf, (3, 0), 0.0, np.float32)),
        NonFiniteError,
        ["action", "index 6"],
    ),
    (
        "venv actions NaN strided",
        "venv",
        lambda v: v.step(spoiled((N, 4), np.nan, (1, 0), 0.0)[:, ::2]),
        NonFiniteError,
        ["action", "index 2"],
    ),
    (
        "venv mask long",
        "venv",
        lambda v: v.reset(options={"reset_mask": np.ones(N + 1, bool)}),
        ShapeError,
        ["reset_mask", f"({N},)"],
    ),
    (
        "venv mask int",
        "venv",
        lambda v: v.reset(options={"reset_mask": np.ones(N, int)}),
        DTypeError,
        ["reset_mask", "bool"],
    ),
    (
        "venv mask list",
        "venv",
        lambda v: v.reset(options={"reset_mask": [True] * N}),
        DTypeError,
        ["reset_mask", "list"],
    ),
    (
        "venv mask empty",
        "venv",
        lambda v: v.reset(options={"reset_mask": np.zeros(N, bool)}),
        OutOfRangeError,
        ["reset_mask", "True"],
    ),
    ("venv seed float", "venv", lambda v: v.reset(seed=2.0), DTypeError, ["seed"]),
    ("venv seed negative", "venv", lambda v: v.reset(seed=-5), OutOfRangeError, ["seed"]),
    ("venv seed overflow", "venv", lambda v: v.reset(seed=2**64 - 2), OutOfRangeError, ["seed"]),
    ("venv seed list short", "venv", lambda v: v.reset(seed=[1, 2]), ShapeError, ["seed", f"{N}"]),
    ("venv seed list str", "venv", lambda v: v.reset(seed=[1, 2, "3", 4]), DTypeError, ["seed"]),
    ("venv make num_envs 0", "none", lambda _: mk_venv(0), OutOfRangeError, ["num_envs"]),
    ("venv make num_envs float", "none", lambda _: mk_venv(2.0), DTypeError, ["num_envs", "float"]),
    (
        "venv make autoreset",
        "none",
        lambda _: mk_venv(autoreset_mode="sometimes"),
        OutOfRangeError,
        ["autoreset_mode"],
    ),
    ("venv make unknown key", "none", lambda _: mk_venv(gain=3), UnknownNameError, ['"gain"']),
    # --- stable-baselines3 VecEnv ---
    (
        "sb3 actions shape",
        "sb3",
        lambda v: v.step(np.zeros((N, 3))),
        ShapeError,
        ["actions", f"({N}, 3)"],
    ),
    (
        "sb3 actions NaN",
        "sb3",
        lambda v: v.step(spoiled((N, 2), np.nan, base=0.0)),
        NonFiniteError,
        ["action"],
    ),
    ("sb3 actions str", "sb3", lambda v: v.step(np.full((N, 2), "x")), DTypeError, ["actions"]),
    (
        "sb3 make num_envs 0",
        "none",
        lambda _: GimbalSB3VecEnv(num_envs=0),
        OutOfRangeError,
        ["num_envs"],
    ),
    (
        "sb3 make unknown key",
        "none",
        lambda _: GimbalSB3VecEnv(num_envs=2, perturbashun=0.1),
        UnknownNameError,
        ["perturbashun"],
    ),
    (
        "sb3 make u_max 0",
        "none",
        lambda _: GimbalSB3VecEnv(num_envs=2, u_max=0.0),
        ScenarioError,
        ["u_max"],
    ),
    # --- policies ---
    ("ppc k1 negative", "none", lambda _: PPC(k1=-1.0), OutOfRangeError, ["k1"]),
    ("ppc k1 NaN", "none", lambda _: PPC(k1=math.nan), OutOfRangeError, ["k1"]),
    ("ppc k1 str", "none", lambda _: PPC(k1="big"), DTypeError, ["k1", "str"]),
    ("ppc delta 0", "none", lambda _: PPC(delta2=0.0), OutOfRangeError, ["delta2"]),
    ("ppc u_max 0", "none", lambda _: PPC(u_max=0.0), OutOfRangeError, ["u_max"]),
    ("ppc unknown", "none", lambda _: PPC(gain=1.0), UnknownNameError, ['"gain"', "k1"]),
    ("pid kp negative", "none", lambda _: PID(kp=-1.0), OutOfRangeError, ["kp"]),
    ("pid dt 0", "none", lambda _: PID(dt=0.0), OutOfRangeError, ["dt"]),
    ("pid dt str", "none", lambda _: PID(dt="1ms"), DTypeError, ["dt"]),
    ("ppc obs 1-D short", "ppc", lambda p: p(np.zeros(14)), ShapeError, ["obs", "15"]),
    ("ppc obs 3-D", "ppc", lambda p: p(np.zeros((N, 15, 1))), ShapeError, ["obs"]),
    ("ppc obs str", "ppc", lambda p: p(np.full((N, 15), "a")), DTypeError, ["obs"]),
    (
        "ppc obs NaN",
        "ppc",
        lambda p: p(spoiled((N, 15), np.nan, (1, 0), 0.1, np.float32)),
        NonFiniteError,
        ["NaN"],
    ),
    ("ppc set_params negative", "ppc", lambda p: p.set_params(k2=-3.0), OutOfRangeError, ["k2"]),
    ("pid obs rows", "pid", lambda p: p(OBS[:3]), ShapeError, ["obs", f"built for {N}"]),
    (
        "pid obs NaN",
        "pid",
        lambda p: p(spoiled((N, 15), np.nan, (2, 7), 0.25, np.float32)),
        NonFiniteError,
        ["NaN"],
    ),
    (
        "pid obs inf",
        "pid",
        lambda p: p(spoiled((N, 15), np.inf, (0, 0), 0.25, np.float32)),
        NonFiniteError,
        ["inf"],
    ),
    (
        "pid mask long",
        "pid",
        lambda p: p(OBS, reset_mask=np.ones(N + 1, bool)),
        ShapeError,
        ["mask"],
    ),
    (
        "pid mask int",
        "pid",
        lambda p: p(OBS, reset_mask=np.ones(N, int)),
        DTypeError,
        ["mask", "bool"],
    ),
    ("pid set_params str", "pid", lambda p: p.set_params(kp="x"), DTypeError, ["kp"]),
    ("rollout scenario", "none", lambda _: rollout(PPC(), "nope"), UnknownNameError, ["nope"]),
    (
        "rollout num_envs 0",
        "none",
        lambda _: rollout(PPC(), num_envs=0),
        OutOfRangeError,
        ["num_envs"],
    ),
    (
        "rollout num_envs float",
        "none",
        lambda _: rollout(PPC(), num_envs=2.0),
        DTypeError,
        ["num_envs"],
    ),
    ("rollout seed negative", "none", lambda _: rollout(PPC(), seed=-1), OutOfRangeError, ["seed"]),
    (
        "rollout seeds float",
        "none",
        lambda _: rollout(PID(), num_envs=2, seeds=[0.5, 1]),
        DTypeError,
        ["seeds"],
    ),
    (
        "rollout field",
        "none",
        lambda _: rollout(PID(), fields=["speed"]),
        UnknownNameError,
        ['"speed"'],
    ),
    (
        "rollout params length",
        "none",
        lambda _: rollout(PPC(), num_envs=3, params={"k1": np.ones(2)}),
        ShapeError,
        ["k1", "(3,)"],
    ),
    (
        "rollout params str",
        "none",
        lambda _: rollout(PPC(), num_envs=2, params={"k1": ["a", "b"]}),
        DTypeError,
        ["k1"],
    ),
    (
        "rollout policy",
        "none",
        lambda _: gimbal_gym._core.rollout("", None, "PPC", 1),
        DTypeError,
        ["policy"],
    ),
    ("rollout overrides", "none", lambda _: rollout(PPC(), u_max=-1.0), ScenarioError, ["u_max"]),
    # --- metrics ---
    ("metrics dt 0", "none", metric(gm.run_metrics, dt=0.0), OutOfRangeError, ["dt"]),
    ("metrics dt str", "none", metric(gm.run_metrics, dt="1e-3"), DTypeError, ["dt"]),
    (
        "metrics NaN rate",
        "none",
        metric(gm.run_metrics, rate=spoiled(200, np.nan, 3)),
        NonFiniteError,
        ["rate"],
    ),
    (
        "metrics inf voltage",
        "none",
        metric(gm.run_metrics, voltage=spoiled(200, np.inf, 9)),
        NonFiniteError,
        ["voltage"],
    ),
    (
        "metrics shapes",
        "none",
        metric(gm.run_metrics, rate=np.ones(199)),
        ShapeError,
        ["rate", "(200,)"],
    ),
    (
        "metrics empty",
        "none",
        metric(gm.run_metrics, reference=np.ones(0), rate=np.ones(0), voltage=np.ones(0)),
        ShapeError,
        ["reference"],
    ),
    (
        "metrics str",
        "none",
        metric(gm.run_metrics, voltage=np.full(200, "v")),
        DTypeError,
        ["voltage"],
    ),
    (
        "metrics amplitude 0",
        "none",
        metric(gm.run_metrics, amplitude=0.0),
        OutOfRangeError,
        ["amplitude"],
    ),
    ("metrics envelope", "none", metric(gm.run_metrics, delta1=-1.0), OutOfRangeError, ["delta1"]),
    ("metrics step bool", "none", metric(gm.run_metrics, step="yes"), DTypeError, ["step", "bool"]),
    (
        "metrics periods float",
        "none",
        metric(gm.run_metrics, isolation_periods=1.5),
        DTypeError,
        ["isolation_periods"],
    ),
    (
        "metrics carrier shape",
        "none",
        metric(gm.run_metrics, carrier_rate=np.ones(5), disturbance_omega=3.0),
        ShapeError,
        ["carrier_rate"],
    ),
]


@pytest.mark.parametrize(
    ("kind", "call", "error", "fragments"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_bad_input_raises_a_documented_error_and_changes_nothing(kind, call, error, fragments):
    k = KINDS[kind]
    obj, twin = k.make(), k.make()
    before = k.snapshot(obj)
    with pytest.raises(error) as info:
        call(obj)
    e = info.value
    assert isinstance(e, GimbalError) and not isinstance(e, PanicError), repr(e)
    assert isinstance(e, ValueError | TypeError | RuntimeError)
    message = str(e)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert k.snapshot(obj) == before
    # No hidden change either: it evolves exactly like its twin.
    for _ in range(5):
        assert k.advance(obj) == k.advance(twin)
    assert k.snapshot(obj) == k.snapshot(twin)


def test_every_error_class_is_documented_with_its_builtin_base():
    expected = {
        "ShapeError": ValueError,
        "NonFiniteError": ValueError,
        "OutOfRangeError": ValueError,
        "UnknownNameError": ValueError,
        "ScenarioError": ValueError,
        "DTypeError": TypeError,
        "ThreadPoolError": RuntimeError,
        "PanicError": RuntimeError,
        "ResetNeededError": RuntimeError,
        "ClosedEnvironmentError": RuntimeError,
        "ConcurrentUseError": RuntimeError,
    }
    subclasses = {
        name
        for name in dir(gimbal_gym._core)
        if isinstance(getattr(gimbal_gym._core, name), type)
        and issubclass(getattr(gimbal_gym._core, name), GimbalError)
        and name != "GimbalError"
    }
    assert subclasses == set(expected)
    for name, builtin in expected.items():
        cls = getattr(gimbal_gym, name)
        assert issubclass(cls, GimbalError) and issubclass(cls, builtin), name
        assert cls.__doc__, name


# --- clips: out-of-range actions are clipped, not errors ----------------------------------


def test_out_of_range_actions_are_clipped_exactly_like_the_bounds():
    def run(action):
        venv = mk_venv(scenario="paper-step-dr")
        venv.reset(seed=11)
        out = []
        for _ in range(20):
            obs, reward, *_ = venv.step(action)
            out.append((bits(obs), bits(reward)))
        return out

    big = np.tile([7.0, -1e30], (N, 1))
    assert run(big) == run(np.tile([1.0, -1.0], (N, 1)))
    assert run(big) != run(np.tile([0.5, -1.0], (N, 1)))


# --- non-contiguous, read-only and aliased inputs work ------------------------------------


@pytest.mark.parametrize("layout", ["c", "fortran", "strided", "read-only", "negative"])
def test_any_layout_of_a_valid_array_gives_the_same_steps(layout):
    rng = np.random.default_rng(4)
    volts = [rng.uniform(-4, 4, (N, 2)) for _ in range(10)]

    def arrange(v):
        if layout == "fortran":
            return np.asfortranarray(v)
        if layout == "strided":
            wide = np.zeros((N, 4))
            wide[:, ::2] = v
            return wide[:, ::2]
        if layout == "read-only":
            return read_only(v)
        if layout == "negative":
            return v[::-1][::-1].copy()[::-1][::-1]
        return v

    def run(arrange):
        sim = Simulator(N, num_threads=1)
        venv = mk_venv(scenario="paper-step-dr")
        venv.reset(seed=2)
        out = []
        for v in volts:
            sim.step(arrange(v))
            obs, *_ = venv.step(arrange(v / 4).astype(np.float32))
            out.append((bits(sim.rate), bits(sim.torque), bits(obs)))
        return out

    assert run(arrange) == run(lambda v: v)


def test_reversed_and_read_only_masks_seeds_and_observations_work():
    sim = make_sim()
    mask = read_only(np.array([True, False, True, False]))
    sim.reset(mask[::-1][::-1])
    assert (sim.time[[0, 2]] == 0).all() and (sim.time[[1, 3]] > 0).all()
    ppc = PPC()
    obs = read_only(OBS)
    assert bits(ppc(obs)) == bits(ppc(np.asfortranarray(OBS)))
    sim.perturb(0.5, 1, episode=read_only(np.arange(N)), mask=read_only(np.ones(N, bool)))


# --- step before reset, after the episode, after close -------------------------------------


def test_lifecycle_errors():
    env = mk_env()
    with pytest.raises(ResetNeededError, match="reset"):
        env.step(np.zeros(2))
    short = mk_env(episode_seconds=0.003)
    short.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = short.step(np.zeros(2))
    assert truncated
    with pytest.raises(ResetNeededError):
        short.step(np.zeros(2))
    short.reset()
    short.step(np.zeros(2))

    venv = mk_venv()
    with pytest.raises(ResetNeededError):
        venv.step(np.zeros((N, 2)))
    sb3 = GimbalSB3VecEnv(num_envs=N)
    with pytest.raises(ResetNeededError):
        sb3.step(np.zeros((N, 2)))

    for obj, calls in [
        (mk_env(), [lambda e: e.reset(), lambda e: e.step(np.zeros(2)), lambda e: e.unwrapped.sim]),
        (mk_venv(), [lambda v: v.reset(), lambda v: v.step(np.zeros((N, 2)))]),
        (sb3, [lambda v: v.reset(), lambda v: v.step(np.zeros((N, 2))), lambda v: v.sim]),
    ]:
        obj.close()
        obj.close()  # idempotent
        for call in calls:
            with pytest.raises(ClosedEnvironmentError, match="closed"):
                call(obj)


def test_a_batch_steps_only_once_every_instance_was_reset():
    from gimbal_gym.envs import load_scenario

    batch = gimbal_gym._core.EnvBatch(load_scenario("paper-step"), None, num_envs=5)
    actions = np.zeros((5, 2))
    with pytest.raises(ResetNeededError, match="instance 0 has never been reset"):
        batch.step(actions)
    batch.reset(mask=np.array([True, True, False, True, False]))
    with pytest.raises(ResetNeededError, match="instance 2 has never been reset"):
        batch.step_copy(actions)
    batch.reset(mask=np.array([False, False, True, False, False]))
    with pytest.raises(ResetNeededError, match="instance 4 has never been reset"):
        batch.step(actions)
    # Reset again, the started ones stay started.
    batch.reset(mask=np.array([True, False, False, False, True]))
    batch.step(actions)
    assert batch.sim.time.min() > 0


# --- scenario files -------------------------------------------------------------------------

PAPER_STEP = (gimbal_gym.envs.SCENARIO_DIRS[0] / "paper-step.toml").read_text()


def edited(**changes: str) -> str:
    lines = [line for line in PAPER_STEP.splitlines() if line.split("=")[0].strip() not in changes]
    return "\n".join(lines + [f"{k} = {v}" for k, v in changes.items()]) + "\n"


SCENARIO_FILES = [
    ("not TOML", "reference = step\n[[[", ScenarioError, ["TOML"]),
    ("binary", "\x00\x01\x02", ScenarioError, ["TOML"]),
    ("unknown key", edited(refrence_amplitude="1.0"), ScenarioError, ["refrence_amplitude"]),
    ("unknown table key", PAPER_STEP + "[pitch]\nJ = 1.0\n", ScenarioError, ['"J"', "J_L"]),
    ("negative inertia", PAPER_STEP + "[pitch]\nJ_L = -0.0012\n", ScenarioError, ["J_L", "> 0"]),
    ("zero inductance", PAPER_STEP + "[yaw]\nL_a = 0.0\n", ScenarioError, ["yaw", "L_a"]),
    ("perturbation 1", edited(perturbation="1.0"), ScenarioError, ["perturbation", "[0, 1)"]),
    ("perturbation 3", edited(perturbation="3.0"), ScenarioError, ["perturbation"]),
    ("perturbation negative", edited(perturbation="-0.1"), ScenarioError, ["perturbation"]),
    ("u_max 0", edited(u_max="0.0"), ScenarioError, ["u_max", "> 0"]),
    ("u_max negative", edited(u_max="-10.0"), ScenarioError, ["u_max"]),
    ("u_max nan", edited(u_max="nan"), ScenarioError, ["u_max"]),
    ("episode 0", edited(episode_seconds="0.0"), ScenarioError, ["episode_seconds"]),
    ("episode negative", edited(episode_seconds="-5.0"), ScenarioError, ["episode_seconds"]),
    ("episode inf", edited(episode_seconds="inf"), ScenarioError, ["episode_seconds"]),
    ("wrong type", edited(u_max='"ten"'), ScenarioError, ["u_max"]),
    ("reference kind", edited(reference='"ramp"'), ScenarioError, ["ramp"]),
    (
        "range reversed",
        edited(disturbance_phase="{ min = 1.0, max = -1.0 }"),
        ScenarioError,
        ["disturbance_phase"],
    ),
]

ENTRY_POINTS = {
    "GimbalEnv": lambda path: gym.make(ENV_ID, scenario=path),
    "GimbalVectorEnv": lambda path: mk_venv(scenario=path),
    "GimbalSB3VecEnv": lambda path: GimbalSB3VecEnv(path, num_envs=2),
    "rollout": lambda path: rollout(PID(), path, num_envs=2),
}


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
@pytest.mark.parametrize(
    ("text", "error", "fragments"),
    [c[1:] for c in SCENARIO_FILES],
    ids=[c[0] for c in SCENARIO_FILES],
)
def test_bad_scenario_files_raise_naming_the_problem(tmp_path, entry, text, error, fragments):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    with pytest.raises(error) as info:
        ENTRY_POINTS[entry](str(path))
    assert isinstance(info.value, GimbalError)
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


def test_the_unedited_scenario_file_works(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(edited(perturbation="0.5"))
    for make in ENTRY_POINTS.values():
        make(str(path))


# --- panics never cross into Python ----------------------------------------------------------


def test_a_panic_in_the_core_becomes_panic_error_and_the_interpreter_survives():
    for message in ["boom", "ünïcode", ""]:
        with pytest.raises(PanicError, match="internal error") as info:
            gimbal_gym._core._panic_for_tests(message)
        assert message in str(info.value)
        assert isinstance(info.value, GimbalError) and isinstance(info.value, RuntimeError)
    sim = Simulator(2, num_threads=2)
    sim.step(np.ones((2, 2)))
    assert np.isfinite(sim.rate).all()


@pytest.mark.parametrize("value", ["fast", "-1", "20000001"])
def test_a_bad_spin_setting_is_an_error_at_construction(value: str) -> None:
    # The variable is read once per process, so each value runs in a fresh one.
    code = (
        "import gimbal_gym\n"
        "try:\n"
        "    gimbal_gym.Simulator(4, num_threads=1)\n"
        "except gimbal_gym.OutOfRangeError as e:\n"
        "    print('OutOfRangeError', e)\n"
    )
    env = {**os.environ, "GIMBAL_GYM_SPIN_POLLS": value}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("OutOfRangeError GIMBAL_GYM_SPIN_POLLS"), out.stdout
    assert repr(value).replace("'", '"') in out.stdout
