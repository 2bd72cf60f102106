//! Python bindings of gimbal-core, imported as `gimbal_gym._core` and re-exported by the
//! `gimbal_gym` package. This crate only converts types, releases the GIL around core
//! work, catches panics and maps errors; the simulation lives in `gimbal-core`.

mod convert;
mod env;
mod errors;
mod simulator;

use pyo3::prelude::*;

/// The compiled core of gimbal_gym. Use it through `gimbal_gym`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<simulator::Simulator>()?;
    m.add_function(wrap_pyfunction!(simulator::panic_for_tests, m)?)?;
    m.add_class::<env::EnvBatch>()?;
    m.add_class::<env::SimulatorView>()?;
    errors::register(m)
}
