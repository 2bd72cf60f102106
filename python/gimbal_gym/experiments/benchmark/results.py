"""The benchmark's aggregation: the rows of results.csv, the IQM and stratified-bootstrap
CIs over training seeds (rliable's definitions) of the score and of each primary figure,
the probability of improvement over ADRC and PID, results.md with each task's target,
and the best run by the validation late breach rate and its export."""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gimbal_gym import provenance
from gimbal_gym.experiments.benchmark.protocol import (
    BOOTSTRAP_REPS,
    EVAL_INSTANCES,
    FIGURES,
    REFERENCE_LABELS,
    REFERENCES,
    BenchmarkConfig,
    normalized_score,
    run_label,
    run_name,
)


def result_rows(
    refs: Mapping[str, Mapping[str, Any]], records: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """One row per run (and per reference policy): settings, J, normalized score, figures."""
    rows = []
    for task, ref in refs.items():
        own = ref.get("own", {})  # your own controllers (--policy), beside the references
        for name, e in [*((n, ref[n]) for n in REFERENCES), *own.items()]:
            rows.append(
                {
                    "task": task,
                    "algo": name,
                    "variant": "reference",
                    "seed": "",
                    "run": "",
                    "timesteps": 0,
                    "train_seconds": 0.0,
                    "train_cpu_seconds": 0.0,
                    "J": e["J"],
                    "score": normalized_score(e["J"], ref),
                    "validation_score": normalized_score(
                        e["validation"]["J"],
                        {"zero": ref["zero"]["validation"], "pid": ref["pid"]["validation"]},
                    ),
                    **{k: e[k] for k in FIGURES},
                    "validation_late_breach_rate": e["validation"]["late_breach_rate"],
                    "breach_free_fraction": e["breach_free_fraction"],
                }
            )
    for r in records:
        meta, ref = r["meta"], refs[r["meta"]["task"]]
        e, v = r["evaluation"], r["validation"]
        rows.append(
            {
                "task": meta["task"],
                "algo": run_label(meta["algo"], meta["num_envs"]),
                "variant": meta["variant"],
                "seed": meta["seed"],
                "run": run_name(meta),
                "timesteps": r["timesteps"],
                "train_seconds": r["train_seconds"],
                "train_cpu_seconds": r["train_cpu_seconds"],
                "J": e["J"],
                "score": normalized_score(e["J"], ref),
                "validation_score": normalized_score(
                    v["J"], {"zero": ref["zero"]["validation"], "pid": ref["pid"]["validation"]}
                ),
                **{k: e[k] for k in FIGURES},
                "validation_late_breach_rate": v["late_breach_rate"],
                "breach_free_fraction": e["breach_free_fraction"],
            }
        )
    return rows


def run_groups(
    rows: Sequence[Mapping[str, Any]],
) -> dict[tuple[str, str, str], list[Mapping[str, Any]]]:
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row["variant"] != "reference":
            groups.setdefault((row["task"], row["algo"], row["variant"]), []).append(row)
    return groups


def _percentile_interval(
    point: float, resampled: NDArray[np.float64]
) -> tuple[float, float, float]:
    low, high = np.percentile(resampled, [2.5, 97.5])
    return float(point), float(low), float(high)


def _resample(values: NDArray[np.float64], reps: int, rng: np.random.Generator) -> Any:
    """``reps`` bootstrap resamples (rows) of the runs ``values``, drawn with replacement."""
    return values[rng.integers(0, len(values), size=(reps, len(values)))]


def interval_estimates(
    scores: Sequence[float], reps: int = BOOTSTRAP_REPS
) -> tuple[float, float, float]:
    """IQM of ``scores`` (one per training seed) and its stratified-bootstrap 95 % CI
    (percentile method, ``reps`` resamples; rliable's default, 50 000, unless a caller asks
    for fewer). rliable's definitions (``aggregate_iqm``: the 25 % trimmed mean; one task,
    so one stratum), computed on all resamples at once with a fixed seed, so that the same
    runs give the same tables; tests/test_benchmark_stats.py checks it against rliable."""
    x = np.asarray(scores, dtype=np.float64)
    rng = np.random.default_rng(0)
    return _percentile_interval(_iqm(x), _iqm(_resample(x, reps, rng)))


def _iqm(values: Any) -> Any:
    """The interquartile mean over the last axis: the mean without the lowest and the
    highest quarter of the values (``scipy.stats.trim_mean(values, 0.25)``, which rliable's
    ``aggregate_iqm`` is)."""
    n = values.shape[-1]
    cut = int(0.25 * n)
    return np.sort(values, axis=-1)[..., cut : n - cut].mean(axis=-1)


def _improvement(x: Any, y: Any) -> Any:
    """P(X > Y) + P(X = Y) / 2 over all pairs of the last axis (rliable's
    ``probability_of_improvement`` for one task: the Mann-Whitney U statistic / (n m))."""
    pairs = x[..., :, None], y[..., None, :]
    return ((pairs[0] > pairs[1]) + 0.5 * (pairs[0] == pairs[1])).mean(axis=(-1, -2))


def improvement_probability(
    better: Sequence[float], than: Sequence[float], reps: int = BOOTSTRAP_REPS
) -> tuple[float, float, float]:
    """rliable's probability of improvement P(X > Y) of the runs ``better`` over the runs
    ``than`` (one value per run, higher is better; a reference controller is one run),
    with its bootstrap 95 % CI, each set resampled independently (rliable's
    ``StratifiedIndependentBootstrap``)."""
    x = np.asarray(better, dtype=np.float64)
    y = np.asarray(than, dtype=np.float64)
    rng = np.random.default_rng(0)
    resampled = _improvement(_resample(x, reps, rng), _resample(y, reps, rng))
    return _percentile_interval(_improvement(x, y), resampled)


def _fmt(value: float, spec: str = ".3f") -> str:
    return "n/a" if value is None or not math.isfinite(value) else format(value, spec)


def _interval(values: Sequence[float], reps: int, spec: str) -> str:
    """``IQM [low, high]`` of per-seed values (the value alone for one seed)."""
    if len(values) < 2:
        return _fmt(values[0], spec)
    iqm, low, high = interval_estimates(values, reps)
    return f"{_fmt(iqm, spec)} [{_fmt(low, spec)}, {_fmt(high, spec)}]"


def summary_markdown(
    refs: Mapping[str, Mapping[str, Any]],
    rows: Sequence[Mapping[str, Any]],
    config: BenchmarkConfig | None = None,
    reps: int | None = None,
    command: str | None = None,
    exploit: Sequence[Mapping[str, str]] = (),
) -> str:
    """results.md: per task, the references and every (algo, variant) over its seeds: IQM
    and 95 % CI of the score and the three primary figures, and the probability that a run
    has a lower late breach rate than ADRC and than PID; then the exploit rows, if any.
    ``reps``: bootstrap resamples (default the config's, else :data:`BOOTSTRAP_REPS`);
    ``command``: the command recorded as the table's maker (default the config's)."""
    if reps is None:
        reps = BOOTSTRAP_REPS if config is None else config.bootstrap_reps
    if command is None:
        command = "gimbal-gym benchmark" if config is None else config.command
    lines = [
        "# gimbal-gym benchmark results",
        "",
        provenance.line(command)
        + " From the runs in this directory (do not edit by hand). Protocol: "
        "docs/benchmark.md. Score = (J - J_zero) / (J_PID - J_zero) on the "
        f"task's default reward over {EVAL_INSTANCES if config is None else config.eval_instances} "
        "held-out instances (seeds from 2^40). Breach rate after 0.5 s, RMSE and RMS voltage "
        "are means over instances and axes; each learned row gives the interquartile mean "
        "(IQM) over training seeds of the score and of these figures with its "
        f"stratified-bootstrap 95 % CI (rliable, {reps} resamples), and rliable's probability "
        "of improvement P(lower breach rate after 0.5 s) over ADRC and over PID, the "
        "reference being one run, with its CI.",
        "",
    ]
    groups = run_groups(rows)
    for task in refs:
        lines += [f"## {task}", ""]
        lines.append(
            "| controller | seeds | steps per run | train CPU min per run | score IQM [95 % CI] "
            "| breach rate after 0.5 s | RMSE (rad/s) | RMS voltage (V) "
            "| P(better than ADRC) | P(better than PID) |"
        )
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        reference = {}
        for row in rows:
            if row["task"] == task and row["variant"] == "reference":
                reference[row["algo"]] = row
                label = REFERENCE_LABELS.get(row["algo"], row["algo"])
                lines.append(
                    f"| {label} | - | - | - | {_fmt(row['score'])} | "
                    f"{_fmt(row['late_breach_rate'], '.4f')} | {_fmt(row['rmse'], '.4g')} | "
                    f"{_fmt(row['rms_voltage'], '.3f')} | - | - |"
                )
        for (t, algo, variant), members in groups.items():
            if t != task:
                continue
            scores = [m["score"] for m in members]
            breach = [m["late_breach_rate"] for m in members]
            poi = []
            for name in ("adrc", "pid"):
                if name not in reference:
                    poi.append("n/a")
                    continue
                # Lower is better: compare negated rates.
                p, low, high = improvement_probability(
                    [-b for b in breach], [-reference[name]["late_breach_rate"]], reps
                )
                poi.append(f"{_fmt(p, '.2f')} [{_fmt(low, '.2f')}, {_fmt(high, '.2f')}]")
            label = algo if variant == "plain" else f"{algo} ({variant})"
            lines.append(
                f"| {label} | {len(members)} | {members[0]['timesteps']} | "
                f"{np.median([m['train_cpu_seconds'] for m in members]) / 60:.1f} | "
                f"{_interval(scores, reps, '.3f')} | {_interval(breach, reps, '.4f')} | "
                f"{_interval([m['rmse'] for m in members], reps, '.4g')} | "
                f"{_interval([m['rms_voltage'] for m in members], reps, '.3f')} | "
                f"{poi[0]} | {poi[1]} |"
            )
        lines.append("")
        best = best_run(rows, task)
        if best is not None:
            members = groups[(task, best["algo"], best["variant"])]
            lines += [target_line(task, best, reference, members, reps), ""]
    if exploit:
        lines += exploit_section(exploit)
    return "\n".join(lines)


def exploit_section(exploit: Sequence[Mapping[str, str]]) -> list[str]:
    """The exploit row (``exploit.csv`` of ``python benchmarks/exploit.py``, see
    exploit.md) beside ADRC, task by task: evidence of whether a task's timing can be
    memorized."""
    lines = [
        "## Can the timing be memorized? ADRC + fixed pulse schedule",
        "",
        "A schedule of pulses learned from ADRC's late breaches on training instances of "
        "paper-sine-dr and applied unchanged (exploit.md, `python benchmarks/exploit.py`; "
        "its own evaluation instances).",
        "",
        "| task | controller | instances | breach rate after 0.5 s | RMSE (rad/s) "
        "| RMS voltage (V) |",
        "|---|---|---|---|---|---|",
    ]
    for row in exploit:
        lines.append(
            f"| {row['task']} | {row['controller']} | {row['instances']} | "
            f"{_fmt(float(row['late_breach_rate']), '.4f')} | {_fmt(float(row['rmse']), '.4g')} | "
            f"{_fmt(float(row['rms_voltage']), '.3f')} |"
        )
    return [*lines, ""]


#: The benchmark's target per task: (what, check(agent row, reference rows by name)).
#: Seeds a configuration needs before its CI can meet a target.
MIN_SEEDS_FOR_CI = 5
#: Per task: the target and its check of (the best run, the reference rows by name, the
#: late breach rate's IQM and 95 % CI over the best run's configuration's seeds).
TARGETS: dict[
    str,
    tuple[
        str,
        Callable[
            [Mapping[str, Any], Mapping[str, Mapping[str, Any]], tuple[float, float, float]],
            bool,
        ],
    ],
] = {
    "paper-sine-dr": (
        "breach rate after 0.5 s <= half PID's at RMS voltage <= 2x PID's",
        lambda a, r, ci: (
            a["late_breach_rate"] <= 0.5 * r["pid"]["late_breach_rate"]
            and a["rms_voltage"] <= 2.0 * r["pid"]["rms_voltage"]
        ),
    ),
    "paper-step-dr": (
        "no breach after 0.5 s and RMSE <= 1.5x PID's",
        lambda a, r, ci: a["late_breach_rate"] == 0.0 and a["rmse"] <= 1.5 * r["pid"]["rmse"],
    ),
    "sine-random": (
        "breach rate after 0.5 s below ADRC's, the upper end of its configuration's IQM CI "
        "too, at RMS voltage <= 1.5x ADRC's",
        lambda a, r, ci: (
            a["late_breach_rate"] < r["adrc"]["late_breach_rate"]
            and ci[2] < r["adrc"]["late_breach_rate"]
            and a["rms_voltage"] <= 1.5 * r["adrc"]["rms_voltage"]
        ),
    ),
    "step-random": (
        "no breach after 0.5 s and RMSE <= ADRC's",
        lambda a, r, ci: a["late_breach_rate"] == 0.0 and a["rmse"] <= r["adrc"]["rmse"],
    ),
}


def best_run(rows: Sequence[Mapping[str, Any]], task: str) -> Mapping[str, Any] | None:
    """The task's learned run with the lowest validation late breach rate (the task's
    target metric; the validation score breaks ties), never chosen by the evaluation."""
    runs = [r for r in rows if r["task"] == task and r["variant"] != "reference"]
    return min(
        runs,
        key=lambda r: (r["validation_late_breach_rate"], -r["validation_score"]),
        default=None,
    )


def target_line(
    task: str,
    best: Mapping[str, Any],
    reference: Mapping[str, Mapping[str, Any]],
    members: Sequence[Mapping[str, Any]] = (),
    reps: int = BOOTSTRAP_REPS,
) -> str:
    """The best run (by the validation late breach rate) on the held-out figures against
    the target; ``reference``: the task's reference rows by name; ``members``: the runs of
    the best run's configuration (its seeds; default the best run alone)."""
    pid = reference["pid"]
    name = f"{best['algo']} ({best['variant']}) seed {best['seed']}"
    text = (
        "Best run by the validation breach rate after 0.5 s "
        f"({_fmt(best['validation_late_breach_rate'], '.4f')}): **{name}**: score "
        f"{_fmt(best['score'])}, breach rate "
        f"after 0.5 s {_fmt(best['late_breach_rate'], '.4f')} (PID "
        f"{_fmt(pid['late_breach_rate'], '.4f')}), RMSE {_fmt(best['rmse'], '.4g')} (PID "
        f"{_fmt(pid['rmse'], '.4g')}), RMS voltage {_fmt(best['rms_voltage'], '.3f')} V (PID "
        f"{_fmt(pid['rms_voltage'], '.3f')} V)."
    )
    runs = list(members) or [best]
    ci = interval_estimates([m["late_breach_rate"] for m in runs], reps)
    text += (
        f" Its configuration, {len(runs)} seed{'s' if len(runs) > 1 else ''}: breach rate "
        f"after 0.5 s IQM {_fmt(ci[0], '.4f')} [{_fmt(ci[1], '.4f')}, {_fmt(ci[2], '.4f')}]."
    )
    if len(runs) < MIN_SEEDS_FOR_CI:
        # A bootstrap over so few seeds says nothing: no upper end to meet a target with.
        text += f" (Fewer than {MIN_SEEDS_FOR_CI} seeds: the CI does not count.)"
        ci = (ci[0], -math.inf, math.inf)
    if task in TARGETS:
        what, check = TARGETS[task]
        met = check(best, reference, ci)
        text += f" Target ({what}): **{'met' if met else 'not met'}**."
    return text


def export_best(runs_dir: Path, rows: Sequence[Mapping[str, Any]], dest: Path) -> list[Path]:
    """Copies each task's best run (:func:`best_run`) to ``dest/<algo>-<variant>-<task>``:
    the files its train.json lists (an SB3 model and its normalization, loadable as
    ``sb3:PATH``; a policy search's ``policy.npz``, loadable as ``mlp:PATH``), train.json
    and the learning curve."""
    written = []
    for task in sorted({r["task"] for r in rows}):
        best = best_run(rows, task)
        if best is None:
            continue
        source = runs_dir / best["run"]
        record = json.loads((source / "train.json").read_text(encoding="utf-8"))
        target = dest / f"{best['algo'].replace(' ', '-')}-{best['variant']}-{task}"
        target.mkdir(parents=True, exist_ok=True)
        names = [
            *record["files"].values(),
            "train.json",
            "learning_curve.csv",
            "learning_curve.png",
        ]
        for name in names:
            if (source / name).is_file():
                shutil.copy2(source / name, target / name)
        written.append(target)
    return written
