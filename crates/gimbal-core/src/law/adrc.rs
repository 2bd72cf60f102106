//! Linear active disturbance rejection control (LADRC, Gao's bandwidth parametrization)
//! on the rate loop, per axis and batched on observations.
//!
//! From voltage to rate each axis is exactly of second order: with y = x1,
//!
//! ```text
//! y'' = b u + f,   b = C_m k_PWM / (L_a J_L)   (≈ 31 500 rad/s³ per V, Table 1)
//! f   = -(1/J_L) [ (C_m C_e / L_a) v + (R_a / L_a) x2 + dF_f(v)/dt ]
//! ```
//!
//! so everything but the input (back-EMF, armature lag, the carrier's rate, friction and
//! its jumps at v = 0, and the error of the guess b0 of b) is one "total disturbance" f,
//! which an extended state observer (ESO) estimates as a third state and the control
//! cancels:
//!
//! ```text
//! ESO (z1 ≈ y, z2 ≈ y', z3 ≈ f), current discrete form for the control period T, from
//! the zero-order-hold model of the chain z1' = z2, z2' = z3 + b0 u, z3' = 0:
//!   predict  z̄ = Φ z + Γ u_{k-1},  Φ = [[1, T, T²/2], [0, 1, T], [0, 0, 1]],
//!                                 Γ = b0 [T²/2, T, 0]
//!   correct  z = z̄ + L (y_k - z̄1),  L = [1 - β³, 3 (1 - β)² (1 + β) / (2T), (1 - β)³ / T²]
//!            with β = exp(-ω_o T): the estimation error decays with a triple pole at β,
//!            the discrete image of s = -ω_o.
//! control  u0 = ω_c² (r - z1) + 2 ω_c (r' - z2),   u = (u0 - z3) / b0, limited to ±u_max
//! ```
//!
//! With a perfect estimate the loop is e'' + 2 ω_c e' + ω_c² e = r'' for e = r - y: a
//! double pole at -ω_c. r is the observed reference and r' its backward difference
//! (0 at the first sample after a reset). The observer is fed the voltage actually
//! applied (after the limit), so saturation cannot wind it up. It is initialized at the
//! first sample after a reset with z = (y, 0, 0).
//!
//! The law reads a measured rate and a reference only; the ADRC policy
//! ([`crate::control::adrc`]) feeds it the observation's, and the task's residual mode
//! (`residual = "adrc"`) runs it under an agent, its observer fed the voltage actually
//! applied, the agent's residual included ([`AdrcState::previous_voltage`]).

use crate::error::{GimbalError, Result};
use crate::named_params::parameter_names;
use crate::physics::params::PlantParams;

/// LADRC parameters. Plain data: check with [`AdrcParams::validate`] (building an
/// [`AdrcPolicy`] validates). Defaults (a hand design; the tuning procedure shared with
/// PID and PPC starts from it): ω_c = 200 rad/s, the default PID's closed-loop pole;
/// ω_o = 10 ω_c, the usual observer-to-controller ratio (ω_o T = 2 at 1 ms, β ≈ 0.14);
/// b0 the nominal b of Table 1 ([`AdrcParams::nominal_b0`], ≈ 31 502 rad/s³ per V);
/// u_max = 10 V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdrcParams {
    /// Observer bandwidth ω_o, rad/s (> 0): the ESO's error decays as exp(-ω_o t).
    /// Default 2000.
    pub omega_o: f64,
    /// Controller bandwidth ω_c, rad/s (> 0): the double closed-loop pole. Default 200.
    pub omega_c: f64,
    /// Input gain b0, rad/s³ per V (> 0): the guess of b = C_m k_PWM / (L_a J_L).
    /// Default the nominal plant's, ≈ 31 502.
    pub b0: f64,
    /// Voltage limit u_max, V (> 0). Default 10.
    pub u_max: f64,
}

impl AdrcParams {
    /// b = C_m k_PWM / (L_a J_L) of `plant`, rad/s³ per V.
    pub fn nominal_b0(plant: &PlantParams) -> f64 {
        plant.torque_constant * plant.pwm_gain / (plant.inductance * plant.inertia)
    }
}

impl Default for AdrcParams {
    fn default() -> Self {
        Self {
            omega_o: 2000.0,
            omega_c: 200.0,
            b0: Self::nominal_b0(&PlantParams::default()),
            u_max: 10.0,
        }
    }
}

parameter_names! {
    /// The parameter names in declaration order, as used by the bindings.
    ADRC_PARAM_NAMES for AdrcParams, "ADRC parameter" {
        omega_o => "omega_o",
        omega_c => "omega_c",
        b0 => "b0",
        u_max => "u_max",
    }
}

impl AdrcParams {
    /// Checks that every parameter is finite and > 0.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in self.values() {
            if !(value.is_finite() && value > 0.0) {
                return Err(GimbalError::OutOfRange {
                    name: name.into(),
                    message: format!("ADRC parameter must be finite and > 0, got {value}"),
                });
            }
        }
        Ok(())
    }

    /// The ESO correction gains L for control period `dt` (s): see the module docs.
    pub fn observer_gains(&self, dt: f64) -> [f64; 3] {
        let beta = (-self.omega_o * dt).exp();
        let m = 1.0 - beta;
        [
            1.0 - beta * beta * beta,
            1.5 * m * m * (1.0 + beta) / dt,
            m * m * m / (dt * dt),
        ]
    }

    /// One sample of the law on the measured rate `rate` (x1, rad/s) and the reference
    /// `reference` (x_d, rad/s) with control period `dt` (s, > 0): updates `state` and
    /// returns the voltage (V, within ±u_max). The params must be valid.
    #[inline(always)]
    pub fn voltage(&self, state: &mut AdrcState, rate: f64, reference: f64, dt: f64) -> f64 {
        if !state.primed {
            state.previous_reference = reference;
        }
        self.observe(state, rate, dt);
        let [z1, z2, z3] = state.estimate;
        let reference_rate = (reference - state.previous_reference) / dt;
        let u0 = self.omega_c * self.omega_c * (reference - z1)
            + 2.0 * self.omega_c * (reference_rate - z2);
        let u = ((u0 - z3) / self.b0).clamp(-self.u_max, self.u_max);
        state.previous_voltage = u;
        state.previous_reference = reference;
        u
    }

    /// The observer's half of [`AdrcParams::voltage`]: one ESO sample on the measured rate
    /// `rate` (rad/s) with control period `dt` (s), predicting with
    /// [`AdrcState::previous_voltage`] (the initialization z = (y, 0, 0) at the first
    /// sample after a reset). The caller sets `previous_voltage` to the voltage applied
    /// over the next period.
    #[inline(always)]
    pub fn observe(&self, state: &mut AdrcState, rate: f64, dt: f64) {
        if state.primed {
            let [z1, z2, z3] = state.estimate;
            let bu = self.b0 * state.previous_voltage;
            let p1 = z1 + dt * z2 + 0.5 * dt * dt * (z3 + bu);
            let p2 = z2 + dt * (z3 + bu);
            let innovation = rate - p1;
            let [l1, l2, l3] = self.observer_gains(dt);
            state.estimate = [
                p1 + l1 * innovation,
                p2 + l2 * innovation,
                z3 + l3 * innovation,
            ];
        } else {
            state.estimate = [rate, 0.0, 0.0];
        }
        state.primed = true;
    }
}

/// The memory of one axis's ADRC between samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdrcState {
    /// ESO estimate (z1 rad/s, z2 rad/s², z3 rad/s³) of (y, y', f).
    pub estimate: [f64; 3],
    /// Voltage applied over the last period, V.
    pub previous_voltage: f64,
    /// Reference of the last sample, rad/s.
    pub previous_reference: f64,
    /// False until the first sample after a reset.
    pub primed: bool,
}
