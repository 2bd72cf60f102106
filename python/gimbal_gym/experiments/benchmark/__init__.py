"""``gimbal-gym benchmark``: learned controllers trained, evaluated by a fixed protocol and
aggregated over training seeds (docs/benchmark.md is the protocol).

    gimbal-gym benchmark --task paper-sine-dr --algo ppo --algo sac --variant plain \\
        --variant residual --seeds 5 --timesteps 300000 --out DIR [--backend ray]

``--algo`` takes SB3's and sb3-contrib's learners, SBX's JAX versions of five of them
(``sbx-ppo``, ``sbx-sac``, ``sbx-td3``, ``sbx-tqc``, ``sbx-crossq``; the ``[sbx]`` extra),
the constrained PPOs and the policy searches (``cma-es``, ``ars``).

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

import importlib

# By role: protocol (names, seeds, settings, evaluation, score), training (one run),
# runs (checks, orchestration, result files), results (aggregation, tables), plots.
from gimbal_gym.experiments.benchmark.plots import (
    plot_budget_curves,
    plot_lagrangian,
    plot_learning_curves,
    plot_performance_profile,
)
from gimbal_gym.experiments.benchmark.protocol import (
    ALGOS,
    BOOTSTRAP_REPS,
    CHECKPOINTS,
    DEFAULT_NUM_ENVS,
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
    run_label,
    run_name,
    training_seeds,
    validation_figures,
)
from gimbal_gym.experiments.benchmark.results import (
    TARGETS,
    best_run,
    export_best,
    improvement_probability,
    interval_estimates,
    result_rows,
    summary_markdown,
    target_line,
)
from gimbal_gym.experiments.benchmark.runs import (
    run,
    stored_runs,
    validate,
    write_results,
)
from gimbal_gym.experiments.benchmark.training import (
    compute_run,
    make_model,
    train_and_evaluate,
)
from gimbal_gym.experiments.settings import SettingsError

__all__ = [
    "ALGOS",
    "BOOTSTRAP_REPS",
    "CHECKPOINTS",
    "DEFAULT_NUM_ENVS",
    "EVAL_INSTANCES",
    "EVAL_SEED_BASE",
    "FIGURES",
    "HYPERPARAMETERS_PATH",
    "MAX_TRAIN_SEED",
    "REFERENCES",
    "REFERENCE_LABELS",
    "SEARCH_ALGOS",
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
    "plot_budget_curves",
    "plot_lagrangian",
    "plot_learning_curves",
    "plot_performance_profile",
    "reference_record",
    "result_rows",
    "run",
    "run_label",
    "run_name",
    "stored_runs",
    "summary_markdown",
    "target_line",
    "train_and_evaluate",
    "training_seeds",
    "validate",
    "validation_figures",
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
