"""The bindings convert scenario overrides and seeds the same way everywhere: the
environments (``EnvBatch``) and :func:`gimbal_gym.policies.rollout` accept the same
override values and the same seeds, integers in [0, 2**64)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gimbal_gym import _core
from gimbal_gym.envs import load_scenario
from gimbal_gym.policies import PID, PPC, rollout

OVERRIDES: list[tuple[str, Any]] = [
    ("terminate_on_breach", np.True_),
    ("terminate_on_breach", True),
    ("perturbation", np.float32(0.25)),
    ("perturbation", [0.1, 0.2]),
    ("perturbation", (0.1,)),
    ("episode_seconds", np.int64(1)),
    ("reference_kind", "step"),
    ("perturbation", {"min": 0.1}),
    ("perturbation", object()),
]


def outcome(call: Any) -> str:
    try:
        call()
    except _core.GimbalError as e:
        return type(e).__name__
    return "ok"


@pytest.mark.parametrize(("key", "value"), OVERRIDES)
def test_rollout_and_env_batch_accept_the_same_override_values(key: str, value: Any) -> None:
    text = load_scenario("paper-step")
    env = outcome(lambda: _core.EnvBatch(text, {key: value}))
    overrides = {"episode_seconds": 0.01, key: value}
    run = outcome(lambda: rollout(PID(), "paper-step", fields=["rate"], **overrides))
    assert env == run, (key, value)


def test_numpy_bool_override_is_a_bool_in_rollout() -> None:
    # A 1e-4 rad/s envelope is breached, so terminate_on_breach ends the episode early.
    kwargs: dict[str, Any] = {
        "fields": ["rate"],
        "episode_seconds": 0.5,
        "stop_at_first_end": True,
        "h_inf1": 1e-4,
    }
    numpy_true = rollout(PPC(), terminate_on_breach=np.True_, **kwargs)
    true = rollout(PPC(), terminate_on_breach=True, **kwargs)
    false = rollout(PPC(), terminate_on_breach=False, **kwargs)
    assert numpy_true.steps == true.steps < false.steps
    np.testing.assert_array_equal(numpy_true.rate, true.rate)


def test_rollout_seeds_are_exact_64_bit_integers() -> None:
    base = 2**64 - 4  # far above 2**53, where floats skip integers
    kwargs: dict[str, Any] = {
        "num_envs": 3,
        "fields": ["rate"],
        "episode_seconds": 0.05,
        "perturbation": 0.5,
    }
    by_seed = rollout(PID(), "paper-step", seed=base, **kwargs)
    seeds = np.array([base, base + 1, base + 2], dtype=np.uint64)
    by_seeds = rollout(PID(), "paper-step", seeds=seeds, **kwargs)
    np.testing.assert_array_equal(by_seeds.rate, by_seed.rate)
    # Neighbouring seeds draw different plants: the seeds were not rounded together.
    assert not np.array_equal(by_seeds.rate[:, 0], by_seeds.rate[:, 1])
    as_list = rollout(PID(), "paper-step", seeds=[int(s) for s in seeds], **kwargs)
    np.testing.assert_array_equal(as_list.rate, by_seed.rate)


@pytest.mark.parametrize(
    ("seeds", "error"),
    [
        ([0.5, 1], _core.DTypeError),
        ([1.0, 2.0], _core.DTypeError),
        ([-1, 2], _core.OutOfRangeError),
        ([1, 2, 3], _core.ShapeError),
    ],
)
def test_rollout_and_reset_refuse_the_same_seeds(seeds: list[Any], error: type[Exception]) -> None:
    with pytest.raises(error, match="seeds"):
        rollout(PID(), num_envs=2, seeds=seeds)
    env = _core.EnvBatch(load_scenario("paper-step"), None, num_envs=2)
    with pytest.raises(error, match="seeds"):
        env.reset(seeds=seeds)
