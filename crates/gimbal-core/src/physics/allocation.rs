//! Fallible allocation of the batch's arrays: a batch too large for memory is an error that
//! names `num_envs`, not an abort.

use crate::error::{GimbalError, Result};

/// A vector of `n` copies of `value`, or an error (not an abort) if memory runs out.
pub(crate) fn filled<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| too_many(n))?;
    v.resize(n, value);
    Ok(v)
}

/// The error for storage of `n` values that cannot be allocated.
pub(crate) fn too_many(n: usize) -> GimbalError {
    GimbalError::OutOfRange {
        name: "num_envs".into(),
        message: format!("cannot allocate storage for {n} instances"),
    }
}
