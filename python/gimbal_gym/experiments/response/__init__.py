"""``gimbal-gym response``: disturbance isolation, tracking and loop gain against frequency
and amplitude (:mod:`gimbal_gym.response`) for any policy ``evaluate`` takes, into a
directory of tables and figures; and ``gimbal-gym robustness`` (:mod:`.robustness`).

Into ``out``: ``response.json`` (the command, the settings, every policy's curves: per
frequency and amplitude the mean, best and worst over plants and axes, and the wall time
of each sweep), ``isolation.md`` (isolation degree and |LOS/w| at the ``table``
frequencies for each amplitude), ``margins.md`` (gain and phase margins and crossovers,
median and worst over plants and axes; tracking bandwidth and resonance peak),
``isolation.png``, ``tracking.png``, ``loop.png`` (Bode-style, every policy overlaid: mean
line, band from best to worst plant) and ``amplitude.png`` (isolation and tracking
against amplitude at the ``table`` frequencies).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gimbal_gym import __version__, provenance, response
from gimbal_gym.experiments.comparison import PolicySpec, parse_policies, policy_overrides
from gimbal_gym.experiments.response.plots import plot_amplitude, plot_bode
from gimbal_gym.experiments.response.report import curves, isolation_table, margins_table
from gimbal_gym.experiments.settings import SettingsError, check_output_dir, check_scenario
from gimbal_gym.policies import POLICIES

__all__ = [
    "ResponseConfig",
    "factory_of",
    "parse_floats",
    "parse_sweep",
    "run",
    "run_overrides",
]


@dataclass
class ResponseConfig:
    """``gimbal-gym response``'s settings (its options, parsed)."""

    scenario: str
    policies: list[str]
    out: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    kinds: list[str] = field(default_factory=lambda: list(response.KINDS))
    #: Hz of the isolation and tracking sweeps (with ``by_amplitude``: the fixed ones).
    frequencies: list[float] = field(default_factory=list)
    #: Hz of the loop-gain sweep (ignored with ``by_amplitude``).
    loop_frequencies: list[float] = field(default_factory=list)
    #: Per kind, the amplitudes: carrier rate (rad/s), reference (rad/s), injection (V).
    amplitudes: dict[str, list[float]] = field(default_factory=dict)
    by_amplitude: bool = False
    friction_off: bool = False
    #: Frequencies (Hz) of isolation.md's columns.
    table: list[float] = field(default_factory=lambda: [1.0, 10.0, 50.0])
    plants: int = 100
    seed: int = 0
    num_threads: int | None = None
    plots: bool = True
    command: str = "gimbal-gym response"


def parse_sweep(text: str) -> list[float]:
    """``LOW:HIGH:COUNT`` (log-spaced, Hz) or a comma list of numbers."""
    try:
        if ":" in text:
            low, high, count = text.split(":")
            return response.log_frequencies(float(low), float(high), int(count)).tolist()
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(
            f"expected LOW:HIGH:COUNT (log-spaced) or V1,V2,... numbers, got {text!r}"
        ) from None


def parse_floats(text: str) -> list[float]:
    """A comma list of numbers."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(f"expected comma-separated numbers, got {text!r}") from None


def factory_of(spec: PolicySpec, scenario: dict[str, Any]) -> Callable[[], Callable[[Any], Any]]:
    """Fresh controllers of ``spec``: a reference policy adopting ``scenario``'s u_max
    (and PPC its envelope), the agent, or a new instance of your own controller."""
    if spec.kind == "sb3":
        return spec.agent
    if spec.kind == "python":
        return spec.python_policy
    return response.reference_factory(spec.kind, spec.params, spec.task, scenario)


def run_overrides(spec: PolicySpec, overrides: dict[str, Any]) -> dict[str, Any]:
    """The scenario options ``spec`` runs with (:func:`policy_overrides`), plus what its law
    reads unless given (a policy's ``scenario_overrides``: PID-FF's privileged
    observation), as :func:`gimbal_gym.policies.rollout` adds them."""
    own = policy_overrides(spec, overrides)
    if spec.kind in POLICIES:
        return {**POLICIES[spec.kind].scenario_overrides, **own}
    if spec.kind == "python":
        return {**getattr(spec.python_policy(), "scenario_overrides", {}), **own}
    return own


def validate(config: ResponseConfig) -> tuple[list[PolicySpec], dict[str, Any]]:
    """The policies and the scenario overrides in effect, every input checked before any
    work (a bad one raises its documented error)."""
    if config.seed < 0:
        raise SettingsError(f"--seed must be >= 0, got {config.seed}")
    bad = [k for k in config.kinds if k not in response.KINDS]
    if bad or not config.kinds:
        raise SettingsError(f"--measure: expected some of {list(response.KINDS)}, got {bad}")
    overrides = dict(config.overrides)
    if config.friction_off:
        overrides = {**response.friction_off(), **overrides}
    _, obs_dim = check_scenario(config.scenario, overrides)
    specs = parse_policies(config.policies, obs_dim, config.scenario, False, overrides, config.seed)
    check_output_dir(config.out)
    return specs, overrides


def sweep_all(
    specs: Sequence[PolicySpec],
    config: ResponseConfig,
    overrides: dict[str, Any],
    sweeps: dict[str, list[float]],
    log: Callable[[str], Any],
    progress: Callable[..., Any] | None,
) -> dict[str, dict[str, response.Response]]:
    """Every policy's response of every kind, over ``sweeps[kind]`` (Hz)."""
    results: dict[str, dict[str, response.Response]] = {}
    for spec in specs:
        own = run_overrides(spec, overrides)
        check_scenario(config.scenario, own)
        scenario = response.scenario_in_effect(config.scenario, own)
        make = factory_of(spec, scenario)
        results[spec.label] = {}
        for kind in config.kinds:
            r = response.measure(
                kind,
                make,
                config.scenario,
                own,
                frequencies=sweeps[kind],
                amplitudes=config.amplitudes[kind],
                plants=config.plants,
                seed=config.seed,
                num_threads=config.num_threads,
                progress=progress,
            )
            results[spec.label][kind] = r
            log(
                f"{spec.label} {kind}: {len(sweeps[kind])} frequencies x "
                f"{len(config.amplitudes[kind])} amplitudes x {config.plants} plants in "
                f"{r.seconds:.1f} s"
            )
    return results


def run(
    config: ResponseConfig,
    log: Callable[[str], Any] = print,
    progress: Callable[..., Any] | None = None,
) -> list[str]:
    """Measures and writes everything into ``config.out``; returns the files written."""
    specs, overrides = validate(config)
    out = Path(config.out)
    kinds = config.kinds
    sweeps = {k: config.frequencies for k in kinds}
    if "loop" in kinds and not config.by_amplitude:
        sweeps["loop"] = config.loop_frequencies
    results = sweep_all(specs, config, overrides, sweeps, log, progress)
    record = {
        "command": config.command,
        "gimbal_gym": __version__,
        "scenario": config.scenario,
        "overrides": overrides,
        "plants": config.plants,
        "seed": config.seed,
        "policies": [{"policy": s.text, "label": s.label, **s.identity} for s in specs],
        "results": {
            label: {kind: curves(r) for kind, r in by.items()} for label, by in results.items()
        },
        "settings": {
            label: {kind: r.settings for kind, r in by.items()} for label, by in results.items()
        },
    }
    (out / "response.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    header = f"{provenance.line(config.command)}\n\n"
    written = ["response.json"]
    if "isolation" in kinds:
        at = config.table if not config.by_amplitude else config.frequencies
        text = header + isolation_table(results, at)
        (out / "isolation.md").write_text(text + "\n", encoding="utf-8")
        log(text)
        written.append("isolation.md")
    if "loop" in kinds or "tracking" in kinds:
        text = header + margins_table(results)
        (out / "margins.md").write_text(text + "\n", encoding="utf-8")
        log(text)
        written.append("margins.md")
    if config.plots:
        if config.by_amplitude:
            plot_amplitude(results, out / "amplitude.png")
            written.append("amplitude.png")
        else:
            for kind in kinds:
                plot_bode(results, kind, out / f"{kind}.png")
                written.append(f"{kind}.png")
    log(f"wrote {', '.join(written)} into {out}")
    return written
