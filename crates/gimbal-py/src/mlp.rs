//! `gimbal_gym._core.MlpPolicy`: a bank of small MLPs (`gimbal_core::control::mlp`) with
//! weights from numpy, acting on observation arrays and inside `rollout`. The public
//! Python API is `gimbal_gym.policies.MLP`.

use gimbal_core::control::mlp::Mlp;
use gimbal_core::eval::rollout::Controller;
use gimbal_core::AXES;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{self, describe, shape_error};
use crate::errors::{borrow, guarded, to_py, DTYPE_ERROR, OUT_OF_RANGE_ERROR};

/// A bank of `count` MLPs of one architecture on the task's observations: tanh hidden
/// layers (at most 4, of at most 64 units; none: a linear policy) and a linear output of
/// one value per axis, clipped to [-1, 1]. Computed in float32. Use
/// `gimbal_gym.policies.MLP`.
///
/// Args:
///     weights: one array per layer, (in, out) for one network or (count, in, out) for a
///         bank; the first `in` is the observation size, the last `out` is 2.
///     biases: one array per layer, (out,) or (count, out), as the weights.
///     input_mean, input_scale: None (0 and 1) or (obs_dim,) arrays: the network reads
///         (obs - input_mean) * input_scale.
///
/// Raises:
///     ShapeError: arrays whose shapes do not chain. OutOfRangeError: a layer wider than
///         64 units, more than 4 hidden layers, an output other than 2. NonFiniteError: a
///         NaN or infinite value. DTypeError: values that are not real numbers.
#[pyclass(module = "gimbal_gym._core", frozen)]
pub struct MlpPolicy {
    pub(crate) inner: Mlp,
}

/// One list argument of arrays: (shape, float32 values) per entry.
fn arrays(obj: &Bound<'_, PyAny>, name: &str, what: &str) -> PyResult<Vec<(Vec<usize>, Vec<f32>)>> {
    let items: Vec<Bound<'_, PyAny>> = obj.extract().map_err(|_| {
        DTYPE_ERROR.err(format!(
            "{name}: expected a list of arrays ({what}), got {}",
            describe(obj)
        ))
    })?;
    items
        .iter()
        .enumerate()
        .map(|(l, item)| {
            let a = convert::real_array(item, &format!("{name}[{l}]"), what)?;
            if let Some(i) = a.values.iter().position(|v| !v.is_finite()) {
                return Err(crate::errors::NON_FINITE_ERROR.err(format!(
                    "{name}[{l}]: value at flat index {i} is not finite ({})",
                    a.values[i]
                )));
            }
            Ok((a.shape, a.values.iter().map(|&v| v as f32).collect()))
        })
        .collect()
}

fn vector(obj: Option<&Bound<'_, PyAny>>, name: &str, n: usize) -> PyResult<Option<Vec<f32>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let expected = format!("array of shape ({n},), one value per observation entry");
    let a = convert::real_array(obj, name, &expected)?;
    if a.shape != [n] {
        return Err(shape_error(name, &expected, &a.description));
    }
    Ok(Some(a.values.iter().map(|&v| v as f32).collect()))
}

#[pymethods]
impl MlpPolicy {
    #[new]
    #[pyo3(signature = (weights, biases, input_mean = None, input_scale = None))]
    fn new(
        weights: &Bound<'_, PyAny>,
        biases: &Bound<'_, PyAny>,
        input_mean: Option<&Bound<'_, PyAny>>,
        input_scale: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let w = arrays(
            weights,
            "weights",
            "(in, out) or (count, in, out) per layer",
        )?;
        let b = arrays(biases, "biases", "(out,) or (count, out) per layer")?;
        let Some((first, _)) = w.first() else {
            return Err(OUT_OF_RANGE_ERROR.err(
                "weights: need at least one layer (a linear policy: one (obs_dim, 2) array)",
            ));
        };
        let bank = first.len() == 3;
        let count = if bank { first[0] } else { 1 };
        let mut sizes = Vec::with_capacity(w.len() + 1);
        for (l, (shape, _)) in w.iter().enumerate() {
            let (i, o) = match (bank, &shape[..]) {
                (false, &[i, o]) => (i, o),
                (true, &[k, i, o]) if k == count => (i, o),
                _ => {
                    return Err(shape_error(
                        &format!("weights[{l}]"),
                        &if bank {
                            format!("({count}, in, out), as weights[0]")
                        } else {
                            "(in, out), as weights[0]".into()
                        },
                        &convert::shape_str(shape),
                    ))
                }
            };
            match sizes.last() {
                None => sizes.push(i),
                Some(&prev) if prev != i => {
                    return Err(shape_error(
                        &format!("weights[{l}]"),
                        &format!("{prev} input rows (the previous layer's width)"),
                        &convert::shape_str(shape),
                    ))
                }
                Some(_) => {}
            }
            sizes.push(o);
        }
        for (l, (shape, _)) in b.iter().enumerate() {
            let o = sizes.get(l + 1).copied().unwrap_or(0);
            let expected: Vec<usize> = if bank { vec![count, o] } else { vec![o] };
            if *shape != expected {
                return Err(shape_error(
                    &format!("biases[{l}]"),
                    &convert::shape_str(&expected),
                    &convert::shape_str(shape),
                ));
            }
        }
        let mean = vector(input_mean, "input_mean", sizes[0])?;
        let scale = vector(input_scale, "input_scale", sizes[0])?;
        let wr: Vec<&[f32]> = w.iter().map(|(_, v)| &v[..]).collect();
        let br: Vec<&[f32]> = b.iter().map(|(_, v)| &v[..]).collect();
        let inner = guarded(|| {
            Mlp::new(&sizes, count, &wr, &br, mean.as_deref(), scale.as_deref()).map_err(to_py)
        })?;
        Ok(Self { inner })
    }

    fn __repr__(&self) -> String {
        format!(
            "MlpPolicy(sizes={:?}, count={})",
            self.inner.sizes(),
            self.inner.count()
        )
    }

    /// Layer widths: the observation size, the hidden layers, then 2.
    #[getter]
    fn sizes(&self) -> Vec<usize> {
        self.inner.sizes().to_vec()
    }

    /// Networks in the bank.
    #[getter]
    fn count(&self) -> usize {
        self.inner.count()
    }

    /// Weights and biases of one network.
    #[getter]
    fn params_per_network(&self) -> usize {
        self.inner.params_per_network()
    }

    /// The normalized actions (N, 2) float64 of observations (N, obs_dim), N a multiple
    /// of the bank's count (instance i runs network i // (N // count)).
    ///
    /// Raises:
    ///     ShapeError, OutOfRangeError (N not a multiple of count), NonFiniteError.
    fn act<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let dim = self.inner.input_dim();
        let expected = format!("observations of shape (N, {dim})");
        let array = convert::real_array(obs, "obs", &expected)?;
        if array.shape.len() != 2 || array.shape[1] != dim {
            return Err(shape_error("obs", &expected, &array.description));
        }
        let n = array.shape[0];
        let values: Vec<f32> = array.values.iter().map(|&v| v as f32).collect();
        let mut out = vec![0.0f64; n * AXES];
        guarded(|| self.inner.act(&values, &mut out).map_err(to_py))?;
        Ok(PyArray1::from_vec(py, out).reshape([n, AXES])?.into_any())
    }
}

/// The rollout's controller when `policy` is an MlpPolicy (per-instance `params` do not
/// apply to it: a bank gives each block of instances its own network); None otherwise.
pub fn controller(
    policy: &Bound<'_, PyAny>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<Option<Controller>> {
    let Ok(mlp) = policy.cast::<MlpPolicy>() else {
        return Ok(None);
    };
    if params.is_some_and(|p| !p.is_empty()) {
        return Err(OUT_OF_RANGE_ERROR.err(
            "params: per-instance parameters apply to the reference policies; give an \
             MlpPolicy a bank of networks (weights of shape (count, in, out)) instead",
        ));
    }
    Ok(Some(Controller::Mlp(borrow(mlp, "rollout")?.inner.clone())))
}
