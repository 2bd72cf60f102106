//! `gimbal_gym._core.PpcPolicy`, `PidPolicy`, `AdrcPolicy` and `PidFfPolicy`: the core's
//! reference policies acting on observation arrays (their closed-loop rollouts are in
//! `rollout.rs`). The public Python API is `gimbal_gym.policies`, which loads the tuned
//! default gains and handles single observations.

use gimbal_core::control::adrc::AdrcParams;
use gimbal_core::control::pid::PidParams;
use gimbal_core::control::pid_ff::PidFfParams;
use gimbal_core::control::ppc::{PpcParams, PpcPolicy as CorePpc};
use gimbal_core::control::stateful::{AxisLaw, StatefulPolicy};
use gimbal_core::task::observation::{self, BASE_DIM};
use gimbal_core::AXES;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args;
use crate::convert::{self, describe, shape_error, shape_str};
use crate::errors::{
    borrow, borrow_mut, detached, guarded, to_py, DTYPE_ERROR, OUT_OF_RANGE_ERROR,
};

fn obs_dim_arg(value: i64) -> PyResult<usize> {
    match usize::try_from(value) {
        Ok(n) if n >= BASE_DIM => Ok(n),
        _ => Err(OUT_OF_RANGE_ERROR.err(format!(
            "obs_dim: must be >= {BASE_DIM} (the observation layout), got {value}"
        ))),
    }
}

/// `(name, value)` pairs of a params dict, values as float.
fn param_pairs(params: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<(String, f64)>> {
    let Some(params) = params
        .map(|p| args::optional_dict(p, "params"))
        .transpose()?
        .flatten()
    else {
        return Ok(Vec::new());
    };
    params
        .iter()
        .map(|(k, v)| {
            let k: String = k.extract().map_err(|_| {
                DTYPE_ERROR.err(format!(
                    "params: keys must be str parameter names, got {}",
                    describe(&k)
                ))
            })?;
            let v = args::real(&v, &k)?;
            Ok((k, v))
        })
        .collect()
}

/// `base` with `pairs` applied by `set`, then checked by `validate`.
fn with_pairs<P>(
    mut base: P,
    pairs: &[(String, f64)],
    set: fn(&mut P, &str, f64) -> gimbal_core::Result<()>,
    validate: fn(&P) -> gimbal_core::Result<()>,
) -> PyResult<P> {
    guarded(|| {
        for (name, value) in pairs {
            set(&mut base, name, *value).map_err(to_py)?;
        }
        validate(&base).map_err(to_py)?;
        Ok(base)
    })
}

fn params_dict<'py>(py: Python<'py>, values: &[(&str, f64)]) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    for (name, value) in values {
        dict.set_item(name, value)?;
    }
    Ok(dict)
}

/// An observation batch `(num_envs, obs_dim)` as float32, row-major.
fn observations(obj: &Bound<'_, PyAny>, num_envs: usize, obs_dim: usize) -> PyResult<Vec<f32>> {
    let shape = [num_envs, obs_dim];
    let expected = format!(
        "observations of shape {} (a policy built for {num_envs} environment(s))",
        shape_str(&shape)
    );
    let array = convert::real_array(obj, "obs", &expected)?;
    if array.shape != shape {
        return Err(shape_error("obs", &expected, &array.description));
    }
    Ok(array.values.iter().map(|&v| v as f32).collect())
}

fn actions<'py>(py: Python<'py>, values: Vec<f64>, n: usize) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, values)
        .reshape([n, AXES])?
        .into_any())
}

/// The paper's Prescribed Performance Controller (docs/design.md section 2) on a batch of
/// `num_envs` observations, stateless. Use `gimbal_gym.policies.PPC`, which loads the tuned
/// default gains.
///
/// Args:
///     num_envs: environments per call, >= 1.
///     obs_dim: entries per observation, >= 15 (privileged fields beyond are ignored).
///     params: None or a dict of section 2 names ("k1", "k2", "kappa1", "theta1",
///         "h_inf1", "delta1", "kappa2", "theta2", "h_inf2", "delta2", "u_max") to values
///         replacing the core's hand-designed defaults; each must be finite and > 0.
///
/// Raises:
///     OutOfRangeError: a parameter <= 0 or not finite, num_envs < 1, obs_dim < 15.
///     UnknownNameError: a name that is not a parameter. DTypeError: a non-number value.
#[pyclass(module = "gimbal_gym._core")]
pub struct PpcPolicy {
    pub(crate) policy: CorePpc,
}

#[pymethods]
impl PpcPolicy {
    #[new]
    #[pyo3(signature = (num_envs, obs_dim = 15, params = None))]
    fn new(
        #[pyo3(from_py_with = args::int::num_envs)] num_envs: i64,
        #[pyo3(from_py_with = args::int::obs_dim)] obs_dim: i64,
        params: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (n, d) = (convert::count(num_envs, "num_envs")?, obs_dim_arg(obs_dim)?);
        let p = with_pairs(
            PpcParams::default(),
            &param_pairs(params)?,
            PpcParams::set,
            PpcParams::validate,
        )?;
        Ok(Self {
            policy: guarded(|| CorePpc::new(p, n, d).map_err(to_py))?,
        })
    }

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        let this = borrow(slf, "PpcPolicy.__repr__")?;
        Ok(format!(
            "PpcPolicy(num_envs={}, obs_dim={})",
            this.policy.num_envs(),
            this.policy.obs_dim()
        ))
    }

    /// Environments per call.
    #[getter]
    fn num_envs(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(borrow(slf, "PpcPolicy.num_envs")?.policy.num_envs())
    }

    /// Entries per observation.
    #[getter]
    fn obs_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        Ok(borrow(slf, "PpcPolicy.obs_dim")?.policy.obs_dim())
    }

    /// The parameters, a new dict of the section 2 names (SI units: N·m, V, rad/s, 1/s).
    #[getter]
    fn params<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let this = borrow(slf, "PpcPolicy.params")?;
        params_dict(slf.py(), &this.policy.law().params().values())
    }

    /// Replaces the parameters named in `params` (a dict name -> value); all are checked
    /// first, so an error changes nothing.
    ///
    /// Raises:
    ///     OutOfRangeError, UnknownNameError, DTypeError.
    fn set_params(slf: &Bound<'_, Self>, params: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut this = borrow_mut(slf, "PpcPolicy.set_params")?;
        let params = args::dict(params, "params")?;
        let p = with_pairs(
            *this.policy.law().params(),
            &param_pairs(Some(&params))?,
            PpcParams::set,
            PpcParams::validate,
        )?;
        let (n, d) = (this.policy.num_envs(), this.policy.obs_dim());
        this.policy = guarded(|| CorePpc::new(p, n, d).map_err(to_py))?;
        Ok(())
    }

    /// Normalized actions u / u_max in [-1, 1], float64 (num_envs, 2), for `obs`, a real
    /// array of shape (num_envs, obs_dim) (read as float32, the environments' dtype).
    ///
    /// Raises:
    ///     ShapeError: obs has the wrong shape. NonFiniteError: a field PPC reads (rate
    ///     error, torque, time) is NaN or infinite. DTypeError: not real numbers.
    fn act<'py>(slf: &Bound<'py, Self>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let this = borrow(slf, "PpcPolicy.act")?;
        let n = this.policy.num_envs();
        let obs = observations(obs, n, this.policy.obs_dim())?;
        let policy = &this.policy;
        let out = detached(py, || {
            let mut out = vec![0.0f64; n * AXES];
            policy.act(&obs, &mut out).map(|()| out)
        })?;
        actions(py, out, n)
    }
}

/// The parameter tables of the stateful laws, as the bindings need them.
pub(crate) trait NamedParams: AxisLaw + Default {
    fn pairs(&self) -> Vec<(&'static str, f64)>;
    fn set_named(&mut self, name: &str, value: f64) -> gimbal_core::Result<()>;
}

macro_rules! named_params {
    ($($t:ty),*) => {$(
        impl NamedParams for $t {
            fn pairs(&self) -> Vec<(&'static str, f64)> {
                self.values().to_vec()
            }
            fn set_named(&mut self, name: &str, value: f64) -> gimbal_core::Result<()> {
                self.set(name, value)
            }
        }
    )*};
}
named_params!(PidParams, AdrcParams, PidFfParams);

/// What `PidPolicy`, `AdrcPolicy` and `PidFfPolicy` share: a core stateful policy, its
/// control period and the episode-start buffer.
pub(crate) struct Stateful<L: AxisLaw> {
    pub(crate) policy: StatefulPolicy<L>,
    dt: f64,
    starts: Vec<bool>,
}

impl<L: NamedParams> Stateful<L> {
    fn new(
        num_envs: i64,
        obs_dim: i64,
        dt: f64,
        params: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (n, d) = (convert::count(num_envs, "num_envs")?, obs_dim_arg(obs_dim)?);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(OUT_OF_RANGE_ERROR.err(format!(
                "dt: must be a finite number of seconds > 0, got {dt}"
            )));
        }
        let p = with_pairs(
            L::default(),
            &param_pairs(params)?,
            L::set_named,
            L::validate,
        )?;
        Ok(Self {
            policy: guarded(|| StatefulPolicy::new(p, n, d).map_err(to_py))?,
            dt,
            starts: vec![false; n],
        })
    }

    fn repr(&self, class: &str) -> String {
        format!(
            "{class}(num_envs={}, obs_dim={}, dt={:?})",
            self.policy.num_envs(),
            self.policy.obs_dim(),
            self.dt
        )
    }

    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        params_dict(py, &self.policy.params().pairs())
    }

    fn set_params(&mut self, params: &Bound<'_, PyAny>) -> PyResult<()> {
        let params = args::dict(params, "params")?;
        let p = with_pairs(
            *self.policy.params(),
            &param_pairs(Some(&params))?,
            L::set_named,
            L::validate,
        )?;
        let (n, d) = (self.policy.num_envs(), self.policy.obs_dim());
        self.policy = guarded(|| StatefulPolicy::new(p, n, d).map_err(to_py))?;
        Ok(())
    }

    fn reset(&mut self, mask: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let mask = convert::mask(mask, self.policy.num_envs())?;
        guarded(|| self.policy.reset(mask.as_deref()).map_err(to_py))
    }

    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        reset_mask: Option<&Bound<'py, PyAny>>,
        detect_episode_starts: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (n, d) = (self.policy.num_envs(), self.policy.obs_dim());
        let obs = observations(obs, n, d)?;
        let mask = convert::mask(reset_mask, n)?;
        let Self { policy, dt, starts } = self;
        let dt = *dt;
        let out = detached(py, || {
            if detect_episode_starts {
                observation::episode_starts(&obs, d, starts);
            } else {
                starts.fill(false);
            }
            if let Some(m) = &mask {
                starts.iter_mut().zip(m).for_each(|(s, &m)| *s |= m);
            }
            // Act on a copy so that a bad observation leaves the state untouched.
            let mut next = policy.clone();
            next.reset(Some(starts))?;
            let mut out = vec![0.0f64; n * AXES];
            next.act(&obs, dt, &mut out)?;
            *policy = next;
            Ok(out)
        })?;
        actions(py, out, n)
    }
}

/// The pyclass of a stateful law: the methods of [`Stateful`], each a line.
macro_rules! stateful_pyclass {
    ($class:ident, $law:ty, $obs_dim:literal, $signature:literal, $doc:literal, { $($extra:tt)* }) => {
        #[doc = $doc]
        #[pyclass(module = "gimbal_gym._core")]
        pub struct $class {
            pub(crate) inner: Stateful<$law>,
        }

        #[pymethods]
        impl $class {
            #[new]
            #[pyo3(
                signature = (num_envs, obs_dim = $obs_dim, dt = 1e-3, params = None),
                text_signature = $signature
            )]
            fn new(
                #[pyo3(from_py_with = args::int::num_envs)] num_envs: i64,
                #[pyo3(from_py_with = args::int::obs_dim)] obs_dim: i64,
                #[pyo3(from_py_with = args::real::dt)] dt: f64,
                params: Option<&Bound<'_, PyAny>>,
            ) -> PyResult<Self> {
                Ok(Self {
                    inner: Stateful::new(num_envs, obs_dim, dt, params)?,
                })
            }

            fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
                let this = borrow(slf, concat!(stringify!($class), ".__repr__"))?;
                Ok(this.inner.repr(stringify!($class)))
            }

            /// Environments per call.
            #[getter]
            fn num_envs(slf: &Bound<'_, Self>) -> PyResult<usize> {
                let this = borrow(slf, concat!(stringify!($class), ".num_envs"))?;
                Ok(this.inner.policy.num_envs())
            }

            /// Entries per observation.
            #[getter]
            fn obs_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
                let this = borrow(slf, concat!(stringify!($class), ".obs_dim"))?;
                Ok(this.inner.policy.obs_dim())
            }

            /// Control period, s.
            #[getter]
            fn dt(slf: &Bound<'_, Self>) -> PyResult<f64> {
                Ok(borrow(slf, concat!(stringify!($class), ".dt"))?.inner.dt)
            }

            /// The parameters, a new dict of name -> value (SI units).
            #[getter]
            fn params<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
                let this = borrow(slf, concat!(stringify!($class), ".params"))?;
                this.inner.params(slf.py())
            }

            /// Replaces the parameters named in `params` (a dict name -> value), checked
            /// first; the state is cleared.
            ///
            /// Raises:
            ///     OutOfRangeError, UnknownNameError, DTypeError.
            fn set_params(slf: &Bound<'_, Self>, params: &Bound<'_, PyAny>) -> PyResult<()> {
                let mut this = borrow_mut(slf, concat!(stringify!($class), ".set_params"))?;
                this.inner.set_params(params)
            }

            /// Clears the state of every environment, or where the bool `mask` (num_envs,)
            /// is True.
            ///
            /// Raises:
            ///     DTypeError, ShapeError.
            #[pyo3(signature = (mask = None))]
            fn reset(slf: &Bound<'_, Self>, mask: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
                let mut this = borrow_mut(slf, concat!(stringify!($class), ".reset"))?;
                this.inner.reset(mask)
            }

            /// Advances every axis by one period and returns the normalized actions
            /// u / u_max, float64 (num_envs, 2), for `obs` (real, (num_envs, obs_dim), read
            /// as float32).
            ///
            /// Before acting, the state of an environment is cleared where `reset_mask`
            /// (bool, (num_envs,)) is True, and, if `detect_episode_starts`, where the
            /// observation's time field is exactly 0 (the first observation of every
            /// episode). Everything is checked first: an error changes no state.
            ///
            /// Raises:
            ///     ShapeError, DTypeError, NonFiniteError (a NaN or infinite field that the
            ///     law reads).
            #[pyo3(signature = (obs, reset_mask = None, detect_episode_starts = true))]
            fn act<'py>(
                slf: &Bound<'py, Self>,
                obs: &Bound<'py, PyAny>,
                reset_mask: Option<&Bound<'py, PyAny>>,
                #[pyo3(from_py_with = args::flag::detect_episode_starts)]
                detect_episode_starts: bool,
            ) -> PyResult<Bound<'py, PyAny>> {
                let mut this = borrow_mut(slf, concat!(stringify!($class), ".act"))?;
                this.inner
                    .act(slf.py(), obs, reset_mask, detect_episode_starts)
            }

            $($extra)*
        }
    };
}

stateful_pyclass!(
    PidPolicy,
    PidParams,
    15,
    "(num_envs, obs_dim=15, dt=0.001, params=None)",
    "The discrete PID on the rate error (docs/design.md section 2; filtered derivative,
conditional-integration anti-windup, |u| <= u_max) for `num_envs` environments, each
axis with its own state. Use `gimbal_gym.policies.PID`, which loads the tuned gains.

Args:
    num_envs: environments per call, >= 1.
    obs_dim: entries per observation, >= 15.
    dt: control period, s (> 0): the environment's dt.
    params: None or a dict of \"kp\" (V/(rad/s)), \"ki\" (V/rad), \"kd\" (V·s/(rad/s)),
        \"derivative_filter\" (s), \"u_max\" (V) replacing the core's defaults; gains and
        filter finite and >= 0 (not all gains 0), u_max > 0.

Raises:
    OutOfRangeError, UnknownNameError, DTypeError.",
    {
        /// Integral term I of every (env, axis), V: a float64 (num_envs, 2) copy (|I| <=
        /// u_max always, by the anti-windup).
        #[getter]
        fn integral<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
            let this = borrow(slf, "PidPolicy.integral")?;
            let values = this
                .inner
                .policy
                .state()
                .iter()
                .map(|s| s.integral)
                .collect();
            actions(slf.py(), values, this.inner.policy.num_envs())
        }
    }
);

stateful_pyclass!(
    AdrcPolicy,
    AdrcParams,
    15,
    "(num_envs, obs_dim=15, dt=0.001, params=None)",
    "Linear ADRC on the rate loop (gimbal-core `control::adrc`): a discrete extended state
observer with bandwidth omega_o, a PD law with bandwidth omega_c, input gain b0, |u| <=
u_max; reads the measured rate and the reference. Use `gimbal_gym.policies.ADRC`, which
loads the tuned gains.

Args:
    num_envs: environments per call, >= 1.
    obs_dim: entries per observation, >= 15.
    dt: control period, s (> 0): the environment's dt.
    params: None or a dict of \"omega_o\" (rad/s), \"omega_c\" (rad/s), \"b0\" (rad/s^3
        per V), \"u_max\" (V) replacing the core's defaults; each finite and > 0.

Raises:
    OutOfRangeError, UnknownNameError, DTypeError.",
    {}
);

stateful_pyclass!(
    PidFfPolicy,
    PidFfParams,
    17,
    "(num_envs, obs_dim=17, dt=0.001, params=None)",
    "PID with Stribeck friction feed-forward (gimbal-core `control::pid_ff`) on privileged
observations: the PID plus the voltage that drives the torque to the nominal friction at
the desired relative rate x_d + w, w being the carrier rate of a base-mounted gyro (the
privileged fields). Use `gimbal_gym.policies.PIDFF`, which loads the tuned gains.

Args:
    num_envs: environments per call, >= 1.
    obs_dim: entries per observation, >= 17 (the privileged observation).
    dt: control period, s (> 0): the environment's dt.
    params: None or a dict of the PID's names and \"friction_smoothing\" (rad/s, > 0),
        \"friction_anticipation\" (s, >= 0).

Raises:
    OutOfRangeError (also for obs_dim < 17), UnknownNameError, DTypeError.",
    {}
);
