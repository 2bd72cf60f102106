"""The paper's two-axis gimbal written the way a user would in numpy: plain RK4 at 1 ms.

This is the baseline of ``gimbal-gym bench`` (row "numpy RK4"): the same plant as
``gimbal_gym`` (docs/design.md section 1, Table 1, 50% perturbation of s_J, s_E, s_R per axis
and instance, carrier disturbance A sin(omega t + phi)), stepped with one fixed RK4 step per
1 ms control period and eq. 2 evaluated literally (sgn(0) = 0, no stick phase), plus the
observation and envelope reward a task needs. It is what gimbal_gym's integrator replaces:
this scheme measures 0.6-30% off a converged solution, where the default
gimbal_gym integrator stays within 0.02%.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

# Table 1 (SI units).
J_L, C_M, L_A, R_A, K_PWM, C_E = 0.0012, 0.625, 0.062, 5.1, 3.75, 0.75
F_C, F_S, B_V, V_S = 0.2, 0.3, 0.017, 0.2
U_MAX = 10.0


class NumpyGimbal:
    """``num_envs`` two-axis gimbals as (num_envs, 2) numpy arrays.

    ``step(actions)`` takes normalized voltages in [-1, 1] (num_envs, 2) and returns
    ``(obs, reward)``: obs (num_envs, 5) float32 (rate error and rate per axis, time),
    reward (num_envs,) the envelope reward 1 - |e| / bound averaged over the axes.
    """

    def __init__(
        self, num_envs: int, seed: int = 0, dt: float = 1e-3, perturbation: float = 0.5
    ) -> None:
        rng = np.random.default_rng(seed)
        shape = (num_envs, 2)
        draw = lambda: rng.uniform(1 - perturbation, 1 + perturbation, shape)  # noqa: E731
        self.a = draw() / J_L  # s_J / J_L
        self.b = draw() * C_M * C_E / L_A  # s_E C_m C_e / L_a
        self.c = draw() * R_A / L_A  # s_R R_a / L_a
        self.g = C_M * K_PWM / L_A
        self.amplitude = np.ones(shape)
        self.omega = np.full(shape, 3.0)
        self.phase = np.full(shape, -0.5)
        self.dt = dt
        self.x1 = np.zeros(shape)
        self.x2 = np.zeros(shape)
        self.t = 0.0

    def _carrier(self, t: float) -> NDArray[np.float64]:
        return self.amplitude * np.sin(self.omega * t + self.phase)

    def _derivative(
        self, x1: NDArray[np.float64], x2: NDArray[np.float64], t: float, u: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        v = x1 + self._carrier(t)
        friction = (F_C + (F_S - F_C) * np.exp(-((v / V_S) ** 2))) * np.sign(v) + B_V * v
        return self.a * (x2 - friction), -self.b * v - self.c * x2 + self.g * u

    def step(
        self, actions: NDArray[np.floating[Any]]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        """One 1 ms control period with zero-order-hold voltages ``U_MAX * actions``."""
        u = U_MAX * np.clip(actions, -1.0, 1.0)
        h, t = self.dt, self.t
        k1 = self._derivative(self.x1, self.x2, t, u)
        k2 = self._derivative(self.x1 + 0.5 * h * k1[0], self.x2 + 0.5 * h * k1[1], t + 0.5 * h, u)
        k3 = self._derivative(self.x1 + 0.5 * h * k2[0], self.x2 + 0.5 * h * k2[1], t + 0.5 * h, u)
        k4 = self._derivative(self.x1 + h * k3[0], self.x2 + h * k3[1], t + h, u)
        self.x1 = self.x1 + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.x2 = self.x2 + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.t = t + h
        # The paper-step task: unit rate step, PPC envelope csch(10 t + 0.1) + 0.03.
        error = self.x1 - 1.0
        bound = 1.0 / np.sinh(10.0 * self.t + 0.1) + 0.03
        reward = np.mean(1.0 - np.minimum(np.abs(error) / bound, 1.0), axis=1)
        obs = np.empty((self.x1.shape[0], 5), dtype=np.float32)
        obs[:, 0:2] = error
        obs[:, 2:4] = self.x1
        obs[:, 4] = self.t
        return obs, reward
