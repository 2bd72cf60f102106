//! PID with Stribeck friction feed-forward ("pid-ff"): the rate-error PID of
//! [`crate::control::pid`] plus the voltage that drives the motor torque to the friction
//! torque the nominal model (Table 1) predicts at the bearing's relative rate.
//!
//! Friction acts on the relative rate v = x1 + w, not on the inertial rate x1 that the
//! platform gyro measures, so the law needs the carrier rate w. It reads it from the
//! `privileged` observation fields ([`crate::task::observation::carrier_rate`]): on a
//! real platform that is a second rate gyro mounted on the base (carrier), which
//! stabilized platforms commonly carry. The scenario must set `privileged = true`.
//!
//! Per axis, every control period T:
//!
//! ```text
//! v_d  = x_d + w                    the relative rate while the axis tracks x_d
//! v̂    = v_d + τ_a (v_d,k - v_d,k-1) / T                 v_d predicted τ_a ahead
//! F̂_k  = [F_c + (F_s - F_c) exp(-(v̂/v_s)²)] sat(v̂/ε) + B_v v̂      Table 1 values
//! u_ff = (R_a F̂_k + L_a (F̂_k - F̂_k-1) / T) / (C_m k_PWM)
//! u    = clamp(PID(x_d - x1) + u_ff, -u_max, u_max)
//! ```
//!
//! * **Feed-forward, not feedback**: F̂ is the friction at the relative rate the axis has
//!   when it tracks (x1 = x_d), built from the observed reference and the base gyro, not
//!   from the measured x1. Compensating on the measured v = x1 + w instead pulls the
//!   torque down whenever v nears 0, the opposite of what the Stribeck rise there needs,
//!   and cannot tell a stick that must break away from one that must hold: with the
//!   default PID gains on the nominal paper-step task it breaches the envelope where the
//!   PID alone does not.
//! * **Anticipation** τ_a = [`PidFfParams::friction_anticipation`]: the torque must
//!   reverse by about 2 F_s at every zero crossing of v, which takes the armature about a
//!   millisecond at full voltage; evaluating F̂ τ_a ahead starts that reversal in time.
//! * The sign of eq. 2 is replaced by the ramp sat(v/ε) = clamp(v/ε, -1, 1) of width
//!   ε = [`PidFfParams::friction_smoothing`], so F̂ stays continuous through a crossing.
//! * u_ff inverts the nominal armature, L_a x2' = C_m k_PWM u - R_a x2 - (back-EMF), for
//!   the torque F̂: the steady part R_a F̂ holds the friction torque, the lead part
//!   L_a dF̂/dt (backward difference) makes the torque follow F̂ through the 12 ms
//!   armature lag. Back-EMF is left to the PID. At the first sample after a reset both
//!   differences are 0.
//! * The PID's conditional integration sees the sum, so the integrator does not wind up
//!   while the feed-forward saturates the output.

use crate::control::pid::{PidParams, PidState, PID_PARAM_NAMES};
use crate::control::stateful::{AxisLaw, StatefulPolicy};
use crate::error::{GimbalError, Result};
use crate::physics::friction::Stribeck;
use crate::physics::params::PlantParams;
use crate::task::observation::{carrier_rate, index, AxisField, PRIVILEGED_DIM};

/// PID-FF parameters: the PID's and the shape of the friction feed-forward. Plain data:
/// check with [`PidFfParams::validate`]. The friction and armature values of the
/// feed-forward are the nominal Table 1 ones ([`PlantParams::default`]), not parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidFfParams {
    /// The PID on the rate error (defaults [`PidParams::default`]).
    pub pid: PidParams,
    /// Width ε of the linear ramp that replaces sgn(v) in the feed-forward, rad/s (> 0).
    /// Default 0.01.
    pub friction_smoothing: f64,
    /// How far ahead τ_a the feed-forward evaluates the relative rate, s (>= 0).
    /// Default 0.001.
    pub friction_anticipation: f64,
}

impl Default for PidFfParams {
    fn default() -> Self {
        Self {
            pid: PidParams::default(),
            friction_smoothing: 0.01,
            friction_anticipation: 0.001,
        }
    }
}

/// The parameter names, PID's first, as used by the bindings.
pub const PID_FF_PARAM_NAMES: [&str; 7] = [
    PID_PARAM_NAMES[0],
    PID_PARAM_NAMES[1],
    PID_PARAM_NAMES[2],
    PID_PARAM_NAMES[3],
    PID_PARAM_NAMES[4],
    "friction_smoothing",
    "friction_anticipation",
];

/// The nominal model the feed-forward inverts.
#[derive(Debug, Clone, Copy)]
struct Nominal {
    friction: Stribeck,
    resistance: f64,
    inductance: f64,
    /// 1 / (C_m k_PWM), 1/(N·m/A · V/V).
    inv_drive_gain: f64,
}

impl Nominal {
    fn table1() -> Self {
        let p = PlantParams::default();
        Self {
            friction: Stribeck::from(&p),
            resistance: p.resistance,
            inductance: p.inductance,
            inv_drive_gain: 1.0 / (p.torque_constant * p.pwm_gain),
        }
    }
}

impl PidFfParams {
    /// The parameters as `(name, value)` pairs, in [`PID_FF_PARAM_NAMES`] order.
    pub fn values(&self) -> [(&'static str, f64); 7] {
        // The PID's parameters lead, all but its secant correction (a coupled-gimbal
        // option PID-FF does not take).
        let pid = self.pid.values();
        let shared = PID_FF_PARAM_NAMES.len() - 2;
        let own = [self.friction_smoothing, self.friction_anticipation];
        std::array::from_fn(|i| {
            if i < shared {
                pid[i]
            } else {
                (PID_FF_PARAM_NAMES[i], own[i - shared])
            }
        })
    }

    /// Sets one parameter by name; the result is not validated.
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        match name {
            "friction_smoothing" => self.friction_smoothing = value,
            "friction_anticipation" => self.friction_anticipation = value,
            _ if !PID_FF_PARAM_NAMES.contains(&name) => {
                return Err(GimbalError::UnknownName {
                    kind: "PID-FF parameter".into(),
                    name: name.into(),
                    valid: PID_FF_PARAM_NAMES.join(", "),
                })
            }
            _ => {
                return self
                    .pid
                    .set(name, value)
                    .map_err(|_| GimbalError::UnknownName {
                        kind: "PID-FF parameter".into(),
                        name: name.into(),
                        valid: PID_FF_PARAM_NAMES.join(", "),
                    })
            }
        }
        Ok(())
    }

    /// Checks the PID's parameters, that the ramp width is finite and > 0 and the
    /// anticipation finite and >= 0.
    pub fn validate(&self) -> Result<()> {
        self.pid.validate()?;
        let (e, a) = (self.friction_smoothing, self.friction_anticipation);
        let bad = |name: &str, need: &str, value: f64| GimbalError::OutOfRange {
            name: name.into(),
            message: format!("PID-FF parameter must be finite and {need}, got {value}"),
        };
        if !(e.is_finite() && e > 0.0) {
            return Err(bad("friction_smoothing", "> 0 (rad/s)", e));
        }
        if !(a.is_finite() && a >= 0.0) {
            return Err(bad("friction_anticipation", ">= 0 (s)", a));
        }
        Ok(())
    }

    /// The modelled friction torque F̂(v), N·m, at relative rate `v` (rad/s).
    pub fn friction_estimate(&self, v: f64) -> f64 {
        self.friction_with(&Nominal::table1(), v)
    }

    fn friction_with(&self, nominal: &Nominal, v: f64) -> f64 {
        let ramp = (v / self.friction_smoothing).clamp(-1.0, 1.0);
        nominal.friction.slip_torque(v, ramp)
    }

    /// One sample for the tracking error r = x_d - x1 (rad/s) and the desired relative
    /// rate v_d = x_d + w (rad/s) with control period `dt` (s, > 0): updates `state`,
    /// returns the voltage (V, within ±u_max). The params must be valid.
    #[inline(always)]
    pub fn voltage(&self, state: &mut PidFfState, error: f64, relative_rate: f64, dt: f64) -> f64 {
        let nominal = Nominal::table1();
        let primed = state.pid.primed;
        let previous_rate = if primed {
            state.previous_relative_rate
        } else {
            relative_rate
        };
        let ahead =
            relative_rate + self.friction_anticipation * (relative_rate - previous_rate) / dt;
        let friction = self.friction_with(&nominal, ahead);
        let previous_friction = if primed {
            state.previous_friction
        } else {
            friction
        };
        let feedforward = (nominal.resistance * friction
            + nominal.inductance * (friction - previous_friction) / dt)
            * nominal.inv_drive_gain;
        state.previous_friction = friction;
        state.previous_relative_rate = relative_rate;
        self.pid
            .voltage_with_feedforward(&mut state.pid, error, feedforward, dt)
    }
}

/// The memory of one axis's PID-FF between samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidFfState {
    /// The PID's.
    pub pid: PidState,
    /// F̂ of the last sample, N·m.
    pub previous_friction: f64,
    /// v_d of the last sample, rad/s.
    pub previous_relative_rate: f64,
}

impl AxisLaw for PidFfParams {
    type State = PidFfState;
    const READS: &'static [usize] = &[
        index(0, AxisField::RateError),
        index(0, AxisField::Reference),
        carrier_rate(0),
        index(1, AxisField::RateError),
        index(1, AxisField::Reference),
        carrier_rate(1),
    ];
    const MIN_OBS_DIM: usize = PRIVILEGED_DIM;
    const OBS_DIM_HINT: &'static str = "(pid-ff reads the carrier rate of both axes, a \
        base-mounted rate gyro, from the privileged observation: set privileged = true in \
        the scenario)";

    fn validate(&self) -> Result<()> {
        PidFfParams::validate(self)
    }

    fn u_max(&self) -> f64 {
        self.pid.u_max
    }

    #[inline(always)]
    fn voltage_of(&self, state: &mut PidFfState, obs: &[f32], axis: usize, dt: f64) -> f64 {
        let error = -f64::from(obs[index(axis, AxisField::RateError)]);
        let relative_rate =
            f64::from(obs[index(axis, AxisField::Reference)]) + f64::from(obs[carrier_rate(axis)]);
        self.voltage(state, error, relative_rate, dt)
    }
}

/// PID-FF on a batch of privileged observations (see [`StatefulPolicy`]).
pub type PidFfPolicy = StatefulPolicy<PidFfParams>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::BASE_DIM;

    const T: f64 = 1e-3;

    #[test]
    fn feedforward_holds_the_nominal_friction_torque() {
        // At a steady relative rate beyond the ramp, with zero tracking error and a fresh
        // PID, u is R_a F_f(v) / (C_m k_PWM): the voltage whose steady torque is F_f(v).
        let p = PidFfParams::default();
        let plant = PlantParams::default();
        let f = Stribeck::from(&plant).torque(1.0);
        let mut s = PidFfState::default();
        let u = p.voltage(&mut s, 0.0, 1.0, T);
        let expected = plant.resistance * f / (plant.torque_constant * plant.pwm_gain);
        assert!((u - expected).abs() < 1e-12, "{u} vs {expected}");
        // Held: no lead, same voltage.
        assert!((p.voltage(&mut s, 0.0, 1.0, T) - expected).abs() < 1e-12);
        // Inside the ramp the estimate is proportional to v/ε near 0 and odd.
        assert_eq!(p.friction_estimate(0.0), 0.0);
        let half = p.friction_estimate(0.005);
        let stribeck = 0.2 + 0.1 * (-(0.005f64 / 0.2).powi(2)).exp();
        assert!((half - (0.5 * stribeck + 0.017 * 0.005)).abs() < 1e-12);
        assert_eq!(p.friction_estimate(-0.005), -half);
    }

    #[test]
    fn anticipation_and_lead_follow_the_desired_relative_rate() {
        let p = PidFfParams::default();
        let plant = PlantParams::default();
        let mut s = PidFfState::default();
        p.voltage(&mut s, 0.0, 0.004, T);
        let mut pid = s.pid;
        let u = p.voltage(&mut s, 0.0, 0.003, T);
        // v_d falls by 1e-3 per period: τ_a = 1 ms ahead it is 0.002.
        let (f0, f1) = (p.friction_estimate(0.004), p.friction_estimate(0.002));
        let ff = (plant.resistance * f1 + plant.inductance * (f1 - f0) / T)
            / (plant.torque_constant * plant.pwm_gain);
        let expected = p.pid.voltage_with_feedforward(&mut pid, 0.0, ff, T);
        assert!((u - expected).abs() < 1e-12, "{u} vs {expected}");
        assert!(
            ff < 0.0,
            "the lead pulls the torque down ahead of the crossing: {ff}"
        );
    }

    #[test]
    fn validation_and_names() {
        for name in PID_FF_PARAM_NAMES {
            let mut p = PidFfParams::default();
            p.set(name, f64::NAN).unwrap();
            assert!(p.validate().unwrap_err().to_string().starts_with(name));
        }
        let mut p = PidFfParams::default();
        p.set("friction_smoothing", 0.0).unwrap();
        assert!(p.validate().is_err());
        let mut p = PidFfParams::default();
        p.set("friction_anticipation", 0.0).unwrap();
        p.validate().unwrap();
        p.set("friction_anticipation", -1e-3).unwrap();
        assert!(p.validate().is_err());
        let err = PidFfParams::default()
            .set("kf", 1.0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("friction_smoothing") && err.contains("kp"),
            "{err}"
        );
        let names: Vec<_> = PidFfParams::default().values().map(|(n, _)| n).to_vec();
        assert_eq!(names, PID_FF_PARAM_NAMES);
    }

    #[test]
    fn needs_the_privileged_observation() {
        let err = PidFfPolicy::new(PidFfParams::default(), 1, BASE_DIM)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("privileged = true") && err.contains("17"),
            "{err}"
        );
        let mut pol = PidFfPolicy::new(PidFfParams::default(), 1, PRIVILEGED_DIM).unwrap();
        let mut obs = [0.0f32; PRIVILEGED_DIM];
        obs[carrier_rate(1)] = f32::NAN;
        let mut out = [0.0f32; 2];
        assert!(pol.act(&obs, T, &mut out).is_err());
        assert_eq!(pol.state()[1], PidFfState::default());
        obs[carrier_rate(1)] = 1.0;
        pol.act(&obs, T, &mut out).unwrap();
        assert_eq!(out[0], 0.0);
        assert!(out[1] > 0.0);
    }
}
