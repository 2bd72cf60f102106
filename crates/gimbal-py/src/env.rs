//! `gimbal_gym._core.EnvBatch`: the core task batch (`gimbal_core::task::env::EnvBatch`) behind a
//! Python class, and `SimulatorView`, a read-only `Simulator`-like view of its plant.
//!
//! The Gymnasium environments and the SB3 VecEnv (`python/gimbal_gym/envs/`, `sb3.py`)
//! are thin Python layers over this class: each of their steps is one `EnvBatch.step` call,
//! which reads the actions in place (or from a preallocated copy when their memory is not
//! C-ordered), releases the GIL and writes every output into buffers that numpy sees
//! through the live read-only views below.

use gimbal_core::physics::params::ParamScale;
use gimbal_core::task::env::{AutoresetMode, EnvBatch as CoreEnvBatch};
use gimbal_core::task::scenario::Scenario;
use gimbal_core::task::step_copy::StepCopy;
use gimbal_core::{Batch, Parallelism, AXES};
use numpy::ndarray::{Ix1, Ix2};
use numpy::{
    Element, PyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyList, PyString};

use crate::args;
use crate::convert::{self, describe, readonly_view, shape_error, shape_str};
use crate::errors::{
    borrow, borrow_mut, detached, guarded, to_py, DTYPE_ERROR, OUT_OF_RANGE_ERROR, PANIC_ERROR,
};
use crate::fresh::FreshOutputs;
use crate::readout::{plant_readout, ReadsBatch};

mod overrides;

/// Upper bound on the bytes one instance needs (simulator, observation and output
/// buffers), used to refuse a `num_envs` that cannot be allocated instead of aborting.
const BYTES_PER_ENV: usize = 1024;

/// A 1-D float32 array.
type Float32s = PyArray1<f32>;

/// A batch of `num_envs` gimbal task environments (scenario, per-episode randomization,
/// observations, rewards, envelope cost, time limit and autoreset), stepped together in
/// Rust. This is the engine under `gimbal_gym.envs` and `gimbal_gym.sb3`; use those.
///
/// Args:
///     scenario: the scenario as TOML text (the contents of an `envs/*.toml` file).
///     overrides: None or a dict from scenario key (or `pitch.<symbol>` / `yaw.<symbol>`)
///         to a bool, int, float, str, list or dict; applied before validation.
///     num_envs: number of instances, >= 1.
///     num_threads: worker threads, >= 1, or None (the default) for all cores.
///     autoreset: "next_step" (the step after an episode's end restarts it, ignoring its
///         action), "same_step" (the ending step restarts it at once; the final
///         observation and multipliers are kept in `final_obs` and `final_inv_inertia`,
///         ...) or "disabled" (an ended instance stays ended until a reset restarts it; a
///         step while one is ended raises ResetNeededError and advances nothing).
///     seed: instance i starts with seed `seed + i`.
///
/// The batch owns the episode lifecycle: `step` raises ResetNeededError until every
/// instance was reset. Every output (`obs`, `reward`, `cost`, ...) is a
/// live, read-only, zero-copy numpy view of the batch's buffers that changes in place on
/// every `step` and `reset`; `.copy()` it to keep a snapshot. A view keeps the batch alive.
///
/// Raises:
///     ScenarioError, UnknownNameError: a scenario or override that cannot be used (the
///         message lists the valid keys). DTypeError: an override of an unsupported type.
///     OutOfRangeError: num_envs < 1 or num_threads < 1. ValueError: unknown autoreset.
#[pyclass(module = "gimbal_gym._core")]
pub struct EnvBatch {
    env: CoreEnvBatch,
    /// Row-major float64 copy of the actions of the current step, for arrays whose memory
    /// cannot be read in place.
    actions: Vec<f64>,
}

/// A TOML value as the matching Python object.
fn py_value<'py>(py: Python<'py>, value: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => PyFloat::new(py, *f).into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(py_value(py, item)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(table) => {
            let dict = PyDict::new(py);
            for (k, v) in table {
                dict.set_item(k, py_value(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

fn mode_name(mode: AutoresetMode) -> &'static str {
    match mode {
        AutoresetMode::NextStep => "next_step",
        AutoresetMode::SameStep => "same_step",
        AutoresetMode::Disabled => "disabled",
    }
}

fn autoreset_mode(name: &str) -> PyResult<AutoresetMode> {
    match name {
        "next_step" => Ok(AutoresetMode::NextStep),
        "same_step" => Ok(AutoresetMode::SameStep),
        "disabled" => Ok(AutoresetMode::Disabled),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!(
            "autoreset: expected \"next_step\", \"same_step\" or \"disabled\", got {name:?}"
        ))),
    }
}

/// A live read-only view of a buffer of `slf`'s batch.
fn view<'py, T: Element, D: numpy::ndarray::Dimension>(
    slf: &Bound<'py, EnvBatch>,
    shape: impl FnOnce(usize, usize) -> D,
    data: impl FnOnce(&CoreEnvBatch) -> &[T],
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    let batch = borrow(slf, "EnvBatch")?;
    let shape = shape(batch.env.num_envs(), batch.env.obs_dim());
    // SAFETY: the core batch allocates every buffer at construction and never reallocates
    // it; the view holds a reference to `slf`, which owns the batch.
    unsafe { readonly_view(slf.as_any(), data(&batch.env), shape) }
}

fn per_env(n: usize, _: usize) -> Ix1 {
    Ix1(n)
}
fn per_axis(n: usize, _: usize) -> Ix2 {
    Ix2(n, AXES)
}
fn per_obs(n: usize, dim: usize) -> Ix2 {
    Ix2(n, dim)
}

impl EnvBatch {
    /// Steps with `actions` ((num_envs, 2), float64 or float32): a C-contiguous, aligned
    /// array is read in place by the core (each worker widens its own chunk's values);
    /// any other layout is copied into `self.actions` first. The GIL is released for the
    /// step, so a Python thread that writes the array meanwhile races with it, as with
    /// numpy's own GIL-free loops.
    fn step_with<T: Element + Copy + Into<f64> + Sync>(
        &mut self,
        actions: &Bound<'_, PyArrayDyn<T>>,
        copy: Option<StepCopy<'_>>,
    ) -> PyResult<()> {
        if actions.shape() != [self.env.num_envs(), AXES] {
            return Err(shape_error(
                "actions",
                &self.expected_actions(),
                &format!("an array of shape {}", shape_str(actions.shape())),
            ));
        }
        let a = actions
            .try_readonly()
            .map_err(|e| PANIC_ERROR.err(format!("actions: the array cannot be read ({e})")))?;
        let Self { env, actions, .. } = self;
        let py = a.py();
        // `as_slice` also accepts Fortran order, which would swap instances and axes.
        match a.as_slice() {
            Ok(s) if a.is_c_contiguous() => detached(py, || env.step_into(s, copy)),
            _ => {
                for (d, s) in actions.iter_mut().zip(a.as_array().iter()) {
                    *d = (*s).into();
                }
                detached(py, || env.step_into(actions, copy))
            }
        }
    }

    /// A step with `actions` of either float type (see `step_with`).
    fn step_any(&mut self, actions: &Bound<'_, PyAny>, copy: Option<StepCopy<'_>>) -> PyResult<()> {
        self.env.ensure_ready().map_err(to_py)?;
        if let Ok(a) = actions.cast::<PyArrayDyn<f64>>() {
            return self.step_with(a, copy);
        }
        if let Ok(a) = actions.cast::<PyArrayDyn<f32>>() {
            return self.step_with(a, copy);
        }
        Err(DTYPE_ERROR.err(format!(
            "actions: expected {}, got {}",
            self.expected_actions(),
            describe(actions)
        )))
    }

    /// What `step` accepts (built only for an error message: a step allocates nothing).
    fn expected_actions(&self) -> String {
        let shape = [self.env.num_envs(), AXES];
        format!("float64 or float32 array of shape {}", shape_str(&shape))
    }
}

#[pymethods]
impl EnvBatch {
    #[new]
    #[pyo3(signature = (scenario, overrides = None, num_envs = 1, num_threads = None,
                        autoreset = "next_step", seed = 0))]
    fn new(
        py: Python<'_>,
        #[pyo3(from_py_with = args::string::scenario)] scenario: String,
        overrides: Option<&Bound<'_, PyAny>>,
        #[pyo3(from_py_with = args::int::num_envs)] num_envs: i64,
        #[pyo3(from_py_with = args::optional_int::num_threads)] num_threads: Option<i64>,
        autoreset: &str,
        #[pyo3(from_py_with = args::seed::seed)] seed: u64,
    ) -> PyResult<Self> {
        let n = convert::count(num_envs, "num_envs")?;
        convert::ensure_allocatable(n, BYTES_PER_ENV)?;
        let threads = convert::num_threads(num_threads)?;
        let mode = autoreset_mode(autoreset)?;
        let pairs = convert::override_pairs(overrides)?;
        let env = detached(py, || {
            let scenario = Scenario::parse(&scenario, &pairs)?;
            CoreEnvBatch::new(scenario, n, Parallelism::new(threads)?, mode, seed)
        })?;
        Ok(Self {
            env,
            actions: vec![0.0; AXES * n],
        })
    }

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        let this = borrow(slf, "EnvBatch.__repr__")?;
        Ok(format!(
            "EnvBatch(num_envs={}, obs_dim={}, episode_steps={}, autoreset={:?}, num_threads={})",
            this.env.num_envs(),
            this.env.obs_dim(),
            this.env.episode_steps(),
            mode_name(this.env.autoreset_mode()),
            this.env.sim().num_threads()
        ))
    }

    /// Starts new episodes of every instance, or only where `mask` is True.
    ///
    /// Args:
    ///     seeds: None (each instance draws its next episode from its current seed) or an
    ///         integer array-like of shape (num_envs,), each in [0, 2**64): the instances
    ///         that reset are reseeded and their episode counters restart at 0.
    ///     mask: None (all instances) or a bool array-like of shape (num_envs,).
    ///
    /// Raises:
    ///     DTypeError, ShapeError, OutOfRangeError (a negative seed).
    #[pyo3(signature = (seeds = None, mask = None))]
    fn reset(
        slf: &Bound<'_, Self>,
        seeds: Option<&Bound<'_, PyAny>>,
        mask: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "EnvBatch.reset")?;
        let n = this.env.num_envs();
        let seeds = convert::seeds(seeds, n)?;
        let mask = convert::mask(mask, n)?;
        let env = &mut this.env;
        detached(slf.py(), || env.reset(seeds.as_deref(), mask.as_deref()))
    }

    /// Raises ResetNeededError unless every instance can step: each was reset, and (with
    /// autoreset "disabled") none has an ended episode that no reset restarted. `step`
    /// checks this first; an environment that checks its own arguments before stepping
    /// calls it to keep that order.
    fn ensure_ready(slf: &Bound<'_, Self>) -> PyResult<()> {
        let this = borrow(slf, "EnvBatch.ensure_ready")?;
        this.env.ensure_ready().map_err(to_py)
    }

    /// Whether every instance was reset at least once.
    #[getter]
    fn started(slf: &Bound<'_, Self>) -> PyResult<bool> {
        Ok(borrow(slf, "EnvBatch.started")?.env.started())
    }

    /// One control period for every instance, with the GIL released.
    ///
    /// Args:
    ///     actions: float64 or float32 numpy array of shape (num_envs, 2), any strides:
    ///         normalized voltages, clipped to [-1, 1] and scaled by the scenario's u_max.
    ///         A C-contiguous array is read in place, any other is copied into a
    ///         preallocated float64 buffer (no allocation either way); float32 values give
    ///         the same results as the same values in float64.
    ///
    /// Raises:
    ///     ResetNeededError: an instance has never been reset, or (autoreset "disabled") an
    ///         instance's episode ended and no reset restarted it (nothing advances).
    ///     DTypeError, ShapeError. NonFiniteError: a NaN or infinite action (nothing
    ///     advances).
    fn step(slf: &Bound<'_, Self>, actions: &Bound<'_, PyAny>) -> PyResult<()> {
        borrow_mut(slf, "EnvBatch.step")?.step_any(actions, None)
    }

    /// `step`, returning new arrays that hold a copy of this step's outputs: a dict from
    /// `"obs"`, `"reward"`, `"cost"`, `"terminated"`, `"truncated"`,
    /// `"numerical_fault"`, `"normalized_error"`, `"breach"`, `"inv_inertia"`,
    /// `"back_emf"` and `"resistance"` to an array like the attribute of that name. The
    /// workers write the copies as they finish their instances, so this is faster than
    /// `step` followed by copying the attributes.
    ///
    /// Raises: as `step`.
    fn step_copy<'py>(
        slf: &Bound<'py, Self>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let mut this = borrow_mut(slf, "EnvBatch.step_copy")?;
        let fresh = FreshOutputs::new(py, this.env.num_envs(), this.env.obs_dim());
        this.step_any(actions, Some(fresh.copy()))?;
        fresh.into_dict(py)
    }

    /// Number of instances.
    #[getter]
    fn num_envs(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let this = borrow(slf, "EnvBatch.num_envs")?;
        Ok(this.env.num_envs())
    }

    /// Length of one observation (15 plus the optional fields, see `field_names`).
    #[getter]
    fn obs_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let this = borrow(slf, "EnvBatch.obs_dim")?;
        Ok(this.env.obs_dim())
    }

    /// Control periods per episode (episode_seconds / dt, rounded).
    #[getter]
    fn episode_steps(slf: &Bound<'_, Self>) -> PyResult<u64> {
        let this = borrow(slf, "EnvBatch.episode_steps")?;
        Ok(this.env.episode_steps())
    }

    /// Control period, s.
    #[getter]
    fn dt(slf: &Bound<'_, Self>) -> PyResult<f64> {
        let this = borrow(slf, "EnvBatch.dt")?;
        Ok(this.env.sim().dt())
    }

    /// Worker threads used by step.
    #[getter]
    fn num_threads(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let this = borrow(slf, "EnvBatch.num_threads")?;
        Ok(this.env.sim().num_threads())
    }

    /// "next_step", "same_step" or "disabled".
    #[getter]
    fn autoreset(slf: &Bound<'_, Self>) -> PyResult<&'static str> {
        Ok(mode_name(
            borrow(slf, "EnvBatch.autoreset")?.env.autoreset_mode(),
        ))
    }

    /// Names of the observation fields in index order ("pitch.rate_error", ..., "time").
    #[getter]
    fn field_names(slf: &Bound<'_, Self>) -> PyResult<Vec<String>> {
        let this = borrow(slf, "EnvBatch.field_names")?;
        let s = this.env.scenario();
        Ok(s.field_names())
    }

    /// The `(low, high)` bounds of one observation, each (obs_dim,) float32: previous
    /// actions in [-1, 1], time in [0, episode_seconds + dt], the envelope half-width in
    /// [0, 1.001 times its value at t = 0], the reference within +-reference_amplitude,
    /// each also in the history's copies of them; the other fields span the finite
    /// float32 range.
    fn observation_bounds<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, Float32s>, Bound<'py, Float32s>)> {
        let (low, high) = borrow(slf, "EnvBatch.observation_bounds")?
            .env
            .observation_bounds();
        let py = slf.py();
        Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
    }

    /// The scenario in effect, as a dict of every key (TOML types: str, float, bool,
    /// {"min", "max"} tables for ranges, tables for `pitch`/`yaw`), with `h_inf1`
    /// resolved to the value in use.
    #[getter]
    fn scenario<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let this = borrow(slf, "EnvBatch.scenario")?;
        let scenario = this.env.scenario();
        let value = toml::Value::try_from(scenario)
            .map_err(|e| PANIC_ERROR.err(format!("scenario cannot be serialized: {e}")))?;
        let dict = py_value(py, &value)?.cast_into::<PyDict>()?;
        dict.set_item("h_inf1", guarded(|| Ok(scenario.envelope().h_inf))?)?;
        Ok(dict)
    }

    /// Observations, (num_envs, obs_dim) float32: live read-only view.
    #[getter]
    fn obs<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        view(slf, per_obs, CoreEnvBatch::obs)
    }

    /// Final observations of the episodes that ended in the last step (same_step mode;
    /// rows where `ended` is True), (num_envs, obs_dim) float32: live read-only view.
    #[getter]
    fn final_obs<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        view(slf, per_obs, CoreEnvBatch::final_obs)
    }

    /// s_J of the episodes that ended in the last step (same_step mode, where `inv_inertia`
    /// already holds the next episode's; rows where `ended` is True), (num_envs, 2)
    /// float64: live read-only view.
    #[getter]
    fn final_inv_inertia<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| {
            e.final_param_scale(ParamScale::InvInertia)
        })
    }

    /// s_E of the episodes that ended in the last step, as `final_inv_inertia`.
    #[getter]
    fn final_back_emf<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| e.final_param_scale(ParamScale::BackEmf))
    }

    /// s_R of the episodes that ended in the last step, as `final_inv_inertia`.
    #[getter]
    fn final_resistance<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| {
            e.final_param_scale(ParamScale::Resistance)
        })
    }

    /// Whether each instance stepped in the last step, (num_envs,) bool: False where
    /// next_step autoreset only restarted it (ignoring its action): live read-only view.
    #[getter]
    fn stepped<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::stepped)
    }

    /// How many instances the last step only restarted: the False entries of `stepped`.
    #[getter]
    fn num_restarted(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(borrow(slf, "EnvBatch.num_restarted")?.env.num_restarted())
    }

    /// Rewards of the last step, (num_envs,) float64: live read-only view.
    #[getter]
    fn reward<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        view(slf, per_env, CoreEnvBatch::reward)
    }

    /// Voltages applied in the last step, (num_envs, 2) float64, V: live read-only view.
    /// With the default options, the clipped actions times u_max.
    #[getter]
    fn voltage<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, CoreEnvBatch::voltage)
    }

    /// Envelope breaches (axes outside, 0, 1 or 2) of the last step, (num_envs,) float64.
    #[getter]
    fn cost<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        view(slf, per_env, CoreEnvBatch::cost)
    }

    /// Episode ended by a breach (terminate_on_breach), (num_envs,) bool.
    #[getter]
    fn terminated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::terminated)
    }

    /// Episode ended by the time limit or a numerical fault, (num_envs,) bool.
    #[getter]
    fn truncated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::truncated)
    }

    /// Episode ended in the last step (terminated or truncated), (num_envs,) bool.
    #[getter]
    fn ended<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::ended)
    }

    /// How many instances' episodes ended in the last step: the True entries of `ended`.
    #[getter]
    fn num_ended(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(borrow(slf, "EnvBatch.num_ended")?.env.num_ended())
    }

    /// The state left physical bounds or became non-finite in the last step, (num_envs,).
    #[getter]
    fn numerical_fault<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::numerical_fault)
    }

    /// Whether each instance's current episode started with a faulted first observation
    /// (its first step ends it), set at every episode start, (num_envs,).
    #[getter]
    fn start_fault<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        view(slf, per_env, CoreEnvBatch::start_fault)
    }

    /// True e1 / (delta1 h1(t)) per (env, axis), (num_envs, 2) float64.
    #[getter]
    fn normalized_error<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, CoreEnvBatch::normalized_error)
    }

    /// Whether each (env, axis) is outside its envelope, (num_envs, 2) bool.
    #[getter]
    fn breach<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        view(slf, per_axis, CoreEnvBatch::breach)
    }

    /// Index of each instance's current episode since its last seeding, (num_envs,) uint64.
    #[getter]
    fn episode<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<u64>>> {
        view(slf, per_env, CoreEnvBatch::episode)
    }

    /// Current seed of each instance, (num_envs,) uint64.
    #[getter]
    fn seeds<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<u64>>> {
        view(slf, per_env, CoreEnvBatch::seeds)
    }

    /// The reference frequency (Hz) and phase (rad) of each instance's current episode,
    /// (num_envs, 2) float64 (the scenario's where they are fixed).
    #[getter]
    fn reference_draws<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, CoreEnvBatch::reference_draws)
    }

    /// s_J of the current episode per (env, axis), (num_envs, 2) float64.
    #[getter]
    fn inv_inertia<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| e.param_scale(ParamScale::InvInertia))
    }

    /// s_E of the current episode per (env, axis), (num_envs, 2) float64.
    #[getter]
    fn back_emf<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| e.param_scale(ParamScale::BackEmf))
    }

    /// s_R of the current episode per (env, axis), (num_envs, 2) float64.
    #[getter]
    fn resistance<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        view(slf, per_axis, |e| e.param_scale(ParamScale::Resistance))
    }

    /// A read-only `Simulator`-like view of the plant under the task (rate, torque, time,
    /// ...), sharing this batch's memory.
    #[getter]
    fn sim(slf: &Bound<'_, Self>) -> SimulatorView {
        SimulatorView {
            env: slf.clone().unbind(),
        }
    }
}

/// Read-only view of the simulator inside an `EnvBatch`: the attributes of
/// `gimbal_gym.Simulator` that read state, without the ones that change it (the task owns
/// the plant: change it through the scenario). `rate`, `torque`, `relative_rate`,
/// `friction_mode` and `time` are live read-only zero-copy views, as on `Simulator`.
#[pyclass(module = "gimbal_gym._core", frozen)]
pub struct SimulatorView {
    env: Py<EnvBatch>,
}

impl ReadsBatch for SimulatorView {
    fn read<'py, R>(
        slf: &Bound<'py, Self>,
        what: &str,
        f: impl FnOnce(&Bound<'py, PyAny>, &Batch) -> PyResult<R>,
    ) -> PyResult<R> {
        let env = slf.get().env.bind(slf.py());
        f(env.as_any(), borrow(env, what)?.env.sim())
    }
}

plant_readout!(SimulatorView);
