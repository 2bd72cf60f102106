//! Per-instance values that replace what an episode draws: the disturbance's amplitude,
//! frequency and phase per axis, the reference's frequency and phase, and the plant
//! multipliers s_J, s_E, s_R per axis (docs/design.md section 3, "Fixed draws").
//!
//! A frequency-response sweep puts one cell (frequency, amplitude, plant) on each
//! instance, and a worst-case search one candidate plant; both need the values set, not
//! drawn. Every value must lie in the scenario's own range for that key (a fixed key
//! admits only its value, the multipliers U[1 - p, 1 + p]), so a fixed draw is always a
//! draw the scenario could have made. The draws are still made, so every other stream is
//! unchanged. Values take effect at each instance's next episode start (`reset` or
//! autoreset) and hold for all its following episodes until cleared.

use super::EnvBatch;
use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::physics::batch::AXES;
use crate::physics::params::ParamScale;
use crate::task::overrides::Overrides;
use crate::task::scenario::{Coupling, Drawn};

/// Checks that every value is finite and within `drawn`'s range.
fn check_within(name: &str, key: &str, values: &[f64], drawn: Drawn) -> Result<()> {
    ensure_finite(name, values)?;
    let (min, max) = drawn.bounds();
    check_bounds(name, key, values, min, max)
}

fn check_bounds(name: &str, key: &str, values: &[f64], min: f64, max: f64) -> Result<()> {
    match values.iter().position(|v| !(min..=max).contains(v)) {
        None => Ok(()),
        Some(i) => Err(GimbalError::OutOfRange {
            name: name.into(),
            message: format!(
                "must lie in the scenario's range of {key}, [{min}, {max}], got {} at index {i}",
                values[i]
            ),
        }),
    }
}

impl EnvBatch {
    /// Fixes the carrier-rate disturbance `amplitude sin(omega t + phase)` of every
    /// `(env, axis)` (each `num_envs × 2`, row-major; rad/s, rad/s, rad) from each
    /// instance's next episode on. Each value must be finite and within the scenario's
    /// `disturbance_amplitude`, `disturbance_omega` and `disturbance_phase`.
    ///
    /// Errors (nothing changes): `Shape`, `NonFinite`, `OutOfRange`, and `Scenario` with
    /// the coupled gimbal (its carrier has its own keys).
    pub fn set_disturbance(
        &mut self,
        amplitude: &[f64],
        omega: &[f64],
        phase: &[f64],
    ) -> Result<()> {
        let s = &self.episodes.scenario;
        if s.coupling == Coupling::Gimbal {
            return Err(GimbalError::Scenario(
                "set_disturbance applies to the decoupled axes only: the coupled gimbal's \
                 carrier is set by the carrier_* keys"
                    .into(),
            ));
        }
        let n = self.num_envs();
        for (name, key, values, drawn) in [
            (
                "amplitude",
                "disturbance_amplitude",
                amplitude,
                s.disturbance_amplitude,
            ),
            ("omega", "disturbance_omega", omega, s.disturbance_omega),
            ("phase", "disturbance_phase", phase, s.disturbance_phase),
        ] {
            ensure_len(name, values, &[n, AXES])?;
            check_within(name, key, values, drawn)?;
        }
        let values = (0..n * AXES).map(|i| [amplitude[i], omega[i], phase[i]]);
        self.episodes.overrides.disturbance = Some(values.collect());
        Ok(())
    }

    /// Fixes the reference frequency (Hz) and phase (rad) of every instance (each
    /// `num_envs` values) from its next episode on, within the scenario's
    /// `reference_frequency` and `reference_phase`.
    ///
    /// Errors (nothing changes): `Shape`, `NonFinite`, `OutOfRange`.
    pub fn set_reference_timing(&mut self, frequency: &[f64], phase: &[f64]) -> Result<()> {
        let s = &self.episodes.scenario;
        let n = self.num_envs();
        for (name, key, values, drawn) in [
            (
                "frequency",
                "reference_frequency",
                frequency,
                s.reference_frequency,
            ),
            ("phase", "reference_phase", phase, s.reference_phase),
        ] {
            ensure_len(name, values, &[n])?;
            check_within(name, key, values, drawn)?;
        }
        self.episodes.overrides.reference =
            Some((0..n).map(|i| [frequency[i], phase[i]]).collect());
        Ok(())
    }

    /// Fixes the plant multipliers s_J, s_E, s_R (`scales`, in [`ParamScale::ALL`]'s order,
    /// each `num_envs × 2`) from each instance's next episode on, within the scenario's
    /// U[1 - p, 1 + p].
    ///
    /// Errors (nothing changes): `Shape`, `NonFinite`, `OutOfRange`.
    pub fn set_plant_scales(&mut self, scales: [&[f64]; 3]) -> Result<()> {
        let n = self.num_envs();
        let p = self.episodes.scenario.perturbation;
        for (which, values) in ParamScale::ALL.iter().zip(scales) {
            let name = which.name();
            ensure_len(name, values, &[n, AXES])?;
            ensure_finite(name, values)?;
            check_bounds(name, "perturbation", values, 1.0 - p, 1.0 + p)?;
        }
        let values = (0..n * AXES).map(|i| scales.map(|s| s[i]));
        self.episodes.overrides.scales = Some(values.collect());
        Ok(())
    }

    /// Drops every fixed draw: from each instance's next episode on, it draws again.
    pub fn clear_overrides(&mut self) {
        self.episodes.overrides = Overrides::default();
    }
}

#[cfg(test)]
mod tests {
    use crate::parallel::Parallelism;
    use crate::task::env::{AutoresetMode, EnvBatch};
    use crate::task::scenario::{Drawn, Scenario};

    fn batch(n: usize) -> EnvBatch {
        let s = Scenario {
            perturbation: 0.5,
            disturbance_amplitude: Drawn::Range { min: 0.0, max: 2.0 },
            disturbance_omega: Drawn::Range {
                min: 1.0,
                max: 1000.0,
            },
            disturbance_phase: Drawn::Range {
                min: -4.0,
                max: 4.0,
            },
            ..Default::default()
        };
        EnvBatch::new(s, n, Parallelism::sequential(), AutoresetMode::SameStep, 7).unwrap()
    }

    #[test]
    fn fixed_draws_take_effect_at_the_next_episode_and_hold_until_cleared() {
        let mut b = batch(3);
        b.reset(None, None).unwrap();
        let drawn = b
            .param_scale(crate::physics::params::ParamScale::InvInertia)
            .to_vec();
        let sj = [0.6, 0.7, 0.8, 0.9, 1.1, 1.2];
        let ones = [1.0; 6];
        b.set_plant_scales([&sj, &ones, &ones]).unwrap();
        assert_eq!(
            b.param_scale(crate::physics::params::ParamScale::InvInertia),
            &drawn[..]
        );
        b.reset(None, None).unwrap();
        assert_eq!(
            b.param_scale(crate::physics::params::ParamScale::InvInertia),
            &sj[..]
        );
        b.reset(None, None).unwrap();
        assert_eq!(
            b.param_scale(crate::physics::params::ParamScale::InvInertia),
            &sj[..]
        );
        b.clear_overrides();
        b.reset(None, None).unwrap();
        assert_ne!(
            b.param_scale(crate::physics::params::ParamScale::InvInertia),
            &sj[..]
        );
    }

    #[test]
    fn bad_fixed_draws_are_refused_and_change_nothing() {
        let mut b = batch(2);
        let ok = [1.0, 10.0, 100.0, 500.0];
        let zero = [0.0; 4];
        // Wrong length, non-finite, outside the scenario's range.
        assert!(b.set_disturbance(&ok[..3], &ok, &zero).is_err());
        assert!(b
            .set_disturbance(&zero, &[1.0, f64::NAN, 1.0, 1.0], &zero)
            .is_err());
        assert!(b
            .set_disturbance(&zero, &[1.0, 2000.0, 1.0, 1.0], &zero)
            .is_err());
        assert!(b
            .set_disturbance(&[3.0, 0.0, 0.0, 0.0], &ok, &zero)
            .is_err());
        let big = [1.6, 1.0, 1.0, 1.0];
        let one = [1.0; 4];
        assert!(b.set_plant_scales([&one, &big, &one]).is_err());
        // The scenario's reference is fixed: only its own values are admitted.
        assert!(b.set_reference_timing(&[2.0, 2.0], &[0.0, 0.0]).is_err());
        assert!(
            b.episodes.overrides.disturbance.is_none() && b.episodes.overrides.scales.is_none()
        );
        assert!(b.episodes.overrides.reference.is_none());
    }
}
