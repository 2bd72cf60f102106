"""The ``gimbal-gym train`` command line: its arguments, and the call of
:mod:`gimbal_gym.experiments.train`, where the experiment lives."""

from __future__ import annotations

from typing import Any

from gimbal_gym.cli._common import add_run_arguments, positive_int
from gimbal_gym.experiments.extras import require
from gimbal_gym.experiments.settings import SettingsError
from gimbal_gym.experiments.train import (
    ALGOS,
    SEARCH_ALGOS,
    TrainConfig,
    run,
)
from gimbal_gym.sbx_learners import SBX_ALGOS


def add_train(subparsers: Any) -> None:
    """``gimbal-gym train``: the parser and its handler."""
    import argparse

    p = subparsers.add_parser(
        "train",
        help="train a stable-baselines3 agent (PPO or SAC, or SBX's JAX PPO, SAC, TD3, TQC, "
        "CrossQ) on the batched environment, or search an MLP's weights (CMA-ES, ARS) in "
        "Rust rollouts",
        description="Train PPO or SAC (or sbx-ppo, sbx-sac, sbx-td3, sbx-tqc, sbx-crossq: "
        "SBX's JAX versions, the [sbx] extra) on GimbalSB3VecEnv (VecMonitor, VecNormalize "
        "of the observations) and write model.zip, vecnormalize.pkl, train.json (the exact "
        "command and settings) and learning_curve.png/.csv into --out.",
    )
    p.add_argument("--algo", choices=ALGOS, required=True, help="the algorithm")
    add_run_arguments(p, num_envs=16, seeds="train")
    p.add_argument("--timesteps", type=positive_int, required=True, help="environment steps")
    p.add_argument("--torch-threads", type=positive_int, default=1, help="torch threads")
    p.add_argument(
        "--net-arch", default="64,64", help="hidden layer sizes, comma-separated (default 64,64)"
    )
    p.add_argument("--learning-rate", type=float, default=1e-3)
    p.add_argument("--gamma", type=float, default=0.99, help="discount per 1 ms period")
    p.add_argument("--n-steps", type=positive_int, default=256, help="PPO steps per update")
    p.add_argument("--batch-size", type=positive_int, default=512, help="minibatch size")
    p.add_argument(
        "--log-std-init",
        type=float,
        default=None,
        help="initial log std of the policy's action noise (default: the algorithm's)",
    )
    p.add_argument("--no-normalize", action="store_true", help="no VecNormalize")
    p.add_argument("--norm-reward", action="store_true", help="VecNormalize also the rewards")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    search = p.add_argument_group("policy search (--algo cma-es, ars; gimbal_gym.search)")
    search.add_argument(
        "--hidden",
        default="",
        help="MLP hidden widths, comma-separated (default: the hyperparameter file's)",
    )
    search.add_argument(
        "--population",
        type=positive_int,
        default=None,
        help="candidates (cma-es) or directions (ars) per iteration",
    )
    search.add_argument("--top", type=positive_int, default=None, help="ARS's kept directions b")
    search.add_argument(
        "--noise",
        type=float,
        default=None,
        help="CMA-ES's initial step size, ARS's exploration noise",
    )
    search.add_argument("--step-size", type=float, default=None, help="ARS's step size alpha")
    search.add_argument(
        "--instances",
        type=positive_int,
        default=None,
        help="training instances per candidate and iteration",
    )

    def handler(args: argparse.Namespace) -> int:
        import shlex

        from gimbal_gym.experiments.settings import parse_overrides

        search = None
        if args.algo in SEARCH_ALGOS:
            if args.algo == "cma-es":
                require("gimbal-gym train --algo cma-es", "benchmark", "cmaes", "matplotlib")
            else:
                require("gimbal-gym train --algo ars", "reproduce", "matplotlib")
            search = _search_settings(args)
        elif args.algo not in SBX_ALGOS:  # sbx-*: validate names the [sbx] extra
            require("gimbal-gym train", "sb3", "stable_baselines3", "torch", "matplotlib")

        try:
            net_arch = tuple(int(x) for x in args.net_arch.split(","))
        except ValueError:
            raise SettingsError(
                f"--net-arch {args.net_arch!r}: expected sizes like 64,64"
            ) from None
        config = TrainConfig(
            algo=args.algo,
            scenario=args.scenario,
            timesteps=args.timesteps,
            out=args.out,
            overrides=parse_overrides(args.overrides),
            num_envs=args.num_envs,
            seed=args.seed,
            num_threads=args.num_threads,
            torch_threads=args.torch_threads,
            net_arch=net_arch,
            learning_rate=args.learning_rate,
            gamma=args.gamma,
            n_steps=args.n_steps,
            batch_size=args.batch_size,
            normalize=not args.no_normalize,
            norm_reward=args.norm_reward,
            log_std_init=args.log_std_init,
            search=search,
            command="gimbal-gym " + shlex.join(args.argv),
        )
        run(config, progress=not args.no_progress)
        return 0

    p.set_defaults(handler=handler)


def _search_settings(args: Any) -> Any:
    """The SearchSettings of the command line: the benchmark's hyperparameter file's table
    for the algorithm, with the options given replacing its values.

    Raises:
        SettingsError: a bad --hidden or a value the search refuses."""
    from gimbal_gym._core import OutOfRangeError
    from gimbal_gym.experiments.benchmark.protocol import hyperparameters
    from gimbal_gym.search import as_settings

    values: dict[str, Any] = hyperparameters(args.algo)
    if args.hidden.strip():
        try:
            values["hidden"] = tuple(int(x) for x in args.hidden.split(","))
        except ValueError:
            raise SettingsError(f"--hidden {args.hidden!r}: expected widths like 32,32") from None
    for name in ("population", "top", "noise", "step_size", "instances"):
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    try:
        return as_settings(args.algo, values)
    except OutOfRangeError as e:
        raise SettingsError(f"--algo {args.algo}: {e}") from e
