"""Policies named on the command line, run on exactly the same instances.

A policy is named ``ppc``, ``pid``, ``adrc``, ``pid-ff`` (the tuned reference policies of
``default_gains.toml``, run entirely in Rust by :func:`gimbal_gym.policies.rollout`; pid-ff
reads the privileged carrier rate, which its rollout turns on), optionally with parameters
replacing the tuned ones, ``NAME:KEY=VALUE,...`` (e.g. ``pid:secant_limit=6``, PID with the
coupled gimbal's secant correction), or
``sb3:PATH`` (a stable-baselines3 agent written by ``gimbal-gym train``, run batched from
Python by :func:`gimbal_gym.agents.python_rollout`).

Instances: ``num_envs`` instances per batch, ``episodes`` batches, batch j seeding its
instance i with ``seed + j num_envs + i``. Every draw of an episode (the plant
multipliers s_J, s_E, s_R and any drawn disturbance) is keyed by that seed alone, so every
policy, thread count and backend faces the same plants and disturbances; the Rust and
Python rollouts record the same signals the same way (tested bit for bit with PPC).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym._core import GimbalError
from gimbal_gym.agents import SIGNALS, Agent, AgentError, AgentFiles, load_agent
from gimbal_gym.agents import python_rollout as _python_rollout
from gimbal_gym.cli.settings import SettingsError
from gimbal_gym.cli.stats import METRICS, instance_metrics
from gimbal_gym.policies import POLICIES, Rollout, rollout

__all__ = [
    "PolicySpec",
    "check_compatible",
    "instance_seeds",
    "parse_policies",
    "parse_policy",
    "run_metrics_of",
    "run_policy",
]

_NAMES = ", ".join(POLICIES)


@dataclass
class PolicySpec:
    """A policy as named on the command line.

    Attributes:
        text: the name as given (``ppc``, ``pid``, ``adrc``, ``pid-ff``, ``sb3:PATH``).
        kind: a name of :data:`gimbal_gym.policies.POLICIES`, or "sb3".
        label: the column heading (``PPC``, ``PID``, ``ADRC``, ``PID-FF``,
            ``PPO <agent name>``).
        identity: what decides its actions, for result metadata: the gains of a
            reference policy, the SHA-256 of an agent's model and normalization files.
        files: the agent's bytes (sb3 only), so that workers need no file access.
        params: the parameters given after ``NAME:`` (reference policies only).
    """

    text: str
    kind: str
    label: str
    identity: dict[str, Any]
    files: AgentFiles | None = None
    params: dict[str, float] = field(default_factory=dict)
    _agent: Agent | None = field(default=None, repr=False, compare=False)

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
        return state


def parse_policy(text: str, verify: bool = False) -> PolicySpec:
    """The policy named ``text``: ``ppc``, ``pid``, ``adrc``, ``pid-ff`` or ``sb3:PATH``. An
    agent is loaded here, so a missing or unreadable file fails before any work; ``verify``
    first checks its files against the SHA-256 in its ``train.json`` (agent files are
    pickles).

    Raises:
        SettingsError: an unknown name. AgentError: a bad agent path or file.
    """
    name = text.strip()
    lower = name.lower()
    kind, colon, assignments = lower.partition(":")
    if kind in POLICIES:
        cls = POLICIES[kind]
        params = _policy_params(text, assignments) if colon else {}
        policy = cls()
        try:
            policy.set_params(**params)
        except GimbalError as e:  # OutOfRangeError, UnknownNameError
            raise SettingsError(f"--policy {text!r}: {e}") from e
        label = cls.label
        if params:
            label += " (" + ", ".join(f"{k}={v:g}" for k, v in params.items()) + ")"
        identity = {"kind": kind, "params": policy.params}
        return PolicySpec(name, kind, label, identity, params=params)
    if lower.startswith("sb3:"):
        path = name[4:]
        if not path:
            raise SettingsError("--policy sb3:PATH needs the path of a trained agent")
        spec = PolicySpec(name, "sb3", "", {})
        from gimbal_gym.agents import read_agent_files

        spec.files = read_agent_files(path, verify=verify)
        agent = spec.agent()
        spec.label = agent.label
        spec.identity = {
            "kind": "sb3",
            "algo": agent.algo,
            "name": agent.name,
            "sha256": agent.sha256,
        }
        return spec
    raise SettingsError(
        f"--policy {text!r}: expected {_NAMES} or sb3:PATH (a directory written by "
        "`gimbal-gym train` or a model .zip)"
    )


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
    records nothing kept. An sb3 agent is checked by its observation size instead.

    Raises:
        SettingsError: the policy and the scenario do not fit (the core's message).
    """
    if spec.kind == "sb3":
        return
    policy = POLICIES[spec.kind]()
    policy.set_params(**spec.params)
    try:
        rollout(policy, scenario, num_envs=1, num_threads=1, fields=["breach"], **overrides)
    except GimbalError as e:
        raise SettingsError(f"--policy {spec.text!r} cannot run on this scenario: {e}") from e


def parse_policies(
    texts: Sequence[str],
    obs_dim: int,
    scenario: str,
    verify: bool = False,
    overrides: Mapping[str, Any] | None = None,
) -> list[PolicySpec]:
    """Every ``--policy``, checked against the scenario's observation size (agents
    verified first with ``verify``, see :func:`parse_policy`) and, with ``overrides``
    (the scenario's), against the scenario itself (:func:`check_compatible`).

    Raises:
        SettingsError: none given, one given twice, or one that cannot run on the
            scenario. AgentError: a bad or incompatible agent.
    """
    if not texts:
        raise SettingsError(f"give at least one --policy ({_NAMES} or sb3:PATH)")
    specs = [parse_policy(t, verify) for t in texts]
    labels = [s.label for s in specs]
    for s in specs:
        if labels.count(s.label) > 1:
            raise SettingsError(f"--policy {s.text!r}: {s.label} is given more than once")
        if s.kind == "sb3":
            s.agent().check(obs_dim, f"scenario {scenario!r}")
        elif overrides is not None:
            check_compatible(s, scenario, overrides)
    return specs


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
    """One episode of ``spec`` on the instances seeded ``seeds``."""
    if spec.kind == "sb3":
        return _python_rollout(
            spec.agent(),
            scenario,
            seeds=seeds,
            num_threads=num_threads,
            label=spec.label,
            **overrides,
        )
    policy = POLICIES[spec.kind]()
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
