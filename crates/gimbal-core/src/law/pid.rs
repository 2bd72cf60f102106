//! The discrete PID law on the rate error (docs/design.md section 2): the reference
//! policy's (`control::pid`) and the residual mode's (`task::action`).
//!
//! Per axis, with the tracking error r = x_d - x1 (the policy feeds it the negated rate
//! error of the observation), sampled every control period T:
//!
//! ```text
//! P_k = kp r_k
//! D_k = tau/(tau + T) D_{k-1} + kd/(tau + T) (r_k - r_{k-1})     filtered derivative
//! I_k = I_{k-1} + ki T r_k   (conditional integration, see below), |I_k| <= u_max
//! u_k = clamp(P_k + I_k + D_k, -u_max, u_max)
//! ```
//!
//! * **Derivative filter**: kd s / (1 + tau s), discretized by backward Euler, which is
//!   stable and does not ring for any tau >= 0 (tau = 0 is the unfiltered backward
//!   difference). `tau` is [`PidParams::derivative_filter`], in seconds.
//! * **No derivative kick after reset**: the first sample after a reset takes
//!   r_{k-1} = r_k and D_{k-1} = 0, so D is 0 there however large the initial error.
//! * **Anti-windup by conditional integration** (clamping): the integrator step of sample
//!   k is discarded when, with it, the unclamped output would exceed ±u_max and the step
//!   pushes further in that direction; the integral term is moreover kept within
//!   ±u_max. So under any saturation the integrator stays bounded by u_max and unwinds
//!   as soon as the error changes sign.
//!
//! The integral uses the current error (backward Euler), so a constant error r from reset
//! gives u_k = kp r + (k + 1) ki T r while unsaturated.
//!
//! * **Secant correction** (coupled gimbal, optional): the yaw gyro sees the azimuth
//!   motor's rate through cos θ, so the yaw loop's gain falls with the elevation θ. With
//!   [`PidParams::secant_limit`] L > 0 the yaw tracking error is multiplied by
//!   sec θ, clamped to [-L, L], before the law above, which schedules all three terms by
//!   sec θ (the anti-windup still judges the real output). Near θ = ±90° (|cos θ| < 1/L)
//!   the factor holds at ±L with the sign of cos θ. θ is the observation's last field,
//!   which the coupled model's observation carries; pitch is unchanged.

use crate::error::{GimbalError, Result};
use crate::named_params::parameter_names;
use crate::physics::params::PlantParams;

/// PID gains and limits. Plain data: check with [`PidParams::validate`] (building a
/// [`crate::control::pid::PidPolicy`] validates). The defaults are [`PidParams::pole_placement`] on the nominal
/// plant with a triple pole at 200 rad/s, a 1 ms derivative filter and u_max = 10 V:
/// kp ≈ 3.57, ki ≈ 254, kd ≈ 0.0160.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidParams {
    /// Proportional gain kp, V per rad/s of rate error. Default ≈ 3.57.
    pub kp: f64,
    /// Integral gain ki, V per rad of integrated rate error (V/(rad/s)/s). Default ≈ 254.
    pub ki: f64,
    /// Derivative gain kd, V per rad/s² (V·s/(rad/s)). Default ≈ 0.0160.
    pub kd: f64,
    /// Time constant tau of the first-order derivative filter, s (>= 0; 0 disables the
    /// filter). Default 0.001, one control period.
    pub derivative_filter: f64,
    /// Voltage limit u_max, V. Default 10.
    pub u_max: f64,
    /// Largest secant factor |sec θ| of the yaw correction (>= 1), or 0 for none (coupled
    /// gimbal only: it reads the elevation field). Default 0.
    pub secant_limit: f64,
}

/// Closed-loop pole of the default PID design, rad/s (triple).
pub const DEFAULT_PID_POLE: f64 = 200.0;

impl Default for PidParams {
    /// `pole_placement(&PlantParams::default(), DEFAULT_PID_POLE, 1e-3, 10.0)`.
    fn default() -> Self {
        Self::pole_placement(&PlantParams::default(), DEFAULT_PID_POLE, 1e-3, 10.0)
    }
}

impl PidParams {
    /// Gains that put the three closed-loop poles of the unfiltered continuous loop at
    /// s = -`pole` (rad/s), on `plant` linearized on its slip branch away from the
    /// Stribeck region (viscous slope B_v), voltage to rate:
    /// P(s) = G / (s² + a1 s + a0) with G = C_m k_PWM/(L_a J_L), a1 = R_a/L_a + B_v/J_L,
    /// a0 = (R_a B_v + C_m C_e)/(L_a J_L) (for Table 1: G ≈ 31 500 /(V·s²), a1 ≈ 96.4 /s,
    /// a0 ≈ 7 470 /s²). Matching s³ + (a1 + G kd) s² + (a0 + G kp) s + G ki to
    /// (s + pole)³ gives kd = (3 pole - a1)/G, kp = (3 pole² - a0)/G, ki = pole³/G
    /// (kp, kd floored at 0 for slow poles).
    ///
    /// The default pole, 200 rad/s, is 0.2 rad per 1 ms period: fast enough that the
    /// nominal paper-step run stays inside its envelope, slow enough that the zero-order
    /// hold and a one-period derivative filter leave it well damped (on that run 250
    /// rad/s with a 2 ms filter already breaches). The Python package's `PID()` starts
    /// from tuned gains instead (`benchmarks/tune.py`).
    pub fn pole_placement(
        plant: &PlantParams,
        pole: f64,
        derivative_filter: f64,
        u_max: f64,
    ) -> Self {
        let j = plant.inertia;
        let g = plant.torque_constant * plant.pwm_gain / (plant.inductance * j);
        let a1 = plant.resistance / plant.inductance + plant.viscous / j;
        let a0 = (plant.resistance * plant.viscous
            + plant.torque_constant * plant.back_emf_constant)
            / (plant.inductance * j);
        Self {
            kp: ((3.0 * pole * pole - a0) / g).max(0.0),
            ki: pole * pole * pole / g,
            kd: ((3.0 * pole - a1) / g).max(0.0),
            derivative_filter,
            u_max,
            secant_limit: 0.0,
        }
    }
}

parameter_names! {
    /// The parameter names in declaration order, as used by the bindings.
    PID_PARAM_NAMES for PidParams, "PID parameter" {
        kp => "kp",
        ki => "ki",
        kd => "kd",
        derivative_filter => "derivative_filter",
        u_max => "u_max",
        secant_limit => "secant_limit",
    }
}

impl PidParams {
    /// Checks that all values are finite, the gains and the filter time constant are
    /// >= 0, at least one gain is > 0, u_max > 0 and the secant limit 0 or >= 1.
    pub fn validate(&self) -> Result<()> {
        if !(self.secant_limit == 0.0 || self.secant_limit >= 1.0)
            || self.secant_limit.is_infinite()
        {
            return Err(GimbalError::OutOfRange {
                name: "secant_limit".into(),
                message: format!(
                    "must be 0 (no secant correction) or a finite factor >= 1, got {}",
                    self.secant_limit
                ),
            });
        }
        for (name, value) in self.values() {
            let positive = name == "u_max";
            let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
            if !ok {
                let need = if positive { "> 0" } else { ">= 0" };
                return Err(GimbalError::OutOfRange {
                    name: name.into(),
                    message: format!("PID parameter must be finite and {need}, got {value}"),
                });
            }
        }
        if self.kp == 0.0 && self.ki == 0.0 && self.kd == 0.0 {
            return Err(GimbalError::OutOfRange {
                name: "kp".into(),
                message: "kp, ki and kd are all 0: the controller would do nothing".into(),
            });
        }
        Ok(())
    }
}

/// The memory of one axis's PID between samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidState {
    /// Integral term I, V.
    pub integral: f64,
    /// Filtered derivative term D, V.
    pub derivative: f64,
    /// Previous tracking error r = x_d - x1, rad/s.
    pub previous_error: f64,
    /// False until the first sample after a reset.
    pub primed: bool,
}

impl PidParams {
    /// One sample of the law for tracking error r = x_d - x1 (rad/s) with control period
    /// `dt` (s): updates `state` and returns the voltage (V, within ±u_max). The params
    /// must be valid and `dt` > 0.
    #[inline(always)]
    pub fn voltage(&self, state: &mut PidState, error: f64, dt: f64) -> f64 {
        self.voltage_with_feedforward(state, error, 0.0, dt)
    }

    /// [`PidParams::voltage`] with `feedforward` (V) added to P + I + D before the limit;
    /// the conditional integration judges saturation on the sum.
    #[inline(always)]
    pub fn voltage_with_feedforward(
        &self,
        state: &mut PidState,
        error: f64,
        feedforward: f64,
        dt: f64,
    ) -> f64 {
        let previous = if state.primed {
            state.previous_error
        } else {
            state.derivative = 0.0;
            error
        };
        let denom = self.derivative_filter + dt;
        let d = (self.derivative_filter * state.derivative + self.kd * (error - previous)) / denom;
        let p = self.kp * error;
        let step = self.ki * dt * error;
        let mut i = (state.integral + step).clamp(-self.u_max, self.u_max);
        let unclamped = p + i + d + feedforward;
        if unclamped.abs() > self.u_max && step * unclamped > 0.0 {
            // Conditional integration: this step would only deepen the saturation.
            i = state.integral;
        }
        state.integral = i;
        state.derivative = d;
        state.previous_error = error;
        state.primed = true;
        (p + i + d + feedforward).clamp(-self.u_max, self.u_max)
    }
}

impl PidParams {
    /// The yaw correction factor sec θ, clamped to ±[`PidParams::secant_limit`] (> 0).
    #[inline]
    pub fn secant(&self, theta: f64) -> f64 {
        (1.0 / theta.cos()).clamp(-self.secant_limit, self.secant_limit)
    }
}
