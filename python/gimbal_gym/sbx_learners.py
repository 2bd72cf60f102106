"""SBX's JAX learners by ``--algo`` name: ``sbx-rl`` (PyPI, by the stable-baselines3
authors) implements SB3's algorithms behind SB3's API (``learn``, ``save``, ``load``,
``predict``, callbacks, the VecEnv) with flax networks and jitted updates, so they train on
:class:`gimbal_gym.sb3.GimbalSB3VecEnv` and are saved, loaded and evaluated exactly as the
torch learners are. They are the ``[sbx]`` extra.

Importing this module imports neither jax nor sbx; :func:`sbx_class` does. It first asks
XLA for one intra-op CPU thread (``XLA_FLAGS``, only when that variable is unset and jax is
not yet imported), as the torch learners run on one torch thread. jax still dispatches
asynchronously (a jitted call returns before its result is computed, on XLA's own thread),
so its work can overlap the Python thread's: a process's CPU time counts both.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from typing import Any

__all__ = [
    "SBX_ALGOS",
    "SBX_EXTRA",
    "SBX_MODULES",
    "missing_modules",
    "sbx_class",
    "torch_twin",
    "versions",
]

#: ``--algo`` names and the SBX class each trains: the JAX version of the torch
#: algorithm named without the ``sbx-`` prefix (:func:`torch_twin`).
SBX_ALGOS = {
    "sbx-ppo": "PPO",
    "sbx-sac": "SAC",
    "sbx-td3": "TD3",
    "sbx-tqc": "TQC",
    "sbx-crossq": "CrossQ",
}
#: The pyproject extra that installs them, and the modules they import beyond the
#: ``[sb3]`` extra's.
SBX_EXTRA = "sbx"
SBX_MODULES = ("sbx", "jax")
#: XLA's options for one intra-op CPU thread (Eigen's thread pool off).
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def torch_twin(algo: str) -> str:
    """The torch algorithm of the same name (``sbx-ppo`` -> ``ppo``)."""
    return algo.removeprefix("sbx-")


def missing_modules() -> list[str]:
    """The modules of :data:`SBX_MODULES` that are not installed."""
    return [m for m in SBX_MODULES if importlib.util.find_spec(m) is None]


def sbx_class(algo: str) -> Any:
    """The SBX class of ``--algo algo`` (a key of :data:`SBX_ALGOS`), imported with XLA on
    one intra-op thread (see the module docs).

    Raises:
        ImportError: sbx or jax is not installed (the callers name the extra).
    """
    if "jax" not in sys.modules and "XLA_FLAGS" not in os.environ:
        os.environ["XLA_FLAGS"] = XLA_ONE_THREAD
    import sbx

    return getattr(sbx, SBX_ALGOS[algo])


def versions() -> dict[str, str]:
    """The versions of sbx and jax (a train.json's provenance)."""
    import jax
    import sbx

    return {"sbx": str(sbx.__version__), "jax": str(jax.__version__)}
