"""``gimbal-gym reproduce``: the seed paper's experiments rerun over many instances at once.

Each experiment runs PPC and PID (the tuned defaults of ``default_gains.toml``) with
batched Rust rollouts (:func:`gimbal_gym.policies.rollout`) and writes, into ``--out``:

* ``metrics.csv`` and ``metrics.md``: per experiment and policy, the mean and worst case
  over every (instance, axis) of overshoot, settling time, steady-state error, RMSE, ITAE,
  isolation, breach rate (whole run and after the transient), largest |e|/bound, RMS and
  peak voltage;
* ``<experiment>.png``: the rate error of PPC and PID, median and 5-95 % band over
  instances and axes, with the task envelope +-delta1 h1(t);
* ``report.md``: the paper's claims one by one, each with its numbers and verdict;
* ``isolation.png``: the isolation degree of PPC, PID and ADRC against carrier frequency
  at two amplitudes (:func:`isolation_section`), the paper's "more than 95 %" across
  frequency.

Experiments (the paper's Fig. 5-7, plus the control-period evidence):

* ``fig5``: ``paper-step`` (nominal plant). Its disturbance sin(3t - 0.5) has a fixed phase,
  so all nominal instances would be identical; to get a spread this experiment draws the
  disturbance phase per instance and axis uniformly over a full period [-pi, pi] (the
  phase of the carrier's motion when the step is commanded is arbitrary in practice).
* ``fig5-paper``: ``paper-step`` exactly as the paper (phase -0.5), two instances, checked
  to be identical.
* ``fig6``: ``paper-step-dr`` (50 % perturbation of 1/J_L, C_m C_e / L_a, R_a / L_a).
* ``fig7``: ``paper-sine-dr`` (0.5 Hz sine reference, disturbance cos 3t, 50 % perturbation).
* ``fig5-0.1ms``: ``fig5`` at a 0.1 ms control period (``dt=1e-4``) with fewer instances,
  for PPC with the tuned gains, PPC with the core's hand-designed operating-point gains
  and PID: the evidence for why PPC fails at the paper's 1 ms; ``fig5-paper-0.1ms``
  the same for the exact paper set-up (one instance).
"""

from __future__ import annotations

import csv
import datetime
import math
import os
import platform
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import __version__, _core, provenance
from gimbal_gym.experiments.feasibility import control_period_analysis, least_gain_factor
from gimbal_gym.figures import pyplot
from gimbal_gym.metrics import TRANSIENT_SECONDS as TRANSIENT
from gimbal_gym.metrics import rollout_metrics, summarize
from gimbal_gym.policies import DEFAULT_GAINS_PATH, POLICIES, PPC, ReferencePolicy, Rollout, rollout

#: Metrics in the tables: (key, heading, unit, format, which way is worse).
COLUMNS: tuple[tuple[str, str, str, str, str], ...] = (
    ("overshoot", "overshoot", "%", ".3g", "max"),
    ("settling_time", "settling time", "s", ".3g", "max"),
    ("steady_state_error", "steady-state error", "% of amplitude", ".3g", "max"),
    ("rmse", "RMSE", "rad/s", ".3g", "max"),
    ("itae", "ITAE", "rad·s", ".3g", "max"),
    ("isolation_pct", "isolation", "%", ".4g", "min"),
    ("breach_rate", "breach rate", "fraction of samples", ".3g", "max"),
    ("late_breach_rate", f"breach rate after {TRANSIENT:g} s", "fraction of samples", ".3g", "max"),
    ("max_normalized_error", "max abs(e)/bound", "-", ".3g", "max"),
    (
        "late_max_normalized_error",
        f"max abs(e)/bound after {TRANSIENT:g} s",
        "-",
        ".3g",
        "max",
    ),
    ("rms_voltage", "RMS voltage", "V", ".3g", "max"),
    ("peak_voltage", "peak voltage", "V", ".3g", "max"),
)


@dataclass
class Experiment:
    """One scenario, the policies run on it, and its instances."""

    name: str
    title: str
    scenario: str
    num_envs: int
    overrides: dict[str, Any] = field(default_factory=dict)
    policies: tuple[str, ...] = ("PPC", "PID")


@dataclass
class Result:
    """Metrics and error bands of one policy on one experiment."""

    experiment: Experiment
    policy: str
    params: dict[str, float]
    summary: dict[str, dict[str, float]]
    time: NDArray[np.float64]
    bound: NDArray[np.float64]
    band: NDArray[np.float64]  # (3, T): 5 %, 50 %, 95 % of e1 over instances and axes
    seconds: float
    identical_instances: bool
    detail: dict[str, float]  # instance 0, pitch: see first_instance_detail


def experiments(num_envs: int, fine_envs: int, seconds: float | None) -> list[Experiment]:
    """The experiments of the module docs."""
    length = {} if seconds is None else {"episode_seconds": seconds}
    spread = {"disturbance_phase": {"min": -math.pi, "max": math.pi}}
    return [
        Experiment(
            "fig5",
            "Fig. 5: unit step, nominal plant, disturbance sin(3t + phi), phi ~ U[-pi, pi]",
            "paper-step",
            num_envs,
            {**spread, **length},
        ),
        Experiment(
            "fig5-paper",
            "Fig. 5 exactly: unit step, nominal plant, disturbance sin(3t - 0.5)",
            "paper-step",
            2,
            dict(length),
        ),
        Experiment(
            "fig6",
            "Fig. 6: unit step, 50 % perturbation, disturbance sin(3t - 0.5)",
            "paper-step-dr",
            num_envs,
            dict(length),
        ),
        Experiment(
            "fig7",
            "Fig. 7: 0.5 Hz sine reference, 50 % perturbation, disturbance cos(3t)",
            "paper-sine-dr",
            num_envs,
            dict(length),
        ),
        Experiment(
            "fig5-0.1ms",
            "Fig. 5 spread at a 0.1 ms control period (dt = 1e-4 s)",
            "paper-step",
            fine_envs,
            {**spread, **length, "dt": 1e-4},
            ("PPC", "PPC hand-designed", "PID"),
        ),
        Experiment(
            "fig5-paper-0.1ms",
            "Fig. 5 exactly (disturbance sin(3t - 0.5)) at a 0.1 ms control period",
            "paper-step",
            1,
            {**length, "dt": 1e-4},
            ("PPC", "PPC hand-designed", "PID"),
        ),
    ]


def make_policy(label: str, dt: float) -> ReferencePolicy:
    """The policy labelled ``label`` (``PPC``, ``PID``, ``ADRC``, ``PID-FF``: the tuned
    defaults), or the core's hand-designed PPC (``PPC hand-designed``)."""
    if label == "PPC hand-designed":
        # Gain names only: mypy cannot know that no key is num_envs or obs_dim.
        return PPC(**_core.PpcPolicy(1).params)  # type: ignore[arg-type]
    for cls in POLICIES.values():
        if cls.label == label:
            return cls() if cls is PPC else cls(dt=dt)
    raise ValueError(f"unknown policy {label!r}")


def first_instance_detail(run: Rollout) -> dict[str, float]:
    """Of instance 0, pitch axis: the largest |e1|/bound over [0.5, 1.5) s and from 1.5 s
    on, the first breach at t >= 0.5 s, and the first sign change at t >= 0.5 s of the
    relative rate v = x1 + w (where the bearing sticks or reverses: Stribeck friction)."""
    t = run.time[:, 0]
    nu = np.abs(run.signals["rate_error"][:, 0, 0]) / run.bound()[:, 0]
    early = (t >= TRANSIENT) & (t < 1.5)
    after = t >= 1.5

    def first(mask: NDArray[np.bool_]) -> float:
        idx = np.flatnonzero(mask)
        return float(t[idx[0]]) if idx.size else math.nan

    v = run.signals["rate"][:, 0, 0] + run.signals["carrier_rate"][:, 0, 0]
    crossing = np.r_[False, np.sign(v[1:]) != np.sign(v[:-1])]
    return {
        "max_nu_0.5_1.5": float(nu[early].max()) if early.any() else math.nan,
        "max_nu_after_1.5": float(nu[after].max()) if after.any() else math.nan,
        "first_late_breach": first((nu >= 1.0) & (t >= TRANSIENT)),
        "first_late_v_crossing": first(crossing & (t >= TRANSIENT)),
    }


def evaluate(exp: Experiment, policy_name: str, seed: int, num_threads: int | None) -> Result:
    """Run one policy on one experiment and reduce it to metrics and bands."""
    started = time.perf_counter()
    dt = float(exp.overrides.get("dt", 1e-3))
    policy = make_policy(policy_name, dt)
    run = rollout(
        policy,
        exp.scenario,
        num_envs=exp.num_envs,
        seed=seed,
        num_threads=num_threads,
        fields=("rate_error", "reference", "rate", "voltage", "carrier_rate"),
        **exp.overrides,
    )
    m = rollout_metrics(run)
    summary = {key: summarize(m[key], worst) for key, _, _, _, worst in COLUMNS}
    e1 = run.signals["rate_error"].reshape(run.steps, -1)
    band = np.percentile(e1, [5.0, 50.0, 95.0], axis=1)
    first = run.signals["rate"][:, :1, :]
    identical = bool(
        np.array_equal(np.broadcast_to(first, run.signals["rate"].shape), run.signals["rate"])
    )
    return Result(
        experiment=exp,
        policy=policy_name,
        params=run.params,
        summary=summary,
        time=run.time[:, 0].copy(),
        bound=run.bound()[:, 0].copy(),
        band=band,
        seconds=time.perf_counter() - started,
        identical_instances=identical,
        detail=first_instance_detail(run),
    )


def default_gains_search() -> dict[str, Any]:
    """The ``[search]`` table of the shipped gains file (empty without the file)."""
    try:
        with open(DEFAULT_GAINS_PATH, "rb") as f:
            return dict(tomllib.load(f).get("search", {}))
    except FileNotFoundError:
        return {}


def fmt(value: float, spec: str) -> str:
    """A number for the tables; NaN as an em dash."""
    return "—" if math.isnan(value) else format(value, spec)


def write_tables(
    results: Sequence[Result], out: Path, command: str = "gimbal-gym reproduce"
) -> str:
    """metrics.csv (with its provenance sidecar) and metrics.md, each recording
    ``command``; returns the markdown (without that record: report.md has its own)."""
    with open(out / "metrics.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        header = ["experiment", "scenario", "policy", "instances"]
        for key, *_ in COLUMNS:
            header += [f"{key}_mean", f"{key}_worst"]
        header.append("settling_time_unsettled_fraction")
        writer.writerow(header)
        for r in results:
            row: list[Any] = [
                r.experiment.name,
                r.experiment.scenario,
                r.policy,
                r.experiment.num_envs,
            ]
            for key, *_ in COLUMNS:
                row += [f"{r.summary[key]['mean']:.6g}", f"{r.summary[key]['worst']:.6g}"]
            row.append(f"{r.summary['settling_time']['nan_fraction']:.6g}")
            writer.writerow(row)
    provenance.write_sidecar(out / "metrics.csv", command)
    lines: list[str] = []
    for exp_name in dict.fromkeys(r.experiment.name for r in results):
        rows = [r for r in results if r.experiment.name == exp_name]
        exp = rows[0].experiment
        lines.append(f"### {exp.name}: {exp.title}")
        lines.append("")
        lines.append(
            f"Scenario `{exp.scenario}`, {exp.num_envs} instances x 2 axes"
            + (f", overrides `{exp.overrides}`" if exp.overrides else "")
            + ". Each cell is mean / worst over instances and axes (worst = largest, or "
            "smallest for isolation)."
        )
        lines.append("")
        lines.append("| metric | unit | " + " | ".join(r.policy for r in rows) + " |")
        lines.append("|---|---|" + "---|" * len(rows))
        for key, heading, unit, spec, _ in COLUMNS:
            cells = []
            for r in rows:
                s = r.summary[key]
                cell = f"{fmt(s['mean'], spec)} / {fmt(s['worst'], spec)}"
                if key == "settling_time" and s["nan_fraction"] > 0:
                    cell += f" ({100 * s['nan_fraction']:.0f} % never settle)"
                cells.append(cell)
            lines.append(f"| {heading} | {unit} | " + " | ".join(cells) + " |")
        lines.append("")
    text = "\n".join(lines)
    record = provenance.line(command)
    (out / "metrics.md").write_text(f"{record}\n\n{text}\n", encoding="utf-8")
    return text


def plot(results: Sequence[Result], out: Path) -> list[str]:
    """One PNG per experiment; returns the file names."""
    plt = pyplot()

    names = []
    for exp_name in dict.fromkeys(r.experiment.name for r in results):
        rows = [r for r in results if r.experiment.name == exp_name]
        fig, axes = plt.subplots(len(rows), 2, figsize=(10, 2.6 * len(rows)), squeeze=False)
        for (left, right), r in zip(axes, rows, strict=True):
            t, (p5, p50, p95) = r.time, r.band
            for ax, window in ((left, t < TRANSIENT), (right, t >= TRANSIENT)):
                if not window.any():
                    ax.set_visible(False)
                    continue
                tw = t[window]
                ax.fill_between(
                    tw, p5[window], p95[window], color="C0", alpha=0.3, linewidth=0, label="5-95 %"
                )
                ax.plot(tw, p50[window], color="C0", linewidth=0.8, label="median")
                ax.plot(tw, r.bound[window], color="C3", linewidth=1.0, label="envelope")
                ax.plot(tw, -r.bound[window], color="C3", linewidth=1.0)
                if ax is left:
                    limit = 1.5
                else:
                    steady = float(r.bound[window].min())
                    spread = float(np.max(np.abs([p5[window], p95[window]])))
                    limit = max(3.0 * steady, 1.1 * spread)
                ax.set_ylim(-limit, limit)
                ax.set_xlabel("t (s)")
                ax.grid(alpha=0.3)
            left.set_ylabel(f"{r.policy}\ne1 (rad/s)")
            left.set_title("transient, t < 0.5 s", fontsize=9)
            right.set_title("after 0.5 s", fontsize=9)
        axes[0][1].legend(loc="upper right", fontsize=7)
        exp = rows[0].experiment
        fig.suptitle(f"{exp.title}\n{exp.num_envs} instances x 2 axes", fontsize=10)
        fig.tight_layout()
        name = f"{exp_name}.png"
        fig.savefig(out / name, dpi=80)
        plt.close(fig)
        names.append(name)
    return names


def by(results: Sequence[Result], experiment: str, policy: str) -> Result:
    """The result of ``policy`` on ``experiment``."""
    for r in results:
        if r.experiment.name == experiment and r.policy == policy:
            return r
    raise KeyError((experiment, policy))


def claims(results: Sequence[Result]) -> list[str]:
    """The report's verdicts, one markdown block per claim of the paper."""

    def s(exp: str, pol: str, key: str) -> dict[str, float]:
        return by(results, exp, pol).summary[key]

    blocks = []
    # 1. Smaller overshoot and tracking error than PID (Fig. 5).
    os_ppc, os_pid = s("fig5", "PPC", "overshoot"), s("fig5", "PID", "overshoot")
    rm_ppc, rm_pid = s("fig5", "PPC", "rmse"), s("fig5", "PID", "rmse")
    it_ppc, it_pid = s("fig5", "PPC", "itae"), s("fig5", "PID", "itae")
    holds = (
        os_ppc["mean"] < os_pid["mean"]
        and rm_ppc["mean"] < rm_pid["mean"]
        and it_ppc["mean"] < it_pid["mean"]
    )
    blocks.append(
        f'**1. "Smaller overshoot and smaller tracking error than PID" (Fig. 5): '
        f"{'HOLDS' if holds else 'FAILS'}.** On `fig5`, mean / worst over instances: "
        f"overshoot PPC {os_ppc['mean']:.3g} / {os_ppc['worst']:.3g} % vs PID "
        f"{os_pid['mean']:.3g} / {os_pid['worst']:.3g} %; RMSE PPC {rm_ppc['mean']:.3g} / "
        f"{rm_ppc['worst']:.3g} rad/s vs PID {rm_pid['mean']:.3g} / {rm_pid['worst']:.3g} "
        f"rad/s; ITAE PPC {it_ppc['mean']:.3g} vs PID {it_pid['mean']:.3g} rad·s."
        + (
            ""
            if holds
            else " PPC's error is the relay cycle described below, not a tracking response."
        )
    )
    # 2. Steady deviation no more than 3 % under 50 % perturbation (Fig. 6).
    ss_ppc, ss_pid = s("fig6", "PPC", "steady_state_error"), s("fig6", "PID", "steady_state_error")
    holds = ss_ppc["worst"] <= 3.0
    blocks.append(
        f'**2. "Steady deviation no more than 3 % under 50 % perturbation" (Fig. 6): '
        f"{'HOLDS' if holds else 'FAILS'} for PPC.** Steady-state error (max |e| over the "
        f"last second, % of the 1 rad/s step) on `fig6`: PPC mean {ss_ppc['mean']:.3g} %, "
        f"worst {ss_ppc['worst']:.3g} %; PID mean {ss_pid['mean']:.3g} %, worst "
        f"{ss_pid['worst']:.3g} % ({'within' if ss_pid['worst'] <= 3 else 'above'} 3 %)."
    )
    # 3. More than 95 % isolation (Fig. 7).
    is_ppc, is_pid = s("fig7", "PPC", "isolation_pct"), s("fig7", "PID", "isolation_pct")
    verdict = (
        "NOT MEASURED (run shorter than a disturbance period)"
        if math.isnan(is_ppc["worst"])
        else "HOLDS"
        if is_ppc["worst"] > 95.0
        else "FAILS"
    )
    blocks.append(
        f'**3. "More than 95 % isolation of the disturbance" (Fig. 7): '
        f"{verdict} for PPC.** Isolation at 3 rad/s, 100 (1 - "
        f"|E1(3)|/|W(3)|), measured on the rate error over the last two disturbance "
        f"periods of `fig7`: PPC mean {is_ppc['mean']:.4g} %, worst {is_ppc['worst']:.4g} %; "
        f"PID mean {is_pid['mean']:.4g} %, worst {is_pid['worst']:.4g} %."
    )
    # 4. Errors within the prescribed bounds (all experiments).
    parts = []
    all_hold = True
    for exp in ("fig5", "fig6", "fig7"):
        b = s(exp, "PPC", "breach_rate")
        late = s(exp, "PPC", "late_breach_rate")
        pid = s(exp, "PID", "breach_rate")
        all_hold &= b["worst"] == 0.0
        parts.append(
            f"`{exp}` PPC {b['mean']:.3g} (after 0.5 s {late['mean']:.3g}, worst "
            f"{late['worst']:.3g}), PID {pid['mean']:.3g} (worst {pid['worst']:.3g})"
        )
    blocks.append(
        f'**4. "Errors within the prescribed bounds" (Fig. 6, 7): '
        f"{'HOLDS' if all_hold else 'FAILS'} for PPC.** Fraction of samples outside "
        f"|e1| < delta1 h1(t), mean over instances: " + "; ".join(parts) + "."
    )
    return blocks


def report(
    results: Sequence[Result],
    tables: str,
    figures: Sequence[str],
    out: Path,
    command: str,
    elapsed: float,
) -> None:
    """Write report.md."""
    search = default_gains_search()
    fine_ppc = by(results, "fig5-0.1ms", "PPC")
    fine_hand = by(results, "fig5-0.1ms", "PPC hand-designed")
    fine_pid = by(results, "fig5-0.1ms", "PID")
    coarse = by(results, "fig5", "PPC")
    paper = by(results, "fig5-paper", "PPC")
    hand_paper = by(results, "fig5-paper-0.1ms", "PPC hand-designed").detail
    steady = float(coarse.bound[-1])
    a = control_period_analysis(steady, 1e-3)
    a_fine = control_period_analysis(steady, 1e-4)

    def row(label: str, r: Result) -> str:
        sm = r.summary
        return (
            f"| {label} | {r.experiment.num_envs} | "
            f"{fmt(sm['late_max_normalized_error']['mean'], '.3g')}"
            f" / {fmt(sm['late_max_normalized_error']['worst'], '.3g')} | "
            f"{fmt(sm['late_breach_rate']['mean'], '.3g')} / "
            f"{fmt(sm['late_breach_rate']['worst'], '.3g')} | "
            f"{fmt(sm['steady_state_error']['mean'], '.3g')} / "
            f"{fmt(sm['steady_state_error']['worst'], '.3g')} | "
            f"{fmt(sm['rmse']['mean'], '.3g')} | {fmt(sm['rms_voltage']['mean'], '.3g')} |"
        )

    ppc_gains = ", ".join(f"{k} = {v:.4g}" for k, v in coarse.params.items())
    pid_gains = ", ".join(f"{k} = {v:.4g}" for k, v in by(results, "fig5", "PID").params.items())
    hand = ", ".join(
        f"{k} = {v:.4g}" for k, v in fine_hand.params.items() if k in ("k1", "k2", "h_inf2")
    )
    lines = [
        "# Reproducing the seed paper with gimbal-gym",
        "",
        f"Generated by `{command}` (gimbal-gym {__version__}, "
        f"{datetime.date.today().isoformat()}, {os.cpu_count()} CPUs, "
        f"{platform.python_implementation()} {platform.python_version()}, {elapsed:.0f} s). "
        "Every number below is computed by that command; nothing is typed in by hand.",
        "",
        "The paper (Wang et al., *Prescribed Performance Control for Two-axis Optronic "
        "Stabilized Platform*) simulates one nominal or perturbed plant per figure at a 1 ms "
        "step. Here every experiment is a batch of instances x 2 axes (pitch, yaw) run by "
        "Rust rollouts, and each claim is checked on the mean and the worst case.",
        "",
        "## Set-up",
        "",
        f"* **PPC** (docs/design.md section 2, the paper's eq. 14-15): {ppc_gains}. The rate "
        "envelope is each scenario's (steady half-width delta1 h_inf1 = 0.03 rad/s, 3 % of "
        "the 1 rad/s amplitude; kappa1 = 10 /s, theta1 = 0.1).",
        f"* **PID** on the rate error with filtered derivative and anti-windup: {pid_gains}.",
        "* Both sets of gains come from `benchmarks/tune.py` (recorded in "
        "`crates/gimbal-core/default_gains.toml`): the same seeded cross-entropy search with "
        f"the same number of candidate evaluations ({search.get('evaluations_per_policy')} "
        f"each) on `paper-step`, its nominal plant and {search.get('robust_draws')} fixed "
        "perturbed plants (50 % perturbation), minimizing ITAE plus 1 rad·s per breached "
        "sample; the winners were checked on 1000 held-out `paper-step-dr` instances.",
        "* Voltage limit 10 V; 1 ms control period (the paper's T) unless stated.",
        "* `fig5` draws the disturbance phase per instance and axis from U[-pi, pi]: with "
        "the paper's fixed phase all nominal instances are identical "
        f"(`fig5-paper` runs the exact paper set-up on two instances: identical = "
        f"{paper.identical_instances}).",
        "* Steady-state error = max |e1| over the last second, % of the amplitude. "
        "Isolation = 100 (1 - |X(3)|/|W(3)|) at the disturbance frequency 3 rad/s over the "
        "whole disturbance periods after 0.5 s, X the rate for steps and the rate error for "
        "the sine task (its 0.5 Hz = 3.14 rad/s reference cannot be separated from 3 rad/s "
        "in 5 s; the residual tracking error then counts against isolation). A breach is a "
        "sample with |e1| >= delta1 h1(t).",
        "",
        "## The paper's claims",
        "",
    ]
    for block in claims(results):
        lines += [block, ""]
    lines += [
        "## Why PPC fails here: the 1 ms control period",
        "",
        "PPC as specified has no integral action. At the step's operating point (x1 = 1 "
        f"rad/s) the rate loop must hold the friction torque F_f(1) = {a['friction']:.3f} "
        "N·m through its error alone, a2 = -k1 eps1(e1/h1). For any k1, the smallest local "
        f"gain |da2/de1| with which a proportional barrier law can hold that torque inside "
        f"|e1| < {steady:.3g} rad/s is {least_gain_factor():.3f} F_f / (delta1 h_inf1) = "
        f"{a['least_gain']:.3g} N·m/(rad/s). But the rate integrator sampled at T "
        f"(e+ = e + (T/J_L)(x2 - F)) is unstable for a local gain above 2 J_L / T = "
        f"{a['limit']:.3g} N·m/(rad/s) at T = 1 ms, even with an ideal torque loop. So at 1 "
        "ms no k1 holds the 3 % envelope: the loop falls into a limit cycle that reaches "
        "the envelope, where the breach rule (the transform's limit, +-infinity) gives "
        "full voltage, +-10 V. The gain search confirms it: no candidate of PPC's budget "
        "keeps the envelope (see `default_gains.toml`, `[results.ppc]`). A proportional "
        f"barrier law needs delta1 h_inf1 > {a['needed_bound']:.3g} rad/s at 1 ms, or T < "
        f"{1e3 * 2 * a['J_L'] / a['least_gain']:.3g} ms for the 3 % envelope; at 0.1 ms the "
        f"limit is {a_fine['limit']:.3g} N·m/(rad/s) > {a['least_gain']:.3g}.",
        "",
        "The same task at a 0.1 ms control period (`fig5-0.1ms`, "
        f"{fine_ppc.experiment.num_envs} instances, same phase spread as `fig5`):",
        "",
        "| policy, control period | instances | max abs(e)/bound after 0.5 s, mean / worst |"
        " breach rate "
        "after 0.5 s, mean / worst | steady-state error %, mean / worst | RMSE rad/s | "
        "RMS voltage V |",
        "|---|---|---|---|---|---|---|",
        row("PPC tuned, 1 ms", coarse),
        row("PPC tuned, 0.1 ms", fine_ppc),
        row(f"PPC hand-designed ({hand}), 0.1 ms", fine_hand),
        row("PID tuned, 1 ms", by(results, "fig5", "PID")),
        row("PID tuned, 0.1 ms", fine_pid),
        row("PPC tuned, 0.1 ms, paper phase", by(results, "fig5-paper-0.1ms", "PPC")),
        row(
            "PPC hand-designed, 0.1 ms, paper phase",
            by(results, "fig5-paper-0.1ms", "PPC hand-designed"),
        ),
        row("PID tuned, 0.1 ms, paper phase", by(results, "fig5-paper-0.1ms", "PID")),
        "",
        "The hand-designed gains are the core's operating-point design (`PpcParams::default`:"
        " least local gain at the friction operating point, torque loop at half its 1 ms "
        "deadbeat gain). Figures `fig5-0.1ms.png` and `fig5-paper-0.1ms.png` show the three.",
        "",
        "At 0.1 ms the relay cycle is gone, but PPC still does not hold the envelope for "
        "the whole 5 s episode. With the exact paper set-up and the hand-designed gains, "
        f"max |e1|/bound is {fmt(hand_paper['max_nu_0.5_1.5'], '.3g')} over 0.5-1.5 s "
        "(inside, as `cargo run --release -p gimbal-core --example ppc_control_period` "
        "shows on its 1.5 s run) but "
        f"{fmt(hand_paper['max_nu_after_1.5'], '.3g')} afterwards: the first breach after "
        f"the transient is at t = {fmt(hand_paper['first_late_breach'], '.4g')} s, just "
        "before the relative rate v = x1 + w of the bearing first changes sign at t = "
        f"{fmt(hand_paper['first_late_v_crossing'], '.4g')} s (w = sin(3t - 0.5) reaches "
        "-1 rad/s there). Near v = 0 the friction torque leaves its slip value (Stribeck "
        "rise to F_s = 0.3 N·m, then sticking and reversal), and a law without integral "
        "action can only answer with a larger error. So the failure at 1 ms is the sampling "
        "limit above, and at any period the stick-slip crossings of v add a second one.",
        "",
        "## Metrics",
        "",
        tables,
        "",
        "## Figures",
        "",
        "Rate error e1 = x1 - x_d, median and 5-95 % band over instances and both axes, "
        "with the envelope +-delta1 h1(t) in red; left the transient (t < 0.5 s, axis "
        "+-1.5 rad/s), right the rest (zoomed to 3x the steady envelope, or to the band).",
        "",
    ]
    for name in figures:
        lines += [f"![{name}]({name})", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")


#: The isolation sweep of the report: the paper's perturbed step task, its policies.
ISOLATION_SCENARIO = "paper-step-dr"
ISOLATION_POLICIES = ("ppc", "pid", "adrc")
ISOLATION_FREQUENCIES = (0.1, 100.0, 24)  # Hz: low, high, count (log-spaced)
ISOLATION_AMPLITUDES = (0.1, 1.0)  # rad/s
ISOLATION_TABLE = (1.0, 10.0, 50.0)  # Hz, added to the sweep and tabulated


def _nearest(freq: NDArray[np.float64], f: float) -> int:
    """The index of the sweep frequency nearest ``f`` (in log frequency)."""
    return int(np.argmin(np.abs(np.log(freq / f))))


def isolation_section(
    out: Path,
    plants: int,
    seed: int,
    num_threads: int | None,
    plots: bool,
    progress: Callable[..., Any] | None = None,
) -> list[str]:
    """The paper's "more than 95 % isolation" across frequency and amplitude: the
    isolation degree of PPC, PID and ADRC on ``paper-step-dr`` (``plants`` plants per
    cell, :func:`gimbal_gym.response.measure`), the range where it holds, and
    ``isolation.png``. Returns the report's markdown lines."""
    from gimbal_gym import response

    freq = response.log_frequencies(*ISOLATION_FREQUENCIES[:2], int(ISOLATION_FREQUENCIES[2]))
    paper_hz = 3.0 / (2.0 * math.pi)  # the paper's disturbance, 3 rad/s
    freq = np.unique(np.append(freq, [paper_hz, *ISOLATION_TABLE]))
    batch = response.scenario_in_effect(ISOLATION_SCENARIO, {})
    results = {}
    for name in ISOLATION_POLICIES:
        make = response.reference_factory(name, {}, None, batch)
        results[POLICIES[name].label] = response.measure(
            "isolation",
            make,
            ISOLATION_SCENARIO,
            {},
            frequencies=freq,
            amplitudes=ISOLATION_AMPLITUDES,
            plants=plants,
            seed=seed,
            num_threads=num_threads,
            progress=progress,
        )
    i_paper = int(np.argmin(np.abs(freq - paper_hz)))
    lines = [
        "",
        "## Isolation across frequency and amplitude",
        "",
        'The paper claims "more than 95 %" disturbance isolation at one frequency (3 '
        "rad/s) and one amplitude. Here the carrier rate is A sin(2 pi f t) at "
        f"{freq.size} frequencies from {freq[0]:g} to {freq[-1]:g} Hz (3 rad/s = "
        f"{paper_hz:.3f} Hz and "
        + ", ".join(f"{f:g}" for f in ISOLATION_TABLE)
        + " Hz among them) and amplitudes "
        + ", ".join(f"{a:g}" for a in ISOLATION_AMPLITUDES)
        + f" rad/s, on `{ISOLATION_SCENARIO}` (unit step reference, 50 % perturbation), "
        f"{plants} plants per cell (`gimbal_gym.response`, docs/response.md). Isolation "
        "is 100 (1 - |X1/W|) % at the carrier frequency, over the whole periods after "
        f'{TRANSIENT:g} s; "holds up to" is the highest sweep frequency below which every '
        "sweep frequency keeps the worst plant (and axis) above 95 %. PPC at the 1 ms period "
        "is in its +-u_max relay cycle (docs/design.md section 2), whose oscillation "
        "reaches the line of sight at every frequency: a negative isolation means more "
        "LOS rate at the carrier frequency than the carrier itself.",
        "",
        "| policy | amplitude (rad/s) | at 3 rad/s: mean / worst (%) | "
        + " | ".join(f"at {f:g} Hz" for f in ISOLATION_TABLE)
        + " | worst plant > 95 % up to |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, r in results.items():
        s = response.summarize(r)
        for m, amplitude in enumerate(r.amplitude):
            worst = s["worst_percent"][:, m]
            fails = np.flatnonzero(worst <= 95.0)
            if fails.size == 0:
                holds = f"all {freq[-1]:g} Hz"
            elif fails[0] == 0:
                holds = f"nowhere (below 95 % at {freq[0]:g} Hz)"
            else:
                holds = f"{freq[fails[0] - 1]:.3g} Hz (fails at {freq[fails[0]]:.3g} Hz)"

            def at(f: float, m: int = m, s: dict[str, Any] = s) -> str:
                i = _nearest(freq, f)
                return f"{s['mean_percent'][i, m]:.2f} / {s['worst_percent'][i, m]:.2f}"

            lines.append(
                f"| {label} | {amplitude:g} | {at(freq[i_paper])} | "
                + " | ".join(at(f) for f in ISOLATION_TABLE)
                + f" | {holds} |"
            )
    lines.append("")
    if plots:
        plt = pyplot()
        fig, axes = plt.subplots(
            1,
            len(ISOLATION_AMPLITUDES),
            figsize=(5 * len(ISOLATION_AMPLITUDES), 3.6),
            squeeze=False,
        )
        for label, r in results.items():
            s = response.summarize(r)
            for m, ax in enumerate(axes[0]):
                (line,) = ax.semilogx(freq, s["mean_percent"][:, m], label=label)
                best = 100.0 * (1.0 - 10.0 ** (s["best_db"][:, m] / 20.0))
                ax.fill_between(
                    freq, s["worst_percent"][:, m], best, alpha=0.2, color=line.get_color()
                )
                ax.set_title(f"carrier amplitude {r.amplitude[m]:g} rad/s")
        for ax in axes[0]:
            ax.axhline(95.0, color="k", ls=":", lw=1)
            ax.axvline(paper_hz, color="grey", ls="--", lw=1)
            ax.set_ylim(50, 100.5)
            ax.set_xlabel("carrier frequency (Hz)")
            ax.set_ylabel("isolation (%)")
            ax.grid(True, which="both", alpha=0.3)
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "isolation.png", dpi=110)
        plt.close(fig)
        lines += [
            "Isolation degree against frequency, mean over plants and axes, band from the "
            "best to the worst plant; dotted 95 %, dashed the paper's 3 rad/s.",
            "",
            "![isolation.png](isolation.png)",
            "",
        ]
    return lines


def run(
    out: Path,
    num_envs: int = 1000,
    seed: int = 0,
    seconds: float | None = None,
    fine_envs: int = 64,
    num_threads: int | None = None,
    plots: bool = True,
    command: str = "gimbal-gym reproduce",
    progress: Callable[..., Any] | None = None,
    extra_policies: Sequence[str] = (),
    isolation_plants: int = 20,
) -> Path:
    """Run every experiment and write the report into ``out``; returns report.md's path.
    ``extra_policies`` (names of :data:`gimbal_gym.policies.POLICIES`, e.g. "adrc") run in
    every experiment beside its own. ``isolation_plants`` (0: none) is the plants per cell
    of the report's isolation sweep (:func:`isolation_section`)."""
    if num_envs < 1 or fine_envs < 1:
        raise _core.OutOfRangeError("num_envs and fine_envs must be >= 1")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    extra = [POLICIES[name].label for name in extra_policies]
    jobs = [
        (e, p)
        for e in experiments(num_envs, fine_envs, seconds)
        for p in dict.fromkeys([*e.policies, *extra])
    ]
    iterator: Any = jobs
    if progress is not None:
        iterator = progress(jobs, desc="reproduce", unit="run")
    results = []
    for exp, policy in iterator:
        if progress is not None and hasattr(iterator, "set_postfix_str"):
            iterator.set_postfix_str(f"{exp.name} {policy}")
        results.append(evaluate(exp, policy, seed, num_threads))
    tables = write_tables(results, out, command)
    figures = plot(results, out) if plots else []
    report(results, tables, figures, out, command, time.perf_counter() - started)
    if isolation_plants:
        lines = isolation_section(out, isolation_plants, seed, num_threads, plots, progress)
        with (out / "report.md").open("a", encoding="utf-8") as f:
            f.write("\n".join(lines))
    return out / "report.md"
