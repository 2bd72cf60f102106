//! The one error type of the core. The Python bindings map each variant to a documented
//! exception class, so every message says what was expected and what was given.

use thiserror::Error;

/// Everything that can go wrong when configuring or stepping the simulator.
///
/// No variant is ever produced after a state change: every check runs before any
/// instance is touched, so an `Err` leaves the batch exactly as it was.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GimbalError {
    /// An input array has the wrong number of elements.
    #[error("{name}: expected {expected}, got {got}")]
    Shape {
        /// Which argument.
        name: String,
        /// What was expected, e.g. `"(4096, 2)"`.
        expected: String,
        /// What was given.
        got: String,
    },
    /// An input holds NaN or infinity.
    #[error("{name}: value at flat index {index} is not finite ({value})")]
    NonFinite {
        /// Which argument.
        name: String,
        /// Flat (row-major) index of the first offending element.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A value is finite but outside its allowed range.
    #[error("{name}: {message}")]
    OutOfRange {
        /// Which argument or parameter.
        name: String,
        /// What the allowed range is and what was given.
        message: String,
    },
    /// A parameter or scale name that does not exist.
    #[error("unknown {kind} {name:?}; valid names are: {valid}")]
    UnknownName {
        /// What kind of name, e.g. `"parameter scale"`.
        kind: String,
        /// The name that was given.
        name: String,
        /// Comma-separated list of the valid names.
        valid: String,
    },
    /// A scenario file or override that cannot be used.
    #[error("invalid scenario: {0}")]
    Scenario(String),
    /// A step that the episode lifecycle does not allow: an instance was never reset, or
    /// (autoreset disabled) an instance's episode ended and it was not reset since.
    #[error("{0}")]
    ResetNeeded(String),
    /// The worker threads could not be started.
    #[error("could not build a thread pool with {threads} threads: {reason}")]
    ThreadPool {
        /// Requested thread count.
        threads: usize,
        /// Why the operating system could not start the worker threads.
        reason: String,
    },
}

/// Result alias used throughout the core.
pub type Result<T> = std::result::Result<T, GimbalError>;

/// Returns an error naming the first non-finite entry of `values` (f64, or any type that
/// widens to f64 exactly, such as f32).
pub fn ensure_finite<T: Copy + Into<f64>>(name: &str, values: &[T]) -> Result<()> {
    // The pass over blocks has no early exit inside a block, so it vectorizes; the index
    // is looked for only when a block fails.
    let finite = |block: &[T]| block.iter().fold(true, |ok, &v| ok & v.into().is_finite());
    if values.chunks(256).all(finite) {
        return Ok(());
    }
    match values.iter().position(|&v| !v.into().is_finite()) {
        None => Ok(()),
        Some(index) => Err(GimbalError::NonFinite {
            name: name.to_string(),
            index,
            value: values[index].into(),
        }),
    }
}

/// Returns an error unless `values` has as many elements as an array of `shape` (builds
/// the message only on failure, so the hot path allocates nothing).
pub fn ensure_len<T>(name: &str, values: &[T], shape: &[usize]) -> Result<()> {
    let expected: usize = shape.iter().product();
    if values.len() == expected {
        Ok(())
    } else {
        let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
        let dims = if dims.len() == 1 {
            format!("({},)", dims[0])
        } else {
            format!("({})", dims.join(", "))
        };
        Err(GimbalError::Shape {
            name: name.to_string(),
            expected: format!("{dims} = {expected} values"),
            got: format!("{} values", values.len()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_check_names_first_bad_index() {
        let err = ensure_finite("voltage", &[0.0, 1.0, f64::NAN, f64::INFINITY]).unwrap_err();
        match err {
            GimbalError::NonFinite { index, .. } => assert_eq!(index, 2),
            other => panic!("unexpected {other:?}"),
        }
        assert!(ensure_finite("voltage", &[0.0, -3.0]).is_ok());
        // Past the first block, and in f32.
        let mut long = vec![0.5f32; 1000];
        assert!(ensure_finite("action", &long).is_ok());
        long[700] = f32::NEG_INFINITY;
        let err = ensure_finite("action", &long).unwrap_err();
        assert_eq!(
            err,
            GimbalError::NonFinite {
                name: "action".into(),
                index: 700,
                value: f64::NEG_INFINITY
            }
        );
    }

    #[test]
    fn length_check_reports_both_sizes() {
        let msg = ensure_len("voltage", &[0.0; 3], &[2, 2])
            .unwrap_err()
            .to_string();
        assert!(msg.contains("(2, 2) = 4") && msg.contains("got 3"), "{msg}");
    }
}
