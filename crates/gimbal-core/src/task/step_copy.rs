//! Copies of a step's outputs that the caller keeps (Gymnasium returns fresh arrays every
//! step), written by the workers of [`EnvBatch::step_into`] while each has its instances
//! in cache, so that the copies are not a sequential pass after the step.
//!
//! [`EnvBatch::step_into`]: crate::task::env::EnvBatch::step_into

use std::ops::Range;

use crate::error::{GimbalError, Result};
use crate::parallel::DisjointMut;
use crate::physics::batch::AXES;
use crate::physics::params::ParamScale;

/// Where a step's outputs are copied: one slice per output of the batch, with its length
/// and layout ([`EnvBatch`](crate::task::env::EnvBatch)'s accessors of the same names).
#[derive(Debug)]
pub struct StepCopy<'a> {
    /// Observations, `num_envs * obs_dim` (instance-major).
    pub obs: &'a mut [f32],
    /// Rewards, one per instance.
    pub reward: &'a mut [f64],
    /// Envelope costs, one per instance.
    pub cost: &'a mut [f64],
    /// Terminated flags, one per instance.
    pub terminated: &'a mut [bool],
    /// Truncated flags, one per instance.
    pub truncated: &'a mut [bool],
    /// Numerical-fault flags, one per instance.
    pub numerical_fault: &'a mut [bool],
    /// Normalized envelope errors, `2 * num_envs` (`(env, axis)` order).
    pub normalized_error: &'a mut [f64],
    /// Envelope breach flags, `2 * num_envs`.
    pub breach: &'a mut [bool],
    /// The multipliers s_J, s_E, s_R, indexed by [`ParamScale`], `2 * num_envs` each.
    pub param_scale: [&'a mut [f64]; 3],
}

/// A step's outputs of a range of instances, as [`StepCopy`] lays them out.
pub(crate) struct Outputs<'a> {
    pub obs: &'a [f32],
    pub reward: &'a [f64],
    pub cost: &'a [f64],
    pub terminated: &'a [bool],
    pub truncated: &'a [bool],
    pub numerical_fault: &'a [bool],
    pub normalized_error: &'a [f64],
    pub breach: &'a [bool],
    pub param_scale: [&'a [f64]; 3],
}

impl StepCopy<'_> {
    /// An error unless every slice fits a batch of `num_envs` instances with observations
    /// of length `obs_dim`.
    pub(crate) fn check(&self, num_envs: usize, obs_dim: usize) -> Result<()> {
        let n = num_envs;
        let scales = ParamScale::ALL.map(|w| (w.name(), self.param_scale[w as usize].len(), 2 * n));
        let lengths = [
            ("obs", self.obs.len(), n * obs_dim),
            ("reward", self.reward.len(), n),
            ("cost", self.cost.len(), n),
            ("terminated", self.terminated.len(), n),
            ("truncated", self.truncated.len(), n),
            ("numerical_fault", self.numerical_fault.len(), n),
            ("normalized_error", self.normalized_error.len(), 2 * n),
            ("breach", self.breach.len(), 2 * n),
        ];
        match lengths
            .into_iter()
            .chain(scales)
            .find(|&(_, got, want)| got != want)
        {
            None => Ok(()),
            Some((name, got, want)) => Err(GimbalError::Shape {
                name: name.into(),
                expected: format!("{want} values"),
                got: format!("{got} values"),
            }),
        }
    }

    /// Instances `envs` of the copy.
    pub(crate) fn rows(&mut self, envs: Range<usize>, obs_dim: usize) -> StepCopy<'_> {
        let axes = AXES * envs.start..AXES * envs.end;
        let [s_j, s_e, s_r] = &mut self.param_scale;
        StepCopy {
            obs: &mut self.obs[obs_dim * envs.start..obs_dim * envs.end],
            reward: &mut self.reward[envs.clone()],
            cost: &mut self.cost[envs.clone()],
            terminated: &mut self.terminated[envs.clone()],
            truncated: &mut self.truncated[envs.clone()],
            numerical_fault: &mut self.numerical_fault[envs],
            normalized_error: &mut self.normalized_error[axes.clone()],
            breach: &mut self.breach[axes.clone()],
            param_scale: [
                &mut s_j[axes.clone()],
                &mut s_e[axes.clone()],
                &mut s_r[axes],
            ],
        }
    }

    /// Copies `src`, which covers as many instances as `self`.
    pub(crate) fn fill(&mut self, src: Outputs<'_>) {
        self.obs.copy_from_slice(src.obs);
        self.reward.copy_from_slice(src.reward);
        self.cost.copy_from_slice(src.cost);
        self.terminated.copy_from_slice(src.terminated);
        self.truncated.copy_from_slice(src.truncated);
        self.numerical_fault.copy_from_slice(src.numerical_fault);
        self.normalized_error.copy_from_slice(src.normalized_error);
        self.breach.copy_from_slice(src.breach);
        for (d, s) in self.param_scale.iter_mut().zip(src.param_scale) {
            d.copy_from_slice(s);
        }
    }
}

/// A [`StepCopy`] from which each worker takes the rows of its chunk.
pub(crate) struct SharedStepCopy<'a> {
    obs: DisjointMut<'a, f32>,
    reward: DisjointMut<'a, f64>,
    cost: DisjointMut<'a, f64>,
    terminated: DisjointMut<'a, bool>,
    truncated: DisjointMut<'a, bool>,
    numerical_fault: DisjointMut<'a, bool>,
    normalized_error: DisjointMut<'a, f64>,
    breach: DisjointMut<'a, bool>,
    param_scale: [DisjointMut<'a, f64>; 3],
}

impl<'a> SharedStepCopy<'a> {
    pub(crate) fn new(c: &'a mut StepCopy<'_>) -> Self {
        let [s_j, s_e, s_r] = &mut c.param_scale;
        Self {
            obs: DisjointMut::new(c.obs),
            reward: DisjointMut::new(c.reward),
            cost: DisjointMut::new(c.cost),
            terminated: DisjointMut::new(c.terminated),
            truncated: DisjointMut::new(c.truncated),
            numerical_fault: DisjointMut::new(c.numerical_fault),
            normalized_error: DisjointMut::new(c.normalized_error),
            breach: DisjointMut::new(c.breach),
            param_scale: [s_j, s_e, s_r].map(|s| DisjointMut::new(s)),
        }
    }

    /// The rows of instances `envs`.
    ///
    /// # Safety
    /// Ranges in use at the same time must not overlap.
    pub(crate) unsafe fn chunk(&self, envs: Range<usize>, obs_dim: usize) -> StepCopy<'a> {
        let axes = AXES * envs.start..AXES * envs.end;
        // SAFETY: the caller keeps concurrent ranges disjoint.
        unsafe {
            StepCopy {
                obs: self.obs.range(obs_dim * envs.start..obs_dim * envs.end),
                reward: self.reward.range(envs.clone()),
                cost: self.cost.range(envs.clone()),
                terminated: self.terminated.range(envs.clone()),
                truncated: self.truncated.range(envs.clone()),
                numerical_fault: self.numerical_fault.range(envs),
                normalized_error: self.normalized_error.range(axes.clone()),
                breach: self.breach.range(axes.clone()),
                param_scale: self.param_scale.each_ref().map(|s| s.range(axes.clone())),
            }
        }
    }
}
