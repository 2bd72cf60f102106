"""How ``gimbal-gym benchmark`` runs: every check before any work, the runs not on disk
yet (here or on Ray), and the result files from every finished run in the directory."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gimbal_gym import __version__, provenance
from gimbal_gym.experiments.backends import run_on_ray
from gimbal_gym.experiments.benchmark.plots import (
    plot_budget_curves,
    plot_lagrangian,
    plot_learning_curves,
    plot_performance_profile,
)
from gimbal_gym.experiments.benchmark.protocol import (
    ALGOS,
    LAGRANGIANS,
    REFERENCE_LABELS,
    REFERENCES,
    VARIANTS,
    BenchmarkConfig,
    RunSpec,
    evaluate_policy,
    reference_record,
    training_seeds,
)
from gimbal_gym.experiments.benchmark.results import result_rows, summary_markdown
from gimbal_gym.experiments.benchmark.training import compute_run, remove_leftovers
from gimbal_gym.experiments.comparison import PolicySpec, parse_policies
from gimbal_gym.experiments.extras import require
from gimbal_gym.experiments.settings import (
    SettingsError,
    check_output_dir,
    check_scenario,
    write_atomic,
)
from gimbal_gym.sbx_learners import SBX_ALGOS, SBX_EXTRA, SBX_MODULES


def _read_json(path: Path, meta: dict[str, Any]) -> dict[str, Any] | None:
    try:
        record = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("meta") != json.loads(json.dumps(meta)):
        return None
    return record


def validate(config: BenchmarkConfig) -> list[RunSpec]:
    """Every check before any training: names, sizes, seeds, tasks, the output directory.

    Raises:
        SettingsError, UnknownNameError, ScenarioError.
    """
    if not config.tasks or not config.algos or not config.variants:
        raise SettingsError("give at least one --task, --algo and --variant")
    for algo in config.algos:
        if algo not in ALGOS:
            raise SettingsError(f"--algo {algo!r}: choose one of {', '.join(ALGOS)}")
    for variant in config.variants:
        if variant not in VARIANTS:
            raise SettingsError(f"--variant {variant!r}: choose one of {', '.join(VARIANTS)}")
    if config.seeds < 1 or config.timesteps < 1 or config.eval_instances < 1:
        raise SettingsError("--seeds, --timesteps and --eval-instances must be >= 1")
    if config.checkpoints < 0:
        raise SettingsError(f"--checkpoints must be >= 0, got {config.checkpoints}")
    if set(config.algos) & set(SBX_ALGOS):
        require("gimbal-gym benchmark", SBX_EXTRA, *SBX_MODULES)
    constrained = [a for a in config.algos if a in LAGRANGIANS]
    if constrained and config.cost_limit is None:
        raise SettingsError(f"--algo {constrained[0]} needs --cost-limit (mean episode cost)")
    if config.cost_limit is not None and not config.cost_limit >= 0:
        raise SettingsError(f"--cost-limit must be >= 0, got {config.cost_limit}")
    if config.backend not in ("local", "ray"):
        raise SettingsError(f"--backend {config.backend!r}: choose local or ray")
    training_seeds(config.first_seed + config.seeds - 1, config.num_envs)
    training_seeds(config.first_seed, config.num_envs)
    for task in config.tasks:
        for variant in config.variants:
            check_scenario(task, VARIANTS[variant])
    _own_controllers(config)
    check_output_dir(config.out)
    return [
        RunSpec(
            task,
            algo,
            variant,
            seed,
            config.timesteps,
            config.num_envs,
            config.cost_limit if algo in LAGRANGIANS else None,
        )
        for task in config.tasks
        for algo in config.algos
        for variant in config.variants
        for seed in range(config.first_seed, config.first_seed + config.seeds)
    ]


def _own_controllers(config: BenchmarkConfig) -> list[PolicySpec]:
    """The ``--policy`` controllers, each called once on every task's first observation.

    Raises:
        SettingsError: not a ``python:`` controller, a label that a reference row has or
            that is given twice, or a controller that cannot run on a task.
    """
    for text in config.policies:
        if not text.strip().lower().startswith("python:"):
            raise SettingsError(
                f"--policy {text!r}: the benchmark takes your own controller "
                "(python:MODULE:NAME or python:FILE.py:NAME); the reference rows are built "
                "in and learned controllers are trained by --algo"
            )
    specs: list[PolicySpec] = []
    for task in config.tasks:
        _, obs_dim = check_scenario(task, {})
        specs = parse_policies(list(config.policies), obs_dim, task) if config.policies else []
    for spec in specs:
        if spec.label in REFERENCES or spec.label in REFERENCE_LABELS.values():
            raise SettingsError(f"--policy {spec.text!r}: {spec.label} names a reference row")
    return specs


def _references(config: BenchmarkConfig, log: Callable[[str], Any]) -> dict[str, dict[str, Any]]:
    ref_dir = Path(config.out) / "references"
    ref_dir.mkdir(exist_ok=True)
    specs = _own_controllers(config) if config.policies else []
    refs = {}
    for task in config.tasks:
        path = ref_dir / f"{task}.json"
        meta = {
            "task": task,
            "instances": config.eval_instances,
            "references": list(REFERENCES),
            "gimbal_gym": __version__,
        }
        record = _read_json(path, meta)
        if record is None:
            log(f"evaluating the references on {task} ({config.eval_instances} instances)")
            record = {"meta": meta, **reference_record(task, config.eval_instances)}
            write_atomic(path, (json.dumps(record, indent=1) + "\n").encode())
        # Your own controllers, kept beside the references (evaluated again when their
        # source changes).
        own = record.setdefault("own", {})
        for spec in specs:
            if own.get(spec.label, {}).get("identity") != spec.identity:
                log(f"evaluating {spec.label} on {task} ({config.eval_instances} instances)")
                policy = spec.python_policy()
                overrides = getattr(policy, "scenario_overrides", {})
                figures = evaluate_policy(policy, task, overrides, config.eval_instances)
                own[spec.label] = {"identity": spec.identity, **figures}
                write_atomic(path, (json.dumps(record, indent=1) + "\n").encode())
        refs[task] = record
    return refs


def run(
    config: BenchmarkConfig,
    progress: Callable[..., Any] | None = None,
    log: Callable[[str], Any] = print,
) -> list[dict[str, Any]]:
    """Validates, runs what is not on disk yet, aggregates and writes the results; returns
    the rows of results.csv."""
    specs = validate(config)
    out = Path(config.out)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    remove_leftovers(runs_dir)
    refs = _references(config, log)
    for path in sorted((out / "references").glob("*.json")):
        refs.setdefault(path.stem, json.loads(path.read_text("utf-8")))
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for spec in specs:
        record = _read_json(runs_dir / spec.name / "run.json", spec.meta())
        if record is None or record["evaluation"]["instances"] != config.eval_instances:
            todo.append(spec)
        else:
            records[spec.name] = record
    if records:
        log(f"resuming: {len(records)} of {len(specs)} runs already done in {runs_dir}")
    bar = progress(total=len(todo), desc="benchmark", unit="run") if progress and todo else None

    def done(spec: RunSpec, record: dict[str, Any]) -> None:
        records[spec.name] = record
        if bar is not None:
            bar.set_postfix_str(spec.name, refresh=False)
            bar.update(1)

    try:
        if config.backend == "ray" and todo:
            run_on_ray(
                compute_run,
                todo,
                config.ray_address,
                done,
                os.fspath(runs_dir),
                config.eval_instances,
                False,
                config.checkpoints,
            )
        else:
            for spec in todo:
                if bar is not None:
                    bar.set_postfix_str(spec.name)
                done(
                    spec,
                    compute_run(
                        spec,
                        os.fspath(runs_dir),
                        config.eval_instances,
                        show=bar is None and progress is not None,
                        checkpoints=config.checkpoints,
                    ),
                )
    finally:
        if bar is not None:
            bar.close()
    return write_results(out, refs, stored_runs(runs_dir), config, log)


def stored_runs(runs_dir: Path) -> list[dict[str, Any]]:
    """Every finished run in ``runs_dir`` (a run.json whose meta matches its current
    settings), in name order: the results cover all of them, so that invocations with
    different budgets or cost limits per task add to one directory."""
    records = []
    for path in sorted(runs_dir.glob("*/run.json")):
        try:
            record = json.loads(path.read_text("utf-8"))
            spec = RunSpec(**{k: record["meta"][k] for k in RunSpec.__dataclass_fields__})
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if path.parent.name == spec.name and _read_json(path, spec.meta()) is not None:
            records.append(record)
    return records


def write_results(
    out: Path,
    refs: Mapping[str, Mapping[str, Any]],
    records: Sequence[Mapping[str, Any]],
    config: BenchmarkConfig | None,
    log: Callable[[str], Any] = print,
    plots: bool = True,
    reps: int | None = None,
    command: str | None = None,
) -> list[dict[str, Any]]:
    """results.csv (with its provenance sidecar), results.md and the plots from the
    references and run records (``reps`` bootstrap resamples, default the config's;
    ``command`` recorded as their maker, default the config's)."""
    # Everything is computed before anything is written, so that a failure leaves the
    # previous results.csv and results.md as they were (and in agreement).
    rows = result_rows(refs, records)
    exploit_csv = out / "exploit.csv"
    exploit = []
    if exploit_csv.is_file():
        with open(exploit_csv, newline="", encoding="utf-8") as f:
            exploit = list(csv.DictReader(f))
    if command is None:
        command = "gimbal-gym benchmark" if config is None else config.command
    text = summary_markdown(refs, rows, config, reps, command, exploit)
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(out / "results.csv", table.getvalue().encode())
    write_atomic(out / "results.md", (text + "\n").encode())
    provenance.write_sidecar(out / "results.csv", command)
    if plots and (config is None or config.plots) and records:
        plot_performance_profile(rows, out / "performance_profile.png")
        plot_learning_curves(records, out / "learning_curves.png")
        if any(r["meta"]["algo"] in LAGRANGIANS for r in records):
            plot_lagrangian(records, out / "lagrangian_cost.png")
        plot_budget_curves(records, refs, out / "budget_curves.png")
    log(text)
    log(f"wrote {out / 'results.md'}, results.csv and the plots")
    return rows
