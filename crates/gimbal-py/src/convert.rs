//! Conversions between Python objects and the core's flat slices, with messages that say
//! what was expected and what was given. Nothing here touches a simulator's state.

use gimbal_core::{PlantParams, AXES};
use numpy::ndarray::{ArrayView, Dimension, ShapeBuilder};
use numpy::{
    Element, PyArray, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::args;
pub use crate::describe::{describe, describe_array, shape_str};
use crate::errors::{to_py, DTYPE_ERROR, OUT_OF_RANGE_ERROR, PANIC_ERROR, SHAPE_ERROR};

/// `obj` itself if it is an ndarray, else `numpy.asarray(obj)`.
fn as_ndarray<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(array) = obj.cast::<PyUntypedArray>() {
        return Ok(array.clone());
    }
    let py = obj.py();
    let converted = py
        .import(intern!(py, "numpy"))?
        .call_method1(intern!(py, "asarray"), (obj,));
    match converted {
        Ok(array) => Ok(array.cast_into::<PyUntypedArray>()?),
        Err(e) => {
            let message = format!(
                "{name}: expected {expected}, got {} that numpy cannot convert ({e})",
                describe(obj)
            );
            Err(if e.is_instance_of::<PyValueError>(py) {
                SHAPE_ERROR.err(message)
            } else {
                DTYPE_ERROR.err(message)
            })
        }
    }
}

fn cast_to<'py, T: Element + Copy>(array: &Bound<'py, PyUntypedArray>) -> PyResult<Vec<T>> {
    let py = array.py();
    let converted = array.call_method1(intern!(py, "astype"), (numpy::dtype::<T>(py),))?;
    let typed = converted.cast_into::<PyArrayDyn<T>>()?;
    let values = typed
        .try_readonly()
        .map_err(|e| PANIC_ERROR.err(e.to_string()))?;
    Ok(values.as_array().iter().copied().collect())
}

/// A real-valued array argument, flattened in row-major order.
pub struct RealArray {
    /// Shape of the argument.
    pub shape: Vec<usize>,
    /// Its values as float64, row-major.
    pub values: Vec<f64>,
    /// How it was described in messages.
    pub description: String,
}

/// Any array-like of bools, integers or floats, converted to float64. `expected` (e.g.
/// "array of shape (4096, 2)") goes into the message when the dtype is wrong.
pub fn real_array(obj: &Bound<'_, PyAny>, name: &str, expected: &str) -> PyResult<RealArray> {
    let array = as_ndarray(obj, name, expected)?;
    let description = describe_array(&array);
    if !matches!(array.dtype().kind(), b'b' | b'i' | b'u' | b'f') {
        return Err(DTYPE_ERROR.err(format!(
            "{name}: expected real numbers ({expected}, convertible to float64), got {description}"
        )));
    }
    Ok(RealArray {
        shape: array.shape().to_vec(),
        values: cast_to::<f64>(&array)?,
        description,
    })
}

/// A `ShapeError` "`name`: expected `expected`, got `got`".
pub fn shape_error(name: &str, expected: &str, got: &str) -> PyErr {
    SHAPE_ERROR.err(format!("{name}: expected {expected}, got {got}"))
}

/// The three arrays of a sinusoidal disturbance, flattened in `(env, axis, k)` order.
pub struct DisturbanceArrays {
    /// Amplitudes, rad/s.
    pub amplitude: Vec<f64>,
    /// Angular frequencies, rad/s.
    pub omega: Vec<f64>,
    /// Phases, rad.
    pub phase: Vec<f64>,
    /// Components per axis, K.
    pub components: usize,
}

/// Amplitude, omega and phase of one shape, `(n, 2)` (K = 1) or `(n, 2, K)`.
pub fn disturbance(
    amplitude: &Bound<'_, PyAny>,
    omega: &Bound<'_, PyAny>,
    phase: &Bound<'_, PyAny>,
    n: usize,
) -> PyResult<DisturbanceArrays> {
    let expected = format!("array of shape ({n}, {AXES}) or ({n}, {AXES}, K)");
    let a = real_array(amplitude, "amplitude", &expected)?;
    let components = match a.shape[..] {
        [rows, AXES] if rows == n => 1,
        [rows, AXES, k] if rows == n => k,
        _ => return Err(shape_error("amplitude", &expected, &a.description)),
    };
    let same = format!("the shape of amplitude, {}", shape_str(&a.shape));
    let like_amplitude = |obj, name| {
        let v = real_array(obj, name, &same)?;
        if v.shape == a.shape {
            Ok(v.values)
        } else {
            Err(shape_error(name, &same, &v.description))
        }
    };
    let omega = like_amplitude(omega, "omega")?;
    let phase = like_amplitude(phase, "phase")?;
    Ok(DisturbanceArrays {
        amplitude: a.values,
        omega,
        phase,
        components,
    })
}

/// `base` with the entries of `params` (Table 1 symbol -> value) replaced; not validated.
pub fn plant_params(mut base: PlantParams, params: &Bound<'_, PyDict>) -> PyResult<PlantParams> {
    for (key, value) in params.iter() {
        let key: String = key.extract().map_err(|_| {
            DTYPE_ERROR.err(format!(
                "params: keys must be str symbols, got {}",
                describe(&key)
            ))
        })?;
        let value: f64 = value.extract().map_err(|_| {
            DTYPE_ERROR.err(format!(
                "{key}: expected a real number, got {}",
                describe(&value)
            ))
        })?;
        base.set(&key, value).map_err(to_py)?;
    }
    Ok(base)
}

/// A float64 ndarray of exactly `shape` (any strides), without conversion.
pub fn f64_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let expected = format!("float64 array of shape {}", shape_str(shape));
    let Ok(array) = obj.cast::<PyArrayDyn<f64>>() else {
        return Err(DTYPE_ERROR.err(format!(
            "{name}: expected {expected}, got {}",
            describe(obj)
        )));
    };
    if array.shape() != shape {
        return Err(shape_error(name, &expected, &describe(obj)));
    }
    Ok(array.clone())
}

/// An optional per-instance array of `kind` (numpy dtype kinds) and length `n`.
fn per_instance<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    n: usize,
    what: &str,
    kinds: &[u8],
) -> PyResult<Bound<'py, PyUntypedArray>> {
    let expected = format!("{what} array of shape ({n},)");
    let array = as_ndarray(obj, name, &expected)?;
    if !kinds.contains(&array.dtype().kind()) {
        return Err(DTYPE_ERROR.err(format!(
            "{name}: expected {expected}, got {}",
            describe_array(&array)
        )));
    }
    if array.shape() != [n] {
        return Err(shape_error(name, &expected, &describe_array(&array)));
    }
    Ok(array)
}

/// A bool mask of shape `(n,)`; `None` stays `None` (all instances).
pub fn mask(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Option<Vec<bool>>> {
    obj.filter(|o| !o.is_none())
        .map(|o| cast_to::<bool>(&per_instance(o, "mask", n, "bool", b"b")?))
        .transpose()
}

/// Episode indices of shape `(n,)`, integers >= 0; `None` gives zeros.
pub fn episodes(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Vec<u64>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(vec![0; n]);
    };
    let array = per_instance(obj, "episode", n, "integer", b"iu")?;
    if array.dtype().kind() == b'u' {
        return cast_to::<u64>(&array);
    }
    let signed = cast_to::<i64>(&array)?;
    if let Some(i) = signed.iter().position(|&e| e < 0) {
        return Err(OUT_OF_RANGE_ERROR.err(format!(
            "episode: must be >= 0, got {} at index {i}",
            signed[i]
        )));
    }
    Ok(signed.into_iter().map(|e| e as u64).collect())
}

/// Seeds of shape `(n,)`, integers in [0, 2**64); `None` stays `None` (no reseeding).
pub fn seeds(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Option<Vec<u64>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let array = per_instance(obj, "seeds", n, "integer", b"iu")?;
    if array.dtype().kind() == b'u' {
        return cast_to::<u64>(&array).map(Some);
    }
    let signed = cast_to::<i64>(&array)?;
    if let Some(i) = signed.iter().position(|&s| s < 0) {
        return Err(OUT_OF_RANGE_ERROR.err(format!(
            "seeds: must be >= 0, got {} at index {i}",
            signed[i]
        )));
    }
    Ok(Some(signed.into_iter().map(|s| s as u64).collect()))
}

/// A read-only numpy view of `data` (row-major, `shape`) whose base is `owner`.
///
/// # Safety
///
/// `data` must be owned by `owner` and must not be freed or reallocated while `owner`
/// lives. Its contents may change (the view is live).
pub unsafe fn readonly_view<'py, T: Element, D: Dimension>(
    owner: &Bound<'py, PyAny>,
    data: &[T],
    shape: D,
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    let view = ArrayView::from_shape(shape.into_shape_with_order(), data)
        .map_err(|e| PANIC_ERROR.err(format!("view of core buffer: {e}")))?;
    // SAFETY: guaranteed by the caller; the array holds a reference to `owner`.
    let array = unsafe { PyArray::borrow_from_array(&view, owner.clone()) };
    let writable = array
        .try_readwrite()
        .map_err(|e| PANIC_ERROR.err(format!("view of core buffer: {e}")))?;
    Ok((*writable.make_nonwriteable()).clone())
}

/// A count argument that must be >= 1.
pub fn count(value: i64, name: &str) -> PyResult<usize> {
    match usize::try_from(value) {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!("{name}: must be >= 1, got {value}"))),
    }
}

/// A `num_threads` argument: a count, or `None` for all cores.
pub fn num_threads(value: Option<i64>) -> PyResult<Option<usize>> {
    value
        .map(|t| match usize::try_from(t) {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(OUT_OF_RANGE_ERROR.err(format!(
                "num_threads: must be >= 1 (or None for all cores), got {t}"
            ))),
        })
        .transpose()
}

/// Refuses a `num_envs` whose storage, about `bytes_per_env` bytes per instance, cannot
/// be allocated, so that the constructor fails with an error instead of aborting.
pub fn ensure_allocatable(num_envs: usize, bytes_per_env: usize) -> PyResult<()> {
    let probe = num_envs
        .checked_mul(bytes_per_env)
        .map(|b| Vec::<u8>::new().try_reserve_exact(b));
    match probe {
        Some(Ok(())) => Ok(()),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!(
            "num_envs: {num_envs} instances need about {} GB, which cannot be allocated",
            num_envs as f64 * bytes_per_env as f64 / 1e9
        ))),
    }
}

/// Scenario overrides (a dict of scenario keys, or `None`) as `(key, TOML value)` pairs.
pub fn override_pairs(
    overrides: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<(String, toml::Value)>> {
    let Some(overrides) = overrides
        .map(|o| args::optional_dict(o, "overrides"))
        .transpose()?
        .flatten()
    else {
        return Ok(Vec::new());
    };
    overrides
        .iter()
        .map(|(k, v)| {
            let k: String = k.extract().map_err(|_| {
                DTYPE_ERROR.err(format!(
                    "overrides: keys must be str scenario keys, got {}",
                    describe(&k)
                ))
            })?;
            let v = toml_value(&v, &k)?;
            Ok((k, v))
        })
        .collect()
}

/// A Python override value as TOML.
pub fn toml_value(obj: &Bound<'_, PyAny>, key: &str) -> PyResult<toml::Value> {
    let unsupported = || {
        DTYPE_ERROR.err(format!(
            "{key}: expected a bool, int, float, str, list or dict, got {}",
            describe(obj)
        ))
    };
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            OUT_OF_RANGE_ERROR.err(format!("{key}: integer {obj} does not fit in 64 bits"))
        });
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(toml::Value::Float(f.value()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_str()?.to_owned()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = toml::Table::new();
        for (k, v) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                DTYPE_ERROR.err(format!(
                    "{key}: table keys must be str, got {}",
                    describe(&k)
                ))
            })?;
            let value = toml_value(&v, &format!("{key}.{k}"))?;
            table.insert(k, value);
        }
        return Ok(toml::Value::Table(table));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items = obj
            .try_iter()?
            .enumerate()
            .map(|(i, item)| toml_value(&item?, &format!("{key}[{i}]")))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    // numpy scalars and other numbers: numpy.bool_, then __index__, then __float__.
    let numpy_bool = obj
        .get_type()
        .name()
        .is_ok_and(|n| n.to_str().is_ok_and(|n| n == "bool" || n == "bool_"));
    if numpy_bool {
        if let Ok(b) = obj.extract::<bool>() {
            return Ok(toml::Value::Boolean(b));
        }
    }
    if obj.hasattr("__index__")? {
        return obj
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| unsupported());
    }
    if obj.hasattr("__float__")? {
        return obj
            .extract::<f64>()
            .map(toml::Value::Float)
            .map_err(|_| unsupported());
    }
    Err(unsupported())
}
