"""Export a controller to dependency-free C99 or ONNX and prove, in the simulator, that the
export behaves like the original (docs/export.md).

    from gimbal_gym.export import controller_of, write_c, compile_c, parity

    ctrl = controller_of("pid", scenario="paper-sine-dr")     # or "adrc", "sb3:agents/..."
    header, source = write_c(ctrl, "out/", precision="f32", delay=0)
    lib = compile_c(source)                                   # cc into a temp dir, ctypes
    policy = lib.policy(num_envs=1000)                        # obs (N, dim) -> actions (N, 2)

:mod:`gimbal_gym.export.controllers` describes what is exported (a classical law with its
tuned gains, or an SB3 MLP with its normalization and residual PID folded in),
:mod:`~gimbal_gym.export.c` writes the C, :mod:`~gimbal_gym.export.compiled` compiles and
loads it, :mod:`~gimbal_gym.export.onnx` writes and runs the ONNX graph of an MLP, and
:mod:`~gimbal_gym.export.parity` runs the open- and closed-loop comparisons.
"""

from __future__ import annotations

from gimbal_gym.errors import ExportError

__all__ = ["DELAYS", "FORMATS", "PRECISIONS", "ExportError"]

#: Output formats of ``gimbal-gym export --format``.
FORMATS = ("c", "onnx")
#: Arithmetic of the exported code (``--precision``): double, float, Q15 and int8 storage.
PRECISIONS = ("f64", "f32", "q15", "int8")
#: Computation delays in control periods (``--delay``).
DELAYS = (0, 1)
