//! `gimbal_gym._core.rollout`: closed-loop rollouts of the reference policies with no Python
//! per step (`gimbal_core::eval::rollout`). The public Python API is
//! `gimbal_gym.policies.rollout`.

use gimbal_core::control::adrc::{AdrcParams, ADRC_PARAM_NAMES};
use gimbal_core::control::pid::{PidParams, PID_PARAM_NAMES};
use gimbal_core::control::pid_ff::{PidFfParams, PID_FF_PARAM_NAMES};
use gimbal_core::control::ppc::{PpcParams, PPC_PARAM_NAMES};
use gimbal_core::eval::rollout::{
    self as core_rollout, Controller, EpisodeEnd, Fields, RolloutOptions, Trace,
};
use gimbal_core::task::scenario::{Drawn, ReferenceKind, Scenario};
use gimbal_core::{Parallelism, AXES};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args;
use crate::convert::{self, describe, shape_error};
use crate::errors::{borrow, detached, guarded, to_py, DTYPE_ERROR};
use crate::policies::{AdrcPolicy, PidFfPolicy, PidPolicy, PpcPolicy};

/// Per-instance parameter sets: `base` with `params[name][i]` for instance i.
fn per_instance<T: Copy>(
    base: T,
    params: Option<&Bound<'_, PyDict>>,
    n: usize,
    names: &[&str],
    set: impl Fn(&mut T, &str, f64) -> gimbal_core::Result<()>,
) -> PyResult<Vec<T>> {
    let Some(params) = params.filter(|p| !p.is_empty()) else {
        return Ok(vec![base]);
    };
    let mut sets = vec![base; n];
    let expected = format!("array of shape ({n},), one value per instance");
    for (k, v) in params.iter() {
        let name: String = k.extract().map_err(|_| {
            DTYPE_ERROR.err(format!(
                "params: keys must be str parameter names ({}), got {}",
                names.join(", "),
                describe(&k)
            ))
        })?;
        let values = convert::real_array(&v, &name, &expected)?;
        if values.shape != [n] {
            return Err(shape_error(&name, &expected, &values.description));
        }
        guarded(|| {
            for (p, &x) in sets.iter_mut().zip(&values.values) {
                set(p, &name, x).map_err(to_py)?;
            }
            Ok(())
        })?;
    }
    Ok(sets)
}

/// The Python view of the policy argument of `rollout`.
fn controller(
    policy: &Bound<'_, PyAny>,
    params: Option<&Bound<'_, PyDict>>,
    n: usize,
) -> PyResult<Controller> {
    if let Ok(ppc) = policy.cast::<PpcPolicy>() {
        let base = *borrow(ppc, "rollout")?.policy.law().params();
        let sets = per_instance(base, params, n, &PPC_PARAM_NAMES, PpcParams::set)?;
        return Ok(Controller::Ppc(sets));
    }
    if let Ok(pid) = policy.cast::<PidPolicy>() {
        let base = *borrow(pid, "rollout")?.inner.policy.params();
        let sets = per_instance(base, params, n, &PID_PARAM_NAMES, PidParams::set)?;
        return Ok(Controller::Pid(sets));
    }
    if let Ok(adrc) = policy.cast::<AdrcPolicy>() {
        let base = *borrow(adrc, "rollout")?.inner.policy.params();
        let sets = per_instance(base, params, n, &ADRC_PARAM_NAMES, AdrcParams::set)?;
        return Ok(Controller::Adrc(sets));
    }
    if let Ok(ff) = policy.cast::<PidFfPolicy>() {
        let base = *borrow(ff, "rollout")?.inner.policy.params();
        let sets = per_instance(base, params, n, &PID_FF_PARAM_NAMES, PidFfParams::set)?;
        return Ok(Controller::PidFf(sets));
    }
    if let Some(mlp) = crate::mlp::controller(policy, params)? {
        return Ok(mlp);
    }
    Err(DTYPE_ERROR.err(format!(
        "policy: expected a PpcPolicy, PidPolicy, AdrcPolicy, PidFfPolicy or MlpPolicy \
         (gimbal_gym.policies.PPC / PID / ADRC / PIDFF / MLP), got {}",
        describe(policy)
    )))
}

fn fields(names: Option<Vec<String>>) -> PyResult<Fields> {
    let Some(names) = names else {
        return Ok(Fields::ALL);
    };
    let mut f = Fields::NONE;
    for name in &names {
        guarded(|| f.enable(name).map_err(to_py))?;
    }
    Ok(f)
}

fn drawn_value(d: Drawn) -> Option<f64> {
    match d {
        Drawn::Fixed(v) => Some(v),
        Drawn::Range { min, max } if min == max => Some(min),
        Drawn::Range { .. } => None,
    }
}

/// The dict `rollout` returns.
fn trace_dict<'py>(
    py: Python<'py>,
    mut trace: Trace,
    s: &Scenario,
) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    let (t, n) = (trace.steps, trace.num_envs);
    let axis = [t, n, AXES];
    let env = [t, n];
    for (name, values) in trace.take_per_axis() {
        if !values.is_empty() {
            dict.set_item(name, PyArray1::from_vec(py, values).reshape(axis)?)?;
        }
    }
    if !trace.breach.is_empty() {
        dict.set_item(
            "breach",
            PyArray1::from_vec(py, trace.breach).reshape(axis)?,
        )?;
    }
    dict.set_item("time", PyArray1::from_vec(py, trace.time).reshape(env)?)?;
    dict.set_item("ended", PyArray1::from_vec(py, trace.ended).reshape(env)?)?;
    dict.set_item(
        "episode_return",
        PyArray1::from_vec(py, trace.episode_return),
    )?;
    dict.set_item("dt", trace.dt)?;
    dict.set_item("steps", t)?;
    dict.set_item("num_envs", n)?;
    let e = s.envelope();
    let envelope = PyDict::new(py);
    envelope.set_item("kappa1", e.kappa)?;
    envelope.set_item("theta1", e.theta)?;
    envelope.set_item("h_inf1", e.h_inf)?;
    envelope.set_item("delta1", e.delta)?;
    dict.set_item("envelope", envelope)?;
    let kind = match s.reference {
        ReferenceKind::Step => "step",
        ReferenceKind::Sine => "sine",
    };
    dict.set_item("reference_kind", kind)?;
    dict.set_item("reference_amplitude", s.reference_amplitude)?;
    dict.set_item("disturbance_omega", drawn_value(s.disturbance_omega))?;
    dict.set_item("u_max", s.u_max)?;
    Ok(dict)
}

/// Runs a reference policy in closed loop on `num_envs` instances of a scenario for one
/// episode, entirely in Rust, and returns every signal as numpy arrays.
///
/// Args:
///     scenario_text: the scenario as TOML text (an `envs/*.toml` file's contents).
///     overrides: None or a dict of scenario keys to values, applied before validation.
///     policy: a PpcPolicy or PidPolicy; its parameters are used (its num_envs is not).
///         PPC adopts the scenario's rate envelope (kappa1, theta1, h_inf1, delta1) and
///         both adopt its u_max.
///     num_envs: instances, >= 1; instance i is seeded `seed + i`.
///     seed: integer in [0, 2**64).
///     num_threads: physics worker threads, >= 1, or None for all cores. Results are
///         bitwise identical for every value.
///     params: None or a dict from parameter name to an array of shape (num_envs,): per
///         instance values replacing the policy's (one gain candidate per instance).
///     stop_at_first_end: stop after the step in which any episode ends early, instead of
///         restarting that instance (same-step autoreset) and going on.
///     fields: None (all) or the per-axis signals to record, from "rate_error",
///         "reference", "rate", "torque", "voltage", "action", "carrier_rate",
///         "normalized_error", "breach" (each (T, N, 2) float64, 16 T N bytes).
///     seeds: None, or integers (num_envs,) >= 0: instance i's seed, replacing seed + i.
///
/// Returns:
///     A dict: the recorded signals, each (T, num_envs, 2) (time-major; sample k is the
///     state at t_k before action k, and the voltage applied over [t_k, t_k + dt));
///     "time" and "ended" (T, num_envs); "dt", "steps", "num_envs"; and the scenario's
///     "envelope" (dict of kappa1, theta1, h_inf1, delta1), "reference_kind" ("step" or
///     "sine"), "reference_amplitude", "disturbance_omega" (None when drawn from a
///     range) and "u_max".
///
/// Raises:
///     ScenarioError, UnknownNameError, OutOfRangeError, ShapeError, DTypeError.
#[pyfunction]
#[pyo3(signature = (scenario_text, overrides, policy, num_envs, seed = 0, num_threads = None,
                    params = None, stop_at_first_end = false, fields = None, seeds = None))]
#[allow(clippy::too_many_arguments)]
pub fn rollout<'py>(
    py: Python<'py>,
    #[pyo3(from_py_with = args::string::scenario_text)] scenario_text: String,
    overrides: Option<&Bound<'py, PyAny>>,
    policy: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::int::num_envs)] num_envs: i64,
    #[pyo3(from_py_with = args::seed::seed)] seed: u64,
    #[pyo3(from_py_with = args::optional_int::num_threads)] num_threads: Option<i64>,
    params: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::flag::stop_at_first_end)] stop_at_first_end: bool,
    fields: Option<Vec<String>>,
    seeds: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let n = convert::count(num_envs, "num_envs")?;
    let threads = convert::num_threads(num_threads)?;
    let pairs = convert::override_pairs(overrides)?;
    let params = params
        .map(|p| args::optional_dict(p, "params"))
        .transpose()?
        .flatten();
    let controller = controller(policy, params.as_ref(), n)?;
    let options = RolloutOptions {
        end: if stop_at_first_end {
            EpisodeEnd::StopAtFirstEnd
        } else {
            EpisodeEnd::Autoreset
        },
        fields: self::fields(fields)?,
        seeds: convert::seeds(seeds, n)?,
    };
    let (trace, scenario) = detached(py, || {
        let scenario = Scenario::parse(&scenario_text, &pairs)?;
        let parallelism = Parallelism::new(threads)?;
        let trace = core_rollout::rollout(
            scenario.clone(),
            n,
            parallelism,
            seed,
            &controller,
            &options,
        )?;
        Ok((trace, scenario))
    })?;
    trace_dict(py, trace, &scenario)
}
