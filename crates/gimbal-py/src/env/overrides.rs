//! `EnvBatch`'s fixed draws (`gimbal_core::task::env::EnvBatch::set_disturbance` and its
//! siblings): per-instance values, set from numpy, that replace what an episode draws.

use gimbal_core::AXES;
use pyo3::prelude::*;

use super::EnvBatch;
use crate::convert::{self, shape_error, shape_str};
use crate::errors::{borrow_mut, guarded, to_py};

/// The float64 values of a real array argument of shape `shape`.
fn values(obj: &Bound<'_, PyAny>, name: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    let expected = format!("array of shape {}", shape_str(shape));
    let array = convert::real_array(obj, name, &expected)?;
    if array.shape != shape {
        return Err(shape_error(name, &expected, &array.description));
    }
    Ok(array.values)
}

#[pymethods]
impl EnvBatch {
    /// Fixes the carrier-rate disturbance `amplitude sin(omega t + phase)` of every
    /// (env, axis) from each instance's next episode on (its next `reset` or autoreset),
    /// for all its following episodes until `clear_overrides`. The episode's draws are
    /// still made, so no other drawn value changes.
    ///
    /// Args:
    ///     amplitude, omega, phase: real arrays of shape (num_envs, 2): rad/s, rad/s, rad,
    ///         each within the scenario's `disturbance_amplitude`, `disturbance_omega`,
    ///         `disturbance_phase` (a fixed key admits only its value; give the scenario
    ///         a range, e.g. `disturbance_omega={"min": 0.5, "max": 700}`, to set others).
    ///
    /// Raises (nothing changes):
    ///     DTypeError, ShapeError, NonFiniteError, OutOfRangeError (outside the
    ///     scenario's range), ScenarioError (the coupled gimbal).
    fn set_disturbance(
        slf: &Bound<'_, Self>,
        amplitude: &Bound<'_, PyAny>,
        omega: &Bound<'_, PyAny>,
        phase: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        guarded(|| {
            let mut this = borrow_mut(slf, "EnvBatch.set_disturbance")?;
            let shape = [this.env.num_envs(), AXES];
            let a = values(amplitude, "amplitude", &shape)?;
            let w = values(omega, "omega", &shape)?;
            let p = values(phase, "phase", &shape)?;
            this.env.set_disturbance(&a, &w, &p).map_err(to_py)
        })
    }

    /// Fixes the reference frequency and phase of every instance from its next episode
    /// on, until `clear_overrides` (as `set_disturbance`; the current values are
    /// `reference_draws`).
    ///
    /// Args:
    ///     frequency, phase: real arrays of shape (num_envs,): Hz and rad, within the
    ///         scenario's `reference_frequency` and `reference_phase`.
    ///
    /// Raises (nothing changes):
    ///     DTypeError, ShapeError, NonFiniteError, OutOfRangeError.
    fn set_reference_timing(
        slf: &Bound<'_, Self>,
        frequency: &Bound<'_, PyAny>,
        phase: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        guarded(|| {
            let mut this = borrow_mut(slf, "EnvBatch.set_reference_timing")?;
            let shape = [this.env.num_envs()];
            let f = values(frequency, "frequency", &shape)?;
            let p = values(phase, "phase", &shape)?;
            this.env.set_reference_timing(&f, &p).map_err(to_py)
        })
    }

    /// Fixes the plant multipliers s_J, s_E, s_R of every (env, axis) from each
    /// instance's next episode on, until `clear_overrides` (as `set_disturbance`; the
    /// current values are `inv_inertia`, `back_emf`, `resistance`).
    ///
    /// Args:
    ///     inv_inertia, back_emf, resistance: real arrays of shape (num_envs, 2), each in
    ///         the scenario's [1 - perturbation, 1 + perturbation].
    ///
    /// Raises (nothing changes):
    ///     DTypeError, ShapeError, NonFiniteError, OutOfRangeError.
    fn set_plant_scales(
        slf: &Bound<'_, Self>,
        inv_inertia: &Bound<'_, PyAny>,
        back_emf: &Bound<'_, PyAny>,
        resistance: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        guarded(|| {
            let mut this = borrow_mut(slf, "EnvBatch.set_plant_scales")?;
            let shape = [this.env.num_envs(), AXES];
            let j = values(inv_inertia, "inv_inertia", &shape)?;
            let e = values(back_emf, "back_emf", &shape)?;
            let r = values(resistance, "resistance", &shape)?;
            this.env.set_plant_scales([&j, &e, &r]).map_err(to_py)
        })
    }

    /// Drops every fixed draw of `set_disturbance`, `set_reference_timing` and
    /// `set_plant_scales`: from each instance's next episode on it draws again.
    fn clear_overrides(slf: &Bound<'_, Self>) -> PyResult<()> {
        borrow_mut(slf, "EnvBatch.clear_overrides")?
            .env
            .clear_overrides();
        Ok(())
    }
}
