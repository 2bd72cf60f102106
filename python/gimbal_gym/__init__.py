"""gimbal-gym: a batched Rust simulator of the two-axis optronic stabilized platform of
"Prescribed Performance Control for Two-axis Optronic Stabilized Platform".

The simulator is :class:`Simulator`; every error it raises derives from
:class:`GimbalError`.
"""

from gimbal_gym._core import (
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
