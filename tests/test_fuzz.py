"""Hypothesis state machines over the Python API: random sequences of
resets (seeds of every kind, masks), steps (valid, clipped, NaN, wrong shapes and dtypes)
and options on the vector env, the SB3 VecEnv and the PID policy.

Properties: a call either works or raises a documented GimbalError (never another
exception, never PanicError); a refused call is a no-op, checked against a shadow copy
that only ever sees the calls that worked and must stay bitwise identical; outputs are
finite and in their documented ranges.

Bounded for `make test` (a few seconds). Long run:
``GIMBAL_FUZZ=long .venv/bin/python -m pytest tests/test_fuzz.py`` (profile
"gimbal-fuzz-long": 2000 sequences of up to 100 calls each).
"""

import os

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from conftest import bits
from gimbal_gym import ENV_ID, GimbalError, PanicError
from gimbal_gym.policies import PID
from gimbal_gym.sb3 import GimbalSB3VecEnv

settings.register_profile(
    "gimbal-fuzz-long",
    max_examples=2000,
    stateful_step_count=100,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
SETTINGS = (
    settings.get_profile("gimbal-fuzz-long")
    if os.environ.get("GIMBAL_FUZZ") == "long"
    else settings(
        max_examples=20,
        stateful_step_count=20,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
)

N = 3
SCENARIO = {"scenario": "paper-step-dr", "episode_seconds": 0.01, "gyro_noise": 0.01}

finite = st.floats(-3.0, 3.0, allow_nan=False)
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30])
seeds = st.one_of(
    st.none(),
    st.integers(0, 2**64 - N),
    st.integers(-5, -1),
    st.integers(2**64 - 2, 2**66),
    st.lists(st.one_of(st.none(), st.integers(0, 2**63)), min_size=N, max_size=N),
    st.lists(st.integers(0, 9), min_size=0, max_size=N + 2),
    st.sampled_from([1.5, "7", True, (1, 2, 3)]),
)
masks = st.one_of(
    st.none(),
    st.lists(st.booleans(), min_size=N, max_size=N).map(np.array),
    st.lists(st.booleans(), min_size=0, max_size=N + 2).map(np.array),
    st.just(np.ones(N, dtype=int)),
)


@st.composite
def actions(draw, n=N):
    kind = draw(st.sampled_from(["ok", "ok", "ok", "special", "shape", "dtype", "layout"]))
    a = np.array(draw(st.lists(finite, min_size=2 * n, max_size=2 * n))).reshape(n, 2)
    if kind == "special":
        a[draw(st.integers(0, n - 1)), draw(st.integers(0, 1))] = draw(special)
    elif kind == "shape":
        return np.zeros(draw(st.sampled_from([(n,), (n, 3), (n + 1, 2), (2, n), ()])))
    elif kind == "dtype":
        return draw(st.sampled_from([a.astype(np.float32), a.astype(complex), a.astype(str)]))
    elif kind == "layout":
        wide = np.zeros((n, 4))
        wide[:, ::2] = a
        a = wide[:, ::2]
        a.flags.writeable = False
    return a


def expect_documented(error):
    assert isinstance(error, GimbalError) and not isinstance(error, PanicError), repr(error)


class VectorEnvMachine(RuleBasedStateMachine):
    """The vector env under test and its shadow, which only sees the calls that worked."""

    MODE = AutoresetMode.NEXT_STEP

    def __init__(self):
        super().__init__()

        def make():
            env = gym.make_vec(
                ENV_ID,
                num_envs=N,
                vectorization_mode="vector_entry_point",
                autoreset_mode=self.MODE,
                **SCENARIO,
            )
            env.reset(seed=0)  # (unseeded envs draw random seeds, as in Gymnasium)
            return env

        self.env, self.shadow = make(), make()

    def call(self, name, *args, **kwargs):
        try:
            out = getattr(self.env, name)(*args, **kwargs)
        except Exception as error:
            expect_documented(error)
            return None
        shadow = getattr(self.shadow, name)(*args, **kwargs)
        assert bits(*out[:-1]) == bits(*shadow[:-1])
        return out

    @rule(seed=seeds, mask=masks)
    def reset(self, seed, mask):
        options = None if mask is None else {"reset_mask": mask}
        self.call("reset", seed=seed, options=options)

    @rule(a=actions())
    def step(self, a):
        out = self.call("step", a)
        if out is not None:
            obs, reward, _, _, info = out
            assert obs.shape == (N, 15) and obs.dtype == np.float32
            assert np.isfinite(reward).all() and (reward <= 1.0).all() and (reward >= -1).all()
            assert set(np.unique(info.get("cost", np.zeros(N)))) <= {0.0, 1.0, 2.0}

    @invariant()
    def same_as_shadow(self):
        a, b = self.env.unwrapped.sim, self.shadow.unwrapped.sim
        assert bits(a.rate, a.torque, a.time) == bits(b.rate, b.torque, b.time)
        assert np.isfinite(a.rate).all() and np.isfinite(a.torque).all()


class SameStepVectorEnvMachine(VectorEnvMachine):
    MODE = AutoresetMode.SAME_STEP


class SB3Machine(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.env = GimbalSB3VecEnv(num_envs=N, seed=1, **SCENARIO)
        self.shadow = GimbalSB3VecEnv(num_envs=N, seed=1, **SCENARIO)
        self.started = False

    @rule()
    def reset(self):
        assert bits(self.env.reset()) == bits(self.shadow.reset())
        self.started = True

    # (seed(None) draws a random seed in SB3, so it has no shadow to compare with.)
    @rule(seed=st.one_of(st.integers(0, 2**32), st.integers(-3, -1), st.just(2**64)))
    def seed(self, seed):
        self.env.seed(seed)
        try:
            obs = self.env.reset()
        except Exception as error:
            expect_documented(error)
            # The refused seeds stay pending until seed() is called again.
            self.env.seed(0)
            seed, obs = 0, self.env.reset()
        self.shadow.seed(seed)
        assert bits(obs) == bits(self.shadow.reset())
        self.started = True

    @precondition(lambda self: self.started)
    @rule(a=actions())
    def step(self, a):
        try:
            obs, reward, done, infos = self.env.step(a)
        except Exception as error:
            expect_documented(error)
            return
        obs2, reward2, done2, infos2 = self.shadow.step(a)
        assert bits(obs, reward, done) == bits(obs2, reward2, done2)
        for i in np.flatnonzero(done):
            assert bits(infos[i]["terminal_observation"]) == bits(infos2[i]["terminal_observation"])
        assert reward.dtype == np.float32 and np.isfinite(reward).all()


class PidMachine(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.pid, self.shadow = PID(), PID()

    @rule(
        seed=st.integers(0, 2**32),
        new_episode=st.booleans(),
        spoil=st.one_of(st.none(), special),
        mask=masks,
    )
    def act(self, seed, new_episode, spoil, mask):
        obs = np.random.default_rng(seed).uniform(-3, 3, (N, 15)).astype(np.float32)
        obs[:, 14] = 0.0 if new_episode else 0.5
        if spoil is not None:
            obs[1, 0] = spoil
        try:
            a = self.pid(obs, reset_mask=mask)
        except Exception as error:
            expect_documented(error)
            return
        b = self.shadow(obs, reset_mask=mask)
        assert bits(a) == bits(b)
        assert np.isfinite(a).all() and (np.abs(a) <= 1).all()

    @invariant()
    def same_state(self):
        assert bits(self.pid.core.integral) == bits(self.shadow.core.integral)


TestVectorEnv = VectorEnvMachine.TestCase
TestVectorEnv.settings = SETTINGS
TestVectorEnvSameStep = SameStepVectorEnvMachine.TestCase
TestVectorEnvSameStep.settings = SETTINGS
TestSB3 = SB3Machine.TestCase
TestSB3.settings = SETTINGS
TestPid = PidMachine.TestCase
TestPid.settings = SETTINGS
