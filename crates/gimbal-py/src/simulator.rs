//! `gimbal_gym.Simulator`: the core `Batch` behind a Python class.

use gimbal_core::physics::coupled::store::BODY_AXES;
use gimbal_core::physics::coupled::GimbalInertia;
use gimbal_core::physics::disturbance::Sinusoid;
use gimbal_core::physics::faults::contain_faults;
use gimbal_core::{Batch, GimbalError, Parallelism, ParamScale, AXES};
use numpy::ndarray::Ix1;
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::args;
use crate::convert::{self, readonly_view, shape_error};
use crate::describe::describe;
use crate::errors::{
    borrow, borrow_mut, detached, guarded, to_py, DTYPE_ERROR, NON_FINITE_ERROR, PANIC_ERROR,
};
use crate::readout::{self, plant_readout, ReadsBatch};

/// Bytes of storage per instance (state, scales, coefficients, clock, scratch), an upper
/// bound used to refuse a `num_envs` that cannot be allocated instead of aborting.
const BYTES_PER_ENV: usize = 512;

/// A batch of `num_envs` independent two-axis gimbals (pitch = axis 0, yaw = axis 1),
/// stepped together in Rust.
///
/// Starts with the nominal plant of Table 1 on both axes, zero state, zero clock, no
/// disturbance and no voltage limit. Results are bitwise identical for every thread
/// count.
///
/// Args:
///     num_envs: number of instances, >= 1.
///     dt: control period in seconds, finite and > 0 (default 1e-3, the paper's T); each
///         step holds its voltage constant over it.
///     num_threads: worker threads, >= 1 (1 runs on the calling thread), or None (the
///         default) for all cores.
///
/// Raises:
///     OutOfRangeError: num_envs < 1 (or too large to allocate), dt not finite and > 0,
///         num_threads < 1.
///     ThreadPoolError: the thread pool could not be created.
///
/// Setting `u_max` to a value that is not finite and > 0 raises OutOfRangeError.
///
/// `rate`, `torque`, `relative_rate`, `friction_mode` and `time` are live, read-only,
/// zero-copy numpy views of the simulator's buffers: they change in place on every
/// `step`/`reset`; `.copy()` them to keep a snapshot. A view keeps the simulator alive.
/// While `step` runs with the GIL released, a call from another thread raises
/// ConcurrentUseError and changes nothing; the views must not be read then either.
///
/// Every method checks all of its input before changing anything: an exception leaves
/// the state exactly as it was (except `PanicError`, which signals a bug).
#[pyclass(module = "gimbal_gym")]
pub struct Simulator {
    batch: Batch,
    /// Row-major copy of a voltage array that is not C-contiguous or that aliases the
    /// simulator's own buffers.
    scratch: Vec<f64>,
    /// Instances whose state left its bounds in the last step (and were reset).
    faults: Vec<bool>,
}

fn overlaps(a: &[f64], b: &[f64]) -> bool {
    let (a, b) = (a.as_ptr_range(), b.as_ptr_range());
    a.start < b.end && b.start < a.end
}

impl Simulator {
    fn axis_shape(&self) -> [usize; 2] {
        [self.batch.num_envs(), AXES]
    }

    /// The values of an `(num_envs, 2)` real array argument.
    fn axis_values(&self, obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
        let shape = self.axis_shape();
        let expected = format!("array of shape {}", convert::shape_str(&shape));
        let array = convert::real_array(obj, name, &expected)?;
        if array.shape != shape {
            return Err(shape_error(name, &expected, &array.description));
        }
        Ok(array.values)
    }

    /// True if `v` shares memory with a buffer that a step writes or reads as state.
    fn aliases_state(&self, v: &[f64]) -> bool {
        let b = &self.batch;
        [b.rate(), b.torque(), b.relative_rate(), b.time()]
            .iter()
            .any(|s| overlaps(v, s))
    }
}

impl ReadsBatch for Simulator {
    fn read<'py, R>(
        slf: &Bound<'py, Self>,
        what: &str,
        f: impl FnOnce(&Bound<'py, PyAny>, &Batch) -> PyResult<R>,
    ) -> PyResult<R> {
        f(slf.as_any(), &borrow(slf, what)?.batch)
    }
}

plant_readout!(Simulator);

#[pymethods]
impl Simulator {
    #[new]
    #[pyo3(signature = (num_envs, dt = 1e-3, num_threads = None))]
    fn new(
        py: Python<'_>,
        #[pyo3(from_py_with = args::int::num_envs)] num_envs: i64,
        #[pyo3(from_py_with = args::real::dt)] dt: f64,
        #[pyo3(from_py_with = args::optional_int::num_threads)] num_threads: Option<i64>,
    ) -> PyResult<Self> {
        let n = convert::count(num_envs, "num_envs")?;
        convert::ensure_allocatable(n, BYTES_PER_ENV)?;
        let threads = convert::num_threads(num_threads)?;
        let batch = detached(py, || Batch::new(n, dt, Parallelism::new(threads)?))?;
        Ok(Self {
            batch,
            scratch: vec![0.0; AXES * n],
            faults: vec![false; n],
        })
    }

    #[setter]
    fn set_u_max(slf: &Bound<'_, Self>, u_max: &Bound<'_, PyAny>) -> PyResult<()> {
        let u_max = args::optional_real::u_max(u_max)?;
        let mut sim = borrow_mut(slf, "Simulator.u_max")?;
        guarded(|| sim.batch.set_voltage_limit(u_max).map_err(to_py))
    }

    /// Where the last step took an instance's state out of its physical bounds (|x1| or
    /// |x2| >= 1e6, or NaN/inf: only extreme parameters do that): a live read-only bool
    /// view of shape (num_envs,). Such an instance is reset by that step (zero state and
    /// clock, as reset(mask)) so that no NaN ever reaches the views; the others are
    /// untouched.
    #[getter]
    fn numerical_fault<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let sim = borrow(slf, "Simulator.numerical_fault")?;
        let shape = Ix1(sim.batch.num_envs());
        // SAFETY: the simulator owns `faults` and never reallocates it.
        unsafe { readonly_view(slf.as_any(), &sim.faults, shape) }
    }

    /// Advances every instance by one control period dt.
    ///
    /// An instance whose state leaves its physical bounds in this step (extreme
    /// parameters) is reset and flagged in `numerical_fault`.
    ///
    /// Args:
    ///     voltage: float64 numpy array of shape (num_envs, 2), volts, held constant over
    ///         the period (clamped to ±u_max if set). Any strides; C-contiguous input is
    ///         read in place, anything else is copied into a preallocated buffer.
    ///
    /// Raises:
    ///     DTypeError: not a float64 ndarray. ShapeError: wrong shape.
    ///     NonFiniteError: a NaN or infinite voltage.
    fn step(slf: &Bound<'_, Self>, voltage: &Bound<'_, PyAny>) -> PyResult<()> {
        let py = slf.py();
        let mut this = borrow_mut(slf, "Simulator.step")?;
        let array = convert::f64_array(voltage, "voltage", &this.axis_shape())?;
        let values = array
            .try_readonly()
            .map_err(|e| PANIC_ERROR.err(format!("voltage: cannot be read ({e})")))?;
        let in_place = values
            .as_slice()
            .ok()
            .filter(|v| values.is_c_contiguous() && !this.aliases_state(v));
        let Self {
            batch,
            scratch,
            faults,
        } = &mut *this;
        let voltage: &[f64] = match in_place {
            Some(v) => v,
            None => {
                scratch
                    .iter_mut()
                    .zip(values.as_array().iter())
                    .for_each(|(d, s)| *d = *s);
                scratch
            }
        };
        detached(py, || {
            batch.step(voltage)?;
            contain_faults(batch, faults)
        })?;
        Ok(())
    }

    /// Zeroes state and episode clock of every instance, or only where `mask` is True.
    ///
    /// Args:
    ///     mask: None (all instances) or a bool array-like of shape (num_envs,).
    ///
    /// Raises:
    ///     DTypeError: mask is not bool. ShapeError: mask has the wrong shape.
    #[pyo3(signature = (mask = None))]
    fn reset(slf: &Bound<'_, Self>, mask: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.reset")?;
        let mask = convert::mask(mask, this.batch.num_envs())?;
        let batch = &mut this.batch;
        detached(slf.py(), || batch.reset(mask.as_deref()))
    }

    /// Sets one of the three perturbed coefficients' multipliers (nominal 1).
    ///
    /// Args:
    ///     name: "inv_inertia" (s_J, multiplies 1/J_L), "back_emf" (s_E, multiplies
    ///         C_m C_e / L_a) or "resistance" (s_R, multiplies R_a / L_a).
    ///     values: array-like of shape (num_envs, 2), each finite and > 0.
    ///
    /// Raises:
    ///     UnknownNameError, DTypeError, ShapeError, NonFiniteError, OutOfRangeError.
    fn set_param_scale(
        slf: &Bound<'_, Self>,
        #[pyo3(from_py_with = args::string::name)] name: String,
        values: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_param_scale")?;
        let which = ParamScale::from_name(&name).map_err(to_py)?;
        let values = this.axis_values(values, &name)?;
        let batch = &mut this.batch;
        detached(slf.py(), || batch.set_param_scale(which, &values))
    }

    /// Draws s_J, s_E and s_R independently per coefficient, axis and instance from
    /// U[1 - perturbation, 1 + perturbation] (the paper's "50% perturbation" is 0.5).
    ///
    /// The draw of each instance is keyed by (seed, instance index, episode[instance]),
    /// so it does not depend on thread count or on which instances reset together.
    ///
    /// Args:
    ///     perturbation: in [0, 1); 0 restores the nominal multipliers.
    ///     seed: integer in [0, 2**64).
    ///     episode: None (all zeros) or an integer array-like of shape (num_envs,), >= 0.
    ///     mask: None (all instances) or a bool array-like of shape (num_envs,).
    ///
    /// Raises:
    ///     OutOfRangeError, DTypeError, ShapeError.
    #[pyo3(signature = (perturbation, seed, episode = None, mask = None))]
    fn perturb(
        slf: &Bound<'_, Self>,
        #[pyo3(from_py_with = args::real::perturbation)] perturbation: f64,
        #[pyo3(from_py_with = args::seed::seed)] seed: u64,
        episode: Option<&Bound<'_, PyAny>>,
        mask: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.perturb")?;
        let n = this.batch.num_envs();
        let episodes = convert::episodes(episode, n)?;
        let mask = convert::mask(mask, n)?;
        let batch = &mut this.batch;
        detached(slf.py(), || {
            batch.perturb(perturbation, seed, &episodes, mask.as_deref())
        })
    }

    /// Sets the carrier angular-rate disturbance w(t) = sum_k A_k sin(omega_k t + phi_k),
    /// with t each instance's episode clock. The inertial rate is continuous across the
    /// change (the relative rate follows).
    ///
    /// Args:
    ///     amplitude: A, rad/s. omega: angular frequency, rad/s. phase: phi, rad.
    ///         All three array-like of the same shape: (num_envs, 2) for one sinusoid per
    ///         axis, or (num_envs, 2, K) for K summed components (K = 0: none).
    ///
    /// Raises:
    ///     DTypeError, ShapeError, NonFiniteError.
    fn set_disturbance(
        slf: &Bound<'_, Self>,
        amplitude: &Bound<'_, PyAny>,
        omega: &Bound<'_, PyAny>,
        phase: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_disturbance")?;
        let d = convert::disturbance(amplitude, omega, phase, this.batch.num_envs())?;
        let batch = &mut this.batch;
        detached(slf.py(), || {
            batch.set_disturbance(&d.amplitude, &d.omega, &d.phase, d.components)
        })
    }

    /// Switches every instance to the coupled two-axis gimbal (docs/coupled.md) or back
    /// to two independent axes, and resets them all (zero state and clock).
    ///
    /// In coupled mode `rate` holds the line-of-sight rates [ω_Ey, ω_Ez] that the gyros
    /// measure, `relative_rate` the bearing rates [θ̇, ψ̇], `angle` the angles [θ, ψ];
    /// the carrier moves by `set_carrier` (still until then) instead of
    /// `set_disturbance`, and the load is the gimbals' bodies (`J_L` is not used).
    ///
    /// Args:
    ///     coupled: True for the coupled gimbal, False for independent axes.
    ///     inertia: None (the defaults) or a dict from "A_x", "A_y", "A_z", "E_x",
    ///         "E_y", "E_z" to kg·m² (`gimbal_inertia` of a scenario; a moment left
    ///         out keeps its default); coupled mode only.
    ///
    /// Raises:
    ///     DTypeError, UnknownNameError, OutOfRangeError (a moment not finite and > 0,
    ///     or a body's moments that break the triangle inequality), ScenarioError
    ///     (inertia with coupled=False).
    #[pyo3(signature = (coupled, inertia = None))]
    fn set_coupling(
        slf: &Bound<'_, Self>,
        #[pyo3(from_py_with = args::flag::coupled)] coupled: bool,
        inertia: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_coupling")?;
        let inertia = inertia.filter(|i| !i.is_none());
        if !coupled && inertia.is_some() {
            return Err(to_py(GimbalError::Scenario(
                "inertia: the gimbal inertias apply in coupled mode only (coupled=True)".into(),
            )));
        }
        let inertia = coupled.then(|| gimbal_inertia(inertia)).transpose()?;
        let batch = &mut this.batch;
        detached(slf.py(), || batch.set_coupling(inertia))
    }

    /// Sets the carrier's body rates p, q, r (roll, pitch, yaw) of every instance in
    /// coupled mode, each a sum of K sinusoids A_k sin(omega_k t + phi_k) (rad/s, t the
    /// episode clock); takes effect at each instance's next reset.
    ///
    /// Args:
    ///     amplitude: A, rad/s. omega: angular frequency, rad/s. phase: phi, rad.
    ///         All three array-like of the same shape: (num_envs, 3) for one sinusoid per
    ///         body axis, or (num_envs, 3, K) for K summed components.
    ///
    /// Raises:
    ///     ScenarioError (not in coupled mode), DTypeError, ShapeError, NonFiniteError.
    fn set_carrier(
        slf: &Bound<'_, Self>,
        amplitude: &Bound<'_, PyAny>,
        omega: &Bound<'_, PyAny>,
        phase: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_carrier")?;
        let n = this.batch.num_envs();
        if this.batch.gimbal().is_none() {
            return Err(to_py(GimbalError::Scenario(
                "set_carrier: the carrier's body rates exist in coupled mode only \
                 (set_coupling(True)); the independent axes take set_disturbance"
                    .into(),
            )));
        }
        let expected = format!("array of shape ({n}, {BODY_AXES}) or ({n}, {BODY_AXES}, K)");
        let a = convert::real_array(amplitude, "amplitude", &expected)?;
        let k = match a.shape[..] {
            [rows, BODY_AXES] if rows == n => 1,
            [rows, BODY_AXES, k] if rows == n => k,
            _ => return Err(shape_error("amplitude", &expected, &a.description)),
        };
        let same = format!("the shape of amplitude, {}", convert::shape_str(&a.shape));
        let like_amplitude = |obj, name| {
            let v = convert::real_array(obj, name, &same)?;
            if v.shape == a.shape {
                Ok(v.values)
            } else {
                Err(shape_error(name, &same, &v.description))
            }
        };
        let omega = like_amplitude(omega, "omega")?;
        let phase = like_amplitude(phase, "phase")?;
        for (name, values) in [
            ("amplitude", &a.values),
            ("omega", &omega),
            ("phase", &phase),
        ] {
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(NON_FINITE_ERROR.err(format!("{name}: must be finite, got {v}")));
            }
        }
        let batch = &mut this.batch;
        detached(slf.py(), || {
            let mut rates: [Vec<Sinusoid>; BODY_AXES] = Default::default();
            for env in 0..n {
                for (axis, comps) in rates.iter_mut().enumerate() {
                    comps.clear();
                    let base = (env * BODY_AXES + axis) * k;
                    comps.extend((base..base + k).map(|i| Sinusoid {
                        amplitude: a.values[i],
                        omega: omega[i],
                        phase: phase[i],
                    }));
                }
                batch.set_carrier(env, rates.each_ref().map(Vec::as_slice))?;
            }
            Ok(())
        })
    }

    /// Sets the angles [θ, ψ] (rad) that each instance resets to, in coupled mode; takes
    /// effect at its next reset.
    ///
    /// Args:
    ///     angle: array-like of shape (num_envs, 2), finite.
    ///
    /// Raises:
    ///     ScenarioError (not in coupled mode), DTypeError, ShapeError, NonFiniteError.
    fn set_initial_angle(slf: &Bound<'_, Self>, angle: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_initial_angle")?;
        if this.batch.gimbal().is_none() {
            return Err(to_py(GimbalError::Scenario(
                "set_initial_angle: the gimbal angles exist in coupled mode only \
                 (set_coupling(True))"
                    .into(),
            )));
        }
        let values = this.axis_values(angle, "angle")?;
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(NON_FINITE_ERROR.err(format!("angle: must be finite, got {v}")));
        }
        let batch = &mut this.batch;
        detached(slf.py(), || {
            for (env, a) in values.chunks_exact(AXES).enumerate() {
                batch.set_initial_angle(env, [a[0], a[1]])?;
            }
            Ok(())
        })
    }

    /// Replaces nominal plant parameters of `axis` (0 pitch, 1 yaw) for every instance.
    ///
    /// Args:
    ///     axis: 0 or 1.
    ///     params: dict from Table 1 symbols ("J_L", "C_m", "L_a", "R_a", "k_PWM", "C_e",
    ///         "F_c", "F_s", "B_v", "v_s"; SI units) to values. Symbols left out keep
    ///         their current value. Friction terms F_c, F_s, B_v must be >= 0, the rest
    ///         > 0, all finite.
    ///
    /// Raises:
    ///     OutOfRangeError, UnknownNameError, DTypeError.
    fn set_plant_params(
        slf: &Bound<'_, Self>,
        #[pyo3(from_py_with = args::index::axis)] axis: i64,
        params: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let mut this = borrow_mut(slf, "Simulator.set_plant_params")?;
        let axis = readout::axis_index(axis)?;
        let params = args::dict(params, "params")?;
        if this.batch.gimbal().is_some() && params.contains("J_L")? {
            return Err(to_py(GimbalError::Scenario(
                "J_L applies to the independent axes only: in coupled mode the load is the \
                 gimbals' bodies (set_coupling(True, inertia=...))"
                    .into(),
            )));
        }
        let current = guarded(|| this.batch.plant_params(axis).map_err(to_py))?;
        let new = convert::plant_params(current, &params)?;
        let batch = &mut this.batch;
        detached(slf.py(), || batch.set_plant_params(axis, new))
    }
}

/// The six moments of `inertia` (a dict from "A_x" ... "E_z" to kg·m²) over the defaults.
fn gimbal_inertia(inertia: Option<&Bound<'_, PyAny>>) -> PyResult<GimbalInertia> {
    let mut moments = GimbalInertia::default();
    let Some(obj) = inertia else {
        return Ok(moments);
    };
    for (key, value) in args::dict(obj, "inertia")?.iter() {
        let key: String = key.extract().map_err(|_| {
            DTYPE_ERROR.err(format!(
                "inertia: keys must be str names, got {}",
                describe(&key)
            ))
        })?;
        let Some(i) = GimbalInertia::NAMES.iter().position(|n| *n == key) else {
            return Err(to_py(GimbalError::UnknownName {
                kind: "gimbal moment of inertia".into(),
                name: key,
                valid: GimbalInertia::NAMES.join(", "),
            }));
        };
        let value = args::real(&value, &key)?;
        if i < 3 {
            moments.azimuth[i] = value;
        } else {
            moments.elevation[i - 3] = value;
        }
    }
    moments.validate().map_err(to_py)?;
    Ok(moments)
}

/// Raises PanicError through the same guard as every simulator call, so the tests can
/// check that a panic becomes an exception. Not part of the public API.
#[pyfunction(name = "_panic_for_tests")]
pub fn panic_for_tests(py: Python<'_>, message: String) -> PyResult<()> {
    detached(py, move || -> Result<(), gimbal_core::GimbalError> {
        panic!("{message}")
    })
}
