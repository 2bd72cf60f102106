"""How far the elevation of the sweep's instances strays from the grid value: the carrier
turns the gimbal against the vehicle's motion, so θ is not the start angle throughout.
Run from the repository root: python benchmarks/coupled_elevation_spread.py"""

import gymnasium as gym
import numpy as np

import gimbal_gym  # noqa: F401  (registers the environment)
from gimbal_gym.policies import PID

for theta0 in (0.0, 1.396263):
    venv = gym.make_vec(
        "gimbal_gym/Gimbal-v0",
        num_envs=1000,
        vectorization_mode="vector_entry_point",
        scenario="coupled-sine-dr",
        elevation=theta0,
        reference_amplitude=0.2,
        reference_phase=1.5707963267948966,
    )
    obs, _ = venv.reset(seed=0)
    pid = PID(secant_limit=6.0)
    offsets = []
    for _ in range(5000):  # one episode
        offsets.append(obs[:, -1].astype(float) - theta0)
        obs, *_ = venv.step(pid(obs))
    th = np.array(offsets)
    mean = th.mean(axis=0)
    print(
        f"elevation {theta0} rad: per-instance mean offset {mean.mean():+.4f} rad "
        f"(sd {mean.std():.4f}, largest {np.abs(mean).max():.3f}); per-instance largest "
        f"|offset|: 95th percentile {np.percentile(np.abs(th).max(axis=0), 95):.3f} rad, "
        f"largest {np.abs(th).max():.3f} rad"
    )
