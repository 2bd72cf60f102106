"""Your own controller beside the reference ones: the tuned PID, written in Python.

    python examples/my_controller.py [--num-envs 100] [--out out/my_controller]
    gimbal-gym evaluate --scenario paper-step-dr --policy pid \\
        --policy python:examples/my_controller.py:PythonPID --out out/my_controller

PythonPID is the law of crates/gimbal-core/src/control/pid.rs (gimbal_gym.policies.PID)
with the tuned default gains, on batched observations; run through ``rollout`` and
``gimbal-gym evaluate`` it gives the built-in PID's figures bit for bit.
"""

import argparse
from pathlib import Path

import numpy as np

from gimbal_gym.experiments.evaluate import EvaluateConfig, run
from gimbal_gym.metrics import rollout_metrics
from gimbal_gym.policies import PID, rollout


class PythonPID:
    """PID on the rate error r = x_d - x1 with a filtered derivative and conditional
    integration; ``reset(mask)`` clears the state of the instances that (re)start."""

    def __init__(self, dt: float = 1e-3, **gains: float):
        g = {**PID().params, **gains}  # the tuned defaults (default_gains.toml)
        self.kp, self.ki, self.kd, self.tau, self.u_max = (
            g[k] for k in ("kp", "ki", "kd", "derivative_filter", "u_max")
        )
        self.dt, self.state = dt, np.zeros((4, 0, 2))  # integral, derivative, r_prev, primed

    def reset(self, mask: np.ndarray) -> None:
        if self.state.shape[1] != len(mask):
            self.state = np.zeros((4, len(mask), 2))
        self.state[:, mask] = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        i_prev, d_prev, r_prev, primed = self.state
        r = -obs[:, [0, 7]].astype(np.float64)  # rate error fields of pitch and yaw
        r_prev, d_prev = np.where(primed > 0, r_prev, r), np.where(primed > 0, d_prev, 0.0)
        d = (self.tau * d_prev + self.kd * (r - r_prev)) / (self.tau + self.dt)
        p, step = self.kp * r, self.ki * self.dt * r
        i = np.clip(i_prev + step, -self.u_max, self.u_max)
        u = p + i + d
        i = np.where((np.abs(u) > self.u_max) & (step * u > 0.0), i_prev, i)
        self.state = np.stack([i, d, r, np.ones_like(r)])
        return np.clip(p + i + d, -self.u_max, self.u_max) * (1.0 / self.u_max)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-step-dr")
    parser.add_argument("--num-envs", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path("out/my_controller"))
    args = parser.parse_args()
    mine = rollout_metrics(rollout(PythonPID(), args.scenario, num_envs=args.num_envs))
    ref = rollout_metrics(rollout(PID(), args.scenario, num_envs=args.num_envs))
    same = all(np.array_equal(mine[k], ref[k], equal_nan=True) for k in ref)
    print(f"PythonPID RMSE {mine['rmse'].mean():.4g} rad/s, breach rate after 0.5 s ", end="")
    print(f"{mine['late_breach_rate'].mean():.3g}; identical to the built-in PID: {same}")
    policies = ["pid", f"python:{Path(__file__).resolve()}:PythonPID"]
    config = EvaluateConfig(args.scenario, policies, args.out, num_envs=args.num_envs)
    run(config, log=lambda _: None)
    print(f"gimbal-gym evaluate tables and plots: {args.out}")


if __name__ == "__main__":
    main()
