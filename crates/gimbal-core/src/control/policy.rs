//! What the batched reference policies ([`crate::control::ppc::PpcPolicy`],
//! [`crate::control::pid::PidPolicy`]) share: the action element type and the checks of their
//! observation and action buffers.

use crate::error::{GimbalError, Result};
use crate::task::observation::BASE_DIM;
use crate::AXES;

/// An element of a normalized action buffer: `f32` (the agents' action type, what the
/// Python side passes) or `f64` (what [`crate::task::env::EnvBatch::step`] takes).
pub trait ActionValue: Copy {
    /// Converts a normalized action in [-1, 1].
    fn from_f64(value: f64) -> Self;
}

impl ActionValue for f32 {
    #[inline(always)]
    fn from_f64(value: f64) -> Self {
        value as f32
    }
}

impl ActionValue for f64 {
    #[inline(always)]
    fn from_f64(value: f64) -> Self {
        value
    }
}

/// Checks a batch shape shared by the reference policies.
pub fn check_batch_shape(num_envs: usize, obs_dim: usize) -> Result<()> {
    if num_envs == 0 {
        return Err(GimbalError::OutOfRange {
            name: "num_envs".into(),
            message: "must be >= 1, got 0".into(),
        });
    }
    if obs_dim < BASE_DIM {
        return Err(GimbalError::OutOfRange {
            name: "obs_dim".into(),
            message: format!("must be >= {BASE_DIM} (the observation layout), got {obs_dim}"),
        });
    }
    Ok(())
}

/// Checks observation and action buffer lengths, and that the fields at `reads` (indices
/// within one observation) are finite.
pub fn check_io<A>(
    obs: &[f32],
    out: &[A],
    num_envs: usize,
    obs_dim: usize,
    reads: &[usize],
) -> Result<()> {
    if obs.len() != num_envs * obs_dim {
        return Err(GimbalError::Shape {
            name: "obs".into(),
            expected: format!("({num_envs}, {obs_dim}) = {} values", num_envs * obs_dim),
            got: format!("{} values", obs.len()),
        });
    }
    if out.len() != num_envs * AXES {
        return Err(GimbalError::Shape {
            name: "action".into(),
            expected: format!("({num_envs}, {AXES}) = {} values", num_envs * AXES),
            got: format!("{} values", out.len()),
        });
    }
    for (env, o) in obs.chunks_exact(obs_dim).enumerate() {
        for &i in reads {
            if !o[i].is_finite() {
                return Err(GimbalError::NonFinite {
                    name: "obs".into(),
                    index: env * obs_dim + i,
                    value: f64::from(o[i]),
                });
            }
        }
    }
    Ok(())
}
