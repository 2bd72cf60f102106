"""What the tests of the Gymnasium environments share: the scenarios they run, the
SyncVectorEnv of single envs that the vector env must equal, and bitwise comparison of
whole step results."""

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import gimbal_gym
from conftest import ROOT, SENSORS, bits
from gimbal_gym import (
    GimbalEnv,
    GimbalVectorEnv,
)

REPO_ENVS = ROOT / "envs"
FAST = {"episode_seconds": 0.05}  # 50 control periods per episode
# Staggered episode ends: a fast-shrinking envelope that random actions breach at random
# times, ending those episodes (terminated), plus the time limit (truncated).
STAGGERED = {
    **FAST,
    "terminate_on_breach": True,
    "kappa1": 150.0,
    "privileged": True,
    "gyro_noise": 0.01,
}
# The relative rate through a sensor with noise and bandwidth.
RELATIVE_SENSOR = {
    "relative_rate": True,
    "relative_rate_noise": 0.01,
    "relative_rate_omega_n": 600.0,
    "relative_rate_zeta": 0.6,
}
CASES = [
    ("paper-step-dr", FAST),
    ("paper-sine-dr", STAGGERED),
    ("paper-step", {**FAST, "reward": "tracking", "disturbance_omega": {"min": 1, "max": 5}}),
    (
        "paper-sine-dr",
        {**STAGGERED, "residual": "pid", "action_mode": "increment", "integral_error": True},
    ),
    (
        "paper-sine-dr",
        {**STAGGERED, "residual": "adrc", "residual_scale": 1.0},
    ),
    ("paper-sine-dr", {**STAGGERED, **SENSORS}),
    ("coupled-sine-dr", {**FAST, **SENSORS, "privileged": True}),
    (
        "paper-sine-dr",
        {**STAGGERED, "residual": "adrc", "adrc_states": True, "history": 3, **RELATIVE_SENSOR},
    ),
    ("paper-sine-dr", {**STAGGERED, **SENSORS, "adrc_states": True, "history": 2}),
    ("coupled-sine-dr", {**FAST, **RELATIVE_SENSOR, "adrc_states": True, "history": 1}),
]


def make_vec(num_envs, scenario="paper-step", **kwargs):
    return gym.make_vec(
        gimbal_gym.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        **kwargs,
    )


def sync_of_singles(num_envs, scenario, overrides, mode):
    """Gymnasium's own SyncVectorEnv over single environments: the reference."""
    return SyncVectorEnv(
        [lambda: GimbalEnv(scenario, **overrides) for _ in range(num_envs)],
        autoreset_mode=mode,
    )


def assert_identical(a, b, path="infos"):
    """Same structure, types, dtypes, shapes and bits (object arrays element by element)."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), (path, sorted(a), sorted(b))
        for key in a:
            assert_identical(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert bits(a) == bits(b), path
    else:
        assert a == b, path


def random_actions(rng, num_envs):
    # Half of them outside [-1, 1]: clipping must agree too.
    return rng.uniform(-2.0, 2.0, (num_envs, 2)).astype(np.float32)


def run_both(num_envs, scenario, overrides, mode, steps, seed, extra_resets=()):
    """Steps the native vector env and SyncVectorEnv of single envs side by side, asserting
    identical results; returns what happened for further checks."""
    native = GimbalVectorEnv(num_envs, scenario, autoreset_mode=mode, num_threads=2, **overrides)
    reference = sync_of_singles(num_envs, scenario, overrides, mode)
    rng = np.random.default_rng(seed)
    ended = 0
    for out_n, out_r in [(native.reset(seed=seed), reference.reset(seed=seed))]:
        assert_identical(out_n[0], out_r[0], "obs")
        assert_identical(out_n[1], out_r[1])
    for k in range(steps):
        if k in extra_resets:
            kwargs = extra_resets[k]
            assert_identical(native.reset(**kwargs), reference.reset(**kwargs), f"reset {k}")
        actions = random_actions(rng, num_envs)
        out_n, out_r = native.step(actions), reference.step(actions.copy())
        for name, a, b in zip(
            ("obs", "reward", "term", "trunc"), out_n[:4], out_r[:4], strict=True
        ):
            assert_identical(a, b, f"step {k} {name}")
        assert_identical(out_n[4], out_r[4], f"step {k} infos")
        done = out_n[2] | out_n[3]
        ended += int(np.sum(done))
        if mode == AutoresetMode.DISABLED and done.any():
            # The user restarts what ended, every other time with fresh seeds.
            kwargs = {"options": {"reset_mask": done}}
            if k % 2:
                kwargs["seed"] = 1000 + k
            assert_identical(native.reset(**kwargs), reference.reset(**kwargs), f"reset {k}")
    return ended


def step_until_first_end(venv, actions):
    for k in range(venv.episode_steps + 1):
        out = venv.step(actions)
        if (out[2] | out[3]).any():
            return k, out
    raise AssertionError("no episode ended")
