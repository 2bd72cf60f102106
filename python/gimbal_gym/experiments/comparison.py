"""Policies named on the command line, run on exactly the same instances.

A policy is named ``ppc``, ``pid``, ``adrc``, ``pid-ff`` (the tuned reference policies of
``default_gains.toml``, run entirely in Rust by :func:`gimbal_gym.policies.rollout`; pid-ff
reads the privileged carrier rate, which its rollout turns on), optionally with parameters
replacing the tuned ones, ``NAME:KEY=VALUE,...`` (e.g. ``pid:secant_limit=6``, PID with the
coupled gimbal's secant correction), or
``sb3:PATH`` (a stable-baselines3 agent written by ``gimbal-gym train``), ``mlp:PATH`` (an
MLP searched by ``gimbal-gym train --algo cma-es`` or ``ars``: its directory or its
``policy.npz``; run in Rust like the reference policies, with the task options of its
``train.json``), or your own
controller, ``python:MODULE:NAME`` or ``python:PATH/TO/FILE.py:NAME`` (a function on
batched observations, or a class instantiated with no arguments; see
:func:`gimbal_gym.policies.rollout`). Agents and your own controllers run batched from
Python by :func:`gimbal_gym.policies.python_rollout`.

Instances: ``num_envs`` instances per batch, ``episodes`` batches, batch j seeding its
instance i with ``seed + j num_envs + i``. Every draw of an episode (the plant
multipliers s_J, s_E, s_R and any drawn disturbance) is keyed by that seed alone, so every
policy, thread count and backend faces the same plants and disturbances; the Rust and
Python rollouts record the same signals the same way (tested bit for bit with PPC).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import GimbalError
from gimbal_gym.agents import SIGNALS, Agent, AgentError, AgentFiles, load_agent
from gimbal_gym.envs import new_env_batch
from gimbal_gym.experiments.settings import SettingsError, check_scenario
from gimbal_gym.experiments.stats import METRICS, instance_metrics
from gimbal_gym.policies import (
    MLP,
    POLICIES,
    Rollout,
    check_actions,
    python_rollout,
    rollout,
    task_of,
)

__all__ = [
    "AGENT_OPTIONS",
    "PolicySpec",
    "check_compatible",
    "instance_seeds",
    "parse_policies",
    "parse_policy",
    "policy_overrides",
    "run_metrics_of",
    "run_policy",
]

_NAMES = ", ".join(POLICIES)
_FORMS = "sb3:PATH, mlp:PATH or python:MODULE:NAME (or python:FILE.py:NAME)"

#: Scenario options that change what an agent's action means or what it observes for
#: learning (docs/design.md section 8): they belong to an agent (its train.json records
#: them) and never reach a reference policy.
AGENT_OPTIONS = (
    "residual",
    "residual_scale",
    "residual_pid",
    "residual_adrc",
    "action_mode",
    "increment_scale",
    "integral_error",
    "relative_rate",
    "relative_rate_noise",
    "relative_rate_omega_n",
    "relative_rate_zeta",
    "adrc_states",
    "history",
)


@dataclass
class PolicySpec:
    """A policy as named on the command line.

    Attributes:
        text: the name as given (``ppc``, ``pid``, ``adrc``, ``pid-ff``, ``sb3:PATH``,
            ``python:MODULE:NAME``).
        kind: a name of :data:`gimbal_gym.policies.POLICIES`, "sb3", "mlp" or "python".
        label: the column heading (``PPC``, ``PID``, ``ADRC``, ``PID-FF``,
            ``PPO <agent name>``, the NAME of your own controller).
        identity: what decides its actions, for result metadata: the gains of a
            reference policy, the SHA-256 of an agent's model and normalization files,
            the module or file of your own controller with the SHA-256 of its source.
        files: the agent's bytes (sb3 only), so that workers need no file access.
        params: the parameters given after ``NAME:`` (reference policies only).
    """

    text: str
    kind: str
    label: str
    identity: dict[str, Any]
    files: AgentFiles | None = None
    params: dict[str, float] = field(default_factory=dict)
    #: The task whose gains a reference policy starts from (None: the defaults).
    task: str | None = None
    #: The options that define an agent's action and observation (:data:`AGENT_OPTIONS`)
    #: as it was trained with them (its ``train.json`` ``overrides``, e.g.
    #: ``residual = "pid"``), applied to it alone. The other recorded options (episode
    #: length, perturbation, ...) were its training conditions: the evaluation's apply.
    recorded: dict[str, Any] = field(default_factory=dict)
    _agent: Agent | None = field(default=None, repr=False, compare=False)
    _target: Any = field(default=None, repr=False, compare=False)

    def python_policy(self) -> Any:
        """A fresh controller (python only): the function itself, or a new instance of the
        class, so that every run starts from the same state."""
        if self.kind != "python":
            raise SettingsError(f"{self.text!r} is not a python:MODULE:NAME controller")
        if self._target is None:
            self._target = _load_python_target(self.text)[0]
        return self._target() if inspect.isclass(self._target) else self._target

    def agent(self) -> Agent:
        """The loaded agent (sb3 only; loaded once)."""
        if self.files is None:
            raise AgentError(f"{self.text!r} is not an sb3 agent")
        if self._agent is None:
            self._agent = load_agent(self.files)
        return self._agent

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_agent"] = None  # rebuilt from the bytes where it is unpickled
        state["_target"] = None  # imported again where it is unpickled
        return state


def parse_policy(text: str, verify: bool = False, task: str | None = None) -> PolicySpec:
    """The policy named ``text``: ``ppc``, ``pid``, ``adrc``, ``pid-ff`` or ``sb3:PATH``. An
    agent is loaded here, so a missing or unreadable file fails before any work; ``verify``
    first checks its files against the SHA-256 in its ``train.json`` (agent files are
    pickles). A reference policy starts from the gains of ``task`` (its own table in the
    gains file, else the defaults).

    Raises:
        SettingsError: an unknown name. AgentError: a bad agent path or file.
    """
    name = text.strip()
    lower = name.lower()
    kind, colon, assignments = lower.partition(":")
    if kind in POLICIES:
        cls = POLICIES[kind]
        params = _policy_params(text, assignments) if colon else {}
        policy = cls(task=task)
        try:
            policy.set_params(**params)
        except GimbalError as e:  # OutOfRangeError, UnknownNameError
            raise SettingsError(f"--policy {text!r}: {e}") from e
        label = cls.label
        if params:
            label += " (" + ", ".join(f"{k}={v:g}" for k, v in params.items()) + ")"
        identity = {"kind": kind, "params": policy.params}
        return PolicySpec(name, kind, label, identity, params=params, task=task)
    if lower.startswith("sb3:"):
        path = name[4:]
        if not path:
            raise SettingsError("--policy sb3:PATH needs the path of a trained agent")
        spec = PolicySpec(name, "sb3", "", {})
        from gimbal_gym.agents import read_agent_files

        spec.files = read_agent_files(path, verify=verify)
        agent = spec.agent()
        spec.label = agent.label
        recorded = (spec.files.train_record or {}).get("overrides", {})
        if not isinstance(recorded, dict):
            raise AgentError(f"sb3 agent {agent.name!r}: train.json's overrides is not a table")
        spec.recorded = {k: v for k, v in recorded.items() if k in AGENT_OPTIONS}
        spec.identity = {
            "kind": "sb3",
            "algo": agent.algo,
            "name": agent.name,
            "sha256": agent.sha256,
            "overrides": spec.recorded,
        }
        return spec
    if lower.startswith("mlp:"):
        return _mlp_spec(name)
    if lower.startswith("python:"):
        target, source = _load_python_target(name)
        label = name.rsplit(":", 1)[1]
        spec = PolicySpec(name, "python", label, {"kind": "python", **source})
        spec._target = target
        return spec
    raise SettingsError(
        f"--policy {text!r}: expected {_NAMES}, sb3:PATH (a directory written by "
        "`gimbal-gym train` or a model .zip), mlp:PATH (a searched MLP's directory or .npz) "
        "or python:MODULE:NAME (your own controller)"
    )


def _mlp_spec(name: str) -> PolicySpec:
    """The spec of ``mlp:PATH``: a directory with policy.npz (and train.json, whose task
    options follow the policy) or an .npz file.

    Raises:
        SettingsError: no such file, or a file that is not an MLP.
    """
    import json

    path = Path(name[4:])
    if not name[4:]:
        raise SettingsError("--policy mlp:PATH needs the path of a searched MLP")
    npz = path / "policy.npz" if path.is_dir() else path
    if not npz.is_file():
        raise SettingsError(f"--policy {name!r}: no such file {os.fspath(npz)!r}")
    try:
        policy = MLP.load(npz)
    except (GimbalError, ValueError, OSError) as e:
        raise SettingsError(f"--policy {name!r}: {e}") from e
    record_path = npz.parent / "train.json"
    record = json.loads(record_path.read_text(encoding="utf-8")) if record_path.is_file() else {}
    recorded = record.get("overrides", {}) if isinstance(record, dict) else {}
    if not isinstance(recorded, dict):
        raise SettingsError(f"--policy {name!r}: train.json's overrides is not a table")
    algo = str(record.get("algo", "mlp")) if isinstance(record, dict) else "mlp"
    label = f"{algo.upper()} {npz.parent.name if npz.name == 'policy.npz' else npz.stem}"
    with open(npz, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    spec = PolicySpec(
        name,
        "mlp",
        label,
        {
            "kind": "mlp",
            "algo": algo,
            "path": os.fspath(npz),
            "sizes": policy.sizes,
            "sha256": digest,
            "overrides": {k: v for k, v in recorded.items() if k in AGENT_OPTIONS},
        },
    )
    spec.recorded = dict(spec.identity["overrides"])
    return spec


def _load_python_target(text: str) -> tuple[Any, dict[str, Any]]:
    """The function or class named by ``python:MODULE:NAME`` or ``python:FILE.py:NAME``,
    and where it came from (module or file, name, SHA-256 of the source file).

    Raises:
        SettingsError: a malformed name, a module or file that cannot be imported, no
            such attribute, or one that is neither a callable nor a class.
    """
    body = text[len("python:") :]
    where, colon, attr = body.rpartition(":")
    usage = "python:MODULE:NAME or python:PATH/TO/FILE.py:NAME"
    if not colon or not where or not attr.isidentifier():
        raise SettingsError(f"--policy {text!r}: expected {usage}")
    try:
        if where.endswith(".py") or os.sep in where or "/" in where:
            path = Path(where)
            if not path.is_file():
                raise SettingsError(f"--policy {text!r}: no such file {where!r}")
            digest = hashlib.sha256(os.fsencode(path.resolve())).hexdigest()
            key = f"gimbal_gym_policy_{digest[:16]}"
            module = sys.modules.get(key)
            if module is None:
                loader = importlib.util.spec_from_file_location(key, path)
                if loader is None or loader.loader is None:
                    raise SettingsError(f"--policy {text!r}: {where!r} is not a Python file")
                module = importlib.util.module_from_spec(loader)
                sys.modules[key] = module
                try:
                    loader.loader.exec_module(module)
                except BaseException:
                    del sys.modules[key]
                    raise
            source: dict[str, Any] = {"file": os.fspath(path)}
        else:
            module = importlib.import_module(where)
            source = {"module": where}
    except SettingsError:
        raise
    except Exception as e:  # ImportError, SyntaxError, or whatever the module raises
        raise SettingsError(
            f"--policy {text!r}: cannot import {where!r}: {type(e).__name__}: {e}"
        ) from e
    target = getattr(module, attr, None)
    if target is None or not callable(target):
        raise SettingsError(f"--policy {text!r}: {where!r} has no function or class {attr!r}")
    source["name"] = attr
    file = getattr(module, "__file__", None)
    if file and os.path.isfile(file):
        with open(file, "rb") as f:
            source["sha256"] = hashlib.sha256(f.read()).hexdigest()
    return target, source


def _probe(spec: PolicySpec, scenario: str, overrides: Mapping[str, Any], seed: int) -> None:
    """Calls a fresh instance of your own controller once on the first observation of
    the instance seeded ``seed``, so that a controller that cannot be built or returns
    unusable actions is refused before any work.

    Raises:
        SettingsError: it cannot be built, raised, or returned actions of the wrong
            shape, dtype or NaN (the message says which).
    """
    try:
        policy = spec.python_policy()
    except SettingsError:
        raise
    except Exception as e:
        raise SettingsError(
            f"--policy {spec.text!r}: {spec.label}() failed: {type(e).__name__}: {e}"
        ) from e
    own = {**getattr(policy, "scenario_overrides", {}), **overrides}
    batch = new_env_batch(scenario, own, num_envs=1, num_threads=1, autoreset="same_step", seed=0)
    batch.reset(seeds=np.array([seed], dtype=np.uint64))
    obs = batch.obs.copy()
    try:
        reset = getattr(policy, "reset", None)
        if callable(reset):
            reset(np.ones(1, dtype=bool))
        check_actions(policy, policy(obs), 1, 0)
    except GimbalError as e:
        raise SettingsError(f"--policy {spec.text!r}: {e}") from e
    except Exception as e:
        raise SettingsError(
            f"--policy {spec.text!r}: calling it on an observation raised {type(e).__name__}: {e}"
        ) from e


def _policy_params(text: str, assignments: str) -> dict[str, float]:
    """``KEY=VALUE,...`` of a reference policy's name, as floats."""
    params = {}
    for item in assignments.split(","):
        key, eq, value = item.partition("=")
        try:
            if not (eq and key.strip()):
                raise ValueError
            params[key.strip()] = float(value)
        except ValueError:
            raise SettingsError(
                f"--policy {text!r}: parameters are NAME:KEY=VALUE,... with numeric values "
                f"(e.g. pid:secant_limit=6), got {item!r}"
            ) from None
    return params


def check_compatible(
    spec: PolicySpec, scenario: str | os.PathLike[str], overrides: Mapping[str, Any]
) -> None:
    """Refuses, before any work, a reference policy that cannot run on ``scenario`` with
    ``overrides`` (e.g. ``pid:secant_limit=6`` on the decoupled axes, ``pid-ff`` without
    the privileged observation): the core's own checks, by a one-instance episode that
    records nothing kept. An sb3 agent is checked by its observation size instead, your
    own controller by its first call (:func:`parse_policies`).

    Raises:
        SettingsError: the policy and the scenario do not fit (the core's message).
    """
    if spec.kind in ("sb3", "python", "mlp"):
        return
    policy = POLICIES[spec.kind](task=spec.task)
    policy.set_params(**spec.params)
    own = policy_overrides(spec, overrides)
    try:
        rollout(policy, scenario, num_envs=1, num_threads=1, fields=["breach"], **own)
    except GimbalError as e:
        raise SettingsError(f"--policy {spec.text!r} cannot run on this scenario: {e}") from e


def parse_policies(
    texts: Sequence[str],
    obs_dim: int,
    scenario: str,
    verify: bool = False,
    overrides: Mapping[str, Any] | None = None,
    seed: int = 0,
) -> list[PolicySpec]:
    """Every ``--policy``, checked against the scenario's observation size (agents
    verified first with ``verify``, see :func:`parse_policy`) and, with ``overrides``
    (the ``--set`` options), against the scenario itself (:func:`check_compatible`). An
    agent runs with ``overrides`` plus the options it was trained with
    (:func:`policy_overrides`), and one whose recorded options give another value to a
    ``--set`` key is refused. Your own controller is called once on the first
    observation of the instance seeded ``seed`` of ``scenario`` with ``overrides``.

    Raises:
        SettingsError: none given, one given twice, an agent's recorded options in
            conflict with ``--set``, or a policy that cannot run on the scenario.
            AgentError: a bad or incompatible agent.
    """
    if not texts:
        raise SettingsError(f"give at least one --policy ({_NAMES}, {_FORMS})")
    given = dict(overrides or {})
    specs = [parse_policy(t, verify, task_of(scenario)) for t in texts]
    labels = [s.label for s in specs]
    for s in specs:
        if labels.count(s.label) > 1:
            raise SettingsError(f"--policy {s.text!r}: {s.label} is given more than once")
        if s.kind in ("sb3", "mlp"):
            conflicts = {
                k: (given[k], v) for k, v in s.recorded.items() if k in given and given[k] != v
            }
            if conflicts:
                detail = ", ".join(
                    f"{k} = {a!r} (--set) but {b!r} (train.json)" for k, (a, b) in conflicts.items()
                )
                raise SettingsError(
                    f"--policy {s.text!r}: the agent was trained with other task options: "
                    f"{detail}; drop those --set options (the agent's own apply to it alone)"
                )
            own = obs_dim
            if s.recorded:
                _, own = check_scenario(scenario, policy_overrides(s, given))
            if s.kind == "mlp":
                if s.identity["sizes"][0] != own:
                    raise SettingsError(
                        f"--policy {s.text!r}: the MLP reads {s.identity['sizes'][0]} "
                        f"observation entries, scenario {scenario!r} with its train.json "
                        f"options has {own}"
                    )
            else:
                s.agent().check(own, f"scenario {scenario!r} with its train.json options")
        elif s.kind == "python":
            _probe(s, scenario, policy_overrides(s, given), seed)
        elif overrides is not None:
            check_compatible(s, scenario, overrides)
    return specs


def policy_overrides(spec: PolicySpec, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The scenario options ``spec`` runs with: for an agent, ``overrides`` plus the task
    options it was trained with; for a reference policy, ``overrides`` without the
    agents' learning options (:data:`AGENT_OPTIONS`), so that it always runs on the plain
    task, with its tuned gains."""
    if spec.kind in ("sb3", "mlp"):
        return {**overrides, **spec.recorded}
    return {k: v for k, v in overrides.items() if k not in AGENT_OPTIONS}


def instance_seeds(seed: int, num_envs: int, episode: int) -> NDArray[np.uint64]:
    """Seeds of batch ``episode``: ``seed + episode num_envs + i`` for i < num_envs."""
    first = seed + episode * num_envs
    return np.arange(first, first + num_envs, dtype=np.uint64)


def run_policy(
    spec: PolicySpec,
    scenario: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    seeds: NDArray[np.uint64],
    num_threads: int | None = None,
) -> Rollout:
    """One episode of ``spec`` on the instances seeded ``seeds``, with the options
    :func:`policy_overrides` gives it."""
    overrides = policy_overrides(spec, overrides)
    if spec.kind == "mlp":
        return rollout(
            MLP.load(spec.identity["path"]),
            scenario,
            num_envs=len(seeds),
            seeds=seeds,
            num_threads=num_threads,
            fields=SIGNALS,
            **overrides,
        )
    if spec.kind in ("sb3", "python"):
        policy = spec.agent() if spec.kind == "sb3" else spec.python_policy()
        own = {} if spec.kind == "sb3" else dict(getattr(policy, "scenario_overrides", {}))
        return python_rollout(
            policy,
            scenario,
            seeds=seeds,
            num_threads=num_threads,
            label=spec.label,
            fields=SIGNALS,
            **{**own, **overrides},
        )
    policy = POLICIES[spec.kind](task=spec.task)
    policy.set_params(**spec.params)
    return rollout(
        policy,
        scenario,
        num_envs=len(seeds),
        seeds=seeds,
        num_threads=num_threads,
        fields=SIGNALS,
        **overrides,
    )


def run_metrics_of(
    spec: PolicySpec,
    scenario: str | os.PathLike[str],
    overrides: Mapping[str, Any],
    *,
    seed: int,
    num_envs: int,
    episodes: int,
    num_threads: int | None = None,
    keep_first: Callable[[Rollout], Any] | None = None,
) -> tuple[dict[str, NDArray[np.float64]], Any]:
    """Metrics of ``spec`` per (instance, axis) over ``episodes`` batches of ``num_envs``
    instances: arrays (episodes num_envs, 2) in seed order. ``keep_first`` is applied to
    the first batch's rollout and its result returned (e.g. error bands for plots)."""
    chunks: dict[str, list[NDArray[np.float64]]] = {m.key: [] for m in METRICS}
    kept = None
    for j in range(episodes):
        run = run_policy(spec, scenario, overrides, instance_seeds(seed, num_envs, j), num_threads)
        if j == 0 and keep_first is not None:
            kept = keep_first(run)
        for key, values in instance_metrics(run).items():
            chunks[key].append(values)
        del run
    return {key: np.concatenate(v, axis=0) for key, v in chunks.items()}, kept
