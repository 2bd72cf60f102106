//! Carrier angular-rate disturbance w(t) = Σ_k A_k sin(ω_k t + φ_k), the paper's θ̇_d.

/// One sinusoidal component of the carrier rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sinusoid {
    /// Amplitude A, rad/s.
    pub amplitude: f64,
    /// Angular frequency ω, rad/s.
    pub omega: f64,
    /// Phase φ, rad.
    pub phase: f64,
}

/// The components of one axis, borrowed from the batch's struct-of-arrays storage.
/// All three slices have the same length (the number of components, possibly 0).
#[derive(Debug, Clone, Copy)]
pub struct Disturbance<'a> {
    /// Amplitudes A_k, rad/s.
    pub amplitude: &'a [f64],
    /// Angular frequencies ω_k, rad/s.
    pub omega: &'a [f64],
    /// Phases φ_k, rad.
    pub phase: &'a [f64],
}

impl Disturbance<'_> {
    /// No disturbance at all.
    pub const NONE: Disturbance<'static> = Disturbance {
        amplitude: &[],
        omega: &[],
        phase: &[],
    };

    /// The largest |ω_k| of the components with a nonzero amplitude (0 if none), rad/s.
    pub fn fastest_omega(&self) -> f64 {
        self.components()
            .filter(|&(a, _, _)| a != 0.0)
            .fold(0.0, |m, (_, w, _)| m.max(w.abs()))
    }

    /// Carrier rate w(t), rad/s.
    #[inline]
    pub fn rate(&self, t: f64) -> f64 {
        self.components()
            .map(|(a, w, p)| a * (w * t + p).sin())
            .sum()
    }

    /// Carrier angular acceleration dw/dt at `t`, rad/s².
    #[inline]
    pub fn acceleration(&self, t: f64) -> f64 {
        self.components()
            .map(|(a, w, p)| a * w * (w * t + p).cos())
            .sum()
    }

    /// Rate of change of the carrier acceleration, d²w/dt² at `t`, rad/s³.
    #[inline]
    pub fn jerk(&self, t: f64) -> f64 {
        self.components()
            .map(|(a, w, p)| -a * w * w * (w * t + p).sin())
            .sum()
    }

    /// `(w(t), dw/dt(t))` with one `sin_cos` per component.
    #[inline]
    pub fn rate_and_acceleration(&self, t: f64) -> (f64, f64) {
        self.components().fold((0.0, 0.0), |(r, d), (a, w, p)| {
            let (s, c) = (w * t + p).sin_cos();
            (r + a * s, d + a * w * c)
        })
    }

    fn components(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.amplitude
            .iter()
            .zip(self.omega)
            .zip(self.phase)
            .map(|((&a, &w), &p)| (a, w, p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_step_disturbance_values() {
        // sin(3t - 0.5)
        let d = Disturbance {
            amplitude: &[1.0],
            omega: &[3.0],
            phase: &[-0.5],
        };
        for t in [0.0, 0.3, 1.7] {
            assert!((d.rate(t) - (3.0 * t - 0.5f64).sin()).abs() < 1e-15);
            assert!((d.acceleration(t) - 3.0 * (3.0 * t - 0.5f64).cos()).abs() < 1e-15);
            let (r, a) = d.rate_and_acceleration(t);
            assert!((r - d.rate(t)).abs() < 1e-15 && (a - d.acceleration(t)).abs() < 1e-15);
        }
    }

    #[test]
    fn components_add_and_derivative_matches_finite_difference() {
        let d = Disturbance {
            amplitude: &[0.5, 0.2],
            omega: &[3.0, 30.0],
            phase: &[0.1, 1.0],
        };
        let (t, h) = (0.4, 1e-6);
        let fd = (d.rate(t + h) - d.rate(t - h)) / (2.0 * h);
        assert!((fd - d.acceleration(t)).abs() < 1e-6);
        let fd = (d.acceleration(t + h) - d.acceleration(t - h)) / (2.0 * h);
        assert!((fd - d.jerk(t)).abs() < 1e-4, "{fd} {}", d.jerk(t));
        assert_eq!(Disturbance::NONE.rate(1.0), 0.0);
    }
}
