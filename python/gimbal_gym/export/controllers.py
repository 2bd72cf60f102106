"""What an export contains: a classical law with the gains it runs with, or an SB3 MLP
with everything between the sensor and the voltage folded in.

A policy is named as ``gimbal-gym evaluate`` takes it: ``pid``, ``adrc``, ``pid-ff``,
``ppc`` (the tuned gains of ``default_gains.toml``, optionally ``NAME:KEY=VALUE,...``) or
``sb3:PATH``. Like :func:`gimbal_gym.policies.rollout`, every classical law adopts the
scenario's u_max and control period and PPC its rate envelope, so the export runs with
the constants the original runs with on that scenario.

An SB3 agent is exported from its files: VecNormalize's observation mean, variance, epsilon
and clip, the actor's layers (PPO and PPO-Lagrangian: the Gaussian mean, SB3's
deterministic action; SAC: tanh of the mean), the clip to [-1, 1], and, when its
``train.json`` trained it with ``residual = "pid"``, the residual PID (the gains the
scenario gives it, :func:`gimbal_gym._common.with_residual_gains`) and the composition
``clip(u_PID / u_max + residual_scale a, -1, 1)`` of ``task/action.rs``. The exported
controller therefore outputs the normalized voltage u / u_max that the *plain* task
(``residual = "none"``) applies, and it writes its own last command into the observation's
``previous_action`` fields, which is what the residual task shows the agent there.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import _core
from gimbal_gym.agents import Agent, load_agent, read_agent_files
from gimbal_gym.envs import new_env_batch
from gimbal_gym.export import ExportError
from gimbal_gym.policies import POLICIES, ReferencePolicy

__all__ = ["Classical", "Controller", "Mlp", "controller_of", "scenario_of"]

#: Observation indices of the previous action of each axis (observation.rs: 7 a + 6).
PREVIOUS_ACTION = (6, 13)
#: Index of the time since reset (observation.rs's TIME).
TIME = 14


def scenario_of(scenario: str | os.PathLike[str], overrides: dict[str, Any]) -> dict[str, Any]:
    """The scenario in effect for ``scenario`` with ``overrides`` (bad names and values
    raise the core's errors here)."""
    batch = new_env_batch(
        scenario, overrides, num_envs=1, num_threads=1, autoreset="same_step", seed=0
    )
    s = dict(batch.scenario)
    s["obs_dim"] = int(batch.obs_dim)
    return s


@dataclass
class Classical:
    """A classical law (``kind`` in pid, adrc, pid-ff, ppc) with its parameters in effect."""

    kind: str
    label: str
    params: dict[str, float]
    dt: float
    obs_dim: int
    #: The scenario (name or path) whose u_max, period and envelope it adopted.
    scenario: str
    #: Scenario overrides the law needs (pid-ff: the privileged carrier rate).
    overrides: dict[str, Any] = field(default_factory=dict)
    #: The nominal Table 1 plant (pid-ff's feed-forward inverts it), by symbol.
    plant: dict[str, float] = field(default_factory=dict)

    @property
    def u_max(self) -> float:
        return float(self.params["u_max"])

    def original(self) -> ReferencePolicy:
        """The Rust policy with the same parameters (state reset on time 0)."""
        cls: Any = POLICIES[self.kind]
        if self.kind == "ppc":
            return cls(**self.params)
        return cls(dt=self.dt, **self.params)


@dataclass
class Mlp:
    """An SB3 MLP actor with its observation normalization and action composition."""

    label: str
    algo: str
    #: (weight (out, in), bias (out,)) per layer, float32, the last one the action head.
    layers: list[tuple[NDArray[np.float32], NDArray[np.float32]]]
    #: Hidden-layer activation: "tanh" or "relu".
    activation: str
    #: SAC's squashing: tanh of the head's output.
    squash: bool
    #: VecNormalize: mean and sqrt(var + epsilon) per observation entry (float64), clip.
    obs_mean: NDArray[np.float64] | None
    obs_std: NDArray[np.float64] | None
    clip_obs: float
    dt: float
    u_max: float
    obs_dim: int
    #: The scenario (name or path) it is exported for.
    scenario: str
    #: The residual PID's parameters (with the scenario's u_max) and residual_scale, or None.
    residual_pid: dict[str, float] | None
    residual_scale: float
    #: The overrides the agent was trained with (the original runs with them).
    train_overrides: dict[str, Any]
    agent: Agent

    @property
    def kind(self) -> str:
        return "mlp"


Controller = Classical | Mlp


def controller_of(
    text: str,
    scenario: str | os.PathLike[str] | None = None,
    overrides: dict[str, Any] | None = None,
) -> Controller:
    """The controller named ``text`` as it runs on ``scenario`` (default: paper-step-dr for
    a classical law, the scenario an agent was trained on).

    Raises:
        ExportError: an unknown name, bad parameters, or an agent that cannot be exported.
        AgentError: a missing or unreadable agent.
    """
    overrides = dict(overrides or {})
    name = text.strip()
    kind, colon, assignments = name.lower().partition(":")
    if kind in POLICIES:
        return _classical(
            kind, assignments if colon else "", scenario or "paper-step-dr", overrides
        )
    if kind == "sb3" and name[4:]:
        return _mlp(name[4:], scenario, overrides)
    raise ExportError(
        f"--policy {text!r}: expected {', '.join(POLICIES)} or sb3:PATH (a directory "
        "written by `gimbal-gym train`)"
    )


def _classical(
    kind: str, assignments: str, scenario: str | os.PathLike[str], overrides: dict[str, Any]
) -> Classical:
    cls: Any = POLICIES[kind]
    params: dict[str, float] = {}
    for item in filter(None, assignments.split(",")):
        key, eq, value = item.partition("=")
        try:
            params[key.strip()] = float(value) if eq else float("nan")
        except ValueError:
            raise ExportError(
                f"--policy {kind}:{assignments}: {item!r} is not KEY=NUMBER"
            ) from None
    merged = {**cls.scenario_overrides, **overrides}
    s = scenario_of(scenario, merged)
    try:
        policy = cls(**params)
    except _core.GimbalError as e:
        raise ExportError(f"--policy {kind}: {e}") from e
    p = policy.params
    p["u_max"] = float(s["u_max"])
    if kind == "ppc":
        p.update({k: float(s[k]) for k in ("kappa1", "theta1", "h_inf1", "delta1")})
    if p.get("secant_limit", 0.0) != 0.0:
        raise ExportError("--policy pid: the coupled gimbal's secant correction has no export")
    plant = _core.Simulator(1, float(s["dt"])).plant_params(0) if kind == "pid-ff" else {}
    return Classical(
        kind=kind,
        label=cls.label,
        params=p,
        dt=float(s["dt"]),
        obs_dim=int(s["obs_dim"]),
        scenario=os.fspath(scenario),
        overrides=dict(cls.scenario_overrides),
        plant=dict(plant),
    )


def _mlp(path: str, scenario: str | os.PathLike[str] | None, overrides: dict[str, Any]) -> Mlp:
    files = read_agent_files(path)
    agent = load_agent(files)
    record = files.train_record or {}
    train_overrides = dict(record.get("overrides", {}))
    scenario = scenario or str(record.get("scenario", "paper-step-dr"))
    s = scenario_of(scenario, {**train_overrides, **overrides})
    agent.check(int(s["obs_dim"]))
    if s["action_mode"] != "absolute" or float(s["amplifier_dead_zone"]) != 0.0:
        raise ExportError(
            f"sb3 agent {agent.name!r}: only absolute actions without an amplifier model are "
            "exported"
        )
    if agent.algo in ("RECURRENT-PPO",):
        raise ExportError(f"sb3 agent {agent.name!r}: recurrent policies have no export")
    policy = agent._model.policy
    if hasattr(policy, "actor") and hasattr(policy.actor, "latent_pi"):  # SAC, TQC, CrossQ
        body, head, squash = policy.actor.latent_pi, policy.actor.mu, True
    elif hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO, A2C
        if getattr(policy, "squash_output", False):
            raise ExportError(f"sb3 agent {agent.name!r}: gSDE squashing has no export")
        body, head, squash = policy.mlp_extractor.policy_net, policy.action_net, False
    else:
        raise ExportError(f"sb3 agent {agent.name!r}: {type(policy).__name__} has no export")
    layers, activations = [], set()
    for module in [*list(body), head]:
        kind = type(module).__name__
        if kind == "Linear":
            w = module.weight.detach().cpu().numpy().astype(np.float32)
            b = module.bias.detach().cpu().numpy().astype(np.float32)
            layers.append((w, b))
        elif kind in ("Tanh", "ReLU"):
            activations.add(kind.lower())
        else:
            raise ExportError(f"sb3 agent {agent.name!r}: layer {kind} has no export")
    if len(activations) > 1:
        raise ExportError(f"sb3 agent {agent.name!r}: mixed activations {sorted(activations)}")
    norm = agent._normalization
    mean = std = None
    clip = float("inf")
    if norm is not None and getattr(norm, "norm_obs", True):
        mean = np.asarray(norm.obs_rms.mean, dtype=np.float64)
        std = np.sqrt(np.asarray(norm.obs_rms.var, dtype=np.float64) + float(norm.epsilon))
        clip = float(norm.clip_obs)
    if s["residual"] not in ("none", "pid"):
        # The export folds in a residual PID only; without this the residual law would
        # silently be left out of the exported controller.
        raise ExportError(
            f"sb3 agent {agent.name!r} was trained with residual = {s['residual']!r}: only "
            "agents with residual = 'none' or 'pid' can be exported"
        )
    extra = [k for k in ("relative_rate", "adrc_states") if s.get(k)] + (
        ["history"] if s.get("history") else []
    )
    if extra:
        raise ExportError(
            f"sb3 agent {agent.name!r} observes {', '.join(extra)}, fields that the task computes "
            "(a base gyro, an ADRC observer, past observations) and an export does not: agents "
            "with these options have no export"
        )
    residual = None
    if s["residual"] == "pid":
        residual = {k: float(v) for k, v in s["residual_pid"].items()}
        residual["u_max"] = float(s["u_max"])
    return Mlp(
        label=agent.label,
        algo=agent.algo,
        layers=layers,
        activation=activations.pop() if activations else "tanh",
        squash=squash,
        obs_mean=mean,
        obs_std=std,
        clip_obs=clip,
        dt=float(s["dt"]),
        u_max=float(s["u_max"]),
        obs_dim=int(s["obs_dim"]),
        scenario=os.fspath(scenario),
        residual_pid=residual,
        residual_scale=float(s["residual_scale"]),
        train_overrides=train_overrides,
        agent=agent,
    )
