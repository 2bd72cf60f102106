//! Linear ADRC on the rate loop (the law of [`crate::law::adrc`], its module docs give the
//! equations), batched on observations: it reads the measured rate x1 and the reference x_d
//! of each axis ([`AxisField::Rate`], [`AxisField::Reference`]), so it sees exactly what an
//! agent sees (with gyro noise when the scenario has any).

use crate::control::stateful::{AxisLaw, StatefulPolicy};
use crate::error::Result;
pub use crate::law::adrc::{AdrcParams, AdrcState, ADRC_PARAM_NAMES};
use crate::task::observation::{index, AxisField};

impl AxisLaw for AdrcParams {
    type State = AdrcState;
    const READS: &'static [usize] = &[
        index(0, AxisField::Rate),
        index(0, AxisField::Reference),
        index(1, AxisField::Rate),
        index(1, AxisField::Reference),
    ];

    fn validate(&self) -> Result<()> {
        AdrcParams::validate(self)
    }

    fn u_max(&self) -> f64 {
        self.u_max
    }

    #[inline(always)]
    fn voltage_of(&self, state: &mut AdrcState, obs: &[f32], axis: usize, dt: f64) -> f64 {
        let rate = f64::from(obs[index(axis, AxisField::Rate)]);
        let reference = f64::from(obs[index(axis, AxisField::Reference)]);
        self.voltage(state, rate, reference, dt)
    }
}

/// ADRC on a batch of observations (see [`StatefulPolicy`]).
pub type AdrcPolicy = StatefulPolicy<AdrcParams>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::BASE_DIM;

    const T: f64 = 1e-3;

    #[test]
    fn observer_error_has_a_triple_pole_at_beta() {
        let p = AdrcParams::default();
        let [l1, l2, l3] = p.observer_gains(T);
        // Error dynamics M = (I - L C) Φ; its characteristic polynomial must be (z - β)³.
        let phi = [[1.0, T, 0.5 * T * T], [0.0, 1.0, T], [0.0, 0.0, 1.0]];
        let l = [l1, l2, l3];
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = phi[i][j] - l[i] * phi[0][j];
            }
        }
        let trace = m[0][0] + m[1][1] + m[2][2];
        let minors = m[0][0] * m[1][1] - m[0][1] * m[1][0] + m[0][0] * m[2][2] - m[0][2] * m[2][0]
            + m[1][1] * m[2][2]
            - m[1][2] * m[2][1];
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        let beta = (-p.omega_o * T).exp();
        assert!((trace - 3.0 * beta).abs() < 1e-12, "{trace}");
        assert!((minors - 3.0 * beta * beta).abs() < 1e-12, "{minors}");
        assert!((det - beta * beta * beta).abs() < 1e-12, "{det}");
    }

    #[test]
    fn observer_tracks_the_exact_chain_and_its_disturbance() {
        // Drive the ESO's own model, y'' = b0 u + f with constant f, exactly sampled:
        // the estimate converges to (y, y', f).
        let p = AdrcParams::default();
        let f = -2000.0;
        let (mut y, mut dy) = (0.3, 0.0);
        let mut s = AdrcState::default();
        for _ in 0..400 {
            let u = p.voltage(&mut s, y, 0.3, T);
            let a = p.b0 * u + f;
            y += dy * T + 0.5 * a * T * T;
            dy += a * T;
        }
        let [z1, z2, z3] = s.estimate;
        assert!((z3 - f).abs() < 1e-6 * f.abs(), "{z3}");
        assert!(
            (z1 - y).abs() < 1e-9 && (z2 - dy).abs() < 1e-6,
            "{:?}",
            s.estimate
        );
        // And the loop holds the reference against f.
        assert!((y - 0.3).abs() < 1e-9, "{y}");
    }

    #[test]
    fn first_sample_after_reset_and_saturation() {
        let p = AdrcParams::default();
        let mut s = AdrcState::default();
        let u = p.voltage(&mut s, 0.2, 1.0, T);
        // z = (y, 0, 0) and no reference-rate kick: u = ω_c² (r - y) / b0.
        assert_eq!(s.estimate, [0.2, 0.0, 0.0]);
        assert!((u - 200.0 * 200.0 * 0.8 / p.b0).abs() < 1e-15);
        assert_eq!(s.previous_voltage, u);
        // A huge error saturates, and the observer is fed the limited voltage.
        let mut s = AdrcState::default();
        assert_eq!(p.voltage(&mut s, -1e6, 1.0, T), 10.0);
        assert_eq!(s.previous_voltage, 10.0);
        for _ in 0..10_000 {
            let u = p.voltage(&mut s, -1e6, 1.0, T);
            assert!(u.abs() <= 10.0 && s.estimate.iter().all(|z| z.is_finite()));
        }
    }

    #[test]
    fn validation() {
        for name in ADRC_PARAM_NAMES {
            for bad in [f64::NAN, f64::INFINITY, 0.0, -1.0] {
                let mut p = AdrcParams::default();
                p.set(name, bad).unwrap();
                let err = p.validate().unwrap_err().to_string();
                assert!(err.starts_with(name) && err.contains("> 0"), "{err}");
            }
        }
        assert!(AdrcParams::default().set("omega", 1.0).is_err());
        AdrcParams::default().validate().unwrap();
        assert!((AdrcParams::default().b0 - 31_502.016).abs() < 1e-2);
    }

    #[test]
    fn policy_reads_rate_and_reference_only() {
        let mut pol = AdrcPolicy::new(AdrcParams::default(), 2, BASE_DIM).unwrap();
        let mut obs = vec![0.0f32; 2 * BASE_DIM];
        obs[index(0, AxisField::Reference)] = 1.0;
        obs[BASE_DIM + index(1, AxisField::Rate)] = 0.5;
        obs[index(0, AxisField::Torque)] = f32::NAN; // not read
        let mut out = [0.0f64; 4];
        pol.act(&obs, T, &mut out).unwrap();
        let p = AdrcParams::default();
        assert!((out[0] - 4e4 / p.b0 / 10.0).abs() < 1e-15);
        assert_eq!(out[1], 0.0);
        assert!(out[3] < 0.0);
        let before = pol.state().to_vec();
        obs[BASE_DIM + index(1, AxisField::Reference)] = f32::INFINITY;
        assert!(pol.act(&obs, T, &mut out).is_err());
        assert_eq!(pol.state(), &before[..]);
        pol.reset(Some(&[false, true])).unwrap();
        assert_eq!(pol.state()[3], AdrcState::default());
        assert!(pol.state()[0].primed);
        let bad = AdrcParams {
            b0: 0.0,
            ..AdrcParams::default()
        };
        assert!(AdrcPolicy::new(bad, 1, BASE_DIM).is_err());
    }
}
