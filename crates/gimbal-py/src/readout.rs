//! The read-only attributes that `Simulator` and `SimulatorView` share, defined once:
//! `plant_readout!` writes them into a `#[pymethods]` block of each class (pyo3's
//! `multiple-pymethods`), over the `ReadsBatch` access that each class provides.

use gimbal_core::{Batch, ParamScale, AXES};
use numpy::ndarray::{Dimension, Ix1, Ix2};
use numpy::{Element, PyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::PyClass;

use crate::convert::readonly_view;
use crate::errors::{guarded, to_py, OUT_OF_RANGE_ERROR};

/// A Python class that reads a core `Batch`: `Simulator` owns one, `SimulatorView` reads
/// the one inside an `EnvBatch`.
pub trait ReadsBatch: PyClass {
    /// Calls `f` with the Python object that owns the batch (a numpy view of its buffers
    /// must keep that object alive) and the batch, borrowed for the call `what`
    /// ("Simulator.rate"): `ConcurrentUseError` while another thread's call holds it.
    fn read<'py, R>(
        slf: &Bound<'py, Self>,
        what: &str,
        f: impl FnOnce(&Bound<'py, PyAny>, &Batch) -> PyResult<R>,
    ) -> PyResult<R>;
}

/// An axis argument: 0 (pitch) or 1 (yaw).
pub fn axis_index(axis: i64) -> PyResult<usize> {
    match usize::try_from(axis) {
        Ok(a) if a < AXES => Ok(a),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!("axis: must be 0 (pitch) or 1 (yaw), got {axis}"))),
    }
}

/// `Simulator(num_envs=..., dt=..., num_threads=...)`, with the class's name.
pub fn repr<C: ReadsBatch>(slf: &Bound<'_, C>, what: &str) -> PyResult<String> {
    C::read(slf, what, |_, b| {
        Ok(format!(
            "{}(num_envs={}, dt={:?}, num_threads={})",
            <C as PyClass>::NAME,
            b.num_envs(),
            b.dt(),
            b.num_threads()
        ))
    })
}

/// One value read from the batch.
pub fn scalar<C: ReadsBatch, R>(
    slf: &Bound<'_, C>,
    what: &str,
    value: impl FnOnce(&Batch) -> R,
) -> PyResult<R> {
    C::read(slf, what, |_, b| Ok(value(b)))
}

fn view<'py, C: ReadsBatch, T: Element, D: Dimension>(
    slf: &Bound<'py, C>,
    what: &str,
    shape: impl FnOnce(usize) -> D,
    data: impl FnOnce(&Batch) -> &[T],
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    C::read(slf, what, |owner, batch| {
        // SAFETY: the batch allocates its buffers at construction and never reallocates
        // them, and `owner` owns the batch.
        unsafe { readonly_view(owner, data(batch), shape(batch.num_envs())) }
    })
}

/// A live read-only (num_envs, 2) view of a per-(env, axis) buffer.
pub fn axes_view<'py, C: ReadsBatch, T: Element>(
    slf: &Bound<'py, C>,
    what: &str,
    data: impl FnOnce(&Batch) -> &[T],
) -> PyResult<Bound<'py, PyArray2<T>>> {
    view(slf, what, |n| Ix2(n, AXES), data)
}

/// A live read-only (num_envs,) view of a per-env buffer.
pub fn envs_view<'py, C: ReadsBatch, T: Element>(
    slf: &Bound<'py, C>,
    what: &str,
    data: impl FnOnce(&Batch) -> &[T],
) -> PyResult<Bound<'py, PyArray1<T>>> {
    view(slf, what, Ix1, data)
}

/// A (num_envs, 2) copy of the multipliers named `name`.
pub fn param_scale<'py, C: ReadsBatch>(
    slf: &Bound<'py, C>,
    what: &str,
    name: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let which = ParamScale::from_name(name).map_err(to_py)?;
    C::read(slf, what, |_, b| {
        PyArray1::from_slice(slf.py(), b.param_scale(which)).reshape([b.num_envs(), AXES])
    })
}

/// A (num_envs, 2) copy of the gimbal angles [θ, ψ], or None when the batch is not in
/// coupled mode (a copy, not a view: a change of mode frees the angles' storage).
pub fn angle<'py, C: ReadsBatch>(
    slf: &Bound<'py, C>,
    what: &str,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    C::read(slf, what, |_, b| match b.gimbal() {
        Some(g) => PyArray1::from_slice(slf.py(), g.angle())
            .reshape([b.num_envs(), AXES])
            .map(Some),
        None => Ok(None),
    })
}

/// The coupled gimbal's moments of inertia as a dict from name ("A_x" ... "E_z") to
/// kg·m², or None when the batch is not in coupled mode.
pub fn gimbal_inertia<'py, C: ReadsBatch>(
    slf: &Bound<'py, C>,
    what: &str,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let inertia = C::read(slf, what, |_, b| Ok(b.gimbal().map(|g| g.inertia())))?;
    let Some(i) = inertia else {
        return Ok(None);
    };
    let dict = PyDict::new(slf.py());
    let moments = i.azimuth.iter().chain(&i.elevation);
    for (name, value) in gimbal_core::physics::coupled::GimbalInertia::NAMES
        .iter()
        .zip(moments)
    {
        dict.set_item(name, value)?;
    }
    Ok(Some(dict))
}

/// The nominal plant parameters of `axis` as a dict from Table 1 symbol to value.
pub fn plant_params<'py, C: ReadsBatch>(
    slf: &Bound<'py, C>,
    what: &str,
    axis: i64,
) -> PyResult<Bound<'py, PyDict>> {
    let axis = axis_index(axis)?;
    let params = C::read(slf, what, |_, b| {
        guarded(|| b.plant_params(axis).map_err(to_py))
    })?;
    let dict = PyDict::new(slf.py());
    for (name, value) in params.values() {
        dict.set_item(name, value)?;
    }
    Ok(dict)
}

/// Writes the shared read-only attributes into a `#[pymethods]` block of `$class`, which
/// implements `ReadsBatch`. A setter in `$class`'s own block (`u_max`) joins its getter
/// here.
macro_rules! plant_readout {
    ($class:ident) => {
        #[pyo3::pymethods]
        impl $class {
            fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
                $crate::readout::repr(slf, concat!(stringify!($class), ".__repr__"))
            }

            /// Number of instances.
            #[getter]
            fn num_envs(slf: &Bound<'_, Self>) -> PyResult<usize> {
                let what = concat!(stringify!($class), ".num_envs");
                $crate::readout::scalar(slf, what, gimbal_core::Batch::num_envs)
            }

            /// Control period, s.
            #[getter]
            fn dt(slf: &Bound<'_, Self>) -> PyResult<f64> {
                let what = concat!(stringify!($class), ".dt");
                $crate::readout::scalar(slf, what, gimbal_core::Batch::dt)
            }

            /// Worker threads used by step (1 = the calling thread only).
            #[getter]
            fn num_threads(slf: &Bound<'_, Self>) -> PyResult<usize> {
                let what = concat!(stringify!($class), ".num_threads");
                $crate::readout::scalar(slf, what, gimbal_core::Batch::num_threads)
            }

            /// Voltage limit u_max in V: every step clamps |u| to it; None runs unlimited.
            #[getter]
            fn u_max(slf: &Bound<'_, Self>) -> PyResult<Option<f64>> {
                let what = concat!(stringify!($class), ".u_max");
                $crate::readout::scalar(slf, what, gimbal_core::Batch::voltage_limit)
            }

            /// Inertial angular rate x1 per (env, axis), rad/s: a live read-only float64
            /// view of shape (num_envs, 2) that changes on every step and reset.
            #[getter]
            fn rate<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
                let what = concat!(stringify!($class), ".rate");
                $crate::readout::axes_view(slf, what, gimbal_core::Batch::rate)
            }

            /// Motor torque x2 per (env, axis), N·m: a live read-only float64 view of
            /// shape (num_envs, 2) that changes on every step and reset.
            #[getter]
            fn torque<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
                let what = concat!(stringify!($class), ".torque");
                $crate::readout::axes_view(slf, what, gimbal_core::Batch::torque)
            }

            /// Relative rate v = x1 + w(t) seen by the bearing per (env, axis), rad/s: a
            /// live read-only float64 view of shape (num_envs, 2).
            #[getter]
            fn relative_rate<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
                let what = concat!(stringify!($class), ".relative_rate");
                $crate::readout::axes_view(slf, what, gimbal_core::Batch::relative_rate)
            }

            /// Friction mode per (env, axis): 0 stuck to the carrier, -1 or +1 slipping in
            /// that direction of v. A live read-only int8 view of shape (num_envs, 2).
            #[getter]
            fn friction_mode<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<Bound<'py, numpy::PyArray2<i8>>> {
                let what = concat!(stringify!($class), ".friction_mode");
                $crate::readout::axes_view(slf, what, gimbal_core::Batch::friction_mode)
            }

            /// The coupled gimbal's angles [θ (elevation), ψ (azimuth)] relative to the
            /// carrier per instance, rad: a float64 copy of shape (num_envs, 2), or None
            /// when not in coupled mode.
            #[getter]
            fn angle<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<Option<Bound<'py, numpy::PyArray2<f64>>>> {
                let what = concat!(stringify!($class), ".angle");
                $crate::readout::angle(slf, what)
            }

            /// The coupled gimbal's principal moments of inertia, a dict from "A_x",
            /// "A_y", "A_z" (azimuth gimbal), "E_x", "E_y", "E_z" (elevation gimbal with
            /// its payload) to kg·m², or None when not in coupled mode.
            #[getter]
            fn gimbal_inertia<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
                let what = concat!(stringify!($class), ".gimbal_inertia");
                $crate::readout::gimbal_inertia(slf, what)
            }

            /// Seconds since each instance's last reset (its episode clock): a live
            /// read-only float64 view of shape (num_envs,).
            #[getter]
            fn time<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
                let what = concat!(stringify!($class), ".time");
                $crate::readout::envs_view(slf, what, gimbal_core::Batch::time)
            }

            /// A copy (num_envs, 2) float64 of the multipliers named `name`:
            /// "inv_inertia" (s_J), "back_emf" (s_E) or "resistance" (s_R).
            ///
            /// Raises:
            ///     UnknownNameError, DTypeError.
            fn param_scale<'py>(
                slf: &Bound<'py, Self>,
                #[pyo3(from_py_with = $crate::args::string::name)] name: String,
            ) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
                let what = concat!(stringify!($class), ".param_scale");
                $crate::readout::param_scale(slf, what, &name)
            }

            /// The nominal plant parameters of `axis` (0 pitch, 1 yaw) as a dict from
            /// Table 1 symbol to value (SI units).
            ///
            /// Raises:
            ///     OutOfRangeError, DTypeError.
            fn plant_params<'py>(
                slf: &Bound<'py, Self>,
                #[pyo3(from_py_with = $crate::args::index::axis)] axis: i64,
            ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
                let what = concat!(stringify!($class), ".plant_params");
                $crate::readout::plant_params(slf, what, axis)
            }
        }
    };
}

pub(crate) use plant_readout;
