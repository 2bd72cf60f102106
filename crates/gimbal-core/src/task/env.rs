//! The batched task: a [`Batch`] of gimbals plus a [`Scenario`], with per-episode
//! randomization, observations, rewards, envelope costs, time limits and autoreset.
//!
//! The batch owns each instance's episode lifecycle (the model is envpool's `env.h`): it
//! refuses to step an instance that was never reset, runs Gymnasium's three autoreset
//! modes ([`AutoresetMode`]) and keeps the final observation and multipliers of an episode
//! that a same-step autoreset replaced. The Python environments keep no lifecycle state:
//! they read this one.
//!
//! The Gymnasium single and vector environments and the SB3 VecEnv are thin Python views
//! of this struct: each of their steps is one call to [`EnvBatch::step`], which writes into
//! preallocated buffers.
//!
//! The action of each axis becomes a voltage in the stages of [`crate::task::action`]
//! (clip, absolute or increment command, optional residual PID or ADRC, amplifier). What
//! each episode draws is in `task::episode`, the buffers a step writes in
//! `task::outputs`, the pass after the physics in `task::finish`.

use crate::error::{ensure_finite, ensure_len, GimbalError, Result};
use crate::law::adrc::AdrcParams;
use crate::law::pid::PidParams;
use crate::parallel::Parallelism;
use crate::physics::batch::{Batch, AXES};
use crate::physics::params::ParamScale;
use crate::task::action::{ActionPass, ActionState};
use crate::task::envelope::Envelope;
use crate::task::episode::Episodes;
use crate::task::finish::{observation_faulted, GyroMemory, TaskPoint};
use crate::task::observation;
use crate::task::outputs::OutputBuffers;
use crate::task::reference::Reference;
use crate::task::scenario::{Coupling, Residual, Scenario};
use crate::task::sensor::Amplifier;
use crate::task::step_copy::{Outputs, SharedStepCopy, StepCopy};

mod overrides;

/// What happens to an instance whose episode ended (Gymnasium's autoreset modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the end resets it, ignoring that step's action and returning the
    /// first observation with reward 0 (Gymnasium's default).
    NextStep,
    /// The ending step resets it at once; the final observation and multipliers are kept
    /// in [`EnvBatch::final_obs`] and [`EnvBatch::final_param_scale`].
    SameStep,
    /// An ended instance stays ended until [`EnvBatch::reset`] restarts it: a step while
    /// any instance is ended is refused ([`GimbalError::ResetNeeded`]) and nothing
    /// advances.
    Disabled,
}

/// A batch of task environments.
#[derive(Debug)]
pub struct EnvBatch {
    sim: Batch,
    /// The scenario and each instance's episode draws.
    episodes: Episodes,
    obs_dim: usize,
    autoreset: AutoresetMode,
    /// Per instance: its episode ended and it was not reset since (next-step autoreset
    /// restarts it on the next step; disabled autoreset refuses to step).
    needs_reset: Vec<bool>,
    /// Per instance: it was never reset (it cannot step).
    unstarted: Vec<bool>,
    /// The first of them, kept by `reset` so that a step need not search.
    first_unstarted: Option<usize>,
    /// How many instances the last step only restarted (next-step autoreset).
    num_restarted: usize,
    action: ActionState,
    residual_pid: Option<PidParams>,
    residual_adrc: Option<AdrcParams>,
    /// The observer behind `adrc_states` where no residual ADRC runs.
    adrc_observer: Option<AdrcParams>,
    amplifier: Option<Amplifier>,
    /// Everything a step writes.
    out: OutputBuffers,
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
        let amplifier = scenario.amplifier();
        let residual_pid =
            (scenario.residual == Residual::Pid).then(|| scenario.residual_controller());
        let residual_adrc =
            (scenario.residual == Residual::Adrc).then(|| scenario.residual_adrc_controller());
        let adrc_observer = (scenario.adrc_states && scenario.residual != Residual::Adrc)
            .then(|| scenario.residual_adrc_controller());
        let out = OutputBuffers::new(num_envs, obs_dim, scenario.gyro().slots())?;
        Ok(Self {
            episodes: Episodes::new(scenario, num_envs, seed),
            sim,
            obs_dim,
            autoreset,
            needs_reset: vec![false; num_envs],
            unstarted: vec![true; num_envs],
            first_unstarted: (num_envs > 0).then_some(0),
            num_restarted: 0,
            action: ActionState::new(num_envs)?,
            residual_pid,
            residual_adrc,
            adrc_observer,
            amplifier,
            out,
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
                self.episodes.reseed(env, s[env]);
            }
            self.restart(env)?;
            self.out.ended[env] = false;
            self.unstarted[env] = false;
        }
        self.first_unstarted = self.unstarted.iter().position(|&u| u);
        Ok(())
    }

    /// An error unless every instance can step: each was reset at least once, and (with
    /// [`AutoresetMode::Disabled`]) none has an ended episode that no reset restarted.
    /// [`EnvBatch::step`] checks this first.
    pub fn ensure_ready(&self) -> Result<()> {
        if let Some(i) = self.first_unstarted {
            return Err(GimbalError::ResetNeeded(format!(
                "step: instance {i} has never been reset; call reset() first"
            )));
        }
        if self.autoreset == AutoresetMode::Disabled && self.needs_reset.contains(&true) {
            let ended: Vec<usize> = (0..self.num_envs())
                .filter(|&i| self.needs_reset[i])
                .collect();
            return Err(GimbalError::ResetNeeded(format!(
                "step: autoreset is disabled and instances {ended:?} ended; reset them (a \
                 reset with a mask restarts only those) before stepping"
            )));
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
        self.ensure_ready()?;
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
            scenario: &self.episodes.scenario,
            residual_pid: self.residual_pid.as_ref(),
            residual_adrc: self.residual_adrc.as_ref(),
            adrc_observer: self.adrc_observer.as_ref(),
            amplifier: self.amplifier.as_ref(),
            next_step: self.autoreset == AutoresetMode::NextStep,
            obs_dim: self.obs_dim,
        };
        let needs_reset = &self.needs_reset;
        let action = self.action.shared();
        let finish = self.episodes.finish();
        let d = self.obs_dim;
        let outputs = self.out.shared(d, self.episodes.gyro.slots());
        let shared_copy = copy.as_mut().map(SharedStepCopy::new);
        // Each chunk's actions are turned into voltages, stepped and their outputs written
        // by one worker, in one dispatch.
        self.sim.step_chunks(|chunk| {
            let envs = chunk.envs();
            let axes = AXES * envs.start..AXES * envs.end;
            // SAFETY: the batch hands each chunk of instances to exactly one worker, so
            // these ranges never overlap between concurrent calls.
            let (mut act, mut out) =
                unsafe { (action.chunk(envs.clone()), outputs.chunk(envs.clone())) };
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
        self.num_restarted = 0;
        while let Some(env) = next_to_settle(&self.action.active, &self.out.ended, from) {
            from = env + 1;
            if !self.action.active[env] {
                self.restart(env)?;
                self.num_restarted += 1;
            } else {
                match self.autoreset {
                    AutoresetMode::NextStep | AutoresetMode::Disabled => {
                        self.needs_reset[env] = true;
                        continue;
                    }
                    AutoresetMode::SameStep => {
                        let r = env * self.obs_dim..(env + 1) * self.obs_dim;
                        self.out.final_obs[r.clone()].copy_from_slice(&self.out.obs[r]);
                        let axes = env * AXES..(env + 1) * AXES;
                        for which in ParamScale::ALL {
                            let scale = &self.sim.param_scale(which)[axes.clone()];
                            self.out.final_param_scale[which as usize][axes.clone()]
                                .copy_from_slice(scale);
                        }
                        self.begin_episode(env)?;
                    }
                }
            }
            if let Some(c) = copy.as_mut() {
                c.rows(env..env + 1, self.obs_dim).fill(self.out.outputs(
                    env..env + 1,
                    self.obs_dim,
                    &self.sim,
                ));
            }
        }
        Ok(())
    }

    fn restart(&mut self, env: usize) -> Result<()> {
        self.begin_episode(env)?;
        self.needs_reset[env] = false;
        let out = &mut self.out;
        out.reward[env] = 0.0;
        out.cost[env] = 0.0;
        out.terminated[env] = false;
        out.truncated[env] = false;
        // A first observation that would be a fault in a step is flagged here too (the
        // reset's info), and the instance's first step ends the episode.
        out.numerical_fault[env] = out.start_fault[env];
        self.write_errors(env);
        Ok(())
    }

    /// Draws the next episode of `env` and resets its state; writes its first observation.
    fn begin_episode(&mut self, env: usize) -> Result<()> {
        self.episodes.draw_next(env, &mut self.sim)?;
        self.sim.reset_env(env);
        self.action.reset_env(env);
        self.out.integral[env * AXES..(env + 1) * AXES].fill(0.0);
        self.write_obs(env);
        let d = self.obs_dim;
        self.out.start_fault[env] = observation_faulted(&self.out.obs[env * d..(env + 1) * d]);
        Ok(())
    }

    /// True normalized errors and breach flags of `env` at its current time.
    fn write_errors(&mut self, env: usize) {
        let t = self.sim.time()[env];
        let point = TaskPoint::at(&self.reference_of(env), &self.episodes.envelope, t);
        let r = env * AXES..(env + 1) * AXES;
        point.errors(
            &self.sim.rate()[r.clone()],
            &mut self.out.normalized_error[r.clone()],
            &mut self.out.breach[r],
        );
    }

    /// The first observation of `env`'s episode (see [`Finish::observe`]).
    fn write_obs(&mut self, env: usize) {
        let t = self.sim.time()[env];
        let point = TaskPoint::at(&self.reference_of(env), &self.episodes.envelope, t);
        let finish = self.episodes.finish();
        let d = self.obs_dim;
        let view = self.sim.view();
        let out = &mut self.out;
        let integral = &mut out.integral[env * AXES..(env + 1) * AXES];
        let o = &mut out.obs[env * d..(env + 1) * d];
        let mut gyro = GyroMemory {
            filter: &mut out.gyro_filter,
            relative: &mut out.relative_filter,
            ring: &mut out.gyro_ring,
        };
        let axes = env * AXES..(env + 1) * AXES;
        let (command, adrc) = (&self.action.command[axes.clone()], &self.action.adrc[axes]);
        finish.observe(&view, env, &point, o, command, integral, adrc, &mut gyro);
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
        let time_limit = (self.episode_steps() + 1) as f64 * self.episodes.scenario.dt;
        let amplitude = self.episodes.scenario.reference_amplitude;
        let layout = self.episodes.scenario.obs_layout();
        observation::bounds(&self.episodes.envelope, amplitude, time_limit, &layout)
    }
    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.episodes.scenario
    }
    /// The task envelope.
    pub fn envelope(&self) -> Envelope {
        self.episodes.envelope
    }
    /// The rate reference of a scenario whose reference is fixed (see
    /// [`Self::reference_of`] for a drawn one).
    pub fn reference(&self) -> Reference {
        self.episodes.reference
    }
    /// The rate reference of instance `env`'s current episode.
    pub fn reference_of(&self, env: usize) -> Reference {
        self.episodes.reference_of(env)
    }
    /// The reference frequency (Hz) and phase (rad) of each instance's current episode,
    /// two values per instance (`num_envs × 2`, row-major).
    pub fn reference_draws(&self) -> &[f64] {
        &self.episodes.reference_draws
    }
    /// Control periods per episode.
    pub fn episode_steps(&self) -> u64 {
        self.episodes.episode_steps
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
        &self.out.obs
    }
    /// Final observations of the episodes that ended this step (SameStep mode; rows where
    /// [`EnvBatch::ended`] is true are meaningful).
    pub fn final_obs(&self) -> &[f32] {
        &self.out.final_obs
    }
    /// The multipliers of the episodes that ended this step, per `(env, axis)` (SameStep
    /// mode, where [`EnvBatch::param_scale`] already holds the next episode's; entries of
    /// instances where [`EnvBatch::ended`] is true are meaningful).
    pub fn final_param_scale(&self, which: ParamScale) -> &[f64] {
        &self.out.final_param_scale[which as usize]
    }
    /// Whether every instance was reset at least once.
    pub fn started(&self) -> bool {
        self.first_unstarted.is_none()
    }
    /// Per instance: it stepped in the last step (false where next-step autoreset only
    /// restarted it, ignoring its action).
    pub fn stepped(&self) -> &[bool] {
        &self.action.active
    }
    /// How many instances the last step only restarted (the false entries of
    /// [`Self::stepped`]).
    pub fn num_restarted(&self) -> usize {
        self.num_restarted
    }
    /// Rewards of this step.
    pub fn reward(&self) -> &[f64] {
        &self.out.reward
    }
    /// Voltages applied this step per `(env, axis)`, V (0 where an instance only restarted).
    pub fn voltage(&self) -> &[f64] {
        &self.action.voltage
    }
    /// Envelope breaches this step (0, 1 or 2 axes).
    pub fn cost(&self) -> &[f64] {
        &self.out.cost
    }
    /// Episode ended by a breach (`terminate_on_breach`).
    pub fn terminated(&self) -> &[bool] {
        &self.out.terminated
    }
    /// Episode ended by the time limit or a numerical fault.
    pub fn truncated(&self) -> &[bool] {
        &self.out.truncated
    }
    /// Episode ended this step (terminated or truncated).
    pub fn ended(&self) -> &[bool] {
        &self.out.ended
    }
    /// How many instances' episodes ended this step (the true entries of [`Self::ended`]).
    pub fn num_ended(&self) -> usize {
        self.out.ended.iter().filter(|&&e| e).count()
    }
    /// The state left physical bounds or turned non-finite this step.
    pub fn numerical_fault(&self) -> &[bool] {
        &self.out.numerical_fault
    }
    /// Per instance: its current episode's first observation is a numerical fault (a
    /// non-finite field or a measured rate beyond the state bound), so its first step
    /// will end the episode. Set at every episode start: an explicit reset and both
    /// autoresets (in same-step mode, [`Self::numerical_fault`] keeps the ended step's
    /// flag and this one holds the new episode's).
    pub fn start_fault(&self) -> &[bool] {
        &self.out.start_fault
    }
    /// True e1 / (δ1 h1(t)) per `(env, axis)` after this step.
    pub fn normalized_error(&self) -> &[f64] {
        &self.out.normalized_error
    }
    /// Whether each `(env, axis)` is outside its envelope after this step.
    pub fn breach(&self) -> &[bool] {
        &self.out.breach
    }
    /// Index of each instance's current episode since its last seeding.
    pub fn episode(&self) -> &[u64] {
        &self.episodes.episode
    }
    /// Current seed of each instance.
    pub fn seeds(&self) -> &[u64] {
        &self.episodes.seeds
    }
    /// Multipliers of the current episode, per `(env, axis)`.
    pub fn param_scale(&self, which: ParamScale) -> &[f64] {
        self.sim.param_scale(which)
    }
}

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
