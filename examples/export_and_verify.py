"""Export the committed best agent and the tuned PID to C, compile them, and print their
parity with the originals in open and closed loop.

    python examples/export_and_verify.py --out out/export [--num-envs 100] [--seconds 5]

The agent is the best run of the committed benchmark (docs/benchmark/results.md:
PPO-Lagrangian over the tuned PID on paper-sine-dr); its export folds in the observation
normalization, the deterministic action and the residual PID, and runs on the plain task.
Each export is written to ``OUT/NAME/`` (``NAME.h``, ``NAME.c``), compiled with ``cc`` and
run as a batched policy in the same rollouts as its original (docs/export.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gimbal_gym.experiments.export import evaluate_figures, open_loop_tolerance
from gimbal_gym.export.c import generate_c, write_c
from gimbal_gym.export.compiled import compile_c
from gimbal_gym.export.controllers import controller_of
from gimbal_gym.export.parity import check

ROOT = Path(__file__).resolve().parent.parent
BEST_AGENT = ROOT / "agents" / "ppo-lagrangian-residual-paper-sine-dr"
SCENARIO = "paper-sine-dr"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--num-envs", type=int, default=100, help="closed-loop instances")
    parser.add_argument("--open-loop-envs", type=int, default=20, help="replayed instances")
    parser.add_argument("--seconds", type=float, default=None, help="episode length, s")
    parser.add_argument("--precision", default="f64", help="f64 or f32")
    args = parser.parse_args()
    overrides = {} if args.seconds is None else {"episode_seconds": args.seconds}
    for policy, name in ((f"sb3:{BEST_AGENT}", "gg_agent"), ("pid", "gg_pid")):
        ctrl = controller_of(policy, SCENARIO, overrides)
        code = generate_c(ctrl, name, args.precision)
        header, source = write_c(code, args.out / name)
        lib = compile_c(code)
        opened = compile_c(generate_c(ctrl, name, args.precision, command_from_obs=True))
        r = check(
            ctrl,
            lib.policy,
            opened.policy,
            SCENARIO,
            evaluate_figures,
            num_envs=args.num_envs,
            open_loop_envs=args.open_loop_envs,
            **overrides,
        )
        tol = open_loop_tolerance(ctrl, args.precision)
        print(f"{ctrl.label} ({args.precision}): wrote {header} and {source}")
        print(
            f"  open loop: {r.open_loop_observations} observations, max |difference| "
            f"{r.open_loop_max_abs:.3g} of u_max (tolerance {tol:g})"
        )
        print(
            f"  closed loop: {r.closed_loop_instances} instances, max relative difference of "
            f"the evaluate table's {len(r.original)} figures {r.closed_loop_max_relative:.3g}"
            f" ({r.closed_loop_worst_figure or 'all equal'})"
        )
        for key in ("late_breach_rate.mean", "rmse.mean", "rms_voltage.mean"):
            print(f"    {key}: original {r.original[key]:.6g}, export {r.exported[key]:.6g}")


if __name__ == "__main__":
    main()
