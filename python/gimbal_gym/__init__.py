"""gimbal-gym: a batched Rust simulator of the two-axis optronic stabilized platform of
"Prescribed Performance Control for Two-axis Optronic Stabilized Platform".

The simulator is :class:`Simulator`; every error gimbal-gym raises derives from
:class:`GimbalError` (all of them are in :mod:`gimbal_gym.errors`).
"""

from gimbal_gym._core import Simulator, __version__
from gimbal_gym.errors import (
    AgentError,
    ConcurrentUseError,
    DTypeError,
    ExportError,
    GimbalError,
    NonFiniteError,
    OutOfRangeError,
    PanicError,
    ScenarioError,
    SettingsError,
    ShapeError,
    ThreadPoolError,
    UnknownNameError,
)

__all__ = [
    "AgentError",
    "ConcurrentUseError",
    "DTypeError",
    "ExportError",
    "GimbalError",
    "NonFiniteError",
    "OutOfRangeError",
    "PanicError",
    "ScenarioError",
    "SettingsError",
    "ShapeError",
    "Simulator",
    "ThreadPoolError",
    "UnknownNameError",
    "__version__",
]

# Gymnasium environments: `gym.make("gimbal_gym/Gimbal-v0", scenario=...)` after import.
# (gimbal_gym.sb3 is not imported here: it imports stable_baselines3 and torch.)
from gimbal_gym._core import EnvBatch, SimulatorView
from gimbal_gym.envs import ENV_ID, GimbalEnv, GimbalVectorEnv, register_envs
from gimbal_gym.errors import ClosedEnvironmentError, ResetNeededError

# Reference policies and Rust rollouts: `from gimbal_gym.policies import PPC, PID, ADRC, PIDFF`.
from gimbal_gym.policies import ADRC, PID, PIDFF, PPC, rollout

register_envs()
__all__ += [
    "ENV_ID",
    "ClosedEnvironmentError",
    "EnvBatch",
    "GimbalEnv",
    "GimbalVectorEnv",
    "ResetNeededError",
    "SimulatorView",
]
__all__ += ["ADRC", "PID", "PIDFF", "PPC", "rollout"]
