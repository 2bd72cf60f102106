//! The Python exception hierarchy, the mapping from the core's error enum, and the guard
//! that runs core code with the GIL released and turns a panic into an exception.
//!
//! `GimbalError` is made with `create_exception!`. Its subclasses also derive from a
//! builtin (`ValueError`, `TypeError`, `RuntimeError`) so that callers can catch either;
//! `create_exception!` takes a single base, so those are made once per interpreter by
//! calling `type(name, (GimbalError, builtin), namespace)`.

use std::any::Any;
use std::panic::{catch_unwind, AssertUnwindSafe};

use gimbal_core::GimbalError as CoreError;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};
use pyo3::{PyClass, PyRef, PyRefMut};

create_exception!(
    gimbal_gym,
    GimbalError,
    PyException,
    "Base class of every error raised by gimbal_gym."
);

/// An exception class deriving from both `GimbalError` and a builtin exception.
pub struct Subclass {
    name: &'static str,
    doc: &'static str,
    builtin: fn(Python<'_>) -> Bound<'_, PyType>,
    cell: PyOnceLock<Py<PyType>>,
}

impl Subclass {
    const fn new(
        name: &'static str,
        doc: &'static str,
        builtin: fn(Python<'_>) -> Bound<'_, PyType>,
    ) -> Self {
        Self {
            name,
            doc,
            builtin,
            cell: PyOnceLock::new(),
        }
    }

    /// The class object, created on first use.
    pub fn type_object<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyType>> {
        let ty = self.cell.get_or_try_init(py, || -> PyResult<_> {
            let bases = PyTuple::new(py, [py.get_type::<GimbalError>(), (self.builtin)(py)])?;
            let namespace = PyDict::new(py);
            namespace.set_item("__module__", "gimbal_gym")?;
            namespace.set_item("__doc__", self.doc)?;
            let ty = py
                .get_type::<PyType>()
                .call1((self.name, bases, namespace))?;
            Ok(ty.cast_into::<PyType>()?.unbind())
        })?;
        Ok(ty.bind(py).clone())
    }

    /// A new exception of this class with `message`.
    pub fn err(&self, message: impl Into<String>) -> PyErr {
        let message = message.into();
        Python::attach(|py| match self.type_object(py) {
            Ok(ty) => PyErr::from_type(ty, message),
            Err(e) => e,
        })
    }
}

fn value_error(py: Python<'_>) -> Bound<'_, PyType> {
    py.get_type::<PyValueError>()
}
fn type_error(py: Python<'_>) -> Bound<'_, PyType> {
    py.get_type::<PyTypeError>()
}
fn runtime_error(py: Python<'_>) -> Bound<'_, PyType> {
    py.get_type::<PyRuntimeError>()
}

/// An array has the wrong shape.
pub static SHAPE_ERROR: Subclass = Subclass::new(
    "ShapeError",
    "An array argument has the wrong shape (or number of elements).",
    value_error,
);
/// An input holds NaN or infinity.
pub static NON_FINITE_ERROR: Subclass = Subclass::new(
    "NonFiniteError",
    "An input holds NaN or infinity.",
    value_error,
);
/// A finite value outside its allowed range.
pub static OUT_OF_RANGE_ERROR: Subclass = Subclass::new(
    "OutOfRangeError",
    "A value is outside its allowed range (e.g. num_envs <= 0, dt <= 0, a scale <= 0).",
    value_error,
);
/// A name that does not exist.
pub static UNKNOWN_NAME_ERROR: Subclass = Subclass::new(
    "UnknownNameError",
    "A parameter or scale name that does not exist; the message lists the valid names.",
    value_error,
);
/// An argument of the wrong type or dtype.
pub static DTYPE_ERROR: Subclass = Subclass::new(
    "DTypeError",
    "An argument has the wrong type or dtype (e.g. float32 where float64 is required).",
    type_error,
);
/// A scenario file or override that cannot be used.
pub static SCENARIO_ERROR: Subclass = Subclass::new(
    "ScenarioError",
    "A scenario (TOML file or keyword override) that cannot be used.",
    value_error,
);
/// The worker thread pool could not be created.
pub static THREAD_POOL_ERROR: Subclass = Subclass::new(
    "ThreadPoolError",
    "The worker thread pool could not be created.",
    runtime_error,
);
/// A panic inside the simulator (or another broken internal invariant): a bug.
pub static PANIC_ERROR: Subclass = Subclass::new(
    "PanicError",
    "An internal error (a Rust panic) inside the simulator. This is a bug; please report it. \
     The simulator's state may be partially updated.",
    runtime_error,
);

/// An environment stepped before its first reset (or after its episode ended).
pub static RESET_NEEDED_ERROR: Subclass = Subclass::new(
    "ResetNeededError",
    "An environment was stepped before reset() (or, for a single env, after its episode \
     ended without a reset).",
    runtime_error,
);
/// An environment used after close().
pub static CLOSED_ENVIRONMENT_ERROR: Subclass = Subclass::new(
    "ClosedEnvironmentError",
    "An environment was used after close().",
    runtime_error,
);

/// An object used from a second thread while a call on it is still running.
pub static CONCURRENT_USE_ERROR: Subclass = Subclass::new(
    "ConcurrentUseError",
    "An object (Simulator, EnvBatch, policy, environment) was called from one thread while \
     another thread's call on it was still running (steps release the GIL). Nothing was \
     changed by the refused call; use one object per thread, or guard it with a lock.",
    runtime_error,
);

/// Every subclass, for module registration.
pub static SUBCLASSES: [&Subclass; 11] = [
    &SHAPE_ERROR,
    &NON_FINITE_ERROR,
    &OUT_OF_RANGE_ERROR,
    &UNKNOWN_NAME_ERROR,
    &DTYPE_ERROR,
    &SCENARIO_ERROR,
    &THREAD_POOL_ERROR,
    &PANIC_ERROR,
    &RESET_NEEDED_ERROR,
    &CLOSED_ENVIRONMENT_ERROR,
    &CONCURRENT_USE_ERROR,
];

/// Adds `GimbalError` and its subclasses to `module`.
pub fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = module.py();
    module.add("GimbalError", py.get_type::<GimbalError>())?;
    for class in SUBCLASSES {
        module.add(class.name, class.type_object(py)?)?;
    }
    Ok(())
}

/// The Python exception for a core error, one class per variant.
pub fn to_py(err: CoreError) -> PyErr {
    let message = err.to_string();
    let class = match err {
        CoreError::Shape { .. } => &SHAPE_ERROR,
        CoreError::NonFinite { .. } => &NON_FINITE_ERROR,
        CoreError::OutOfRange { .. } => &OUT_OF_RANGE_ERROR,
        CoreError::UnknownName { .. } => &UNKNOWN_NAME_ERROR,
        CoreError::Scenario(_) => &SCENARIO_ERROR,
        CoreError::ResetNeeded(_) => &RESET_NEEDED_ERROR,
        CoreError::ThreadPool { .. } => &THREAD_POOL_ERROR,
    };
    class.err(message)
}

fn panic_message(payload: &(dyn Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(no message)"
    }
}

/// Runs core code `f` with the GIL released, mapping its error and any panic.
pub fn detached<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: Send + FnOnce() -> Result<T, CoreError>,
    T: Send,
{
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(result) => result.map_err(to_py),
        Err(payload) => Err(panic_error(payload.as_ref())),
    }
}

fn panic_error(payload: &(dyn Any + Send)) -> PyErr {
    PANIC_ERROR.err(format!(
        "internal error in gimbal-core (a bug; please report it): {}",
        panic_message(payload)
    ))
}

/// Runs `f` with the GIL held, turning a panic into `PanicError`: the guard of the
/// bindings' calls into core code that are too short to release the GIL for.
pub fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| Err(panic_error(payload.as_ref())))
}

fn in_use(what: &str) -> PyErr {
    CONCURRENT_USE_ERROR.err(format!(
        "{what}: this object is in use by a call from another thread (which runs with the \
         GIL released); use one object per thread, or guard it with a lock"
    ))
}

/// Shared access to `slf` for the call `what` ("Simulator.rate"), or `ConcurrentUseError`
/// while another thread's call holds it exclusively.
pub fn borrow<'py, T: PyClass>(slf: &Bound<'py, T>, what: &str) -> PyResult<PyRef<'py, T>> {
    slf.try_borrow().map_err(|_| in_use(what))
}

/// Exclusive access to `slf` for the call `what` ("Simulator.step"), or
/// `ConcurrentUseError` while another thread's call uses it.
pub fn borrow_mut<'py, T: PyClass<Frozen = pyo3::pyclass::boolean_struct::False>>(
    slf: &Bound<'py, T>,
    what: &str,
) -> PyResult<PyRefMut<'py, T>> {
    slf.try_borrow_mut().map_err(|_| in_use(what))
}
