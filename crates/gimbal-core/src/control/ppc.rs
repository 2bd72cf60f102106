//! The paper's Prescribed Performance Controller (eq. 14-15, typos resolved as in
//! docs/design.md section 2), per axis and batched on observations.
//!
//! ```text
//! h1(t) = csch(kappa1 t + theta1) + h_inf1                       rate-error envelope
//! e1 = x1 - x_d ;  mu1 = e1 / h1 ;  eps1 = ln((mu1 + delta1) / (delta1 - mu1))
//! a2 = -k1 eps1                                                   virtual torque, N·m
//! h2(t) = csch(kappa2 t + theta2) + h_inf2                       torque-error envelope
//! e2 = x2 - a2 ;  mu2 = e2 / h2 ;  eps2 = ln((mu2 + delta2) / (delta2 - mu2))
//! u  = -k2 eps2, limited to +-u_max                               voltage, V
//! ```
//!
//! # Breach rule
//!
//! The transform ε(μ) = ln((μ + δ)/(δ - μ)) is undefined for |μ| >= δ, which happens in
//! discrete time (the error can jump past the bound within one control period) and under
//! voltage saturation. The controller extends ε by its own limits: **ε = +∞ for μ >= δ and
//! ε = -∞ for μ <= -δ**. Propagated through the law this means:
//!
//! * a torque-envelope breach (|μ2| >= δ2) gives u = -u_max sgn(μ2): full voltage in the
//!   direction that shrinks the torque error;
//! * a rate-envelope breach (|μ1| >= δ1) gives a2 = ∓∞, hence e2 = ±∞, a torque breach, and
//!   u = -u_max sgn(e1): full voltage in the direction that shrinks the rate error.
//!
//! Because ε → ±∞ as μ → ±δ from inside, this is the continuous extension of the law: the
//! voltage reaches ±u_max at (or, through the torque envelope, before) the boundary and
//! stays there past it. No tuning constant is involved, and, for finite inputs, the result
//! is always a finite voltage in [-u_max, u_max], never NaN. (The alternative of clamping μ
//! to ±δ(1 - η) caps the virtual torque at about k1 ln(2/η); with small k1 that cap can
//! fall below the friction torque, and a breached axis would then never recover.)
//!
//! # Default gains
//!
//! The rate envelope defaults are the paper-step scenario's (docs/design.md section 3). The
//! gains `k1, k2` and the torque envelope come from an operating-point design on the
//! nominal plant documented on [`PpcParams::default`], which also explains why no gains
//! let this law hold the paper-step 3 % envelope at a 1 ms control period. The Python
//! package's `PPC()` starts from tuned gains instead (`benchmarks/tune.py` writes them
//! to `crates/gimbal-core/default_gains.toml`); these are the fallback.

use crate::control::policy::{check_batch_shape, check_io, ActionValue};
use crate::error::{GimbalError, Result};
use crate::named_params::parameter_names;
use crate::task::envelope::Envelope;
use crate::task::observation::{index, AxisField, TIME};
use crate::AXES;

/// Parameters of the PPC law, with the docs/design.md section 2 names. Plain data: check with
/// [`PpcParams::validate`] (or build a [`Ppc`] / [`PpcPolicy`], which validate). The
/// defaults and how they were chosen are documented on [`PpcParams::default`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpcParams {
    /// Outer (rate) loop gain k1, N·m of virtual torque per unit of transformed rate
    /// error ε1. Default 0.14.
    pub k1: f64,
    /// Inner (torque) loop gain k2, V per unit of transformed torque error ε2.
    /// Default 0.44.
    pub k2: f64,
    /// Rate-envelope decay rate κ1, 1/s. Default 10 (paper-step scenario).
    pub kappa1: f64,
    /// Rate-envelope offset θ1 (dimensionless). Default 0.1, so h1(0) ≈ 10 rad/s covers
    /// any initial error of a unit step.
    pub theta1: f64,
    /// Steady rate-envelope value h1∞, rad/s. Default 0.03 (3 % of the 1 rad/s step).
    pub h_inf1: f64,
    /// Rate-envelope width factor δ1 (dimensionless). Default 1.
    pub delta1: f64,
    /// Torque-envelope decay rate κ2, 1/s. Default 10.
    pub kappa2: f64,
    /// Torque-envelope offset θ2 (dimensionless). Default 0.1.
    pub theta2: f64,
    /// Steady torque-envelope value h2∞, N·m. Default 0.12.
    pub h_inf2: f64,
    /// Torque-envelope width factor δ2 (dimensionless). Default 1.
    pub delta2: f64,
    /// Voltage limit u_max, V. Default 10.
    pub u_max: f64,
}

/// x* ≈ 0.7717, the root of 2 x tanh x = 1: a proportional barrier law k ε that must
/// hold a steady output A does so with the smallest local gain when A/(2k) = x*, i.e.
/// k = A/(2 x*); that smallest gain is (cosh² x*/x*) A/(δ h∞) ≈ 2.233 A/(δ h∞).
pub const LEAST_GAIN_OPERATING_POINT: f64 = 0.771_702;

impl Default for PpcParams {
    /// Rate envelope: the paper-step scenario's (κ1 = 10 /s, θ1 = 0.1, h1∞ = 0.03 rad/s,
    /// δ1 = 1). u_max = 10 V. The rest is an operating-point design on the nominal plant
    /// (Table 1) at the paper-step operating point, x1 = x_d = 1 rad/s with the mean
    /// relative rate v = 1 rad/s (the Python package's tuned gains replace it):
    ///
    /// * PPC has no integral action, so in steady state each loop must hold its output
    ///   through its error alone: the rate loop a torque A1 = F_f(1) = F_c + (F_s - F_c)
    ///   e^{-25} + B_v ≈ 0.217 N·m, the torque loop a voltage
    ///   A2 = (C_m C_e v + R_a A1)/(C_m k_PWM) ≈ 0.672 V. With a = k ε(μ), the local
    ///   gain da/de at that point is least when A/(2k) = x* (see
    ///   [`LEAST_GAIN_OPERATING_POINT`]), so k1 = A1/(2x*) ≈ 0.14 N·m and
    ///   k2 = A2/(2x*) ≈ 0.44 V (|μ| = tanh x* ≈ 0.65 there).
    /// * h2∞ puts the torque loop's least local gain 2.233 A2/(δ2 h2∞) at half the
    ///   deadbeat gain of the torque lag sampled at T = 1 ms with zero-order hold
    ///   (x2⁺ = a x2 + b u, a = e^{-R_a T/L_a} ≈ 0.921, b = (1 - a) C_m k_PWM/R_a
    ///   ≈ 0.0363 N·m/V; deadbeat a/b ≈ 25.4 V/(N·m), instability past (1 + a)/b ≈ 53):
    ///   h2∞ ≈ 0.12 N·m. κ2 = κ1, θ2 = θ1 and δ2 = 1 give the torque envelope the rate
    ///   envelope's shape.
    ///
    /// **Known limit.** The same bound applied to the rate loop gives a least local gain
    /// of 2.233 A1/(δ1 h1∞) ≈ 16 N·m/(rad/s), while the rate integrator sampled at 1 ms
    /// (e⁺ = e + (T/J_L)(x2 - F)) is unstable past 2 J_L/T = 2.4 N·m/(rad/s) even with
    /// an ideal torque loop. So no k1 lets this law hold a 3 % envelope at 1 ms on the
    /// nominal plant: its steady state is a limit cycle that reaches the envelope and,
    /// by the breach rule, full voltage. A proportional barrier law needs about
    /// δ1 h1∞ > 2.233 A1 T/(2 J_L) ≈ 0.2 rad/s here. PID, with integral action, holds
    /// the 3 % envelope (see `tests/controllers.rs`).
    fn default() -> Self {
        Self {
            k1: 0.14,
            k2: 0.44,
            kappa1: 10.0,
            theta1: 0.1,
            h_inf1: 0.03,
            delta1: 1.0,
            kappa2: 10.0,
            theta2: 0.1,
            h_inf2: 0.12,
            delta2: 1.0,
            u_max: 10.0,
        }
    }
}

parameter_names! {
    /// The parameter names in declaration order, as used by the bindings.
    PPC_PARAM_NAMES for PpcParams, "PPC parameter" {
        k1 => "k1",
        k2 => "k2",
        kappa1 => "kappa1",
        theta1 => "theta1",
        h_inf1 => "h_inf1",
        delta1 => "delta1",
        kappa2 => "kappa2",
        theta2 => "theta2",
        h_inf2 => "h_inf2",
        delta2 => "delta2",
        u_max => "u_max",
    }
}

impl PpcParams {
    /// Checks that every parameter is finite and > 0; the error names the first that is
    /// not.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in self.values() {
            if !(value.is_finite() && value > 0.0) {
                return Err(GimbalError::OutOfRange {
                    name: name.into(),
                    message: format!("PPC parameter must be finite and > 0, got {value}"),
                });
            }
        }
        Ok(())
    }

    /// The rate-error envelope (κ1, θ1, h1∞, δ1), rad/s.
    pub fn rate_envelope(&self) -> Envelope {
        Envelope {
            kappa: self.kappa1,
            theta: self.theta1,
            h_inf: self.h_inf1,
            delta: self.delta1,
        }
    }

    /// The torque-error envelope (κ2, θ2, h2∞, δ2), N·m.
    pub fn torque_envelope(&self) -> Envelope {
        Envelope {
            kappa: self.kappa2,
            theta: self.theta2,
            h_inf: self.h_inf2,
            delta: self.delta2,
        }
    }

    /// These parameters with the rate envelope replaced by a scenario's: PPC adopts the
    /// task's specification (docs/design.md section 2).
    pub fn with_rate_envelope(self, envelope: Envelope) -> Self {
        Self {
            kappa1: envelope.kappa,
            theta1: envelope.theta,
            h_inf1: envelope.h_inf,
            delta1: envelope.delta,
            ..self
        }
    }
}

/// ε = ln((μ + δ)/(δ - μ)) = 2 artanh(μ/δ), extended by ±∞ outside (-δ, δ) (the breach
/// rule of the module docs).
#[inline(always)]
pub fn transformed_error(mu: f64, delta: f64) -> f64 {
    if mu >= delta {
        f64::INFINITY
    } else if mu <= -delta {
        f64::NEG_INFINITY
    } else {
        2.0 * (mu / delta).atanh()
    }
}

/// A validated single-axis PPC: the law of the module docs with both envelopes built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ppc {
    params: PpcParams,
    rate_envelope: Envelope,
    torque_envelope: Envelope,
}

impl Ppc {
    /// Validates `params` and builds the envelopes.
    pub fn new(params: PpcParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params,
            rate_envelope: params.rate_envelope(),
            torque_envelope: params.torque_envelope(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &PpcParams {
        &self.params
    }

    /// The rate-error envelope, rad/s.
    pub fn rate_envelope(&self) -> &Envelope {
        &self.rate_envelope
    }

    /// The torque-error envelope, N·m.
    pub fn torque_envelope(&self) -> &Envelope {
        &self.torque_envelope
    }

    /// Virtual torque command a2 = -k1 ε1, N·m, for rate error e1 = x1 - x_d (rad/s) at
    /// episode time `t` (s). ±∞ at a rate-envelope breach.
    #[inline(always)]
    pub fn virtual_torque(&self, rate_error: f64, t: f64) -> f64 {
        let mu1 = rate_error / self.rate_envelope.h(t);
        -self.params.k1 * transformed_error(mu1, self.params.delta1)
    }

    /// Voltage u (V, within ±u_max) for rate error e1 = x1 - x_d (rad/s), motor torque
    /// x2 (N·m) and episode time `t` (s). Finite inputs always give a finite voltage; see
    /// the module docs for the breach rule.
    #[inline(always)]
    pub fn voltage(&self, rate_error: f64, torque: f64, t: f64) -> f64 {
        let a2 = self.virtual_torque(rate_error, t);
        // x2 finite and a2 possibly infinite: e2 is ±∞, never NaN.
        let mu2 = (torque - a2) / self.torque_envelope.h(t);
        let u = -self.params.k2 * transformed_error(mu2, self.params.delta2);
        u.clamp(-self.params.u_max, self.params.u_max)
    }
}

/// The observation fields PPC reads.
const PPC_READS: [usize; 5] = [
    index(0, AxisField::RateError),
    index(0, AxisField::Torque),
    index(1, AxisField::RateError),
    index(1, AxisField::Torque),
    TIME,
];

/// PPC on a batch of observations: `num_envs` environments × 2 axes, no internal state.
///
/// It reads, per environment, only the [`AxisField::RateError`] and [`AxisField::Torque`]
/// fields of each axis and [`TIME`] (observation layout of [`crate::task::observation`]), and
/// writes the normalized action u/u_max ∈ [-1, 1], row-major `(env, axis)`, as `f32`
/// (the agents' action type) or `f64` (what [`crate::task::env::EnvBatch::step`] takes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpcPolicy {
    law: Ppc,
    num_envs: usize,
    obs_dim: usize,
}

impl PpcPolicy {
    /// A policy for `num_envs` environments whose observations have `obs_dim` entries each
    /// (at least [`crate::task::observation::BASE_DIM`]; privileged fields beyond it are
    /// ignored).
    pub fn new(params: PpcParams, num_envs: usize, obs_dim: usize) -> Result<Self> {
        check_batch_shape(num_envs, obs_dim)?;
        Ok(Self {
            law: Ppc::new(params)?,
            num_envs,
            obs_dim,
        })
    }

    /// The single-axis law.
    pub fn law(&self) -> &Ppc {
        &self.law
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Entries per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Writes the normalized actions for `obs` (`num_envs * obs_dim` entries) into `out`
    /// (`num_envs * 2` entries). Shapes and the finiteness of the fields read are checked
    /// before anything is written; allocates nothing.
    pub fn act<A: ActionValue>(&self, obs: &[f32], out: &mut [A]) -> Result<()> {
        check_io(obs, out, self.num_envs, self.obs_dim, &PPC_READS)?;
        let inv_u_max = 1.0 / self.law.params.u_max;
        for (o, a) in obs
            .chunks_exact(self.obs_dim)
            .zip(out.chunks_exact_mut(AXES))
        {
            let t = f64::from(o[TIME]);
            for (axis, action) in a.iter_mut().enumerate() {
                let e1 = f64::from(o[index(axis, AxisField::RateError)]);
                let x2 = f64::from(o[index(axis, AxisField::Torque)]);
                *action = A::from_f64(self.law.voltage(e1, x2, t) * inv_u_max);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::BASE_DIM;

    fn law() -> Ppc {
        Ppc::new(PpcParams::default()).unwrap()
    }

    #[test]
    fn law_by_hand_inside_both_envelopes() {
        let p = PpcParams::default();
        let c = law();
        let (e1, x2, t) = (-0.02, 0.1, 0.7);
        let h1 = 1.0 / (p.kappa1 * t + p.theta1).sinh() + p.h_inf1;
        let mu1 = e1 / h1;
        let eps1 = ((mu1 + p.delta1) / (p.delta1 - mu1)).ln();
        let a2 = -p.k1 * eps1;
        let h2 = 1.0 / (p.kappa2 * t + p.theta2).sinh() + p.h_inf2;
        let mu2 = (x2 - a2) / h2;
        assert!(mu2.abs() < p.delta2);
        let eps2 = ((mu2 + p.delta2) / (p.delta2 - mu2)).ln();
        let u = -p.k2 * eps2;
        assert!(u.abs() < p.u_max);
        assert!((c.virtual_torque(e1, t) - a2).abs() < 1e-12);
        assert!((c.voltage(e1, x2, t) - u).abs() < 1e-12, "{u}");
    }

    #[test]
    fn defaults_follow_the_operating_point_design() {
        let x = LEAST_GAIN_OPERATING_POINT;
        assert!((2.0 * x * x.tanh() - 1.0).abs() < 1e-5);
        let pp = crate::physics::params::PlantParams::default();
        let v = 1.0;
        let f = pp.coulomb
            + (pp.stiction - pp.coulomb) * (-(v / pp.stribeck_velocity).powi(2)).exp()
            + pp.viscous * v;
        let u = (pp.torque_constant * pp.back_emf_constant * v + pp.resistance * f)
            / (pp.torque_constant * pp.pwm_gain);
        let d = PpcParams::default();
        assert!((d.k1 - f / (2.0 * x)).abs() < 0.005, "{}", f / (2.0 * x));
        assert!((d.k2 - u / (2.0 * x)).abs() < 0.005, "{}", u / (2.0 * x));
        let c = pp.resistance / pp.inductance;
        let a = (-c * 1e-3).exp();
        let b = (1.0 - a) * pp.torque_constant * pp.pwm_gain / pp.resistance;
        let least = x.cosh().powi(2) / x * u / d.h_inf2;
        assert!((least / (a / b) - 0.5).abs() < 0.02, "{least} vs {}", a / b);
        // The rate loop's least local gain is far past the 1 ms stability limit.
        let least_rate = x.cosh().powi(2) / x * f / (d.delta1 * d.h_inf1);
        assert!(least_rate > 6.0 * 2.0 * pp.inertia / 1e-3, "{least_rate}");
    }

    #[test]
    fn zero_errors_give_zero_voltage_and_odd_symmetry() {
        let c = law();
        assert_eq!(c.voltage(0.0, 0.0, 0.3), 0.0);
        for (e1, x2, t) in [(0.01, 0.02, 0.5), (0.3, -0.1, 0.05), (-0.001, 0.2, 2.0)] {
            assert!((c.voltage(e1, x2, t) + c.voltage(-e1, -x2, t)).abs() < 1e-12);
        }
    }

    #[test]
    fn voltage_is_clamped_to_u_max() {
        let c = law();
        for (e1, x2) in [(0.0, 1e3), (0.0, -1e3)] {
            assert_eq!(c.voltage(e1, x2, 3.0).abs(), 10.0);
        }
    }

    #[test]
    fn breach_gives_full_voltage_against_the_error_never_nan() {
        let c = law();
        let t = 2.0;
        let b1 = c.rate_envelope().bound(t);
        // At, just past and far past the rate bound, with any torque.
        for k in [1.0, 1.0 + 1e-12, 1.5, 1e6] {
            for x2 in [-5.0, 0.0, 0.3, 5.0] {
                assert_eq!(c.voltage(k * b1, x2, t), -10.0, "e1 = {k} bound");
                assert_eq!(c.voltage(-k * b1, x2, t), 10.0, "e1 = -{k} bound");
            }
        }
        // Torque-envelope breach with the rate error at zero.
        let b2 = c.torque_envelope().bound(t);
        assert_eq!(c.voltage(0.0, b2, t), -10.0);
        assert_eq!(c.voltage(0.0, -b2, t), 10.0);
        assert_eq!(c.voltage(0.0, 1.0001 * b2, t), -10.0);
        // Extreme but finite inputs.
        for e1 in [f64::MAX, -f64::MAX, 1e-300, -1e-300, 0.0] {
            for x2 in [f64::MAX, -f64::MAX, 0.0] {
                for t in [0.0, 1e-9, 1e3, 1e300] {
                    let u = c.voltage(e1, x2, t);
                    assert!(u.is_finite() && u.abs() <= 10.0, "{e1} {x2} {t}: {u}");
                }
            }
        }
    }

    #[test]
    fn voltage_approaches_full_voltage_continuously_from_inside() {
        let c = law();
        let t = 2.0;
        let b1 = c.rate_envelope().bound(t);
        let mut last = 0.0;
        for k in [0.0, 0.5, 0.9, 0.99, 0.999999, 1.0] {
            let u = c.voltage(k * b1, 0.0, t);
            assert!(u <= last, "voltage must fall as e1 grows: {u} after {last}");
            last = u;
        }
        assert_eq!(last, -10.0);
        assert_eq!(c.voltage(0.999 * b1, 0.0, t), -10.0);
    }

    #[test]
    fn transform_matches_log_form_and_limits() {
        for (mu, d) in [(0.3f64, 1.0f64), (-0.7, 2.0), (0.0, 0.5)] {
            let direct = ((mu + d) / (d - mu)).ln();
            assert!((transformed_error(mu, d) - direct).abs() < 1e-14);
        }
        assert_eq!(transformed_error(1.0, 1.0), f64::INFINITY);
        assert_eq!(transformed_error(-3.0, 1.0), f64::NEG_INFINITY);
    }

    #[test]
    fn validation_names_the_parameter() {
        for name in PPC_PARAM_NAMES {
            for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
                let mut p = PpcParams::default();
                p.set(name, bad).unwrap();
                let err = p.validate().unwrap_err().to_string();
                assert!(err.starts_with(name), "{name}: {err}");
                assert!(Ppc::new(p).is_err());
            }
        }
        assert!(PpcParams::default().set("k3", 1.0).is_err());
        PpcParams::default().validate().unwrap();
    }

    #[test]
    fn rate_envelope_is_adopted_from_the_scenario() {
        let e = Envelope {
            kappa: 4.0,
            theta: 0.2,
            h_inf: 0.05,
            delta: 2.0,
        };
        let p = PpcParams::default().with_rate_envelope(e);
        assert_eq!(p.rate_envelope(), e);
        assert_eq!(p.k1, PpcParams::default().k1);
    }

    #[test]
    fn policy_matches_the_law_and_checks_shapes() {
        let n = 3;
        let dim = BASE_DIM + 2;
        let p = PpcPolicy::new(PpcParams::default(), n, dim).unwrap();
        let mut obs = vec![0.0f32; n * dim];
        for env in 0..n {
            let o = &mut obs[env * dim..(env + 1) * dim];
            o[TIME] = 0.1 * env as f32;
            for axis in 0..AXES {
                o[index(axis, AxisField::RateError)] = 0.01 * (env as f32 - axis as f32);
                o[index(axis, AxisField::Torque)] = 0.05 * axis as f32;
                // Fields PPC must ignore.
                o[index(axis, AxisField::Rate)] = f32::NAN;
            }
        }
        let mut out = vec![0.0f32; n * AXES];
        p.act(&obs, &mut out).unwrap();
        for env in 0..n {
            let o = &obs[env * dim..(env + 1) * dim];
            for axis in 0..AXES {
                let u = p.law().voltage(
                    f64::from(o[index(axis, AxisField::RateError)]),
                    f64::from(o[index(axis, AxisField::Torque)]),
                    f64::from(o[TIME]),
                );
                assert_eq!(out[env * AXES + axis], (u / 10.0) as f32);
                assert!(out[env * AXES + axis].abs() <= 1.0);
            }
        }
        let mut out64 = vec![0.0f64; n * AXES];
        p.act(&obs, &mut out64).unwrap();
        for (a, b) in out.iter().zip(&out64) {
            assert_eq!(*a, *b as f32);
        }
        assert!(p.act(&obs[1..], &mut out).is_err());
        assert!(p.act(&obs, &mut out[1..]).is_err());
        obs[dim + TIME] = f32::INFINITY;
        let err = p.act(&obs, &mut out).unwrap_err();
        assert!(matches!(err, GimbalError::NonFinite { index, .. } if index == dim + TIME));
        assert!(PpcPolicy::new(PpcParams::default(), 0, dim).is_err());
        assert!(PpcPolicy::new(PpcParams::default(), 1, BASE_DIM - 1).is_err());
    }
}
