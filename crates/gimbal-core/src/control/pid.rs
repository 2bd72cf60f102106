//! A discrete PID on the rate error, the classical reference policy (docs/design.md
//! section 2), on batches of observations: the law of [`crate::law::pid`] fed the negated
//! [`AxisField::RateError`] observation field of each axis (and, with
//! [`PidParams::secant_limit`], the elevation field of the coupled gimbal's observation).

use crate::control::stateful::{AxisLaw, StatefulPolicy};
use crate::error::Result;
pub use crate::law::pid::{PidParams, PidState, DEFAULT_PID_POLE, PID_PARAM_NAMES};
use crate::task::observation::{elevation, index, AxisField};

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

/// PID on a batch of observations (see [`StatefulPolicy`]). It reads only the
/// [`AxisField::RateError`] field of each axis (the tracking error is its negation).
pub type PidPolicy = StatefulPolicy<PidParams>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::params::PlantParams;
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
