"""Tests of the autoreset modes of the vector env (NEXT_STEP, SAME_STEP, DISABLED): what the
batch's own lifecycle returns around an episode's end."""

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from conftest import bits
from env_cases import (
    FAST,
    STAGGERED,
    make_vec,
    random_actions,
    step_until_first_end,
)
from gimbal_gym import (
    ResetNeededError,
)
from gimbal_gym.envs import RESET_INFO_KEYS, STEP_INFO_KEYS

# --- autoreset ------------------------------------------------------------------------------


def test_next_step_autoreset():
    venv = make_vec(3, "paper-step-dr", **FAST)
    t = venv.unwrapped.field_names.index("time")
    obs, _ = venv.reset(seed=0)
    actions = np.zeros((3, 2), np.float32)
    k, (obs, reward, term, trunc, info) = step_until_first_end(venv, actions)
    assert k == venv.unwrapped.episode_steps - 1 and trunc.all() and not term.any()
    assert (obs[:, t] == np.float32(0.05)).all()  # the last observation
    assert info["_cost"].all()
    old_scales = info["back_emf"]
    assert (venv.unwrapped.batch.episode == 0).all()
    # The next step resets: its action is ignored, reward 0, first observation.
    results = []
    for a in (actions, np.ones((3, 2), np.float32)):
        twin = make_vec(3, "paper-step-dr", **FAST)
        twin.reset(seed=0)
        step_until_first_end(twin, actions)
        results.append(twin.step(a))
    obs, reward, term, trunc, info = results[0]
    assert bits(obs) == bits(results[1][0])
    assert (obs[:, t] == 0).all() and not reward.any() and not (term | trunc).any()
    for key in set(STEP_INFO_KEYS) - set(RESET_INFO_KEYS):  # a reset's info only
        assert key not in info and f"_{key}" not in info
    assert info["_numerical_fault"].all() and not info["numerical_fault"].any()
    assert info["_back_emf"].all()
    assert bits(info["back_emf"]) != bits(old_scales)
    assert bits(info["back_emf"]) == bits(twin.unwrapped.sim.param_scale("back_emf"))
    assert (twin.unwrapped.batch.episode == 1).all()
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_disabled_autoreset_keeps_ended_instances_until_a_masked_reset():
    venv = make_vec(3, "paper-step-dr", autoreset_mode=AutoresetMode.DISABLED, **FAST)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    t = venv.unwrapped.field_names.index("time")
    venv.reset(seed=0)
    actions = np.zeros((3, 2), np.float32)
    _, (obs, _, _, trunc, info) = step_until_first_end(venv, actions)
    assert trunc.all() and info["_cost"].all() and (obs[:, t] == np.float32(0.05)).all()
    state = bits(venv.unwrapped.sim.rate), bits(venv.unwrapped.sim.time)
    # Stepping while an instance is ended is refused, and nothing advances.
    with pytest.raises(ResetNeededError, match=r"instances \[0, 1, 2\] ended"):
        venv.step(actions)
    assert (bits(venv.unwrapped.sim.rate), bits(venv.unwrapped.sim.time)) == state
    # A reset of some of them still leaves the others ended.
    obs, info = venv.reset(options={"reset_mask": np.array([True, False, True])})
    assert obs[0, t] == 0 and obs[2, t] == 0 and obs[1, t] == np.float32(0.05)
    assert info["_back_emf"].tolist() == [True, False, True]
    with pytest.raises(ResetNeededError, match=r"instances \[1\] ended"):
        venv.step(actions)
    venv.reset(options={"reset_mask": np.array([False, True, False])})
    obs, reward, term, trunc, info = venv.step(np.ones((3, 2), np.float32))
    # Every instance stepped with its action: no ignored step as in NEXT_STEP.
    assert (obs[:, t] == np.float32(0.001)).all() and info["_cost"].all()
    assert not (term | trunc).any() and (reward != 0).all()


def test_same_step_autoreset_final_obs_and_final_info():
    venv = make_vec(4, "paper-sine-dr", autoreset_mode=AutoresetMode.SAME_STEP, **STAGGERED)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    t = venv.unwrapped.field_names.index("time")
    venv.reset(seed=2)
    rng = np.random.default_rng(0)
    previous = None
    seen_final = 0
    for _ in range(150):
        obs, _, term, trunc, info = venv.step(random_actions(rng, 4))
        ended = term | trunc
        if not ended.any():
            assert "final_obs" not in info and "final_info" not in info
            assert info["_cost"].all()
        else:
            seen_final += 1
            assert (info["_final_obs"] == ended).all() and (info["_final_info"] == ended).all()
            final_info = info["final_info"]
            for i in range(4):
                if ended[i]:
                    assert obs[i, t] == 0  # the new episode's first observation
                    last = info["final_obs"][i]
                    assert last.dtype == np.float32 and last.shape == (17,)
                    assert last[t] > 0
                    assert final_info["_cost"][i] and final_info["_back_emf"][i]
                    # final_info holds the ended episode's multipliers ...
                    assert bits(final_info["back_emf"][i]) == bits(previous["back_emf"][i])
                    assert not info["_cost"][i]
                else:
                    assert info["final_obs"][i] is None
                    assert not final_info["_cost"][i]
                    assert bits(info["back_emf"][i]) == bits(previous["back_emf"][i])
            # ... and the top level those of the running episodes.
            assert bits(info["back_emf"]) == bits(venv.unwrapped.sim.param_scale("back_emf"))
        previous = info
    assert seen_final >= 3
