"""The ``gimbal-gym benchmark`` command line: its arguments, and the call of
:mod:`gimbal_gym.experiments.benchmark`, where the benchmark lives (its docs are the
command's description)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from gimbal_gym.cli._common import SCENARIO_HELP, positive_int
from gimbal_gym.experiments import benchmark as _benchmark
from gimbal_gym.experiments.benchmark import (
    ALGOS,
    BOOTSTRAP_REPS,
    CHECKPOINTS,
    DEFAULT_NUM_ENVS,
    EVAL_INSTANCES,
    SEARCH_ALGOS,
    VARIANTS,
    BenchmarkConfig,
    export_best,
    require_statistics,
    run,
)
from gimbal_gym.experiments.extras import require, require_all
from gimbal_gym.sbx_learners import SBX_ALGOS, SBX_EXTRA, SBX_MODULES


def add_benchmark(subparsers: Any) -> None:
    """Registers ``gimbal-gym benchmark``."""
    parser = subparsers.add_parser(
        "benchmark",
        help="train, evaluate by the protocol and aggregate learned controllers",
        description=_benchmark.__doc__,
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
    parser.add_argument(
        "--num-envs",
        type=positive_int,
        default=DEFAULT_NUM_ENVS,
        help=f"instances per run (default {DEFAULT_NUM_ENVS}); a size with its own [batch.N.ALGO] "
        "table in the hyperparameter file takes those settings",
    )
    parser.add_argument(
        "--cost-limit", type=float, default=None, help="PPO-Lagrangian's mean episode cost limit"
    )
    parser.add_argument(
        "--eval-instances",
        type=positive_int,
        default=EVAL_INSTANCES,
        help=f"held-out instances (default {EVAL_INSTANCES}, the protocol's)",
    )
    parser.add_argument(
        "--policy",
        action="append",
        default=[],
        dest="policies",
        metavar="python:MODULE:NAME",
        help="your own controller, evaluated by the protocol beside the reference rows "
        "(python:MODULE:NAME or python:FILE.py:NAME; repeatable)",
    )
    parser.add_argument(
        "--checkpoints",
        type=int,
        default=CHECKPOINTS,
        help=f"budget checkpoints per run: validation figures at k/K of the budget, for the "
        f"budget curves (default {CHECKPOINTS}; 0: none)",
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
        needs = [("benchmark", modules, "")]
        if set(args.algo) & set(SBX_ALGOS):
            needs.append((SBX_EXTRA, list(SBX_MODULES), ""))
        require_all("gimbal-gym benchmark", needs)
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
            checkpoints=args.checkpoints,
            policies=tuple(args.policies),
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
