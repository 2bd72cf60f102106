//! The fresh numpy arrays of `EnvBatch.step_copy`: allocated here with the GIL held, filled
//! by the core's workers during the step (`gimbal_core::task::step_copy`), returned by name.

use gimbal_core::physics::params::ParamScale;
use gimbal_core::task::step_copy::StepCopy;
use gimbal_core::AXES;
use numpy::{Element, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// One step's outputs as new arrays, each of the shape of the `EnvBatch` attribute of the
/// same name.
pub struct FreshOutputs<'py> {
    obs: Bound<'py, PyArray2<f32>>,
    reward: Bound<'py, PyArray1<f64>>,
    cost: Bound<'py, PyArray1<f64>>,
    terminated: Bound<'py, PyArray1<bool>>,
    truncated: Bound<'py, PyArray1<bool>>,
    numerical_fault: Bound<'py, PyArray1<bool>>,
    normalized_error: Bound<'py, PyArray2<f64>>,
    breach: Bound<'py, PyArray2<bool>>,
    param_scale: [Bound<'py, PyArray2<f64>>; 3],
}

/// A new (num_envs,) or (num_envs, width) array. Floats are left uninitialized, like
/// `np.empty`: the step writes every element before the array can reach Python. Flags
/// start zeroed, since a Rust `bool` must never hold another byte.
fn float_rows<T: Element>(py: Python<'_>, n: usize, width: usize) -> Bound<'_, PyArray2<T>> {
    // SAFETY: see above; the array is dropped unread if the step fails.
    unsafe { PyArray2::new(py, [n, width], false) }
}

impl<'py> FreshOutputs<'py> {
    /// Arrays for `num_envs` instances with observations of length `obs_dim`.
    pub fn new(py: Python<'py>, num_envs: usize, obs_dim: usize) -> Self {
        let n = num_envs;
        // SAFETY: as `float_rows`.
        let per_env = || unsafe { PyArray1::<f64>::new(py, n, false) };
        Self {
            obs: float_rows(py, n, obs_dim),
            reward: per_env(),
            cost: per_env(),
            terminated: PyArray1::zeros(py, n, false),
            truncated: PyArray1::zeros(py, n, false),
            numerical_fault: PyArray1::zeros(py, n, false),
            normalized_error: float_rows(py, n, AXES),
            breach: PyArray2::zeros(py, [n, AXES], false),
            param_scale: std::array::from_fn(|_| float_rows(py, n, AXES)),
        }
    }

    /// The arrays' memory, for the step to write into.
    pub fn copy(&self) -> StepCopy<'_> {
        // SAFETY: the arrays were created by `new` and are not yet visible to Python or
        // to any other reference, so these are the only views of their memory.
        unsafe {
            StepCopy {
                obs: self.obs.as_slice_mut().expect("a new array is contiguous"),
                reward: self.reward.as_slice_mut().expect("contiguous"),
                cost: self.cost.as_slice_mut().expect("contiguous"),
                terminated: self.terminated.as_slice_mut().expect("contiguous"),
                truncated: self.truncated.as_slice_mut().expect("contiguous"),
                numerical_fault: self.numerical_fault.as_slice_mut().expect("contiguous"),
                normalized_error: self.normalized_error.as_slice_mut().expect("contiguous"),
                breach: self.breach.as_slice_mut().expect("contiguous"),
                param_scale: self
                    .param_scale
                    .each_ref()
                    .map(|s| s.as_slice_mut().expect("contiguous")),
            }
        }
    }

    /// The arrays by the names of the `EnvBatch` attributes they copy.
    pub fn into_dict(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        dict.set_item("obs", self.obs)?;
        dict.set_item("reward", self.reward)?;
        dict.set_item("cost", self.cost)?;
        dict.set_item("terminated", self.terminated)?;
        dict.set_item("truncated", self.truncated)?;
        dict.set_item("numerical_fault", self.numerical_fault)?;
        dict.set_item("normalized_error", self.normalized_error)?;
        dict.set_item("breach", self.breach)?;
        for (which, array) in ParamScale::ALL.into_iter().zip(self.param_scale) {
            dict.set_item(which.name(), array)?;
        }
        Ok(dict)
    }
}
