//! The buffers a step writes, allocated once: observations (and the final ones of episodes
//! that a same-step autoreset replaced, with their multipliers), rewards, costs, end flags,
//! envelope errors, and the per-axis memory behind the observation (∫e1 dt, the gyro's
//! filter and delay), with their split among the workers of a step.

use std::ops::Range;

use crate::error::Result;
use crate::parallel::DisjointMut;
use crate::physics::batch::{filled, Batch, AXES};
use crate::physics::params::ParamScale;
use crate::task::finish::{GyroMemory, StepOutputs};
use crate::task::sensor::FilterState;
use crate::task::step_copy::Outputs;

/// Every per-step buffer of a batch of `num_envs` instances, per instance or per
/// `(env, axis)`.
#[derive(Debug)]
pub(crate) struct OutputBuffers {
    pub(crate) obs: Vec<f32>,
    pub(crate) final_obs: Vec<f32>,
    /// The multipliers s_J, s_E, s_R of the episodes that ended in the last step (same-step
    /// autoreset), indexed by [`ParamScale`], per `(env, axis)`.
    pub(crate) final_param_scale: [Vec<f64>; 3],
    pub(crate) reward: Vec<f64>,
    pub(crate) cost: Vec<f64>,
    pub(crate) terminated: Vec<bool>,
    pub(crate) truncated: Vec<bool>,
    pub(crate) ended: Vec<bool>,
    pub(crate) numerical_fault: Vec<bool>,
    /// The current episode's first observation is a fault (see [`EnvBatch::start_fault`]).
    ///
    /// [`EnvBatch::start_fault`]: crate::task::env::EnvBatch::start_fault
    pub(crate) start_fault: Vec<bool>,
    pub(crate) normalized_error: Vec<f64>,
    pub(crate) breach: Vec<bool>,
    pub(crate) integral: Vec<f64>,
    pub(crate) gyro_filter: Vec<FilterState>,
    /// The relative-rate sensor's filter states.
    pub(crate) relative_filter: Vec<FilterState>,
    /// `slots` delayed measurements per `(env, axis)`.
    pub(crate) gyro_ring: Vec<f64>,
}

impl OutputBuffers {
    /// The buffers of `num_envs` instances with observations of length `obs_dim` and a
    /// gyro that keeps `slots` delayed measurements per axis.
    pub(crate) fn new(num_envs: usize, obs_dim: usize, slots: usize) -> Result<Self> {
        let n = AXES * num_envs;
        Ok(Self {
            obs: vec![0.0; num_envs * obs_dim],
            final_obs: vec![0.0; num_envs * obs_dim],
            final_param_scale: std::array::from_fn(|_| vec![0.0; n]),
            reward: vec![0.0; num_envs],
            cost: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            ended: vec![false; num_envs],
            numerical_fault: vec![false; num_envs],
            start_fault: vec![false; num_envs],
            normalized_error: vec![0.0; n],
            breach: vec![false; n],
            integral: vec![0.0; n],
            gyro_filter: vec![FilterState::default(); n],
            relative_filter: vec![FilterState::default(); n],
            gyro_ring: filled(n * slots, 0.0)?,
        })
    }

    /// The buffers split so that the workers of one step take disjoint chunks of them
    /// (observations of length `obs_dim`, `slots` gyro delay slots per axis).
    pub(crate) fn shared(&mut self, obs_dim: usize, slots: usize) -> SharedOutputs<'_> {
        SharedOutputs {
            obs_dim,
            slots,
            obs: DisjointMut::new(&mut self.obs),
            integral: DisjointMut::new(&mut self.integral),
            gyro_filter: DisjointMut::new(&mut self.gyro_filter),
            relative_filter: DisjointMut::new(&mut self.relative_filter),
            gyro_ring: DisjointMut::new(&mut self.gyro_ring),
            normalized_error: DisjointMut::new(&mut self.normalized_error),
            breach: DisjointMut::new(&mut self.breach),
            reward: DisjointMut::new(&mut self.reward),
            cost: DisjointMut::new(&mut self.cost),
            terminated: DisjointMut::new(&mut self.terminated),
            truncated: DisjointMut::new(&mut self.truncated),
            numerical_fault: DisjointMut::new(&mut self.numerical_fault),
            ended: DisjointMut::new(&mut self.ended),
        }
    }

    /// The outputs of instances `envs` (observations of length `obs_dim`), with the
    /// current multipliers of `sim`.
    pub(crate) fn outputs<'a>(
        &'a self,
        envs: Range<usize>,
        obs_dim: usize,
        sim: &'a Batch,
    ) -> Outputs<'a> {
        let axes = AXES * envs.start..AXES * envs.end;
        let d = obs_dim;
        Outputs {
            obs: &self.obs[d * envs.start..d * envs.end],
            reward: &self.reward[envs.clone()],
            cost: &self.cost[envs.clone()],
            terminated: &self.terminated[envs.clone()],
            truncated: &self.truncated[envs.clone()],
            numerical_fault: &self.numerical_fault[envs],
            normalized_error: &self.normalized_error[axes.clone()],
            breach: &self.breach[axes.clone()],
            param_scale: ParamScale::ALL.map(|w| &sim.param_scale(w)[axes.clone()]),
        }
    }
}

/// [`OutputBuffers`] shared by the workers of one step.
pub(crate) struct SharedOutputs<'a> {
    obs_dim: usize,
    slots: usize,
    obs: DisjointMut<'a, f32>,
    integral: DisjointMut<'a, f64>,
    gyro_filter: DisjointMut<'a, FilterState>,
    relative_filter: DisjointMut<'a, FilterState>,
    gyro_ring: DisjointMut<'a, f64>,
    normalized_error: DisjointMut<'a, f64>,
    breach: DisjointMut<'a, bool>,
    reward: DisjointMut<'a, f64>,
    cost: DisjointMut<'a, f64>,
    terminated: DisjointMut<'a, bool>,
    truncated: DisjointMut<'a, bool>,
    numerical_fault: DisjointMut<'a, bool>,
    ended: DisjointMut<'a, bool>,
}

impl<'a> SharedOutputs<'a> {
    /// The buffers of the instances `envs`.
    ///
    /// # Safety
    /// Ranges taken while another is still in use must not overlap.
    pub(crate) unsafe fn chunk(&self, envs: Range<usize>) -> StepOutputs<'a> {
        let (d, slots) = (self.obs_dim, self.slots);
        let axes = AXES * envs.start..AXES * envs.end;
        // SAFETY: the caller's contract.
        unsafe {
            StepOutputs {
                obs: self.obs.range(d * envs.start..d * envs.end),
                gyro: GyroMemory {
                    filter: self.gyro_filter.range(axes.clone()),
                    relative: self.relative_filter.range(axes.clone()),
                    ring: self.gyro_ring.range(slots * axes.start..slots * axes.end),
                },
                normalized_error: self.normalized_error.range(axes.clone()),
                integral: self.integral.range(axes.clone()),
                breach: self.breach.range(axes.clone()),
                reward: self.reward.range(envs.clone()),
                cost: self.cost.range(envs.clone()),
                terminated: self.terminated.range(envs.clone()),
                truncated: self.truncated.range(envs.clone()),
                numerical_fault: self.numerical_fault.range(envs.clone()),
                ended: self.ended.range(envs),
            }
        }
    }
}
