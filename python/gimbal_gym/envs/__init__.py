"""Gymnasium environments over the Rust task batch (`gimbal_gym._core.EnvBatch`).

``import gimbal_gym`` registers ``"gimbal_gym/Gimbal-v0"``::

    env = gym.make("gimbal_gym/Gimbal-v0", scenario="paper-step", perturbation=0.5)
    venv = gym.make_vec("gimbal_gym/Gimbal-v0", num_envs=4096,
                        vectorization_mode="vector_entry_point", scenario="paper-step")

:class:`GimbalEnv` is a ``gymnasium.Env`` over a one-instance batch; :class:`GimbalVectorEnv`
is a native ``gymnasium.vector.VectorEnv`` whose step is one call into Rust. Instance ``i``
of a vector env seeded ``s`` (or ``[s_0, s_1, ...]``) equals a single env seeded ``s + i``
(or ``s_i``), step for step, bit for bit, in all three autoreset modes.

The package's modules: :mod:`~gimbal_gym.envs.scenarios` (scenario names and files),
:mod:`~gimbal_gym.envs.spaces` (spaces and info keys), :mod:`~gimbal_gym.envs.owner` (the
batch plumbing every environment shares), :mod:`~gimbal_gym.envs.rendering`,
:mod:`~gimbal_gym.envs.single` and :mod:`~gimbal_gym.envs.vector`; every name is
re-exported here.

docs/environment.md documents the observation, reward, cost, info keys, autoreset and copy
semantics.
"""

from __future__ import annotations

import gymnasium as gym

from gimbal_gym.envs.rendering import RENDER_MODES, RenderModes
from gimbal_gym.envs.scenarios import SCENARIO_DIRS, load_scenario, new_env_batch, scenario_names
from gimbal_gym.envs.single import GimbalEnv
from gimbal_gym.envs.spaces import (
    RESET_INFO_KEYS,
    SCALE_NAMES,
    STEP_INFO_KEYS,
    action_space,
    observation_space,
)
from gimbal_gym.envs.vector import GimbalVectorEnv

__all__ = [
    "ENV_ID",
    "RENDER_MODES",
    "RESET_INFO_KEYS",
    "SCALE_NAMES",
    "SCENARIO_DIRS",
    "STEP_INFO_KEYS",
    "GimbalEnv",
    "GimbalVectorEnv",
    "RenderModes",
    "action_space",
    "load_scenario",
    "new_env_batch",
    "observation_space",
    "register_envs",
    "scenario_names",
]

ENV_ID = "gimbal_gym/Gimbal-v0"
"""The Gymnasium id of the environment."""


def register_envs() -> None:
    """Registers ``gimbal_gym/Gimbal-v0`` with Gymnasium (done by ``import gimbal_gym``)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="gimbal_gym.envs:GimbalEnv",
            vector_entry_point="gimbal_gym.envs:GimbalVectorEnv",
            # The batch enforces reset-before-step itself, with ResetNeededError (a
            # GimbalError); gymnasium's OrderEnforcing would raise its own class first.
            order_enforce=False,
        )
