"""An exported C controller compiled with the machine's C compiler into a shared library
in a temporary directory, and run batched from Python through ctypes over numpy arrays.

    lib = compile_c(code)                 # a gimbal_gym.export.c.CCode
    policy = lib.policy(num_envs=1000)    # obs float32 (N, dim) -> actions float64 (N, 2)
    run = python_rollout(policy, "paper-sine-dr", seeds=np.arange(1000))

The compiler is ``$CC`` or ``cc``, called as ``cc -std=c99 -O2 -ffp-contract=off -shared
-fPIC``: strict C99 (which rules out fused multiply-adds, so the double export gives the
bits of the Rust law) plus what a shared library needs.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gimbal_gym._core import ShapeError
from gimbal_gym.export import ExportError
from gimbal_gym.export.c import CCode, write_c

__all__ = ["CompiledController", "CompiledPolicy", "compile_c", "compiler"]

#: Flags for the exported code: strict C99, no fused multiply-add.
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-pedantic")


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc`` on the PATH (ExportError if neither)."""
    cc = os.environ.get("CC") or "cc"
    path = shutil.which(cc)
    if path is None:
        raise ExportError(f"no C compiler: {cc!r} is not on the PATH (set CC)")
    return path


class CompiledController:
    """A compiled export: ``policy(num_envs)`` makes a batched policy with its own state."""

    def __init__(self, code: CCode, library: Path, warnings: str):
        self.code = code
        self.name = code.name
        self.warnings = warnings
        self._lib = ctypes.CDLL(os.fspath(library))
        self.state_size = int(self._fn("state_size", ctypes.c_size_t, [])())
        self.out_dtype = np.float64 if code.precision == "f64" else np.float32
        out_p = ctypes.POINTER(ctypes.c_double if code.precision == "f64" else ctypes.c_float)
        vp = ctypes.c_void_p
        self._init = self._fn("init_batch", None, [vp, ctypes.c_int32])
        self._step = self._fn(
            "step_batch", None, [vp, ctypes.c_int32, ctypes.POINTER(ctypes.c_float), out_p]
        )
        self._values = self._fn("state_values", None, [vp, ctypes.POINTER(ctypes.c_double)])
        self._out_p = out_p
        self.obs_dim = int(code.header.split(f"{code.name.upper()}_OBS_DIM ")[1].split()[0])
        self.state_values_count = int(
            code.header.split(f"{code.name.upper()}_STATE_VALUES ")[1].split()[0]
        )

    def _fn(self, suffix: str, restype: Any, argtypes: list[Any]) -> Any:
        f = getattr(self._lib, f"{self.name}_{suffix}")
        f.restype = restype
        f.argtypes = argtypes
        return f

    def policy(self, num_envs: int) -> CompiledPolicy:
        """A batched policy over ``num_envs`` instances, every state freshly initialized."""
        return CompiledPolicy(self, num_envs)


class CompiledPolicy:
    """``policy(obs)``: float32 observations (N, obs_dim) to normalized actions (N, 2)
    float64, one C call per batch; each instance's state resets where its time is 0."""

    def __init__(self, lib: CompiledController, num_envs: int):
        self.lib = lib
        self.num_envs = int(num_envs)
        self._state = np.zeros(self.num_envs * lib.state_size + 16, dtype=np.uint8)
        self._addr = self._state.ctypes.data
        self._out = np.zeros((self.num_envs, 2), dtype=lib.out_dtype)
        self.reset()

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Initializes the state of every instance, or of those where the bool ``mask``
        ((num_envs,)) is True (what :func:`gimbal_gym.policies.rollout` calls when
        episodes restart)."""
        if mask is None:
            self.lib._init(self._addr, self.num_envs)
            return
        for i in np.flatnonzero(np.asarray(mask, dtype=bool).reshape(-1)[: self.num_envs]):
            self.lib._init(self._addr + int(i) * self.lib.state_size, 1)

    def __call__(self, obs: ArrayLike) -> NDArray[np.float64]:
        x = np.ascontiguousarray(obs, dtype=np.float32)
        if x.shape != (self.num_envs, self.lib.obs_dim):
            raise ShapeError(
                f"obs: the compiled {self.lib.name} policy takes ({self.num_envs}, "
                f"{self.lib.obs_dim}), got {x.shape}"
            )
        self.lib._step(
            self._addr,
            self.num_envs,
            x.ctypes.data_as(ctypes.POINTER(ctypes.c_float)),
            self._out.ctypes.data_as(self.lib._out_p),
        )
        return self._out.astype(np.float64)

    def state_values(self) -> NDArray[np.float64]:
        """Every instance's state fields as doubles, (N, NAME_STATE_VALUES)."""
        k = self.lib.state_values_count
        out = np.zeros((self.num_envs, max(k, 1)))
        for i in range(self.num_envs):
            self.lib._values(
                self._addr + i * self.lib.state_size,
                out[i].ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
            )
        return out[:, :k]


def compile_c(code: CCode, workdir: str | os.PathLike[str] | None = None) -> CompiledController:
    """Writes ``code`` into ``workdir`` (default a new temporary directory), compiles it
    into a shared library and loads it.

    Raises:
        ExportError: no compiler, or the code does not compile (the message has its output).
    """
    cc = compiler()
    d = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="gimbal-export-"))
    _, source = write_c(code, d)
    library = d / f"lib{code.name}.so"
    done = subprocess.run(
        [cc, *CFLAGS, "-shared", "-fPIC", "-o", os.fspath(library), os.fspath(source), "-lm"],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise ExportError(f"{cc} failed on {source}:\n{done.stderr.strip()}")
    return CompiledController(code, library, done.stderr.strip())
