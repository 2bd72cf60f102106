//! Rate references x_d(t) for the tracking tasks.

/// The commanded inertial rate of one axis as a function of episode time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// x_d = `amplitude` for t >= 0 (rad/s): the paper's step (Fig. 5, 6).
    Step {
        /// Step height, rad/s.
        amplitude: f64,
    },
    /// x_d = `amplitude` sin(2π `frequency` t + `phase`): the paper's sine (Fig. 7).
    Sine {
        /// Amplitude, rad/s.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Phase, rad.
        phase: f64,
    },
}

impl Reference {
    /// This reference (a sine, as every drawn reference is) with frequency `frequency`
    /// (Hz) and phase `phase` (rad); a step is unchanged.
    #[inline(always)]
    pub fn with_timing(&self, frequency: f64, phase: f64) -> Self {
        match *self {
            Self::Sine { amplitude, .. } => Self::Sine {
                amplitude,
                frequency,
                phase,
            },
            step @ Self::Step { .. } => step,
        }
    }

    /// x_d(t), rad/s.
    pub fn rate(&self, t: f64) -> f64 {
        match *self {
            Self::Step { amplitude } => amplitude,
            Self::Sine {
                amplitude,
                frequency,
                phase,
            } => amplitude * (std::f64::consts::TAU * frequency * t + phase).sin(),
        }
    }

    /// The amplitude that the task's tolerances are relative to, rad/s.
    pub fn amplitude(&self) -> f64 {
        match *self {
            Self::Step { amplitude } | Self::Sine { amplitude, .. } => amplitude,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_and_sine_values() {
        let s = Reference::Step { amplitude: 1.0 };
        assert_eq!(s.rate(0.0), 1.0);
        assert_eq!(s.rate(3.0), 1.0);
        let w = Reference::Sine {
            amplitude: 2.0,
            frequency: 0.5,
            phase: 0.0,
        };
        assert!(w.rate(0.0).abs() < 1e-15);
        assert!((w.rate(0.5) - 2.0).abs() < 1e-12); // quarter period of 0.5 Hz
        assert_eq!(w.amplitude(), 2.0);
    }
}
