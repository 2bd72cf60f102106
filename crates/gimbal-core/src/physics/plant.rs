//! Eq. 1 of the paper for one axis, written in the relative rate v = x1 + w.
//!
//! The integrator works in `(v, x2)` because friction depends on `v` alone and the stick
//! phase is simply `v ≡ 0`; the inertial rate is recovered as `x1 = v - w(t)`.

use nalgebra::{Matrix2, Vector2};

use crate::physics::friction::Stribeck;
use crate::physics::params::PlantParams;

/// The coefficients of eq. 1 for one axis with the multipliers s_J, s_E, s_R applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisCoefficients {
    /// s_J / J_L, 1/(kg·m²).
    pub inv_inertia: f64,
    /// J_L / s_J, kg·m²: the reciprocal of `inv_inertia`, kept to spare a division.
    pub inertia: f64,
    /// s_E C_m C_e / L_a, N·m/(rad·s⁻¹)/s: back-EMF torque rate per unit relative rate.
    pub back_emf: f64,
    /// s_R R_a / L_a, 1/s: the torque loop's decay rate.
    pub resistance: f64,
    /// C_m k_PWM / L_a, N·m/(V·s): torque rate per volt.
    pub input_gain: f64,
}

/// Linearization of eq. 1 about an operating point, in the inertial state (x1, x2):
/// d(δx)/dt = A δx + B δu + E δw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearization {
    /// State matrix A (2×2).
    pub a: Matrix2<f64>,
    /// Input vector B (per volt).
    pub b: Vector2<f64>,
    /// Disturbance vector E (per rad/s of carrier rate).
    pub e: Vector2<f64>,
}

impl AxisCoefficients {
    /// Coefficients from the plant parameters and the three multipliers.
    pub fn new(p: &PlantParams, s_j: f64, s_e: f64, s_r: f64) -> Self {
        Self {
            inv_inertia: s_j / p.inertia,
            inertia: p.inertia / s_j,
            back_emf: s_e * p.torque_constant * p.back_emf_constant / p.inductance,
            resistance: s_r * p.resistance / p.inductance,
            input_gain: p.torque_constant * p.pwm_gain / p.inductance,
        }
    }

    /// d(v, x2)/dt on the slip branch `sign` (±1), with the carrier acceleration `accel`
    /// (dw/dt, rad/s²) and the voltage `u` (V).
    #[inline(always)]
    pub fn slip_derivative(
        &self,
        friction: &Stribeck,
        sign: f64,
        state: Vector2<f64>,
        accel: f64,
        u: f64,
    ) -> Vector2<f64> {
        let friction_torque = friction.slip_torque(state.x, sign);
        self.slip_rhs(state, friction_torque, accel, u)
    }

    /// [`AxisCoefficients::slip_derivative`] and its directional derivative along
    /// `tangent` (a rate of change of `state`), with `accel_rate` the rate of change of
    /// `accel` along the same path: forward differentiation of eq. 1 on a slip branch.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn slip_derivative_along(
        &self,
        friction: &Stribeck,
        sign: f64,
        state: Vector2<f64>,
        tangent: Vector2<f64>,
        accel: f64,
        accel_rate: f64,
        u: f64,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let (friction_torque, slope) = friction.slip_torque_and_slope(state.x, sign);
        let derivative = self.slip_rhs(state, friction_torque, accel, u);
        (derivative, self.slip_rate(slope, tangent, accel_rate))
    }

    /// The rate of change of eq. 1's right-hand side along `tangent`, given the friction
    /// slope dF/dv at the state.
    #[inline(always)]
    fn slip_rate(
        &self,
        friction_slope: f64,
        tangent: Vector2<f64>,
        accel_rate: f64,
    ) -> Vector2<f64> {
        let (dv, dx2) = (tangent.x, tangent.y);
        Vector2::new(
            self.inv_inertia * (dx2 - friction_slope * dv) + accel_rate,
            -self.back_emf * dv - self.resistance * dx2,
        )
    }

    /// Eq. 1 in `(v, x2)` with the friction torque given.
    #[inline(always)]
    fn slip_rhs(
        &self,
        state: Vector2<f64>,
        friction_torque: f64,
        accel: f64,
        u: f64,
    ) -> Vector2<f64> {
        let (v, x2) = (state.x, state.y);
        Vector2::new(
            self.inv_inertia * (x2 - friction_torque) + accel,
            -self.back_emf * v - self.resistance * x2 + self.input_gain * u,
        )
    }

    /// The friction torque that holding v = 0 needs: x2 + (J_L/s_J) dw/dt, N·m.
    #[inline(always)]
    pub fn stick_torque(&self, x2: f64, accel: f64) -> f64 {
        x2 + accel * self.inertia
    }

    /// The torque x2 settles to while stuck (v = 0) under constant `u`: C_m k_PWM u / R_a.
    #[inline(always)]
    pub fn stuck_torque_equilibrium(&self, u: f64) -> f64 {
        self.input_gain * u / self.resistance
    }

    /// The rate an axis at rest settles to under constant `u` with no disturbance, rad/s:
    /// 0 if the stuck torque equilibrium stays within F_s, else the largest root of
    /// b x1 + c F(x1) = g u on the slip branch of u's sign.
    pub fn steady_rate(&self, friction: &Stribeck, u: f64) -> f64 {
        if self.stuck_torque_equilibrium(u).abs() <= friction.stiction {
            return 0.0;
        }
        let s = u.signum();
        let h = |x: f64| {
            self.back_emf * x + self.resistance * friction.slip_torque(x, s) - self.input_gain * u
        };
        // h(hi) has the sign of s: there b x alone balances g u and friction adds to it.
        let hi = self.input_gain * u / self.back_emf;
        let n = 256;
        let grid = |i: usize| hi * i as f64 / n as f64;
        let i = (0..n).rev().find(|&i| s * h(grid(i)) <= 0.0).unwrap_or(0);
        let (mut lo, mut hi) = (grid(i), grid(i + 1));
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if s * h(mid) <= 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// Linearization about inertial rate `x1` and carrier rate `w` on the slip branch of
    /// v = x1 + w (at v = 0 the branch's one-sided slope, B_v, is used).
    pub fn linearize(&self, friction: &Stribeck, x1: f64, w: f64) -> Linearization {
        let v = x1 + w;
        let r = v / friction.stribeck_velocity;
        let slope = friction.viscous
            - v.signum() * (friction.stiction - friction.coulomb) * (-r * r).exp() * 2.0 * r
                / friction.stribeck_velocity;
        let df = self.inv_inertia * slope;
        Linearization {
            a: Matrix2::new(-df, self.inv_inertia, -self.back_emf, -self.resistance),
            b: Vector2::new(0.0, self.input_gain),
            e: Vector2::new(-df, -self.back_emf),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nominal() -> (AxisCoefficients, Stribeck) {
        let p = PlantParams::default();
        (AxisCoefficients::new(&p, 1.0, 1.0, 1.0), Stribeck::from(&p))
    }

    #[test]
    fn coefficients_from_table_1_and_scales() {
        let p = PlantParams::default();
        let c = AxisCoefficients::new(&p, 1.5, 0.5, 2.0);
        assert!((c.inv_inertia - 1.5 / 0.0012).abs() < 1e-9);
        assert!((c.back_emf - 0.5 * 0.625 * 0.75 / 0.062).abs() < 1e-12);
        assert!((c.resistance - 2.0 * 5.1 / 0.062).abs() < 1e-12);
        assert!((c.input_gain - 0.625 * 3.75 / 0.062).abs() < 1e-12);
    }

    #[test]
    fn steady_rate_balances_eq_1() {
        let (c, f) = nominal();
        // Far above the Stribeck region: (g u - c F_c) / (b + c B_v).
        let u = 5.0;
        let analytic =
            (c.input_gain * u - c.resistance * 0.2) / (c.back_emf + c.resistance * 0.017);
        assert!((c.steady_rate(&f, u) - analytic).abs() < 1e-9);
        assert!((c.steady_rate(&f, -u) + analytic).abs() < 1e-9);
        // A voltage whose stuck torque stays below F_s never moves the axis.
        assert_eq!(c.steady_rate(&f, 0.5), 0.0);
    }

    #[test]
    fn linearization_matches_finite_differences() {
        let (c, f) = nominal();
        let (x1, w, x2, u) = (0.15, 0.05, 0.3, 1.0);
        let lin = c.linearize(&f, x1, w);
        let rhs = |x1: f64, x2: f64, w: f64, u: f64| {
            c.slip_derivative(&f, 1.0, Vector2::new(x1 + w, x2), 0.0, u) - Vector2::new(0.0, 0.0)
        };
        let h = 1e-7;
        // columns of A: derivative of d(x1,x2)/dt; note d(v)/dt = d(x1)/dt when dw/dt = 0
        let d1 = (rhs(x1 + h, x2, w, u) - rhs(x1 - h, x2, w, u)) / (2.0 * h);
        let d2 = (rhs(x1, x2 + h, w, u) - rhs(x1, x2 - h, w, u)) / (2.0 * h);
        let dw = (rhs(x1, x2, w + h, u) - rhs(x1, x2, w - h, u)) / (2.0 * h);
        let du = (rhs(x1, x2, w, u + h) - rhs(x1, x2, w, u - h)) / (2.0 * h);
        let tol = 1e-4;
        assert!((lin.a.column(0) - d1).norm() < tol * d1.norm().max(1.0));
        assert!((lin.a.column(1) - d2).norm() < tol * d2.norm().max(1.0));
        assert!((lin.e - dw).norm() < tol * dw.norm().max(1.0));
        assert!((lin.b - du).norm() < tol);
    }

    #[test]
    fn nominal_linear_modes_are_stable_and_underdamped() {
        let (c, f) = nominal();
        let lin = c.linearize(&f, 5.0, 0.0);
        let eig = lin.a.complex_eigenvalues();
        for z in eig.iter() {
            assert!(z.re < 0.0 && z.im.abs() > 0.0, "{z}");
        }
    }
}
