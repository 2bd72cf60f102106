"""Two Python threads on one object: the second call is refused with ConcurrentUseError
(a GimbalError and a RuntimeError) and changes nothing, and the refused object goes on
bit for bit as a twin that saw only the calls that succeeded."""

import threading

import gymnasium as gym
import numpy as np
import pytest

from conftest import bits
from gimbal_gym import ENV_ID, ConcurrentUseError, GimbalError, Simulator
from gimbal_gym.policies import PID
from gimbal_gym.sb3 import GimbalSB3VecEnv

pytestmark = pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")

OBS = np.random.default_rng(1).uniform(-0.5, 0.5, (4, 15)).astype(np.float32)
OBS[:, 14] = 0.25  # time > 0: no episode start


def mk_env(**kw):
    return gym.make(ENV_ID, scenario="paper-step", **kw)


def mk_venv(num_envs, **kw):
    return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kw)


# --- two Python threads on one object -------------------------------------------------------

BIG = 100_000


def hammer(target, attempts=400):
    """Runs ``target`` in two threads at once; returns (successes, errors) per thread."""
    results = [[0, []], [0, []]]
    start = threading.Barrier(2)

    def worker(slot):
        start.wait()
        for _ in range(attempts):
            try:
                target()
                results[slot][0] += 1
            except BaseException as e:
                results[slot][1].append(e)
            if results[1 - slot][1] and results[slot][1]:
                break

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
        assert not t.is_alive(), "hang"
    return results


def check_refusals(results):
    errors = [e for _, errs in results for e in errs]
    assert errors, "the two threads never overlapped"
    for e in errors:
        assert isinstance(e, ConcurrentUseError), repr(e)
        assert isinstance(e, GimbalError) and isinstance(e, RuntimeError)
        assert "another thread" in str(e)
    return sum(ok for ok, _ in results)


def test_two_threads_stepping_one_simulator():
    sim = Simulator(BIG, num_threads=1)
    v = np.full((BIG, 2), 2.0)
    ok = check_refusals(hammer(lambda: sim.step(v), attempts=60))
    # Every successful step advanced every instance exactly once; refused ones nothing.
    assert np.all(sim.time == sim.time[0])
    twin = Simulator(BIG, num_threads=1)
    for _ in range(ok):
        twin.step(v)
    assert bits(sim.time) == bits(twin.time)
    assert bits(sim.rate) == bits(twin.rate) and bits(sim.torque) == bits(twin.torque)


def test_two_threads_on_the_vector_envs_and_the_policies():
    venv = mk_venv(num_envs=BIG, scenario="paper-step", num_threads=1, episode_seconds=60.0)
    venv.reset(seed=0)
    a = np.zeros((BIG, 2), np.float32)
    ok = check_refusals(hammer(lambda: venv.step(a), attempts=40))
    assert np.allclose(venv.unwrapped.sim.time, ok * 1e-3)

    sb3 = GimbalSB3VecEnv(num_envs=BIG, num_threads=1, episode_seconds=60.0)
    sb3.reset()
    ok = check_refusals(hammer(lambda: sb3.step(a), attempts=40))
    assert np.allclose(sb3.sim.time, ok * 1e-3)

    pid = PID()
    obs = np.tile(OBS[:1], (BIG, 1))
    check_refusals(hammer(lambda: pid(obs), attempts=60))
    pid(obs)  # still usable

    # An episode longer than the two threads' 6000 attempts, so that none ends it.
    env = mk_env(episode_seconds=60.0)
    env.reset(seed=0)
    # The single env is tiny: its guard, not the Rust borrow, must refuse the overlap.
    results = hammer(lambda: env.step(np.zeros(2)), attempts=3000)
    for e in [e for _, errs in results for e in errs]:
        assert isinstance(e, ConcurrentUseError), repr(e)
    assert env.unwrapped.sim.time[0] == pytest.approx(sum(ok for ok, _ in results) * 1e-3)


def test_the_same_thread_may_nest_guarded_calls():
    sb3 = GimbalSB3VecEnv(num_envs=2)
    sb3.reset()
    sb3.step(np.zeros((2, 2)))  # step -> step_async + step_wait, all guarded
