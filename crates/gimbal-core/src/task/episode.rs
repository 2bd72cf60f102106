//! What each instance's episodes draw from the scenario: its seed and episode counter, and
//! per episode the plant multipliers, the carrier motion and initial pose (coupled model),
//! the reference timing, the disturbance and the gyro bias.
//!
//! Randomness is counter-based: everything an episode draws is keyed by the instance's
//! seed and its episode index (see [`crate::physics::perturbation::uniform`]), so one seed
//! reproduces a whole run whatever the thread count, and instance `i` of a vector env
//! seeded `[s_0, s_1, …]` equals a single env seeded `s_i`.

use crate::error::Result;
use crate::physics::batch::{Batch, AXES};
use crate::physics::disturbance::Sinusoid;
use crate::physics::perturbation::{self, uniform};
use crate::task::envelope::Envelope;
use crate::task::finish::Finish;
use crate::task::overrides::Overrides;
use crate::task::reference::Reference;
use crate::task::scenario::{Coupling, Scenario};
use crate::task::sensor::Gyro;
use crate::task::streams::{
    STREAM_CARRIER, STREAM_DISTURBANCE, STREAM_GYRO_BIAS, STREAM_POSE, STREAM_REFERENCE,
    STREAM_SCALES,
};

/// The scenario, what the task derives from it, and each instance's episode draws.
#[derive(Debug)]
pub(crate) struct Episodes {
    pub(crate) scenario: Scenario,
    pub(crate) envelope: Envelope,
    pub(crate) reference: Reference,
    /// This episode's reference frequency (Hz) and phase (rad) per instance, two values
    /// each (the scenario's when fixed).
    pub(crate) reference_draws: Vec<f64>,
    pub(crate) episode_steps: u64,
    pub(crate) gyro: Gyro,
    /// The relative-rate sensor (`relative_rate`).
    pub(crate) relative_gyro: Gyro,
    pub(crate) seeds: Vec<u64>,
    pub(crate) next_episode: Vec<u64>,
    pub(crate) episode: Vec<u64>,
    /// This episode's gyro bias per `(env, axis)`, rad/s.
    pub(crate) gyro_bias: Vec<f64>,
    /// Values that replace the draws (`EnvBatch::set_disturbance` and its siblings).
    pub(crate) overrides: Overrides,
}

impl Episodes {
    /// The episodes of `num_envs` instances of `scenario`, instance `i` seeded `seed + i`.
    pub(crate) fn new(scenario: Scenario, num_envs: usize, seed: u64) -> Self {
        Self {
            envelope: scenario.envelope(),
            reference: scenario.rate_reference(),
            reference_draws: vec![0.0; 2 * num_envs],
            episode_steps: scenario.episode_steps(),
            gyro: scenario.gyro(),
            relative_gyro: scenario.relative_rate_gyro(),
            scenario,
            seeds: (0..num_envs as u64).map(|i| seed.wrapping_add(i)).collect(),
            next_episode: vec![0; num_envs],
            episode: vec![0; num_envs],
            gyro_bias: vec![0.0; AXES * num_envs],
            overrides: Overrides::default(),
        }
    }

    /// The post-step pass over these episodes.
    pub(crate) fn finish(&self) -> Finish<'_> {
        Finish {
            scenario: &self.scenario,
            envelope: &self.envelope,
            reference: &self.reference,
            reference_draws: self
                .scenario
                .reference_is_drawn()
                .then_some(&self.reference_draws[..]),
            episode_steps: self.episode_steps,
            seeds: &self.seeds,
            episode: &self.episode,
            gyro: &self.gyro,
            relative_gyro: &self.relative_gyro,
            layout: self.scenario.obs_layout(),
            gyro_bias: &self.gyro_bias,
        }
    }

    /// Reseeds `env` with `seed`: its episode counter restarts.
    pub(crate) fn reseed(&mut self, env: usize, seed: u64) {
        self.seeds[env] = seed;
        self.next_episode[env] = 0;
    }

    /// The rate reference of instance `env`'s current episode.
    pub(crate) fn reference_of(&self, env: usize) -> Reference {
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

    /// Draws the next episode of `env`: its multipliers, carrier motion, pose and
    /// disturbance go into `sim` (whose state the caller then resets), its reference timing
    /// and gyro bias stay here.
    pub(crate) fn draw_next(&mut self, env: usize, sim: &mut Batch) -> Result<()> {
        let k = self.next_episode[env];
        self.next_episode[env] += 1;
        self.episode[env] = k;
        let seed = self.seeds[env];
        let s = &self.scenario;
        let scales = perturbation::scales(seed, s.perturbation, STREAM_SCALES, k);
        let scales = self.overrides.scales(env).unwrap_or(scales);
        sim.set_env_scales(env, scales)?;
        if s.coupling == Coupling::Gimbal {
            let draw = |what: u64, i: u64| uniform(seed, &[STREAM_CARRIER, k, i, what]);
            let body: [[Sinusoid; 1]; 3] = std::array::from_fn(|i| {
                [Sinusoid {
                    amplitude: s.carrier_amplitude[i].at(draw(0, i as u64)),
                    omega: s.carrier_omega[i].at(draw(1, i as u64)),
                    phase: s.carrier_phase[i].at(draw(2, i as u64)),
                }]
            });
            sim.set_carrier(env, body.each_ref().map(|b| &b[..]))?;
            let pose = |i: u64| uniform(seed, &[STREAM_POSE, k, i]);
            let angle = [s.elevation.at(pose(0)), s.azimuth.at(pose(1))];
            sim.set_initial_angle(env, angle)?;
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
            sim.set_axis_disturbance(env, axis, &[component])?;
        }
        for axis in 0..AXES {
            let u = uniform(seed, &[STREAM_GYRO_BIAS, k, axis as u64]);
            self.gyro_bias[env * AXES + axis] = self.scenario.gyro_bias.at(u);
        }
        Ok(())
    }
}
