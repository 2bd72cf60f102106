//! Python bindings of gimbal-core, imported as `gimbal_gym._core` and re-exported by the
//! `gimbal_gym` package. This crate only converts types, releases the GIL around core
//! work, catches panics and maps errors; the simulation lives in `gimbal-core`.

mod args;
mod convert;
mod describe;
mod env;
mod errors;
mod fresh;
mod metrics;
mod mlp;
mod policies;
mod readout;
mod rollout;
mod simulator;

use gimbal_core::control::adrc::ADRC_PARAM_NAMES;
use gimbal_core::control::pid::PID_PARAM_NAMES;
use gimbal_core::control::pid_ff::PID_FF_PARAM_NAMES;
use gimbal_core::control::ppc::PPC_PARAM_NAMES;
use gimbal_core::physics::params::ParamScale;
use gimbal_core::task::gains::DEFAULT_GAINS_TOML;
use gimbal_core::task::observation::BASE_DIM;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// The compiled core of gimbal_gym. Use it through `gimbal_gym`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PPC_PARAM_NAMES", PyTuple::new(m.py(), PPC_PARAM_NAMES)?)?;
    m.add("PID_PARAM_NAMES", PyTuple::new(m.py(), PID_PARAM_NAMES)?)?;
    m.add("ADRC_PARAM_NAMES", PyTuple::new(m.py(), ADRC_PARAM_NAMES)?)?;
    m.add(
        "PID_FF_PARAM_NAMES",
        PyTuple::new(m.py(), PID_FF_PARAM_NAMES)?,
    )?;
    m.add("OBS_BASE_DIM", BASE_DIM)?;
    m.add("DEFAULT_GAINS_TOML", DEFAULT_GAINS_TOML)?;
    m.add(
        "TRANSIENT_SECONDS",
        gimbal_core::eval::metrics::TRANSIENT_SECONDS,
    )?;
    m.add(
        "PARAM_SCALE_NAMES",
        PyTuple::new(m.py(), ParamScale::ALL.map(ParamScale::name))?,
    )?;
    m.add_class::<simulator::Simulator>()?;
    m.add_function(wrap_pyfunction!(simulator::panic_for_tests, m)?)?;
    m.add_class::<env::EnvBatch>()?;
    m.add_class::<env::SimulatorView>()?;
    m.add_class::<policies::PpcPolicy>()?;
    m.add_class::<policies::PidPolicy>()?;
    m.add_class::<policies::AdrcPolicy>()?;
    m.add_class::<policies::PidFfPolicy>()?;
    m.add_class::<mlp::MlpPolicy>()?;
    m.add_function(wrap_pyfunction!(rollout::rollout, m)?)?;
    for f in [
        wrap_pyfunction!(metrics::run_metrics, m)?,
        wrap_pyfunction!(metrics::step_info, m)?,
        wrap_pyfunction!(metrics::tracking_errors, m)?,
        wrap_pyfunction!(metrics::disturbance_isolation, m)?,
        wrap_pyfunction!(metrics::envelope_breaches, m)?,
        wrap_pyfunction!(metrics::control_effort, m)?,
        wrap_pyfunction!(metrics::steady_state_error, m)?,
    ] {
        m.add_function(f)?;
    }
    errors::register(m)
}
