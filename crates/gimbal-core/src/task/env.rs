//! The batched task: a [`Batch`] of gimbals plus a [`Scenario`], with per-episode
//! randomization, observations, rewards, envelope costs, time limits and autoreset.
//!
//! The Gymnasium single and vector environments and the SB3 VecEnv are thin Python views
//! of this struct: each of their steps is one call to [`EnvBatch::step`], which writes into
//! preallocated buffers.
//!
//! The action of each axis becomes a voltage in the stages of [`crate::task::action`]
//! (clip, absolute or increment command, optional residual PID or ADRC, amplifier).
//!
//! Randomness is counter-based: everything an episode draws is keyed by the instance's
//! seed and its episode index (see [`crate::physics::perturbation::uniform`]), so one seed
//! reproduces a whole run whatever the thread count, and instance `i` of a vector env
//! seeded `[s_0, s_1, …]` equals a single env seeded `s_i`.

use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::law::adrc::AdrcParams;
use crate::law::pid::PidParams;
use crate::parallel::{DisjointMut, Parallelism};
use crate::physics::batch::{filled, Batch, AXES};
use crate::physics::disturbance::Sinusoid;
use crate::physics::params::ParamScale;
use crate::physics::perturbation::{self, uniform};
use crate::task::action::{ActionPass, ActionState};
use crate::task::envelope::Envelope;
use crate::task::finish::{observation_faulted, Finish, GyroMemory, StepOutputs, TaskPoint};
use crate::task::observation;
use crate::task::reference::Reference;
use crate::task::scenario::{Coupling, Residual, Scenario};
use crate::task::sensor::{Amplifier, FilterState, Gyro};
use crate::task::step_copy::{Outputs, SharedStepCopy, StepCopy};
use crate::task::streams::{
    STREAM_CARRIER, STREAM_DISTURBANCE, STREAM_GYRO_BIAS, STREAM_POSE, STREAM_REFERENCE,
    STREAM_SCALES,
};
use std::ops::Range;

mod overrides;

/// What happens to an instance whose episode ended (Gymnasium's autoreset modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the end resets it, ignoring that step's action and returning the
    /// first observation with reward 0 (Gymnasium's default).
    NextStep,
    /// The ending step resets it at once; the final observation is kept in
    /// [`EnvBatch::final_obs`].
    SameStep,
}

/// A batch of task environments.
#[derive(Debug)]
pub struct EnvBatch {
    scenario: Scenario,
    sim: Batch,
    envelope: Envelope,
    reference: Reference,
    /// This episode's reference frequency (Hz) and phase (rad) per instance, two values
    /// each (the scenario's when fixed).
    reference_draws: Vec<f64>,
    episode_steps: u64,
    obs_dim: usize,
    autoreset: AutoresetMode,
    seeds: Vec<u64>,
    next_episode: Vec<u64>,
    episode: Vec<u64>,
    needs_reset: Vec<bool>,
    action: ActionState,
    residual_pid: Option<PidParams>,
    residual_adrc: Option<AdrcParams>,
    integral: Vec<f64>,
    gyro: Gyro,
    /// This episode's gyro bias per `(env, axis)`, rad/s.
    gyro_bias: Vec<f64>,
    gyro_filter: Vec<FilterState>,
    /// [`Gyro::slots`] delayed measurements per `(env, axis)`.
    gyro_ring: Vec<f64>,
    amplifier: Option<Amplifier>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f64>,
    cost: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    ended: Vec<bool>,
    numerical_fault: Vec<bool>,
    normalized_error: Vec<f64>,
    breach: Vec<bool>,
    /// Values that replace the episode draws ([`overrides`]).
    overrides: overrides::Overrides,
}

impl EnvBatch {
    /// `num_envs` instances of `scenario`. Instance `i` starts with seed `seed + i` (as
    /// Gymnasium seeds vector envs); call [`EnvBatch::reset`] before stepping.
    pub fn new(
        scenario: Scenario,
        num_envs: usize,
        parallelism: Parallelism,
        autoreset: AutoresetMode,
        seed: u64,
    ) -> Result<Self> {
        scenario.validate()?;
        let mut sim = Batch::new(num_envs, scenario.dt, parallelism)?;
        for axis in 0..AXES {
            sim.set_plant_params(axis, scenario.plant(axis)?)?;
        }
        sim.set_voltage_limit(Some(scenario.u_max))?;
        let zeros = vec![0.0; AXES * num_envs];
        sim.set_disturbance(&zeros, &zeros, &zeros, 1)?;
        if scenario.coupling == Coupling::Gimbal {
            sim.set_coupling(Some(scenario.gimbal_inertia()))?;
        }
        let obs_dim = scenario.obs_dim();
        let n = AXES * num_envs;
        let (gyro, amplifier) = (scenario.gyro(), scenario.amplifier());
        let residual_pid =
            (scenario.residual == Residual::Pid).then(|| scenario.residual_controller());
        let residual_adrc =
            (scenario.residual == Residual::Adrc).then(|| scenario.residual_adrc_controller());
        Ok(Self {
            envelope: scenario.envelope(),
            reference: scenario.rate_reference(),
            reference_draws: vec![0.0; 2 * num_envs],
            episode_steps: scenario.episode_steps(),
            scenario,
            sim,
            obs_dim,
            autoreset,
            seeds: (0..num_envs as u64).map(|i| seed.wrapping_add(i)).collect(),
            next_episode: vec![0; num_envs],
            episode: vec![0; num_envs],
            needs_reset: vec![false; num_envs],
            action: ActionState::new(num_envs)?,
            residual_pid,
            residual_adrc,
            integral: vec![0.0; n],
            gyro_bias: vec![0.0; n],
            gyro_filter: vec![FilterState::default(); n],
            gyro_ring: filled(n * gyro.slots(), 0.0)?,
            gyro,
            amplifier,
            obs: vec![0.0; num_envs * obs_dim],
            final_obs: vec![0.0; num_envs * obs_dim],
            reward: vec![0.0; num_envs],
            cost: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            ended: vec![false; num_envs],
            numerical_fault: vec![false; num_envs],
            normalized_error: vec![0.0; n],
            breach: vec![false; n],
            overrides: overrides::Overrides::default(),
        })
    }

    /// Starts new episodes where `mask` is true (all if `None`). With `seeds` (one per
    /// instance) those instances are reseeded and their episode counters restart; without,
    /// each draws its next episode.
    pub fn reset(&mut self, seeds: Option<&[u64]>, mask: Option<&[bool]>) -> Result<()> {
        let n = self.num_envs();
        if let Some(s) = seeds {
            if s.len() != n {
                return Err(shape("seeds", n, s.len()));
            }
        }
        if let Some(m) = mask {
            if m.len() != n {
                return Err(shape("reset_mask", n, m.len()));
            }
        }
        for env in 0..n {
            if mask.is_some_and(|m| !m[env]) {
                continue;
            }
            if let Some(s) = seeds {
                self.seeds[env] = s[env];
                self.next_episode[env] = 0;
            }
            self.restart(env)?;
            self.ended[env] = false;
        }
        Ok(())
    }

    /// One control period for every instance. `actions` are `2 * num_envs` normalized
    /// actions, f64 or f32 (widened exactly: the same values give the same bits either
    /// way), clipped to [-1, 1] and turned into voltages as [`crate::task::action`] says (by
    /// default scaled by `u_max`). A non-finite action is an error and no instance advances.
    pub fn step<A: Copy + Into<f64> + Sync>(&mut self, actions: &[A]) -> Result<()> {
        self.step_into(actions, None)
    }

    /// [`EnvBatch::step`], also writing a copy of every output into `copy` (whose slices
    /// must have the lengths of the batch's buffers). Each worker copies the instances it
    /// stepped while they are in its cache, so the copies cost little and run in parallel;
    /// the instances restarted after the dispatch are copied again once they are.
    pub fn step_into<A: Copy + Into<f64> + Sync>(
        &mut self,
        actions: &[A],
        mut copy: Option<StepCopy<'_>>,
    ) -> Result<()> {
        let n = self.num_envs();
        ensure_len("action", actions, &[n, AXES])?;
        if let Some(c) = &copy {
            c.check(n, self.obs_dim)?;
        }
        // A read-only pass before anything moves (it vectorizes, see `ensure_finite`): the
        // action pass itself runs inside the dispatch, where an error could no longer stop
        // the chunks already stepped.
        ensure_finite("action", actions)?;
        let pass = ActionPass {
            scenario: &self.scenario,
            residual_pid: self.residual_pid.as_ref(),
            residual_adrc: self.residual_adrc.as_ref(),
            amplifier: self.amplifier.as_ref(),
            next_step: self.autoreset == AutoresetMode::NextStep,
            obs_dim: self.obs_dim,
        };
        let needs_reset = &self.needs_reset;
        let action = self.action.shared();
        let finish = finish!(self);
        let d = self.obs_dim;
        let obs = DisjointMut::new(&mut self.obs);
        let integral = DisjointMut::new(&mut self.integral);
        let gyro_filter = DisjointMut::new(&mut self.gyro_filter);
        let gyro_ring = DisjointMut::new(&mut self.gyro_ring);
        let slots = self.gyro.slots();
        let normalized_error = DisjointMut::new(&mut self.normalized_error);
        let breach = DisjointMut::new(&mut self.breach);
        let reward = DisjointMut::new(&mut self.reward);
        let cost = DisjointMut::new(&mut self.cost);
        let terminated = DisjointMut::new(&mut self.terminated);
        let truncated = DisjointMut::new(&mut self.truncated);
        let numerical_fault = DisjointMut::new(&mut self.numerical_fault);
        let ended = DisjointMut::new(&mut self.ended);
        let shared_copy = copy.as_mut().map(SharedStepCopy::new);
        // Each chunk's actions are turned into voltages, stepped and their outputs written
        // by one worker, in one dispatch.
        self.sim.step_chunks(|chunk| {
            let envs = chunk.envs();
            let axes = AXES * envs.start..AXES * envs.end;
            // SAFETY: the batch hands each chunk of instances to exactly one worker, so
            // these ranges never overlap between concurrent calls.
            let (mut act, mut out) = unsafe {
                (
                    action.chunk(envs.clone()),
                    StepOutputs {
                        obs: obs.range(d * envs.start..d * envs.end),
                        gyro: GyroMemory {
                            filter: gyro_filter.range(axes.clone()),
                            ring: gyro_ring.range(slots * axes.start..slots * axes.end),
                        },
                        normalized_error: normalized_error.range(axes.clone()),
                        integral: integral.range(axes.clone()),
                        breach: breach.range(axes.clone()),
                        reward: reward.range(envs.clone()),
                        cost: cost.range(envs.clone()),
                        terminated: terminated.range(envs.clone()),
                        truncated: truncated.range(envs.clone()),
                        numerical_fault: numerical_fault.range(envs.clone()),
                        ended: ended.range(envs.clone()),
                    },
                )
            };
            pass.run(
                &actions[axes],
                &needs_reset[envs.clone()],
                out.obs,
                &mut act,
            );
            let view = chunk.step(act.voltage, Some(act.active));
            finish.run(&view, &act, &mut out);
            if let Some(c) = &shared_copy {
                // SAFETY: as above, this chunk's instances are this worker's alone.
                unsafe { c.chunk(envs, d) }.fill(Outputs {
                    obs: out.obs,
                    reward: out.reward,
                    cost: out.cost,
                    terminated: out.terminated,
                    truncated: out.truncated,
                    numerical_fault: out.numerical_fault,
                    normalized_error: out.normalized_error,
                    breach: out.breach,
                    param_scale: view.param_scale,
                });
            }
        });
        // Episode starts change the simulator's per-instance parameters: one at a time.
        let mut from = 0;
        while let Some(env) = next_to_settle(&self.action.active, &self.ended, from) {
            from = env + 1;
            if !self.action.active[env] {
                self.restart(env)?;
            } else {
                match self.autoreset {
                    AutoresetMode::NextStep => {
                        self.needs_reset[env] = true;
                        continue;
                    }
                    AutoresetMode::SameStep => {
                        let r = env * self.obs_dim..(env + 1) * self.obs_dim;
                        self.final_obs[r.clone()].copy_from_slice(&self.obs[r]);
                        self.begin_episode(env)?;
                    }
                }
            }
            if let Some(c) = copy.as_mut() {
                c.rows(env..env + 1, self.obs_dim)
                    .fill(self.outputs(env..env + 1));
            }
        }
        Ok(())
    }

    /// The outputs of instances `envs`.
    fn outputs(&self, envs: Range<usize>) -> Outputs<'_> {
        let axes = AXES * envs.start..AXES * envs.end;
        let d = self.obs_dim;
        Outputs {
            obs: &self.obs[d * envs.start..d * envs.end],
            reward: &self.reward[envs.clone()],
            cost: &self.cost[envs.clone()],
            terminated: &self.terminated[envs.clone()],
            truncated: &self.truncated[envs.clone()],
            numerical_fault: &self.numerical_fault[envs],
            normalized_error: &self.normalized_error[axes.clone()],
            breach: &self.breach[axes.clone()],
            param_scale: ParamScale::ALL.map(|w| &self.sim.param_scale(w)[axes.clone()]),
        }
    }

    fn restart(&mut self, env: usize) -> Result<()> {
        self.begin_episode(env)?;
        self.needs_reset[env] = false;
        self.reward[env] = 0.0;
        self.cost[env] = 0.0;
        self.terminated[env] = false;
        self.truncated[env] = false;
        // A first observation that would be a fault in a step is flagged here too (the
        // reset's info), and the instance's first step ends the episode.
        let d = self.obs_dim;
        self.numerical_fault[env] = observation_faulted(&self.obs[env * d..(env + 1) * d]);
        self.write_errors(env);
        Ok(())
    }

    /// Draws the next episode of `env` and resets its state; writes its first observation.
    fn begin_episode(&mut self, env: usize) -> Result<()> {
        let k = self.next_episode[env];
        self.next_episode[env] += 1;
        self.episode[env] = k;
        let seed = self.seeds[env];
        let s = &self.scenario;
        let scales = perturbation::scales(seed, s.perturbation, STREAM_SCALES, k);
        let scales = self.overrides.scales(env).unwrap_or(scales);
        self.sim.set_env_scales(env, scales)?;
        if s.coupling == Coupling::Gimbal {
            let draw = |what: u64, i: u64| uniform(seed, &[STREAM_CARRIER, k, i, what]);
            let body: [[Sinusoid; 1]; 3] = std::array::from_fn(|i| {
                [Sinusoid {
                    amplitude: s.carrier_amplitude[i].at(draw(0, i as u64)),
                    omega: s.carrier_omega[i].at(draw(1, i as u64)),
                    phase: s.carrier_phase[i].at(draw(2, i as u64)),
                }]
            });
            self.sim.set_carrier(env, body.each_ref().map(|b| &b[..]))?;
            let pose = |i: u64| uniform(seed, &[STREAM_POSE, k, i]);
            let angle = [s.elevation.at(pose(0)), s.azimuth.at(pose(1))];
            self.sim.set_initial_angle(env, angle)?;
        }
        // One reference per instance (both axes track it); the draws are made whether or
        // not the scenario draws, so the stream of one key never depends on another key.
        let draw = |what: u64| uniform(seed, &[STREAM_REFERENCE, k, what]);
        self.reference_draws[2 * env] = s.reference_frequency.at(draw(0));
        self.reference_draws[2 * env + 1] = s.reference_phase.at(draw(1));
        if let Some(fixed) = self.overrides.reference(env) {
            self.reference_draws[2 * env..2 * env + 2].copy_from_slice(&fixed);
        }
        for axis in (0..AXES).filter(|_| s.coupling == Coupling::None) {
            let draw = |what: u64| uniform(seed, &[STREAM_DISTURBANCE, k, axis as u64, what]);
            let component = Sinusoid {
                amplitude: s.disturbance_amplitude.at(draw(0)),
                omega: s.disturbance_omega.at(draw(1)),
                phase: s.disturbance_phase.at(draw(2)),
            };
            let component = self.overrides.disturbance(env, axis).unwrap_or(component);
            self.sim.set_axis_disturbance(env, axis, &[component])?;
        }
        self.sim.reset_env(env);
        for axis in 0..AXES {
            let u = uniform(seed, &[STREAM_GYRO_BIAS, k, axis as u64]);
            self.gyro_bias[env * AXES + axis] = self.scenario.gyro_bias.at(u);
        }
        self.action.reset_env(env);
        self.integral[env * AXES..(env + 1) * AXES].fill(0.0);
        self.write_obs(env);
        Ok(())
    }

    /// True normalized errors and breach flags of `env` at its current time.
    fn write_errors(&mut self, env: usize) {
        let t = self.sim.time()[env];
        let point = TaskPoint::at(&self.reference_of(env), &self.envelope, t);
        let r = env * AXES..(env + 1) * AXES;
        point.errors(
            &self.sim.rate()[r.clone()],
            &mut self.normalized_error[r.clone()],
            &mut self.breach[r],
        );
    }

    /// The first observation of `env`'s episode (see [`Finish::observe`]).
    fn write_obs(&mut self, env: usize) {
        let t = self.sim.time()[env];
        let point = TaskPoint::at(&self.reference_of(env), &self.envelope, t);
        let finish = finish!(self);
        let d = self.obs_dim;
        let view = self.sim.view();
        let integral = &mut self.integral[env * AXES..(env + 1) * AXES];
        let o = &mut self.obs[env * d..(env + 1) * d];
        let mut gyro = GyroMemory {
            filter: &mut self.gyro_filter,
            ring: &mut self.gyro_ring,
        };
        let command = &self.action.command[env * AXES..(env + 1) * AXES];
        finish.observe(&view, env, &point, o, command, integral, &mut gyro);
    }

    /// Number of instances.
    pub fn num_envs(&self) -> usize {
        self.sim.num_envs()
    }
    /// Length of one observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// The `(low, high)` float32 bounds of one observation ([`observation::bounds`]):
    /// time up to one period past the episode's end.
    pub fn observation_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let time_limit = (self.episode_steps() + 1) as f64 * self.scenario.dt;
        let amplitude = self.scenario.reference_amplitude;
        observation::bounds(&self.envelope, amplitude, time_limit, self.obs_dim)
    }
    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    /// The task envelope.
    pub fn envelope(&self) -> Envelope {
        self.envelope
    }
    /// The rate reference of a scenario whose reference is fixed (see
    /// [`Self::reference_of`] for a drawn one).
    pub fn reference(&self) -> Reference {
        self.reference
    }
    /// The rate reference of instance `env`'s current episode.
    pub fn reference_of(&self, env: usize) -> Reference {
        if self.scenario.reference_is_drawn() {
            let (f, phase) = (
                self.reference_draws[2 * env],
                self.reference_draws[2 * env + 1],
            );
            self.reference.with_timing(f, phase)
        } else {
            self.reference
        }
    }
    /// The reference frequency (Hz) and phase (rad) of each instance's current episode,
    /// two values per instance (`num_envs × 2`, row-major).
    pub fn reference_draws(&self) -> &[f64] {
        &self.reference_draws
    }
    /// Control periods per episode.
    pub fn episode_steps(&self) -> u64 {
        self.episode_steps
    }
    /// The autoreset mode.
    pub fn autoreset_mode(&self) -> AutoresetMode {
        self.autoreset
    }
    /// The underlying simulator.
    pub fn sim(&self) -> &Batch {
        &self.sim
    }
    /// Observations, `num_envs × obs_dim`, row-major.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    /// Final observations of the episodes that ended this step (SameStep mode; rows where
    /// [`EnvBatch::ended`] is true are meaningful).
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }
    /// Rewards of this step.
    pub fn reward(&self) -> &[f64] {
        &self.reward
    }
    /// Voltages applied this step per `(env, axis)`, V (0 where an instance only restarted).
    pub fn voltage(&self) -> &[f64] {
        &self.action.voltage
    }
    /// Envelope breaches this step (0, 1 or 2 axes).
    pub fn cost(&self) -> &[f64] {
        &self.cost
    }
    /// Episode ended by a breach (`terminate_on_breach`).
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }
    /// Episode ended by the time limit or a numerical fault.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }
    /// Episode ended this step (terminated or truncated).
    pub fn ended(&self) -> &[bool] {
        &self.ended
    }
    /// How many instances' episodes ended this step (the true entries of [`Self::ended`]).
    pub fn num_ended(&self) -> usize {
        self.ended.iter().filter(|&&e| e).count()
    }
    /// The state left physical bounds or turned non-finite this step.
    pub fn numerical_fault(&self) -> &[bool] {
        &self.numerical_fault
    }
    /// True e1 / (δ1 h1(t)) per `(env, axis)` after this step.
    pub fn normalized_error(&self) -> &[f64] {
        &self.normalized_error
    }
    /// Whether each `(env, axis)` is outside its envelope after this step.
    pub fn breach(&self) -> &[bool] {
        &self.breach
    }
    /// Index of each instance's current episode since its last seeding.
    pub fn episode(&self) -> &[u64] {
        &self.episode
    }
    /// Current seed of each instance.
    pub fn seeds(&self) -> &[u64] {
        &self.seeds
    }
    /// Multipliers of the current episode, per `(env, axis)`.
    pub fn param_scale(&self, which: ParamScale) -> &[f64] {
        self.sim.param_scale(which)
    }
}

/// The `Finish` of an `EnvBatch`, built from borrows of its fields (not by a method on
/// it), so that its output buffers can be borrowed mutably beside it.
macro_rules! finish {
    ($env:expr) => {
        Finish {
            scenario: &$env.scenario,
            envelope: &$env.envelope,
            reference: &$env.reference,
            reference_draws: $env
                .scenario
                .reference_is_drawn()
                .then_some(&$env.reference_draws[..]),
            episode_steps: $env.episode_steps,
            seeds: &$env.seeds,
            episode: &$env.episode,
            gyro: &$env.gyro,
            gyro_bias: &$env.gyro_bias,
        }
    };
}
use finish;

fn shape(name: &str, n: usize, got: usize) -> GimbalError {
    GimbalError::Shape {
        name: name.into(),
        expected: format!("({n},) = {n} values"),
        got: format!("{got} values"),
    }
}

/// The first instance from `from` on that sat this step out (`active` false: it restarts)
/// or ended in it: what the calling thread settles after the dispatch, while the helpers
/// wait. A step ends or restarts few instances (about num_envs / episode_steps), so the
/// search reads eight flags per word (a `bool` is one byte, 0 or 1), not one at a time.
fn next_to_settle(active: &[bool], ended: &[bool], from: usize) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    let word = |flags: &[bool; 8]| u64::from_le_bytes(flags.map(u8::from));
    let mut i = from;
    while let (Some(a), Some(e)) = (
        active.get(i..).and_then(<[bool]>::first_chunk::<8>),
        ended.get(i..).and_then(<[bool]>::first_chunk::<8>),
    ) {
        let flagged = (word(a) ^ ONES) | word(e);
        if flagged != 0 {
            // Little-endian: instance i + k is byte k.
            return Some(i + flagged.trailing_zeros() as usize / 8);
        }
        i += 8;
    }
    (i..active.len().min(ended.len())).find(|&j| !active[j] || ended[j])
}

#[cfg(test)]
mod tests {
    use super::next_to_settle;

    #[test]
    fn next_to_settle_finds_every_flagged_instance_in_order() {
        // Lengths around the word size, flags at the edges of words and in the tail.
        for n in [0, 1, 7, 8, 9, 16, 23, 64, 67] {
            for seed in 0..40u64 {
                let bit =
                    |k: usize, salt: u64| (seed * 7 + salt * 13 + k as u64 * 5).is_multiple_of(11);
                let active: Vec<bool> = (0..n).map(|k| !bit(k, 1)).collect();
                let ended: Vec<bool> = (0..n).map(|k| bit(k, 2)).collect();
                let expected: Vec<usize> = (0..n).filter(|&k| !active[k] || ended[k]).collect();
                let mut found = Vec::new();
                let mut from = 0;
                while let Some(k) = next_to_settle(&active, &ended, from) {
                    found.push(k);
                    from = k + 1;
                }
                assert_eq!(found, expected, "n {n}, seed {seed}");
            }
        }
        assert_eq!(next_to_settle(&[true; 8], &[false; 8], 9), None);
    }
}
