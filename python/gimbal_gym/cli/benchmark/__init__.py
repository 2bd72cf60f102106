"""``gimbal-gym benchmark``: learned controllers trained, evaluated by a fixed protocol and
aggregated over training seeds (docs/benchmark.md is the protocol).

    gimbal-gym benchmark --task paper-sine-dr --algo ppo --algo sac --variant plain \\
        --variant residual --seeds 5 --timesteps 300000 --out DIR [--backend ray]

Each (task, algo, variant, seed) run trains in a temporary directory, is evaluated on the
task's held-out instances and is then moved into ``DIR/runs/<task>__<algo>__<variant>__s<seed>``
in one rename, with its ``run.json`` (settings, evaluation, timings); a rerun with the same
settings skips finished runs, as ``gimbal-gym sweep`` skips finished cells. The reference
rows of each task (the zero action and the tuned PID, ADRC and PID-FF) are stored the same
way in ``DIR/references``.
``DIR`` then receives ``results.csv`` (one row per run), ``results.md`` (IQM and
stratified-bootstrap 95 % CIs over seeds with rliable, and the primary figures),
``performance_profile.png``, ``learning_curves.png`` and, for PPO-Lagrangian,
``lagrangian_cost.png`` (its episode cost against the limit).

Seeds: training run ``s`` seeds its instances ``s * TRAIN_SEED_STRIDE + i`` (i < num_envs),
which are always below ``VALIDATION_SEED_BASE < EVAL_SEED_BASE``; evaluation uses instances
``EVAL_SEED_BASE + i`` for i < 1000, one episode each, and the choice of the best
configuration uses only ``VALIDATION_SEED_BASE + i`` (i < 200).
"""

from __future__ import annotations

import argparse
import importlib
import shlex
from pathlib import Path
from typing import Any

from gimbal_gym.cli._common import SCENARIO_HELP, positive_int, require

# By role: protocol (names, seeds, settings, evaluation, score), training (one run),
# runs (checks, orchestration, result files), results (aggregation, tables), plots.
from gimbal_gym.cli.benchmark.plots import (
    plot_lagrangian,
    plot_learning_curves,
    plot_performance_profile,
)
from gimbal_gym.cli.benchmark.protocol import (
    ALGOS,
    BOOTSTRAP_REPS,
    EVAL_INSTANCES,
    EVAL_SEED_BASE,
    FIGURES,
    HYPERPARAMETERS_PATH,
    MAX_TRAIN_SEED,
    REFERENCE_LABELS,
    REFERENCES,
    SEARCH_ALGOS,
    TRAIN_SEED_STRIDE,
    VALIDATION_INSTANCES,
    VALIDATION_SEED_BASE,
    VARIANTS,
    BenchmarkConfig,
    RunSpec,
    evaluate_policy,
    evaluation_seeds,
    hyperparameters,
    normalized_score,
    reference_record,
    training_seeds,
)
from gimbal_gym.cli.benchmark.results import (
    TARGETS,
    best_run,
    export_best,
    improvement_probability,
    interval_estimates,
    result_rows,
    summary_markdown,
    target_line,
)
from gimbal_gym.cli.benchmark.runs import (
    run,
    stored_runs,
    validate,
    write_results,
)
from gimbal_gym.cli.benchmark.training import (
    compute_run,
    make_model,
    train_and_evaluate,
)
from gimbal_gym.cli.settings import SettingsError

__all__ = [
    "ALGOS",
    "BOOTSTRAP_REPS",
    "EVAL_INSTANCES",
    "EVAL_SEED_BASE",
    "FIGURES",
    "HYPERPARAMETERS_PATH",
    "MAX_TRAIN_SEED",
    "REFERENCES",
    "REFERENCE_LABELS",
    "TARGETS",
    "TRAIN_SEED_STRIDE",
    "VALIDATION_INSTANCES",
    "VALIDATION_SEED_BASE",
    "VARIANTS",
    "BenchmarkConfig",
    "RunSpec",
    "add_benchmark",
    "best_run",
    "compute_run",
    "evaluate_policy",
    "evaluation_seeds",
    "export_best",
    "hyperparameters",
    "improvement_probability",
    "interval_estimates",
    "make_model",
    "normalized_score",
    "plot_lagrangian",
    "plot_learning_curves",
    "plot_performance_profile",
    "reference_record",
    "result_rows",
    "run",
    "stored_runs",
    "summary_markdown",
    "target_line",
    "train_and_evaluate",
    "training_seeds",
    "validate",
    "write_results",
]


def require_statistics() -> None:
    """Imports the aggregation's statistics stack (rliable and its bootstrap library,
    arch), so that a version that is installed but fails at import (arch with an
    incompatible pandas, say) is refused before any training, not after it.

    Raises:
        SettingsError: an import fails (the message names the module and the error).
    """
    for module in ("arch.bootstrap", "rliable.library", "rliable.metrics"):
        try:
            importlib.import_module(module)
        except Exception as e:  # any failure at import, not only ImportError
            raise SettingsError(
                f"gimbal-gym benchmark aggregates with rliable, but {module} does not import "
                f"({type(e).__name__}: {e}); reinstall its pinned versions: "
                "pip install 'gimbal-gym[benchmark]'"
            ) from e


def add_benchmark(subparsers: Any) -> None:
    """Registers ``gimbal-gym benchmark``."""
    parser = subparsers.add_parser(
        "benchmark",
        help="train, evaluate by the protocol and aggregate learned controllers",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--task", action="append", required=True, help=f"scenario (repeatable): {SCENARIO_HELP}"
    )
    parser.add_argument("--algo", action="append", required=True, choices=ALGOS, help="repeatable")
    parser.add_argument(
        "--variant", action="append", choices=list(VARIANTS), help="repeatable (default plain)"
    )
    parser.add_argument(
        "--seeds", type=positive_int, required=True, help="training seeds per configuration"
    )
    parser.add_argument("--first-seed", type=int, default=0, help="first training seed (default 0)")
    parser.add_argument(
        "--timesteps", type=positive_int, required=True, help="environment steps per run"
    )
    parser.add_argument("--num-envs", type=positive_int, default=16, help="instances per run (16)")
    parser.add_argument(
        "--cost-limit", type=float, default=None, help="PPO-Lagrangian's mean episode cost limit"
    )
    parser.add_argument(
        "--eval-instances",
        type=positive_int,
        default=EVAL_INSTANCES,
        help=f"held-out instances (default {EVAL_INSTANCES}, the protocol's)",
    )
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--ray-address", default=None)
    parser.add_argument(
        "--export-best",
        type=Path,
        default=None,
        help="copy each task's best run (lowest validation breach rate after 0.5 s) into "
        "this directory",
    )
    parser.add_argument(
        "--bootstrap-reps",
        type=positive_int,
        default=BOOTSTRAP_REPS,
        help=f"bootstrap resamples of every CI (default {BOOTSTRAP_REPS}, rliable's)",
    )
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--out", type=Path, required=True)

    def handler(args: argparse.Namespace) -> int:
        from tqdm import tqdm

        modules = ["rliable", "matplotlib"]
        if set(args.algo) - set(SEARCH_ALGOS):
            modules[:0] = ["stable_baselines3", "torch"]
        if "cma-es" in args.algo:
            modules.append("cmaes")
        if set(args.algo) & {"recurrent-ppo", "tqc", "crossq"}:
            modules.append("sb3_contrib")
        require("gimbal-gym benchmark", "benchmark", *modules)
        require_statistics()
        if args.backend == "ray":
            require("--backend ray", "ray", "ray", instead="--backend local")

        config = BenchmarkConfig(
            tasks=args.task,
            algos=args.algo,
            variants=args.variant or ["plain"],
            seeds=args.seeds,
            timesteps=args.timesteps,
            out=args.out,
            first_seed=args.first_seed,
            num_envs=args.num_envs,
            cost_limit=args.cost_limit,
            eval_instances=args.eval_instances,
            backend=args.backend,
            ray_address=args.ray_address,
            plots=not args.no_plots,
            bootstrap_reps=args.bootstrap_reps,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        rows = run(config, progress=None if args.no_progress else tqdm)
        if args.export_best is not None:
            for path in export_best(Path(args.out) / "runs", rows, args.export_best):
                print(f"best run copied to {path}")
        return 0

    parser.set_defaults(handler=handler)
