"""SBX's JAX learners by ``--algo`` name: ``sbx-rl`` (PyPI, by the stable-baselines3
authors) implements SB3's algorithms behind SB3's API (``learn``, ``save``, ``load``,
``predict``, callbacks, the VecEnv) with flax networks and jitted updates, so they train on
:class:`gimbal_gym.sb3.GimbalSB3VecEnv` and are saved, loaded and evaluated exactly as the
torch learners are. They are the ``[sbx]`` extra.

Importing this module imports neither jax nor sbx; :func:`sbx_class` does. jax runs its
CPU work on its own thread pool, sized by the process's CPU affinity (``XLA_FLAGS``'
``intra_op_parallelism_threads=1`` does not limit it; jax's issue #1539 names the affinity
as the way), and dispatches asynchronously, so
an SBX run may use more than one core where torch's learners use one thread: a process's
CPU time counts every thread; ``taskset -c 0 gimbal-gym train ...`` keeps it to one core.
"""

from __future__ import annotations

import importlib.util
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


def torch_twin(algo: str) -> str:
    """The torch algorithm of the same name (``sbx-ppo`` -> ``ppo``)."""
    return algo.removeprefix("sbx-")


def missing_modules() -> list[str]:
    """The modules of :data:`SBX_MODULES` that are not installed."""
    return [m for m in SBX_MODULES if importlib.util.find_spec(m) is None]


def sbx_class(algo: str) -> Any:
    """The SBX class of ``--algo algo`` (a key of :data:`SBX_ALGOS`).

    Raises:
        ImportError: sbx or jax is not installed (the callers name the extra).
    """
    import sbx

    return getattr(sbx, SBX_ALGOS[algo])


def versions() -> dict[str, str]:
    """The versions of sbx and jax (a train.json's provenance)."""
    import jax
    import sbx

    return {"sbx": str(sbx.__version__), "jax": str(jax.__version__)}
