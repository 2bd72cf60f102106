//! The prescribed-performance envelope of paper eq. 3-4: -δ h(t) < e(t) < δ h(t) with
//! h(t) = csch(κ t + θ) + h_∞.

use crate::error::{GimbalError, Result};

/// A csch performance envelope. It starts at δ (csch θ + h_∞), large for small θ, and
/// decays at rate κ to the steady half-width δ h_∞.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Decay rate κ, 1/s.
    pub kappa: f64,
    /// Offset θ (dimensionless, > 0); smaller θ widens the envelope at t = 0.
    pub theta: f64,
    /// Steady value h_∞ of h, in the error's units.
    pub h_inf: f64,
    /// Width factor δ (dimensionless); the bound is δ h(t).
    pub delta: f64,
}

impl Envelope {
    /// Checks that all four parameters are finite and > 0; `suffix` names them in errors
    /// (e.g. `"1"` gives `kappa1`).
    pub fn validate(&self, suffix: &str) -> Result<()> {
        for (name, v) in [
            ("kappa", self.kappa),
            ("theta", self.theta),
            ("h_inf", self.h_inf),
            ("delta", self.delta),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GimbalError::OutOfRange {
                    name: format!("{name}{suffix}"),
                    message: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        Ok(())
    }

    /// h(t) = csch(κ t + θ) + h_∞.
    #[inline]
    pub fn h(&self, t: f64) -> f64 {
        let x = self.kappa * t + self.theta;
        // csch x = 2 e^-x / (1 - e^-2x): no overflow for large x.
        let e = (-x).exp();
        2.0 * e / (1.0 - e * e) + self.h_inf
    }

    /// The half-width δ h(t) of the allowed error band at `t`.
    #[inline]
    pub fn bound(&self, t: f64) -> f64 {
        self.delta * self.h(t)
    }

    /// e / (δ h(t)): inside the envelope exactly when its magnitude is below 1.
    #[inline]
    pub fn normalized(&self, error: f64, t: f64) -> f64 {
        error / self.bound(t)
    }

    /// The steady half-width δ h_∞.
    pub fn steady_bound(&self) -> f64 {
        self.delta * self.h_inf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const E: Envelope = Envelope {
        kappa: 10.0,
        theta: 0.1,
        h_inf: 0.03,
        delta: 1.0,
    };

    #[test]
    fn csch_by_hand_and_limits() {
        assert!((E.h(0.0) - (1.0 / 0.1f64.sinh() + 0.03)).abs() < 1e-12);
        assert!((E.h(0.2) - (1.0 / 2.1f64.sinh() + 0.03)).abs() < 1e-14);
        assert!((E.h(1e6) - 0.03).abs() < 1e-15);
        assert!(E.h(0.5) > E.h(0.6));
        assert_eq!(E.steady_bound(), 0.03);
    }

    #[test]
    fn normalized_error_is_one_on_the_bound() {
        let t = 0.3;
        assert!((E.normalized(E.bound(t), t) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn rejects_nonpositive() {
        let bad = Envelope { kappa: 0.0, ..E };
        assert!(bad
            .validate("1")
            .unwrap_err()
            .to_string()
            .contains("kappa1"));
        assert!(E.validate("1").is_ok());
    }
}
