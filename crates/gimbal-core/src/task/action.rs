//! The action pass of the task: the action of each axis becomes a voltage in three stages,
//! each a scenario option:
//!
//! 1. it is clipped to [-1, 1], giving a;
//! 2. the normalized command c is a (`action_mode = "absolute"`), or
//!    clip(c_prev + `increment_scale` a, -1, 1) (`"increment"`, c = 0 at reset);
//! 3. the normalized voltage is c (`residual = "none"`), or
//!    clip(u_PID / u_max + `residual_scale` c, -1, 1) (`"pid"`), where u_PID is the
//!    `residual_pid` controller's output on the rate error of the observation the agent
//!    acted on, with the law and state of [`crate::law::pid`] (the PID policy's), reset
//!    with the episode; or the same with u_ADRC (`"adrc"`), the `residual_adrc`
//!    controller's output on the observation's measured rate and reference with the law
//!    and state of [`crate::law::adrc`] (the ADRC policy's), whose observer is then fed
//!    the voltage applied (residual and amplifier included), not its own output.
//!
//! The voltage is that times u_max, through the scenario's amplifier (dead zone and slew
//! limit, [`crate::task::sensor`]; ideal by default). The effort penalty of the reward is
//! on the normalized applied voltage, so returns stay comparable across these options;
//! the observation's `previous_action` is c.
//!
//! Actions arrive as f64 or f32 and are widened to f64 element by element as the pass reads
//! them, so an f32 action gives exactly the bits of the same value passed as f64. The pass
//! runs per chunk of instances, on the worker that then steps that chunk.

use std::ops::Range;

use crate::error::Result;
use crate::law::adrc::{AdrcParams, AdrcState};
use crate::law::pid::{PidParams, PidState};
use crate::parallel::DisjointMut;
use crate::physics::batch::{filled, AXES};
use crate::task::observation::{self, AxisField};
use crate::task::scenario::{ActionMode, Scenario};
use crate::task::sensor::Amplifier;

/// What the action pass keeps: per `(env, axis)` unless said otherwise.
#[derive(Debug)]
pub(crate) struct ActionState {
    /// The agent's normalized commands c (observed as `previous_action`; 0 at reset).
    pub(crate) command: Vec<f64>,
    /// The residual PID's state.
    pub(crate) pid: Vec<PidState>,
    /// The residual ADRC's state.
    pub(crate) adrc: Vec<AdrcState>,
    /// The amplifier's last output, V (0 at an episode's start).
    pub(crate) amplifier_output: Vec<f64>,
    /// The normalized voltages u / u_max of this step (what the effort penalty weighs).
    pub(crate) applied: Vec<f64>,
    /// The voltages of this step, V (0 where an instance only restarted).
    pub(crate) voltage: Vec<f64>,
    /// Per instance: it steps this period (false where it only restarts).
    pub(crate) active: Vec<bool>,
}

impl ActionState {
    /// The state of `num_envs` instances at their episodes' start.
    pub(crate) fn new(num_envs: usize) -> Result<Self> {
        let n = AXES * num_envs;
        Ok(Self {
            command: filled(n, 0.0)?,
            pid: filled(n, PidState::default())?,
            adrc: filled(n, AdrcState::default())?,
            amplifier_output: filled(n, 0.0)?,
            applied: filled(n, 0.0)?,
            voltage: filled(n, 0.0)?,
            active: filled(num_envs, true)?,
        })
    }

    /// Puts instance `env` at its episode's start.
    pub(crate) fn reset_env(&mut self, env: usize) {
        for i in AXES * env..AXES * (env + 1) {
            self.amplifier_output[i] = 0.0;
            self.command[i] = 0.0;
            self.applied[i] = 0.0;
            self.pid[i] = PidState::default();
            self.adrc[i] = AdrcState::default();
        }
    }

    /// The state split so that parallel workers take disjoint chunks of it.
    pub(crate) fn shared(&mut self) -> SharedActionState<'_> {
        SharedActionState {
            command: DisjointMut::new(&mut self.command),
            pid: DisjointMut::new(&mut self.pid),
            adrc: DisjointMut::new(&mut self.adrc),
            amplifier_output: DisjointMut::new(&mut self.amplifier_output),
            applied: DisjointMut::new(&mut self.applied),
            voltage: DisjointMut::new(&mut self.voltage),
            active: DisjointMut::new(&mut self.active),
        }
    }
}

/// [`ActionState`] shared by the workers of one step.
pub(crate) struct SharedActionState<'a> {
    command: DisjointMut<'a, f64>,
    pid: DisjointMut<'a, PidState>,
    adrc: DisjointMut<'a, AdrcState>,
    amplifier_output: DisjointMut<'a, f64>,
    applied: DisjointMut<'a, f64>,
    voltage: DisjointMut<'a, f64>,
    active: DisjointMut<'a, bool>,
}

impl<'a> SharedActionState<'a> {
    /// The state of the instances `envs`.
    ///
    /// # Safety
    /// Ranges taken while another is still in use must not overlap.
    pub(crate) unsafe fn chunk(&self, envs: Range<usize>) -> ActionChunk<'a> {
        let axes = AXES * envs.start..AXES * envs.end;
        // SAFETY: the caller's contract.
        unsafe {
            ActionChunk {
                command: self.command.range(axes.clone()),
                pid: self.pid.range(axes.clone()),
                adrc: self.adrc.range(axes.clone()),
                amplifier_output: self.amplifier_output.range(axes.clone()),
                applied: self.applied.range(axes.clone()),
                voltage: self.voltage.range(axes),
                active: self.active.range(envs),
            }
        }
    }
}

/// The [`ActionState`] of a contiguous range of instances, indexed from its first.
pub(crate) struct ActionChunk<'a> {
    pub(crate) command: &'a mut [f64],
    pub(crate) pid: &'a mut [PidState],
    pub(crate) adrc: &'a mut [AdrcState],
    pub(crate) amplifier_output: &'a mut [f64],
    pub(crate) applied: &'a mut [f64],
    pub(crate) voltage: &'a mut [f64],
    pub(crate) active: &'a mut [bool],
}

/// The scenario's action options, as the pass reads them.
pub(crate) struct ActionPass<'a> {
    pub(crate) scenario: &'a Scenario,
    pub(crate) residual_pid: Option<&'a PidParams>,
    pub(crate) residual_adrc: Option<&'a AdrcParams>,
    /// The observer behind the `adrc_states` fields where no residual ADRC runs: fed
    /// like the residual ADRC's, the observation's measured rate and the voltage applied.
    pub(crate) adrc_observer: Option<&'a AdrcParams>,
    pub(crate) amplifier: Option<&'a Amplifier>,
    /// Autoreset in next-step mode: an instance whose episode ended only restarts.
    pub(crate) next_step: bool,
    pub(crate) obs_dim: usize,
}

impl ActionPass<'_> {
    /// Turns the `actions` of one chunk of instances (finite, two per instance) into
    /// voltages, updating `state`: `needs_reset` flags the instances whose episode ended
    /// and `obs` holds the observations the agent acted on, both the chunk's own.
    pub(crate) fn run<A: Copy + Into<f64>>(
        &self,
        actions: &[A],
        needs_reset: &[bool],
        obs: &[f32],
        state: &mut ActionChunk<'_>,
    ) {
        let s = self.scenario;
        let u_max = s.u_max;
        let inv_u_max = 1.0 / u_max;
        let plain = s.action_mode == ActionMode::Absolute
            && self.residual_pid.is_none()
            && self.residual_adrc.is_none()
            && self.adrc_observer.is_none()
            && self.amplifier.is_none();
        if plain && !(self.next_step && needs_reset.iter().any(|&r| r)) {
            // The common case, every instance stepping an absolute command with nothing
            // between it and the motor: the loop below without its branches, which
            // vectorizes (the same operations, so the same bits).
            state.active.fill(true);
            let lanes = state.command.iter_mut().zip(&mut *state.applied);
            for ((&a, (c, applied)), voltage) in actions.iter().zip(lanes).zip(&mut *state.voltage)
            {
                let a = a.into().clamp(-1.0, 1.0);
                (*c, *applied, *voltage) = (a, a, a * u_max);
            }
            return;
        }
        for (i, &a) in actions.iter().enumerate() {
            let e = i / AXES;
            // Next-step autoreset: the step after an episode's end only restarts it.
            let restart = self.next_step && needs_reset[e];
            state.active[e] = !restart;
            let normalized = if restart {
                0.0
            } else {
                let a = a.into().clamp(-1.0, 1.0);
                let c = match s.action_mode {
                    ActionMode::Absolute => a,
                    ActionMode::Increment => {
                        (state.command[i] + s.increment_scale * a).clamp(-1.0, 1.0)
                    }
                };
                state.command[i] = c;
                let o = &obs[e * self.obs_dim..(e + 1) * self.obs_dim];
                let field = |f| f64::from(o[observation::index(i % AXES, f)]);
                let classical = match (self.residual_pid, self.residual_adrc) {
                    (Some(pid), _) => {
                        Some(pid.voltage(&mut state.pid[i], -field(AxisField::RateError), s.dt))
                    }
                    (None, Some(adrc)) => Some(adrc.voltage(
                        &mut state.adrc[i],
                        field(AxisField::Rate),
                        field(AxisField::Reference),
                        s.dt,
                    )),
                    (None, None) => None,
                };
                match classical {
                    None => c,
                    Some(u) => (u * inv_u_max + s.residual_scale * c).clamp(-1.0, 1.0),
                }
            };
            match self.amplifier {
                Some(amp) if !restart => {
                    let u = amp.output(normalized * u_max, state.amplifier_output[i]);
                    state.amplifier_output[i] = u;
                    state.applied[i] = u * inv_u_max;
                    state.voltage[i] = u;
                }
                _ => {
                    state.applied[i] = normalized;
                    state.voltage[i] = normalized * u_max;
                }
            }
            if let (Some(observer), false) = (self.adrc_observer, restart) {
                // The residual ADRC's observer update, without its control.
                let rate = obs[e * self.obs_dim + observation::index(i % AXES, AxisField::Rate)];
                observer.observe(&mut state.adrc[i], f64::from(rate), s.dt);
            }
            if (self.residual_adrc.is_some() || self.adrc_observer.is_some()) && !restart {
                // The observer predicts with the voltage that acted, not the one it asked for.
                state.adrc[i].previous_voltage = state.voltage[i];
            }
        }
    }
}
