//! A discrete PID on the rate error, the classical reference policy (docs/design.md section 2).
//!
//! Per axis, with the tracking error r = x_d - x1 (the negated
//! [`AxisField::RateError`] observation field), sampled every control period T:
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

use crate::control::stateful::{AxisLaw, StatefulPolicy};
use crate::error::{GimbalError, Result};
use crate::named_params::parameter_names;
use crate::physics::params::PlantParams;
use crate::task::observation::{elevation, index, AxisField};

/// PID gains and limits. Plain data: check with [`PidParams::validate`] (building a
/// [`PidPolicy`] validates). The defaults are [`PidParams::pole_placement`] on the nominal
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

impl AxisLaw for PidParams {
    type State = PidState;
    const READS: &'static [usize] = &[
        index(0, AxisField::RateError),
        index(1, AxisField::RateError),
    ];

    fn validate(&self) -> Result<()> {
        PidParams::validate(self)
    }

    fn u_max(&self) -> f64 {
        self.u_max
    }

    fn reads_elevation(&self) -> bool {
        self.secant_limit > 0.0
    }

    #[inline(always)]
    fn voltage_of(&self, state: &mut PidState, obs: &[f32], axis: usize, dt: f64) -> f64 {
        let mut error = -f64::from(obs[index(axis, AxisField::RateError)]);
        if axis == 1 && self.secant_limit > 0.0 {
            error *= self.secant(f64::from(obs[elevation(obs.len())]));
        }
        self.voltage(state, error, dt)
    }
}

impl PidParams {
    /// The yaw correction factor sec θ, clamped to ±[`PidParams::secant_limit`] (> 0).
    #[inline]
    pub fn secant(&self, theta: f64) -> f64 {
        (1.0 / theta.cos()).clamp(-self.secant_limit, self.secant_limit)
    }
}

/// PID on a batch of observations (see [`StatefulPolicy`]). It reads only the
/// [`AxisField::RateError`] field of each axis (the tracking error is its negation).
pub type PidPolicy = StatefulPolicy<PidParams>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::BASE_DIM;

    const T: f64 = 1e-3;

    fn params() -> PidParams {
        PidParams {
            kp: 2.0,
            ki: 50.0,
            kd: 0.01,
            derivative_filter: 0.004,
            u_max: 10.0,
            secant_limit: 0.0,
        }
    }

    #[test]
    fn parts_by_hand() {
        let p = params();
        let mut s = PidState::default();
        // Sample 0 after reset: P + I, no derivative kick.
        let u0 = p.voltage(&mut s, 0.5, T);
        let i0 = 50.0 * T * 0.5;
        assert!((u0 - (2.0 * 0.5 + i0)).abs() < 1e-15);
        assert_eq!(s.derivative, 0.0);
        // Sample 1: error 0.7.
        let u1 = p.voltage(&mut s, 0.7, T);
        let d1 = 0.01 * (0.7 - 0.5) / (0.004 + T);
        let i1 = i0 + 50.0 * T * 0.7;
        assert!((s.derivative - d1).abs() < 1e-15);
        assert!((u1 - (2.0 * 0.7 + i1 + d1)).abs() < 1e-14);
        // Sample 2: error unchanged, the derivative decays by tau/(tau + T) = 0.8.
        let u2 = p.voltage(&mut s, 0.7, T);
        let d2 = 0.8 * d1;
        let i2 = i1 + 50.0 * T * 0.7;
        assert!((s.derivative - d2).abs() < 1e-15);
        assert!((u2 - (2.0 * 0.7 + i2 + d2)).abs() < 1e-14);
    }

    #[test]
    fn unfiltered_derivative_is_the_backward_difference() {
        let p = PidParams {
            kp: 0.0,
            ki: 0.0,
            kd: 0.02,
            derivative_filter: 0.0,
            u_max: 10.0,
            secant_limit: 0.0,
        };
        let mut s = PidState::default();
        assert_eq!(p.voltage(&mut s, 1.0, T), 0.0);
        assert!((p.voltage(&mut s, 1.1, T) - 0.02 * 0.1 / T).abs() < 1e-12);
    }

    #[test]
    fn integrator_stays_bounded_under_saturation_and_unwinds() {
        let p = params();
        let mut s = PidState::default();
        for _ in 0..1_000_000 {
            let u = p.voltage(&mut s, 1e6, T);
            assert_eq!(u, 10.0);
            assert!(s.integral.abs() <= 10.0);
        }
        let held = s.integral;
        assert!(held <= 10.0);
        // Once the error reverses (and the derivative of that jump has decayed), the
        // integral unwinds.
        for _ in 0..100 {
            p.voltage(&mut s, -0.1, T);
        }
        assert!(s.integral < held);
        // Negative saturation likewise.
        let mut s = PidState::default();
        for _ in 0..100_000 {
            assert_eq!(p.voltage(&mut s, -1e3, T), -10.0);
        }
        assert!(s.integral >= -10.0);
        // A small error saturates through the integral alone: it stops at the limit.
        let mut s = PidState::default();
        for _ in 0..100_000 {
            p.voltage(&mut s, 0.1, T);
        }
        assert!(s.integral <= 10.0 - 2.0 * 0.1 + 50.0 * T * 0.1, "{s:?}");
        assert!(s.integral > 9.0, "{s:?}");
        assert!(p.voltage(&mut s, 0.1, T) > 9.99);
    }

    #[test]
    fn conditional_integration_stops_at_saturation() {
        // kp r alone saturates: no integration at all.
        let p = params();
        let mut s = PidState::default();
        for _ in 0..1000 {
            p.voltage(&mut s, 6.0, T);
        }
        assert_eq!(s.integral, 0.0);
        // Below saturation it integrates normally.
        let mut s = PidState::default();
        for _ in 0..10 {
            p.voltage(&mut s, 1.0, T);
        }
        assert!((s.integral - 10.0 * 50.0 * T).abs() < 1e-12);
    }

    #[test]
    fn secant_correction_scales_the_yaw_error_only() {
        let dim = BASE_DIM + 1; // a coupled observation: the elevation last
        let p = PidParams {
            secant_limit: 5.0,
            ..params()
        };
        let act = |p: PidParams, theta: f32| {
            let mut pol = PidPolicy::new(p, 1, dim).unwrap();
            let mut obs = vec![0.0f32; dim];
            obs[index(0, AxisField::RateError)] = -0.1;
            obs[index(1, AxisField::RateError)] = -0.1;
            obs[dim - 1] = theta;
            let mut out = [0.0f64; 2];
            pol.act(&obs, T, &mut out).unwrap();
            out
        };
        let plain = act(params(), 0.0);
        // sec 60° = 2: the first sample (P + I, linear in the error) doubles on yaw only.
        let at60 = act(p, std::f32::consts::FRAC_PI_3);
        assert_eq!(at60[0], plain[0]);
        assert!(
            (at60[1] - 2.0 * plain[1]).abs() < 1e-6 * plain[1],
            "{at60:?}"
        );
        assert_eq!(act(p, 0.0), plain);
        // Clamped near 90° (sec 89° = 57 > 5), with the sign of cos θ past it.
        assert!((p.secant(89f64.to_radians()) - 5.0).abs() < 1e-12);
        assert!((p.secant(91f64.to_radians()) + 5.0).abs() < 1e-12);
        assert!((p.secant(std::f64::consts::FRAC_PI_2) - 5.0).abs() < 1e-12);
        assert!((p.secant(120f64.to_radians()) + 2.0).abs() < 1e-12);
        // Without the correction the last field is not read; with it, it must be finite.
        let mut pol = PidPolicy::new(p, 1, dim).unwrap();
        let mut obs = vec![0.0f32; dim];
        obs[dim - 1] = f32::NAN;
        let mut out = [0.0f64; 2];
        assert!(pol.act(&obs, T, &mut out).is_err());
        assert_eq!(pol.state()[1], PidState::default());
        let mut plain_pol = PidPolicy::new(params(), 1, dim).unwrap();
        plain_pol.act(&obs, T, &mut out).unwrap();
    }

    #[test]
    fn validation() {
        for name in PID_PARAM_NAMES {
            let mut p = PidParams::default();
            p.set(name, f64::NAN).unwrap();
            assert!(p.validate().unwrap_err().to_string().starts_with(name));
            p.set(name, -1.0).unwrap();
            assert!(p.validate().is_err());
        }
        let p = PidParams {
            u_max: 0.0,
            ..PidParams::default()
        };
        assert!(p.validate().is_err());
        let p = PidParams {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
            ..PidParams::default()
        };
        assert!(p.validate().is_err());
        assert!(PidParams::default().set("kf", 1.0).is_err());
        for bad in [0.5, -1.0, f64::INFINITY] {
            let p = PidParams {
                secant_limit: bad,
                ..PidParams::default()
            };
            let err = p.validate().unwrap_err().to_string();
            assert!(err.contains("secant_limit"), "{err}");
        }
        PidParams::default().validate().unwrap();
    }

    #[test]
    fn defaults_place_the_nominal_poles() {
        let p = PidParams::default();
        assert!((p.kp - 3.572).abs() < 1e-3, "{p:?}");
        assert!((p.ki - 254.0).abs() < 0.1, "{p:?}");
        assert!((p.kd - 0.01599).abs() < 1e-5, "{p:?}");
        assert_eq!((p.derivative_filter, p.u_max), (1e-3, 10.0));
        // The characteristic polynomial has a triple root at -200: check it vanishes
        // there together with its first two derivatives.
        let pp = PlantParams::default();
        let g = pp.torque_constant * pp.pwm_gain / (pp.inductance * pp.inertia);
        let a1 = pp.resistance / pp.inductance + pp.viscous / pp.inertia;
        let a0 = (pp.resistance * pp.viscous + pp.torque_constant * pp.back_emf_constant)
            / (pp.inductance * pp.inertia);
        let c = [1.0, a1 + g * p.kd, a0 + g * p.kp, g * p.ki];
        let s = -DEFAULT_PID_POLE;
        let f = ((c[0] * s + c[1]) * s + c[2]) * s + c[3];
        let df = (3.0 * c[0] * s + 2.0 * c[1]) * s + c[2];
        let d2f = 6.0 * c[0] * s + 2.0 * c[1];
        assert!(f.abs() < 1e-6 * c[3], "{f}");
        assert!(df.abs() < 1e-9 * c[2], "{df}");
        assert!(d2f.abs() < 1e-9 * c[1], "{d2f}");
        p.validate().unwrap();
    }

    #[test]
    fn policy_state_reset_and_shapes() {
        let n = 2;
        let mut pol = PidPolicy::new(params(), n, BASE_DIM).unwrap();
        let mut obs = vec![0.0f32; n * BASE_DIM];
        obs[index(0, AxisField::RateError)] = -0.5; // r = +0.5 on env 0, pitch
        obs[BASE_DIM + index(1, AxisField::RateError)] = 0.25; // r = -0.25 on env 1, yaw
        let mut out = [0.0f32; 4];
        pol.act(&obs, T, &mut out).unwrap();
        let u0 = 2.0 * 0.5 + 50.0 * T * 0.5;
        assert!((f64::from(out[0]) - u0 / 10.0).abs() < 1e-7);
        assert_eq!(out[1], 0.0);
        assert!(out[3] < 0.0);
        pol.act(&obs, T, &mut out).unwrap();
        assert!(pol.state()[0].integral > 0.0 && pol.state()[3].integral < 0.0);
        pol.reset(Some(&[true, false])).unwrap();
        assert_eq!(pol.state()[0], PidState::default());
        assert!(pol.state()[3].integral < 0.0);
        pol.reset(None).unwrap();
        assert!(pol.state().iter().all(|s| *s == PidState::default()));
        assert!(pol.reset(Some(&[true])).is_err());
        // Bad inputs change nothing.
        pol.act(&obs, T, &mut out).unwrap();
        let before = pol.state().to_vec();
        assert!(pol.act(&obs, 0.0, &mut out).is_err());
        assert!(pol.act(&obs[1..], T, &mut out).is_err());
        assert_eq!(pol.state(), &before[..]);
        obs[index(0, AxisField::Torque)] = f32::NAN; // not read by PID
        pol.act(&obs, T, &mut out).unwrap();
        let before = pol.state().to_vec();
        obs[BASE_DIM + index(1, AxisField::RateError)] = f32::NAN;
        assert!(pol.act(&obs, T, &mut out).is_err());
        assert_eq!(pol.state(), &before[..]);
        assert!(PidPolicy::new(
            PidParams {
                kp: -1.0,
                ..params()
            },
            1,
            BASE_DIM
        )
        .is_err());
    }
}
