//! Containment of numerical faults: a state that left physical bounds or turned
//! non-finite (only absurd but valid parameters do that, e.g. `C_m = 1e200`) is reset,
//! and no other instance is touched (docs/design.md section 1).

use crate::error::{GimbalError, Result};
use crate::physics::batch::{Batch, AXES};

/// Above this |rate| (rad/s) or |torque| (N·m) the state counts as a numerical fault, and
/// so does an observation with a measured rate this large or any non-finite field.
pub const STATE_BOUND: f64 = 1e6;

/// Numerical faults of the raw simulator (the task handles its own by truncating the
/// episode): sets `faults[env]` (one flag per instance) where an axis of `env` is
/// non-finite or has |x1| or |x2| >= [`STATE_BOUND`] (only extreme parameters do that,
/// e.g. `C_m = 1e200`), resets those instances (zero state and clock, as
/// [`Batch::reset`]) and returns how many there were. Every other instance is untouched.
/// Allocates nothing.
pub fn contain_faults(batch: &mut Batch, faults: &mut [bool]) -> Result<usize> {
    if faults.len() != batch.num_envs() {
        return Err(GimbalError::Shape {
            name: "numerical_fault".into(),
            expected: format!("{} flags (one per instance)", batch.num_envs()),
            got: faults.len().to_string(),
        });
    }
    let mut count = 0;
    for (env, fault) in faults.iter_mut().enumerate() {
        *fault = (env * AXES..(env + 1) * AXES).any(|i| {
            let (x1, x2) = (batch.rate()[i], batch.torque()[i]);
            !(x1.abs() < STATE_BOUND && x2.abs() < STATE_BOUND)
        });
        if *fault {
            batch.reset_env(env);
            count += 1;
        }
    }
    Ok(count)
}
