"""Learned agents as batched policies: stable-baselines3 models loaded from what
``gimbal-gym train`` writes, and closed-loop rollouts of any Python policy that face
exactly the plants and disturbances of :func:`gimbal_gym.policies.rollout`.

    agent = load_agent("agents/ppo-paper-step-dr")   # the train directory, or a model .zip
    agent.check(obs_dim=15)                          # AgentError if the spaces do not match
    run = python_rollout(agent, "paper-step-dr", seeds=np.arange(1000))

An agent is read from bytes (the model zip and, when present, the ``vecnormalize.pkl``
beside it), so it can be shipped to Ray workers and hashed; its SHA-256 identifies it in
evaluation and sweep results. Both files are pickles: loading one runs whatever code it
holds, so load only agents you trust. ``read_agent_files(path, verify=True)`` first
checks the bytes against the SHA-256 that ``train.json`` recorded when the agent was
trained. It acts deterministically (``predict(deterministic=True)``) on observations
normalized by the frozen VecNormalize statistics, with torch limited to one thread while
it acts, so its actions do not depend on the machine's core count. An SBX agent
(``--algo sbx-*``, :mod:`gimbal_gym.sbx_learners`) acts through jax instead, on jax's own
thread pool, which only the process's CPU affinity bounds.

:func:`python_rollout` (:func:`gimbal_gym.policies.python_rollout`, re-exported here)
steps a :class:`gimbal_gym.EnvBatch` with one policy call per control period for the whole
batch and records the same signals, sampled the same way, as the Rust rollout; fed PPC it
reproduces :func:`gimbal_gym.policies.rollout` bit for bit (tested), so a learned agent
and the reference policies are compared on the same plants.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym.errors import AgentError
from gimbal_gym.policies import python_rollout
from gimbal_gym.sbx_learners import SBX_ALGOS, SBX_EXTRA, missing_modules, sbx_class

__all__ = ["Agent", "AgentError", "load_agent", "python_rollout"]

MODEL_FILE = "model.zip"
NORMALIZATION_FILE = "vecnormalize.pkl"
TRAIN_FILE = "train.json"
#: Rollout signals the evaluation needs.
SIGNALS = ("rate_error", "reference", "rate", "voltage", "carrier_rate")


# Index of the time since reset in every observation (observation.rs's TIME).
_TIME_FIELD = 14


@dataclass(frozen=True)
class AgentFiles:
    """The bytes of a saved agent: model zip, optional VecNormalize pickle, its train.json."""

    name: str
    model: bytes
    normalization: bytes | None
    train_record: dict[str, Any] | None

    def __post_init__(self) -> None:
        """Refuses a ``train.json`` that is valid JSON but not the record ``gimbal-gym
        train`` writes: not an object, or an ``algo`` that is not a str, or a ``sha256``
        that is not an object of str."""
        record = self.train_record
        if record is None:
            return
        where = f"sb3 agent {self.name!r}: {TRAIN_FILE}"
        if not isinstance(record, dict):
            raise AgentError(
                f"{where} must hold a JSON object (as `gimbal-gym train` writes), got a "
                f"{_json_type(record)}"
            )
        if "algo" in record and not isinstance(record["algo"], str):
            raise AgentError(
                f'{where}: "algo" must be a string, got a {_json_type(record["algo"])}'
            )
        digests = record.get("sha256")
        if "sha256" in record and not (
            isinstance(digests, dict)
            and all(v is None or isinstance(v, str) for v in digests.values())
        ):
            raise AgentError(
                f'{where}: "sha256" must be an object of hex strings, got {_json_type(digests)} '
                f"{str(digests)[:80]}"
            )

    @property
    def sha256(self) -> str:
        """SHA-256 over the model and normalization bytes (what decides its actions)."""
        digest = hashlib.sha256(self.model)
        digest.update(b"\0" if self.normalization is None else self.normalization)
        return digest.hexdigest()

    def verify(self) -> None:
        """Raises AgentError unless each file's bytes have the SHA-256 that ``train.json``
        recorded for it (``sha256.model``, ``sha256.normalization``), so that files swapped
        or altered since training are refused before anything is unpickled."""
        recorded = (self.train_record or {}).get("sha256")
        if not isinstance(recorded, dict) or "model" not in recorded:
            raise AgentError(
                f"sb3 agent {self.name!r}: nothing to verify against: no {TRAIN_FILE} with "
                "the SHA-256 of its files beside the model (`gimbal-gym train` writes one)"
            )
        for key, file, data in (
            ("model", MODEL_FILE, self.model),
            ("normalization", NORMALIZATION_FILE, self.normalization),
        ):
            actual = None if data is None else hashlib.sha256(data).hexdigest()
            if actual != recorded.get(key):
                raise AgentError(
                    f"sb3 agent {self.name!r}: {file} has SHA-256 {actual}, but {TRAIN_FILE} "
                    f"records {recorded.get(key)}; not loading files that differ from the "
                    "trained ones"
                )


def _json_type(value: Any) -> str:
    """The JSON name of a parsed value's type, for messages."""
    names = {
        dict: "object",
        list: "array",
        str: "string",
        bool: "boolean",
        int: "number",
        float: "number",
    }
    return "null" if value is None else names.get(type(value), type(value).__name__)


def read_agent_files(path: str | os.PathLike[str], verify: bool = False) -> AgentFiles:
    """Reads a saved agent: a directory written by ``gimbal-gym train`` (``model.zip``,
    ``vecnormalize.pkl`` if the run normalized, ``train.json``) or a model ``.zip`` (with
    ``vecnormalize.pkl`` and ``train.json`` taken from its directory when there). Nothing
    is unpickled here; ``verify=True`` checks the bytes read against ``train.json``'s
    SHA-256 of each file (:meth:`AgentFiles.verify`).

    Raises:
        AgentError: the path or the model file does not exist or cannot be read; with
            ``verify``, no recorded SHA-256 or a file that does not match it.
    """
    p = Path(path)
    if p.is_dir():
        model_path, folder = p / MODEL_FILE, p
    else:
        model_path, folder = p, p.parent
    if not model_path.is_file():
        problem = f"the directory has no {MODEL_FILE}" if p.is_dir() else "no such file"
        raise AgentError(
            f"sb3 agent {os.fspath(p)!r}: {problem} (give the directory written by "
            "`gimbal-gym train` or a model .zip)"
        )
    try:
        model = model_path.read_bytes()
        norm_path = folder / NORMALIZATION_FILE
        normalization = norm_path.read_bytes() if norm_path.is_file() else None
        train_path = folder / TRAIN_FILE
        record = json.loads(train_path.read_text("utf-8")) if train_path.is_file() else None
    except (OSError, ValueError) as e:
        raise AgentError(f"sb3 agent {os.fspath(p)!r} cannot be read: {e}") from e
    name = folder.name if p.is_dir() or model_path.name == MODEL_FILE else model_path.stem
    files = AgentFiles(name or model_path.stem, model, normalization, record)
    if verify:
        files.verify()
    return files


class Agent:
    """A stable-baselines3 model as a batched policy: ``agent(obs)`` maps float32
    observations (N, obs_dim) to normalized voltages (N, 2) in [-1, 1].

    Build it with :func:`load_agent`. ``algo`` is the SB3 class name; ``obs_dim`` the
    observation size it was trained on.
    """

    def __init__(self, files: AgentFiles):
        self.files = files
        self.name = files.name
        self.sha256 = files.sha256
        self._model, self.algo = _load_model(files)
        self._normalization = _load_normalization(files)
        self._lstm_state: Any = None
        space = self._model.observation_space
        if len(space.shape) != 1:
            raise AgentError(
                f"sb3 agent {files.name!r}: expected a flat Box observation space, got {space}"
            )
        self.obs_dim = int(space.shape[0])
        action = self._model.action_space
        if getattr(action, "shape", None) != (2,) or not (
            np.all(np.asarray(action.low) == -1.0) and np.all(np.asarray(action.high) == 1.0)
        ):
            raise AgentError(
                f"sb3 agent {files.name!r}: its action space is {action}, but gimbal_gym "
                "environments take Box(-1, 1, (2,)) (normalized pitch and yaw voltages)"
            )
        if self._normalization is not None:
            mean_shape = np.shape(self._normalization.obs_rms.mean)
            if mean_shape != (self.obs_dim,):
                raise AgentError(
                    f"sb3 agent {files.name!r}: its normalization statistics have shape "
                    f"{mean_shape}, its model observations ({self.obs_dim},)"
                )

    @property
    def label(self) -> str:
        """A short name for tables: the agent's name, after its algorithm unless the name
        already starts with it (``ppo-paper-step-dr``, ``SAC my-agent``)."""
        if self.name.lower().startswith(self.algo.lower()):
            return self.name
        return f"{self.algo} {self.name}"

    def check(self, obs_dim: int, what: str = "the scenario") -> None:
        """Raises AgentError unless the agent takes observations of ``obs_dim`` entries."""
        if obs_dim != self.obs_dim:
            raise AgentError(
                f"sb3 agent {self.name!r} was trained on observations of {self.obs_dim} "
                f"entries, but {what} gives {obs_dim} (privileged=true adds the 2 carrier "
                "rates); evaluate it on a scenario with the observation it was trained on"
            )

    def __call__(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        import torch

        x = np.asarray(obs, dtype=np.float32)
        if self._normalization is not None:
            x = self._normalization.normalize_obs(x).astype(np.float32)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            if self.algo == "RECURRENT-PPO":
                # The LSTM state restarts with each episode: where the clock reads 0.
                starts = np.asarray(obs)[:, _TIME_FIELD] == 0.0
                if self._lstm_state is not None and len(self._lstm_state[0][0]) != len(x):
                    self._lstm_state = None
                action, self._lstm_state = self._model.predict(
                    x, state=self._lstm_state, episode_start=starts, deterministic=True
                )
            else:
                action, _ = self._model.predict(x, deterministic=True)
        finally:
            torch.set_num_threads(threads)
        return np.asarray(action, dtype=np.float32)


def algorithm_classes() -> dict[str, Any]:
    """The model classes an agent's ``train.json`` ``algo`` may name (upper case): SB3's,
    sb3-contrib's when it is installed, and gimbal_gym's PPO-Lagrangian (SBX's:
    :func:`_sbx_model_class`)."""
    try:
        from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
        from stable_baselines3.common.base_class import BaseAlgorithm
    except ImportError as e:
        raise AgentError(
            "sb3 agents need stable-baselines3 and torch: pip install 'gimbal-gym[sb3]'"
        ) from e
    from gimbal_gym.lagrangian import PPOLagrangian, PPOPIDLagrangian

    classes: dict[str, type[BaseAlgorithm]] = {
        "PPO": PPO,
        "SAC": SAC,
        "TD3": TD3,
        "A2C": A2C,
        "DDPG": DDPG,
        "PPO-LAGRANGIAN": PPOLagrangian,
        "PPO-PID-LAGRANGIAN": PPOPIDLagrangian,
    }
    try:
        from sb3_contrib import TQC, CrossQ, RecurrentPPO
    except ImportError:
        return classes
    classes.update({"RECURRENT-PPO": RecurrentPPO, "TQC": TQC, "CROSSQ": CrossQ})
    return classes


def _sbx_model_class(name: str, algo: str) -> Any:
    """The SBX class of an agent whose train.json records ``algo`` (an SBX name).

    Raises:
        AgentError: sbx or jax is not installed, naming the extra.
    """
    missing = missing_modules()
    if missing:
        raise AgentError(
            f"sb3 agent {name!r} was trained with {algo} and needs {' and '.join(missing)}: "
            f"pip install 'gimbal-gym[{SBX_EXTRA}]'"
        )
    return sbx_class(algo)


def _load_model(files: AgentFiles) -> tuple[Any, str]:
    classes = algorithm_classes()  # first: it names the extra when stable-baselines3 is missing
    algo = str((files.train_record or {}).get("algo", "")).upper()
    if algo.lower() in SBX_ALGOS:  # before unpickling, which imports sbx
        classes[algo] = _sbx_model_class(files.name, algo.lower())
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(io.BytesIO(files.model), device="cpu")
    except Exception as e:
        raise AgentError(
            f"sb3 agent {files.name!r}: not a stable-baselines3 model zip ({e})"
        ) from e
    if not data or "observation_space" not in data or "action_space" not in data:
        raise AgentError(f"sb3 agent {files.name!r}: the model zip has no spaces recorded")
    if algo not in classes:
        module = getattr(data.get("policy_class"), "__module__", "")
        sbx_name = "sbx-" + module.split(".")[1] if module.startswith("sbx.") else ""
        if sbx_name in SBX_ALGOS:  # an SBX model zip without its train.json
            algo, classes[sbx_name.upper()] = sbx_name.upper(), sbx_class(sbx_name)
        else:
            algo = next((n for n in ("SAC", "TD3", "DDPG") if n.lower() in module), "PPO")
    try:
        model = classes[algo].load(io.BytesIO(files.model), device="cpu")
    except Exception as e:
        raise AgentError(f"sb3 agent {files.name!r}: {algo}.load failed: {e}") from e
    return model, algo


def _load_normalization(files: AgentFiles) -> Any:
    if files.normalization is None:
        return None
    try:
        vec_normalize = pickle.loads(files.normalization)
    except Exception as e:
        raise AgentError(
            f"sb3 agent {files.name!r}: {NORMALIZATION_FILE} cannot be read ({e})"
        ) from e
    if not hasattr(vec_normalize, "normalize_obs") or not hasattr(vec_normalize, "obs_rms"):
        raise AgentError(
            f"sb3 agent {files.name!r}: {NORMALIZATION_FILE} is not a VecNormalize pickle"
        )
    vec_normalize.training = False
    return vec_normalize


def load_agent(path: str | os.PathLike[str] | AgentFiles) -> Agent:
    """The agent saved at ``path`` (see :func:`read_agent_files`), or built from already
    read files. This unpickles them, which runs their code: load only agents you trust.

    Raises:
        AgentError: missing or unreadable files, or spaces gimbal_gym cannot drive.
    """
    files = path if isinstance(path, AgentFiles) else read_agent_files(path)
    return Agent(files)
