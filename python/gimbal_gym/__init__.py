"""gimbal-gym: a batched Rust simulator of the two-axis optronic stabilized platform of
"Prescribed Performance Control for Two-axis Optronic Stabilized Platform".

The simulator is :class:`Simulator`; every error it raises derives from
:class:`GimbalError`.
"""

from gimbal_gym._core import (
    ConcurrentUseError,
    DTypeError,
    GimbalError,
    NonFiniteError,
    OutOfRangeError,
    PanicError,
    ScenarioError,
    ShapeError,
    Simulator,
    ThreadPoolError,
    UnknownNameError,
    __version__,
)

__all__ = [
    "ConcurrentUseError",
    "DTypeError",
    "GimbalError",
    "NonFiniteError",
    "OutOfRangeError",
    "PanicError",
    "ScenarioError",
    "ShapeError",
    "Simulator",
    "ThreadPoolError",
    "UnknownNameError",
    "__version__",
]

# Gymnasium environments: `gym.make("gimbal_gym/Gimbal-v0", scenario=...)` after import.
# (gimbal_gym.sb3 is not imported here: it imports stable_baselines3 and torch.)
from gimbal_gym._core import (
    ClosedEnvironmentError,
    EnvBatch,
    ResetNeededError,
    SimulatorView,
)
from gimbal_gym.envs import ENV_ID, GimbalEnv, GimbalVectorEnv, register_envs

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
