"""Run a batch of perturbed, disturbed gimbals open loop and report throughput.

    python -m gimbal_gym.tools.demo [--num-envs 4096] [--seconds 2] [--repeats 5] [--num-threads N]

Builds a Simulator with the paper's 50% parameter perturbation and carrier disturbance
sin(3t - 0.5) rad/s on both axes, then steps it through 1 ms control periods with
pre-generated uniformly random voltages in [-3, 3] V. Throughput is environment steps per
second (one instance, both axes, one period), the median over the repeats, timed around
the step calls only.
"""

import argparse
import platform
import statistics
import time

import numpy as np

from gimbal_gym import Simulator

DT = 1e-3
PERTURBATION = 0.5
U_RANGE = 3.0


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (Linux), else what platform reports."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def configure(sim: Simulator, seed: int) -> None:
    """Perturb every plant and apply the paper's disturbance sin(3t - 0.5) on both axes."""
    sim.perturb(PERTURBATION, seed)
    ones = np.ones((sim.num_envs, 2))
    sim.set_disturbance(amplitude=ones, omega=3.0 * ones, phase=-0.5 * ones)


def run(sim: Simulator, voltages: np.ndarray) -> float:
    """Steps through `voltages` (periods, num_envs, 2) from reset; returns seconds taken."""
    sim.reset()
    start = time.perf_counter()
    for voltage in voltages:
        sim.step(voltage)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated time per run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--num-threads", type=int, default=None, help="default: all cores")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    sim = Simulator(args.num_envs, dt=DT, num_threads=args.num_threads)
    configure(sim, args.seed)
    periods = round(args.seconds / DT)
    rng = np.random.default_rng(args.seed)
    voltages = rng.uniform(-U_RANGE, U_RANGE, (periods, sim.num_envs, 2))

    print(
        f"gimbal-gym demo: {sim.num_envs} two-axis gimbals, {PERTURBATION:.0%} perturbation "
        f"of s_J, s_E, s_R (seed {args.seed}), carrier disturbance sin(3t - 0.5) rad/s on "
        f"both axes"
    )
    print(
        f"stepping {periods} periods of {DT * 1e3:g} ms ({periods * DT:g} s) with random "
        f"voltages in [-{U_RANGE:g}, {U_RANGE:g}] V, {args.repeats} repeats"
    )
    seconds = [run(sim, voltages) for _ in range(args.repeats)]
    env_steps = sim.num_envs * periods

    stuck = np.mean(sim.friction_mode == 0)
    print(
        f"after {sim.time[0]:g} s: |rate| mean {np.abs(sim.rate).mean():.3f} rad/s, "
        f"max {np.abs(sim.rate).max():.3f} rad/s; {stuck:.1%} of axes stuck to the carrier"
    )
    median = statistics.median(seconds)
    print(
        f"throughput: {env_steps / median:,.0f} env steps/s (median of {args.repeats}; "
        f"{median * 1e3:.1f} ms per run, {median / periods * 1e6:.1f} us per batch step)"
    )
    print(f"threads: {sim.num_threads}; CPU: {cpu_model()}")


if __name__ == "__main__":
    main()
