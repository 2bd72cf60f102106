//! Run metrics (`gimbal_core::eval::metrics`, docs/design.md section 5) over numpy arrays. The
//! public Python API is `gimbal_gym.metrics`.
//!
//! Series are time-major: shape `(T,)` for one run or `(T, *batch)` for many (e.g. the
//! `(T, N, 2)` arrays of a rollout), sample k at t_k = k dt. Batched results are float64
//! arrays of shape `batch` (NaN where a value does not exist, e.g. an unsettled response's
//! settling time).

use gimbal_core::eval::metrics::{
    self as core, IsolationSignal, MetricsSpec, Run, RunMetrics, SETTLING_THRESHOLD,
};
use gimbal_core::task::envelope::Envelope;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{self, shape_error, shape_str, RealArray};

// The Python signatures spell the default settling band as the literal 0.02 (so that the
// stub checker sees it); keep it the core's.
const _: () = assert!(SETTLING_THRESHOLD == 0.02);
use crate::args;
use crate::errors::{detached, guarded, to_py, OUT_OF_RANGE_ERROR};

/// A time-major real array: `(T,)` or `(T, *batch)`, with T >= 1.
struct Series {
    array: RealArray,
    steps: usize,
    columns: usize,
}

impl Series {
    fn new(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Self> {
        let expected = "a time-major array of shape (T,) or (T, *batch), T >= 1";
        let array = convert::real_array(obj, name, expected)?;
        let Some(&steps) = array.shape.first().filter(|&&t| t > 0) else {
            return Err(shape_error(name, expected, &array.description));
        };
        let columns = array.shape[1..].iter().product();
        Ok(Self {
            array,
            steps,
            columns,
        })
    }

    fn like(obj: &Bound<'_, PyAny>, name: &str, first: &Series) -> PyResult<Self> {
        let s = Self::new(obj, name)?;
        if s.array.shape != first.array.shape {
            return Err(shape_error(
                name,
                &format!(
                    "the shape of the first series, {}",
                    shape_str(&first.array.shape)
                ),
                &s.array.description,
            ));
        }
        Ok(s)
    }

    /// Column `j` (one run) into `out`.
    fn column(&self, j: usize, out: &mut Vec<f64>) {
        out.clear();
        out.extend((0..self.steps).map(|k| self.array.values[k * self.columns + j]));
    }

    fn batch_shape(&self) -> Vec<usize> {
        self.array.shape[1..].to_vec()
    }
}

/// Named per-run values, one `Vec` each, gathered over the batch.
struct Table {
    names: Vec<&'static str>,
    columns: Vec<Vec<f64>>,
}

impl Table {
    fn new() -> Self {
        Self {
            names: Vec::new(),
            columns: Vec::new(),
        }
    }

    fn push(&mut self, row: &[(&'static str, f64)]) {
        if self.names.is_empty() {
            self.names = row.iter().map(|(n, _)| *n).collect();
            self.columns = vec![Vec::new(); row.len()];
        }
        for (c, (_, v)) in self.columns.iter_mut().zip(row) {
            c.push(*v);
        }
    }

    /// A dict of floats (`batch` empty: one run) or of arrays of shape `batch`.
    fn into_dict<'py>(self, py: Python<'py>, batch: &[usize]) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for (name, values) in self.names.into_iter().zip(self.columns) {
            if batch.is_empty() {
                dict.set_item(name, values[0])?;
            } else {
                dict.set_item(
                    name,
                    PyArray1::from_vec(py, values).reshape(batch.to_vec())?,
                )?;
            }
        }
        Ok(dict)
    }
}

fn or_nan(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

fn run_row(m: &RunMetrics) -> Vec<(&'static str, f64)> {
    let s = m.step;
    let iso = m.isolation;
    vec![
        ("iae", m.tracking.iae),
        ("ise", m.tracking.ise),
        ("itae", m.tracking.itae),
        ("rmse", m.tracking.rmse),
        ("max_abs_error", m.tracking.max_abs),
        ("steady_state_error", m.steady_state_error),
        ("overshoot", or_nan(s.map(|s| s.overshoot))),
        ("settling_time", or_nan(s.and_then(|s| s.settling_time))),
        ("rise_time", or_nan(s.and_then(|s| s.rise_time))),
        ("peak", or_nan(s.map(|s| s.peak))),
        ("peak_time", or_nan(s.map(|s| s.peak_time))),
        ("breaches", m.envelope.breaches as f64),
        ("breach_rate", m.envelope.breach_rate),
        ("first_breach_time", or_nan(m.envelope.first_breach_time)),
        ("max_normalized_error", m.envelope.max_normalized_error),
        ("late_breach_rate", m.envelope.late_breach_rate),
        (
            "late_max_normalized_error",
            m.envelope.late_max_normalized_error,
        ),
        ("rms_voltage", m.effort.rms),
        ("peak_voltage", m.effort.peak),
        ("isolation_pct", or_nan(iso.map(|i| i.isolation_pct))),
        ("dir_db", or_nan(iso.map(|i| i.dir_db))),
        (
            "response_amplitude",
            or_nan(iso.map(|i| i.response_amplitude)),
        ),
        (
            "disturbance_amplitude",
            or_nan(iso.map(|i| i.disturbance_amplitude)),
        ),
    ]
}

fn envelope(kappa1: f64, theta1: f64, h_inf1: f64, delta1: f64) -> Envelope {
    Envelope {
        kappa: kappa1,
        theta: theta1,
        h_inf: h_inf1,
        delta: delta1,
    }
}

fn periods(value: i64) -> PyResult<usize> {
    match usize::try_from(value) {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!("isolation_periods: must be >= 1, got {value}"))),
    }
}

/// Every section 5 metric of one run or a batch of runs.
///
/// Args:
///     dt: sample period, s (> 0).
///     reference, rate, voltage: x_d (rad/s), x1 (rad/s), applied u (V), each (T,) or
///         (T, *batch), the same shape.
///     carrier_rate: w (rad/s) of the same shape, needed when disturbance_omega is set.
///     kappa1, theta1, h_inf1, delta1: the task's rate envelope (1/s, -, rad/s, -).
///     amplitude: the reference amplitude (step height), rad/s, nonzero.
///     step: compute step metrics (python-control's step_info) with final value
///         `amplitude`.
///     final_window: window of the steady-state error, s.
///     settling_threshold: settling band, fraction of the final value.
///     disturbance_omega: disturbance frequency for isolation, rad/s, or None.
///     isolation_periods: whole disturbance periods in the isolation window.
///     isolation_signal: "rate" (x1, X1 of docs/design.md section 5) or "rate_error" (x1 - x_d).
///
/// Returns:
///     A dict of floats (one run) or of float64 arrays of shape `batch`: iae (rad), ise
///     (rad²/s), itae (rad·s), rmse, max_abs_error (rad/s), steady_state_error (% of
///     amplitude), overshoot (%), settling_time, rise_time, peak_time (s), peak (rad/s),
///     breaches (count), breach_rate (fraction), first_breach_time (s),
///     max_normalized_error, late_breach_rate (fraction of the samples at t >=
///     TRANSIENT_SECONDS), late_max_normalized_error, rms_voltage, peak_voltage (V), isolation_pct (%), dir_db
///     (dB), response_amplitude, disturbance_amplitude (rad/s). NaN where a value does
///     not exist (no step, unsettled, never breached, no isolation, no sample after the
///     transient).
///
/// Raises:
///     ShapeError, NonFiniteError, OutOfRangeError, DTypeError.
#[pyfunction]
#[pyo3(signature = (dt, reference, rate, voltage, carrier_rate = None, *, kappa1, theta1,
                    h_inf1, delta1, amplitude, step = true, final_window = 1.0,
                    settling_threshold = 0.02, disturbance_omega = None,
                    isolation_periods = 1, isolation_signal = "rate"))]
#[allow(clippy::too_many_arguments)]
pub fn run_metrics<'py>(
    py: Python<'py>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
    reference: &Bound<'py, PyAny>,
    rate: &Bound<'py, PyAny>,
    voltage: &Bound<'py, PyAny>,
    carrier_rate: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::real::kappa1)] kappa1: f64,
    #[pyo3(from_py_with = args::real::theta1)] theta1: f64,
    #[pyo3(from_py_with = args::real::h_inf1)] h_inf1: f64,
    #[pyo3(from_py_with = args::real::delta1)] delta1: f64,
    #[pyo3(from_py_with = args::real::amplitude)] amplitude: f64,
    #[pyo3(from_py_with = args::flag::step)] step: bool,
    #[pyo3(from_py_with = args::real::final_window)] final_window: f64,
    #[pyo3(from_py_with = args::real::settling_threshold)] settling_threshold: f64,
    #[pyo3(from_py_with = args::optional_real::disturbance_omega)] disturbance_omega: Option<f64>,
    #[pyo3(from_py_with = args::int::isolation_periods)] isolation_periods: i64,
    isolation_signal: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let reference = Series::new(reference, "reference")?;
    let rate = Series::like(rate, "rate", &reference)?;
    let voltage = Series::like(voltage, "voltage", &reference)?;
    let carrier = carrier_rate
        .filter(|c| !c.is_none())
        .map(|c| Series::like(c, "carrier_rate", &reference))
        .transpose()?;
    let isolation_signal = match isolation_signal {
        "rate" => IsolationSignal::Rate,
        "rate_error" => IsolationSignal::RateError,
        other => {
            return Err(OUT_OF_RANGE_ERROR.err(format!(
                "isolation_signal: must be \"rate\" or \"rate_error\", got {other:?}"
            )))
        }
    };
    let spec = MetricsSpec {
        envelope: guarded(|| Ok(envelope(kappa1, theta1, h_inf1, delta1)))?,
        amplitude,
        step,
        final_window,
        settling_threshold,
        disturbance_omega,
        isolation_periods: periods(isolation_periods)?,
        isolation_signal,
    };
    let table = detached(py, || {
        let mut table = Table::new();
        let (mut xd, mut x1, mut u, mut w) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for j in 0..reference.columns {
            reference.column(j, &mut xd);
            rate.column(j, &mut x1);
            voltage.column(j, &mut u);
            if let Some(c) = &carrier {
                c.column(j, &mut w);
            }
            let run = Run {
                dt,
                reference: &xd,
                rate: &x1,
                voltage: &u,
                carrier_rate: carrier.as_ref().map(|_| &w[..]),
            };
            table.push(&run_row(&RunMetrics::compute(&run, &spec)?));
        }
        Ok(table)
    })?;
    table.into_dict(py, &reference.batch_shape())
}

/// Step characteristics of `response` (T,) sampled every `dt` s, as python-control's
/// `step_info(response, T=arange(T)*dt, yfinal=final_value,
/// SettlingTimeThreshold=settling_threshold)`.
///
/// Returns:
///     A dict: steady_state_value, rise_time (s, NaN if 10 % or 90 % is never reached),
///     settling_time (s, NaN if the last sample is outside the band), overshoot (%),
///     peak (largest |y|), peak_time (s).
///
/// Raises:
///     ShapeError, NonFiniteError, OutOfRangeError (dt <= 0, zero final value).
#[pyfunction]
#[pyo3(signature = (response, dt, final_value = None, settling_threshold = 0.02))]
pub fn step_info<'py>(
    py: Python<'py>,
    response: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
    #[pyo3(from_py_with = args::optional_real::final_value)] final_value: Option<f64>,
    #[pyo3(from_py_with = args::real::settling_threshold)] settling_threshold: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let y = one_dimensional(response, "response")?;
    let s = guarded(|| core::step_info(&y, dt, final_value, settling_threshold).map_err(to_py))?;
    let dict = PyDict::new(py);
    dict.set_item("steady_state_value", s.steady_state_value)?;
    dict.set_item("rise_time", or_nan(s.rise_time))?;
    dict.set_item("settling_time", or_nan(s.settling_time))?;
    dict.set_item("overshoot", s.overshoot)?;
    dict.set_item("peak", s.peak)?;
    dict.set_item("peak_time", s.peak_time)?;
    Ok(dict)
}

/// IAE (rad), ISE (rad²/s), ITAE (rad·s), RMSE and max |e| (rad/s) of the rate error
/// `error` (T,) sampled every `dt` s, as a dict (iae, ise, itae, rmse, max_abs_error).
#[pyfunction]
pub fn tracking_errors<'py>(
    py: Python<'py>,
    error: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let e = one_dimensional(error, "error")?;
    let m = guarded(|| core::tracking_errors(&e, dt).map_err(to_py))?;
    let dict = PyDict::new(py);
    dict.set_item("iae", m.iae)?;
    dict.set_item("ise", m.ise)?;
    dict.set_item("itae", m.itae)?;
    dict.set_item("rmse", m.rmse)?;
    dict.set_item("max_abs_error", m.max_abs)?;
    Ok(dict)
}

/// Isolation of the disturbance `disturbance` (w, rad/s) in `response` (rad/s), both (T,)
/// sampled every `dt` s, at `omega` rad/s over the last `periods` whole periods.
///
/// Returns:
///     A dict: omega, periods, window_samples, response_amplitude, disturbance_amplitude
///     (rad/s), dir_db (dB), isolation_pct (%).
#[pyfunction]
#[pyo3(signature = (response, disturbance, dt, omega, periods = 1))]
pub fn disturbance_isolation<'py>(
    py: Python<'py>,
    response: &Bound<'py, PyAny>,
    disturbance: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
    #[pyo3(from_py_with = args::real::omega)] omega: f64,
    #[pyo3(from_py_with = args::int::periods)] periods: i64,
) -> PyResult<Bound<'py, PyDict>> {
    let x = one_dimensional(response, "response")?;
    let w = one_dimensional(disturbance, "disturbance")?;
    let periods = self::periods(periods)?;
    let iso = guarded(|| core::disturbance_isolation(&x, &w, dt, omega, periods).map_err(to_py))?;
    let dict = PyDict::new(py);
    dict.set_item("omega", iso.omega)?;
    dict.set_item("periods", iso.periods)?;
    dict.set_item("window_samples", iso.window_samples)?;
    dict.set_item("response_amplitude", iso.response_amplitude)?;
    dict.set_item("disturbance_amplitude", iso.disturbance_amplitude)?;
    dict.set_item("dir_db", iso.dir_db)?;
    dict.set_item("isolation_pct", iso.isolation_pct)?;
    Ok(dict)
}

/// Breaches of the envelope |e| < delta1 h1(t) by the rate error `error` (T,) sampled
/// every `dt` s from t = 0: a dict of breaches (count), breach_rate (fraction),
/// first_breach_time (s, NaN if none), max_normalized_error, late_breach_rate and
/// late_max_normalized_error (over the samples at t >= TRANSIENT_SECONDS; NaN if there
/// is none).
#[pyfunction]
#[pyo3(signature = (error, dt, *, kappa1, theta1, h_inf1, delta1))]
pub fn envelope_breaches<'py>(
    py: Python<'py>,
    error: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
    #[pyo3(from_py_with = args::real::kappa1)] kappa1: f64,
    #[pyo3(from_py_with = args::real::theta1)] theta1: f64,
    #[pyo3(from_py_with = args::real::h_inf1)] h_inf1: f64,
    #[pyo3(from_py_with = args::real::delta1)] delta1: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let e = one_dimensional(error, "error")?;
    let env = guarded(|| Ok(envelope(kappa1, theta1, h_inf1, delta1)))?;
    let s = guarded(|| core::envelope_breaches(&e, dt, &env).map_err(to_py))?;
    let dict = PyDict::new(py);
    dict.set_item("breaches", s.breaches)?;
    dict.set_item("breach_rate", s.breach_rate)?;
    dict.set_item("first_breach_time", or_nan(s.first_breach_time))?;
    dict.set_item("max_normalized_error", s.max_normalized_error)?;
    dict.set_item("late_breach_rate", s.late_breach_rate)?;
    dict.set_item("late_max_normalized_error", s.late_max_normalized_error)?;
    Ok(dict)
}

/// RMS and peak of the voltage series `voltage` (T,), V: a dict (rms_voltage,
/// peak_voltage).
#[pyfunction]
pub fn control_effort<'py>(
    py: Python<'py>,
    voltage: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let u = one_dimensional(voltage, "voltage")?;
    let c = guarded(|| core::control_effort(&u).map_err(to_py))?;
    let dict = PyDict::new(py);
    dict.set_item("rms_voltage", c.rms)?;
    dict.set_item("peak_voltage", c.peak)?;
    Ok(dict)
}

/// Max |error| over the last `window` s of `error` (T,), as % of |amplitude|.
#[pyfunction]
pub fn steady_state_error(
    error: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = args::real::dt)] dt: f64,
    #[pyo3(from_py_with = args::real::window)] window: f64,
    #[pyo3(from_py_with = args::real::amplitude)] amplitude: f64,
) -> PyResult<f64> {
    let e = one_dimensional(error, "error")?;
    guarded(|| core::steady_state_error(&e, dt, window, amplitude).map_err(to_py))
}

fn one_dimensional(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let expected = "a real array of shape (T,), T >= 1";
    let a = convert::real_array(obj, name, expected)?;
    if a.shape.len() != 1 {
        return Err(shape_error(name, expected, &a.description));
    }
    Ok(a.values)
}
