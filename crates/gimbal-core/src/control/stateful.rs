//! What the stateful reference policies ([`crate::control::pid`],
//! [`crate::control::adrc`], [`crate::control::pid_ff`]) share: one control law per axis
//! with its own memory between samples, batched over environments in one preallocated
//! state array.
//!
//! A law says which observation fields it reads ([`AxisLaw::READS`]), how long the
//! observation must be, and how one axis turns its observation into a voltage; the batch
//! checks shapes and finiteness before any state changes, clears state on resets and
//! normalizes the output by u_max.

use std::fmt::Debug;

use crate::control::policy::{check_batch_shape, check_io, ActionValue};
use crate::error::{GimbalError, Result};
use crate::task::observation::{elevation, BASE_DIM};
use crate::AXES;

/// One axis's control law with memory: its parameters are `Self`, its memory
/// [`AxisLaw::State`] (the default value is the state right after a reset).
pub trait AxisLaw: Copy + PartialEq + Debug + Send + Sync {
    /// The memory of one axis between samples.
    type State: Copy + Default + PartialEq + Debug + Send + Sync;
    /// The indices within one observation that the law reads, both axes: they are
    /// checked to be finite before any state changes.
    const READS: &'static [usize];
    /// The least observation length the law can act on.
    const MIN_OBS_DIM: usize = BASE_DIM;
    /// What the error for a shorter observation adds (e.g. which scenario key provides
    /// the missing fields).
    const OBS_DIM_HINT: &'static str = "(the observation layout)";

    /// Checks the parameters.
    fn validate(&self) -> Result<()>;

    /// Whether the law also reads the observation's last field, the coupled gimbal's
    /// elevation (checked finite with [`AxisLaw::READS`]).
    fn reads_elevation(&self) -> bool {
        false
    }

    /// Voltage limit u_max, V.
    fn u_max(&self) -> f64;

    /// One sample of axis `axis` of the observation `obs` (one environment's, its
    /// [`AxisLaw::READS`] finite) with control period `dt` (s, > 0): updates `state` and
    /// returns the voltage, V, within ±u_max.
    fn voltage_of(&self, state: &mut Self::State, obs: &[f32], axis: usize, dt: f64) -> f64;
}

/// A law on a batch of observations: `num_envs` environments × 2 axes, each with its own
/// preallocated state. It writes the normalized action u/u_max ∈ [-1, 1], row-major
/// `(env, axis)`, as `f32` or `f64` ([`ActionValue`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StatefulPolicy<L: AxisLaw> {
    params: L,
    num_envs: usize,
    obs_dim: usize,
    state: Vec<L::State>,
}

impl<L: AxisLaw> StatefulPolicy<L> {
    /// A policy for `num_envs` environments whose observations have `obs_dim` entries
    /// each, all axes freshly reset. Validates the parameters and the shape.
    pub fn new(params: L, num_envs: usize, obs_dim: usize) -> Result<Self> {
        params.validate()?;
        check_batch_shape(num_envs, obs_dim)?;
        if obs_dim < L::MIN_OBS_DIM {
            return Err(GimbalError::OutOfRange {
                name: "obs_dim".into(),
                message: format!(
                    "must be >= {} {}, got {obs_dim}",
                    L::MIN_OBS_DIM,
                    L::OBS_DIM_HINT
                ),
            });
        }
        Ok(Self {
            params,
            num_envs,
            obs_dim,
            state: vec![L::State::default(); num_envs * AXES],
        })
    }

    /// The parameters.
    pub fn params(&self) -> &L {
        &self.params
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Entries per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The state of every `(env, axis)`, row-major.
    pub fn state(&self) -> &[L::State] {
        &self.state
    }

    /// Clears the state of every environment, or of those where `mask` is true
    /// (`num_envs` entries). Call it whenever the matching environments reset.
    pub fn reset(&mut self, mask: Option<&[bool]>) -> Result<()> {
        if let Some(m) = mask {
            if m.len() != self.num_envs {
                return Err(GimbalError::Shape {
                    name: "mask".into(),
                    expected: format!("({},) = {} values", self.num_envs, self.num_envs),
                    got: format!("{} values", m.len()),
                });
            }
        }
        for (env, s) in self.state.chunks_exact_mut(AXES).enumerate() {
            if mask.is_none_or(|m| m[env]) {
                s.fill(L::State::default());
            }
        }
        Ok(())
    }

    /// Advances every axis by one sample of `dt` seconds (> 0) on `obs`
    /// (`num_envs * obs_dim` entries) and writes the normalized actions into `out`
    /// (`num_envs * 2` entries). Everything is checked before any state changes;
    /// allocates nothing.
    pub fn act<A: ActionValue>(&mut self, obs: &[f32], dt: f64, out: &mut [A]) -> Result<()> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(GimbalError::OutOfRange {
                name: "dt".into(),
                message: format!("must be a finite number of seconds > 0, got {dt}"),
            });
        }
        check_io(obs, out, self.num_envs, self.obs_dim, L::READS)?;
        if self.params.reads_elevation() {
            let last = [elevation(self.obs_dim)];
            check_io(obs, out, self.num_envs, self.obs_dim, &last)?;
        }
        let inv_u_max = 1.0 / self.params.u_max();
        let rows = obs
            .chunks_exact(self.obs_dim)
            .zip(out.chunks_exact_mut(AXES))
            .zip(self.state.chunks_exact_mut(AXES));
        for ((o, a), s) in rows {
            for axis in 0..AXES {
                let u = self.params.voltage_of(&mut s[axis], o, axis, dt);
                a[axis] = A::from_f64(u * inv_u_max);
            }
        }
        Ok(())
    }
}
