//! Extraction of scalar arguments (`#[pyo3(from_py_with = ...)]`), so that a wrong type
//! or an integer out of range raises a `GimbalError` subclass naming the argument
//! (`DTypeError`, `OutOfRangeError`) instead of PyO3's bare `TypeError` / `OverflowError`.
//!
//! An extractor gets only the object, not the argument's name, so each argument has its
//! own small function, made by the macros below in one submodule per kind: `real::dt`,
//! `int::num_envs`, `seed::seed`, ... Range checks beyond the type (num_envs >= 1, dt > 0)
//! stay with the code that uses the value.

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};

use crate::describe::describe;
use crate::errors::{DTYPE_ERROR, OUT_OF_RANGE_ERROR};

fn is_bool(obj: &Bound<'_, PyAny>) -> bool {
    obj.is_instance_of::<PyBool>()
        || obj
            .get_type()
            .name()
            .is_ok_and(|n| n.to_str().is_ok_and(|n| n == "bool" || n == "bool_"))
}

/// Python int or numpy integer (not bool), as i64.
pub fn integer(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<i64> {
    if is_bool(obj) || !(obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")?) {
        return Err(DTYPE_ERROR.err(format!("{name}: expected an int, got {}", describe(obj))));
    }
    obj.extract::<i64>().map_err(|_| {
        OUT_OF_RANGE_ERROR.err(format!("{name}: must be in [-2**63, 2**63), got {obj}"))
    })
}

/// A count (num_envs, num_threads, ...): as [`integer`], but an int too large for i64 is
/// refused with the count's own range (the check for >= 1 is the caller's).
pub fn count(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<i64> {
    if is_bool(obj) || !(obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")?) {
        return Err(DTYPE_ERROR.err(format!("{name}: expected an int, got {}", describe(obj))));
    }
    obj.extract::<i64>()
        .map_err(|_| OUT_OF_RANGE_ERROR.err(format!("{name}: must be in [1, 2**63), got {obj}")))
}

/// An int in [0, 2**64) (a seed).
pub fn unsigned(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    if is_bool(obj) || !(obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")?) {
        return Err(DTYPE_ERROR.err(format!(
            "{name}: expected an int in [0, 2**64), got {}",
            describe(obj)
        )));
    }
    obj.extract::<u64>()
        .map_err(|_| OUT_OF_RANGE_ERROR.err(format!("{name}: must be in [0, 2**64), got {obj}")))
}

/// A real number: float, int or numpy scalar (not bool, not str), as f64.
pub fn real(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    let numeric = obj.is_instance_of::<PyFloat>()
        || obj.is_instance_of::<PyInt>()
        || obj.hasattr("__float__")?;
    if is_bool(obj) || obj.is_instance_of::<PyString>() || !numeric {
        return Err(DTYPE_ERROR.err(format!(
            "{name}: expected a real number, got {}",
            describe(obj)
        )));
    }
    obj.extract::<f64>().map_err(|e| {
        OUT_OF_RANGE_ERROR.err(format!(
            "{name}: cannot be converted to float64 ({e}), got {obj}"
        ))
    })
}

/// A bool (Python or numpy).
pub fn boolean(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<bool> {
    if !is_bool(obj) {
        return Err(DTYPE_ERROR.err(format!("{name}: expected a bool, got {}", describe(obj))));
    }
    obj.extract::<bool>()
}

/// A str.
pub fn text(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<String> {
    match obj.cast::<PyString>() {
        Ok(s) => Ok(s.to_str()?.to_owned()),
        Err(_) => Err(DTYPE_ERROR.err(format!("{name}: expected a str, got {}", describe(obj)))),
    }
}

/// A dict.
pub fn dict<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    obj.cast::<PyDict>()
        .cloned()
        .map_err(|_| DTYPE_ERROR.err(format!("{name}: expected a dict, got {}", describe(obj))))
}

/// `None` or a dict.
pub fn optional_dict<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    if obj.is_none() {
        Ok(None)
    } else {
        dict(obj, name).map(Some)
    }
}

macro_rules! named {
    ($module:ident, $kind:ident, $t:ty, $($name:ident),+ $(,)?) => {
        /// Named extractors of this kind, one per argument.
        pub mod $module {
            use pyo3::prelude::*;
            $(
                #[doc = concat!("The `", stringify!($name), "` argument.")]
                pub fn $name(obj: &Bound<'_, PyAny>) -> PyResult<$t> {
                    super::$kind(obj, stringify!($name))
                }
            )+
        }
    };
}

macro_rules! named_optional {
    ($module:ident, $kind:ident, $t:ty, $($name:ident),+ $(,)?) => {
        /// Named extractors of this kind that also accept None, one per argument.
        pub mod $module {
            use pyo3::prelude::*;
            $(
                #[doc = concat!("The `", stringify!($name), "` argument, or None.")]
                pub fn $name(obj: &Bound<'_, PyAny>) -> PyResult<Option<$t>> {
                    if obj.is_none() {
                        Ok(None)
                    } else {
                        super::$kind(obj, stringify!($name)).map(Some)
                    }
                }
            )+
        }
    };
}

named!(
    int,
    count,
    i64,
    num_envs,
    obs_dim,
    isolation_periods,
    periods
);
named!(index, integer, i64, axis);
named_optional!(optional_int, count, i64, num_threads);
named!(seed, unsigned, u64, seed);
named!(
    real,
    real,
    f64,
    dt,
    perturbation,
    kappa1,
    theta1,
    h_inf1,
    delta1,
    amplitude,
    final_window,
    settling_threshold,
    omega,
    window,
);
named_optional!(
    optional_real,
    real,
    f64,
    u_max,
    final_value,
    disturbance_omega
);
named!(
    flag,
    boolean,
    bool,
    step,
    coupled,
    stop_at_first_end,
    detect_episode_starts
);
named!(string, text, String, name, scenario, scenario_text);
