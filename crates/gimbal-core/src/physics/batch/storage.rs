//! The batch's storage: allocation, the derived arrays kept consistent with parameters
//! and state (coefficients, rotors, friction modes), the mutable per-chunk slices and
//! read-only views of a step, and the dispatch of chunks to the worker pool.

use std::ops::Range;

use super::kernel::StepKernel;
use super::{Batch, AXES};
use crate::parallel::DisjointMut;
use crate::physics::coupled::store::{CoupledChunk, CoupledInputs, GimbalStore};
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::Stribeck;
use crate::physics::integrator::{AxisModel, AxisState};
use crate::physics::params::ParamScale;
use crate::physics::plant::AxisCoefficients;
use crate::physics::simd::{self, lane_loop};

impl Batch {
    /// Steps the batch chunk by chunk: `job` runs once for each chunk of instances, on the
    /// worker that owns it, and advances it with [`ChunkStep::step`] (a chunk whose job
    /// does not call it stays as it was). So the task's work before and after the physics
    /// of a chunk runs in the same dispatch, with that chunk's memory in the worker's cache.
    /// Which chunks there are depends on the thread count; what a chunk computes does not.
    pub(crate) fn step_chunks(&mut self, job: impl Fn(ChunkStep<'_>) + Sync) {
        let chunk_envs = self.parallelism.chunk_len(self.num_envs);
        let chunks = self.num_envs.div_ceil(chunk_envs);
        let friction = self.params.each_ref().map(Stribeck::from);
        let limit = self.voltage_limit.unwrap_or(f64::INFINITY);
        let dt = self.dt;
        // The coupled angles are stepped in place; the rest of the store is read-only.
        let mut angle = self
            .gimbal
            .as_mut()
            .map(|g| std::mem::take(g.angle_mut()))
            .unwrap_or_default();
        let physics = match &self.gimbal {
            None => Physics::Axes(StepKernel {
                dt,
                limit,
                coefficients: &self.coefficients,
                friction,
                substeps: &self.substeps,
                stride: self.stride,
                amplitude: &self.amplitude,
                omega: &self.omega,
                phase: &self.phase,
                half_turn: &self.half_turn,
                voltage: &[],
                active: None,
            }),
            Some(g) => Physics::Gimbal(
                g,
                CoupledInputs {
                    dt,
                    limit,
                    coefficients: &self.coefficients,
                    inertia_scale: &self.scales[ParamScale::InvInertia as usize],
                    friction,
                },
            ),
        };
        let state = AxisSlices {
            rate: &mut self.rate,
            torque: &mut self.torque,
            relative_rate: &mut self.relative_rate,
            mode: &mut self.mode,
            rotor: &mut self.rotor,
            angle: &mut angle,
            steps: &mut self.steps,
            time: &mut self.time,
        };
        // One chunk gains nothing from the pool and would pay its dispatch latency.
        if chunks == 1 || self.parallelism.threads() == 1 {
            job(ChunkStep {
                env0: 0,
                physics: &physics,
                scales: &self.scales,
                state,
            });
        } else {
            let stride = self.stride;
            let shared = SharedAxisSlices::new(state);
            self.parallelism.for_each_chunk(chunks, |c| {
                job(ChunkStep {
                    env0: c * chunk_envs,
                    physics: &physics,
                    scales: &self.scales,
                    // SAFETY: every chunk index is handed out once, so the ranges are
                    // disjoint.
                    state: unsafe { shared.chunk(c, chunk_envs, stride) },
                });
            });
        }
        if let Some(g) = self.gimbal.as_mut() {
            *g.angle_mut() = angle;
        }
    }

    /// The whole batch as one chunk.
    pub(crate) fn view(&self) -> ChunkView<'_> {
        ChunkView {
            env0: 0,
            rate: &self.rate,
            torque: &self.torque,
            relative_rate: &self.relative_rate,
            angle: self.gimbal.as_ref().map_or(&[], |g| g.angle()),
            time: &self.time,
            steps: &self.steps,
            param_scale: self.scales.each_ref().map(Vec::as_slice),
        }
    }

    /// Sets the rotors of axis `i` to the exact phase at its instance's clock.
    pub(super) fn sync_rotor(&mut self, i: usize) {
        let t = self.time[i / AXES];
        for g in i * self.stride..(i + 1) * self.stride {
            let (s, c) = (self.omega[g] * t + self.phase[g]).sin_cos();
            self.rotor[g] = [s, c];
            let (hs, hc) = (0.5 * self.omega[g] * self.dt).sin_cos();
            self.half_turn[g] = [hc, hs];
        }
    }

    pub(super) fn model(&self, i: usize) -> AxisModel<'_> {
        let k = self.stride;
        let r = i * k..(i + 1) * k;
        AxisModel {
            coefficients: self.coefficients[i],
            friction: Stribeck::from(&self.params[i % AXES]),
            disturbance: Disturbance {
                amplitude: &self.amplitude[r.clone()],
                omega: &self.omega[r.clone()],
                phase: &self.phase[r],
            },
            period: None,
        }
    }

    pub(super) fn store(&mut self, i: usize, s: AxisState) {
        self.relative_rate[i] = s.relative_rate;
        self.torque[i] = s.torque;
        self.mode[i] = s.mode as i8;
    }

    pub(super) fn update_coefficients(&mut self, i: usize) {
        let [sj, se, sr] = [0, 1, 2].map(|w| self.scales[w][i]);
        self.coefficients[i] = AxisCoefficients::new(&self.params[i % AXES], sj, se, sr);
        self.update_substeps(i);
    }

    /// Recomputes the substeps of axis `i` ([`crate::physics::integrator::AxisModel::substeps`])
    /// after its coefficients or its disturbance changed.
    pub(super) fn update_substeps(&mut self, i: usize) {
        self.substeps[i] = self.model(i).substeps(self.dt) as u32;
    }
}

/// The mutable state of a contiguous range of instances: per axis, and (`steps`, `time`)
/// per instance.
pub(super) struct AxisSlices<'a> {
    pub(super) rate: &'a mut [f64],
    pub(super) torque: &'a mut [f64],
    pub(super) relative_rate: &'a mut [f64],
    pub(super) mode: &'a mut [i8],
    pub(super) rotor: &'a mut [[f64; 2]],
    /// The coupled gimbals' `[θ, ψ]` (empty for the decoupled axes).
    pub(super) angle: &'a mut [f64],
    pub(super) steps: &'a mut [u64],
    pub(super) time: &'a mut [f64],
}

impl AxisSlices<'_> {
    pub(super) fn reborrow(&mut self) -> AxisSlices<'_> {
        AxisSlices {
            rate: self.rate,
            torque: self.torque,
            relative_rate: self.relative_rate,
            mode: self.mode,
            rotor: self.rotor,
            angle: self.angle,
            steps: self.steps,
            time: self.time,
        }
    }
}

/// [`AxisSlices`] of the whole batch, from which each worker takes its chunk.
pub(super) struct SharedAxisSlices<'a> {
    rate: DisjointMut<'a, f64>,
    torque: DisjointMut<'a, f64>,
    relative_rate: DisjointMut<'a, f64>,
    mode: DisjointMut<'a, i8>,
    rotor: DisjointMut<'a, [f64; 2]>,
    angle: DisjointMut<'a, f64>,
    steps: DisjointMut<'a, u64>,
    time: DisjointMut<'a, f64>,
}

impl<'a> SharedAxisSlices<'a> {
    pub(super) fn new(s: AxisSlices<'a>) -> Self {
        Self {
            rate: DisjointMut::new(s.rate),
            torque: DisjointMut::new(s.torque),
            relative_rate: DisjointMut::new(s.relative_rate),
            mode: DisjointMut::new(s.mode),
            rotor: DisjointMut::new(s.rotor),
            angle: DisjointMut::new(s.angle),
            steps: DisjointMut::new(s.steps),
            time: DisjointMut::new(s.time),
        }
    }

    /// Chunk `c` of `chunk_envs` instances (the last one may be shorter), with `stride`
    /// rotors per axis.
    ///
    /// # Safety
    /// A chunk index must not be taken again while its slices are in use.
    pub(super) unsafe fn chunk(
        &self,
        c: usize,
        chunk_envs: usize,
        stride: usize,
    ) -> AxisSlices<'a> {
        let envs = c * chunk_envs..((c + 1) * chunk_envs).min(self.time.len());
        let axes = AXES * envs.start..AXES * envs.end;
        let rotors = stride * axes.start..stride * axes.end;
        let angles = if self.angle.len() == 0 {
            0..0
        } else {
            axes.clone()
        };
        // SAFETY: chunks of distinct indices cover disjoint ranges (all angle ranges are
        // empty when there are no angles).
        unsafe {
            AxisSlices {
                rate: self.rate.range(axes.clone()),
                torque: self.torque.range(axes.clone()),
                relative_rate: self.relative_rate.range(axes.clone()),
                mode: self.mode.range(axes),
                rotor: self.rotor.range(rotors),
                angle: self.angle.range(angles),
                steps: self.steps.range(envs.clone()),
                time: self.time.range(envs),
            }
        }
    }
}

/// How the instances of a chunk advance: the decoupled axes' kernel (whole-batch inputs,
/// without voltages: each chunk brings its own) or the coupled gimbals.
enum Physics<'a> {
    Axes(StepKernel<'a>),
    Gimbal(&'a GimbalStore, CoupledInputs<'a>),
}

/// One chunk of instances of a step, in the hands of the worker that runs it (see
/// [`Batch::step_chunks`]).
pub(crate) struct ChunkStep<'a> {
    env0: usize,
    physics: &'a Physics<'a>,
    /// The whole batch's multipliers, indexed by [`ParamScale`].
    scales: &'a [Vec<f64>; 3],
    state: AxisSlices<'a>,
}

impl<'a> ChunkStep<'a> {
    /// The chunk's instances.
    pub(crate) fn envs(&self) -> Range<usize> {
        self.env0..self.env0 + self.state.time.len()
    }

    /// Advances the chunk's instances where `active` is true (all if `None`) by one control
    /// period with `voltage` (V, two per instance, held over the period; finite where
    /// active), and returns their new state. `voltage` and `active` are the chunk's own:
    /// entry `e` belongs to instance `envs().start + e`.
    pub(crate) fn step(self, voltage: &[f64], active: Option<&[bool]>) -> ChunkView<'a> {
        let Self {
            env0,
            physics,
            scales,
            mut state,
        } = self;
        let n = state.time.len();
        let axes = AXES * env0..AXES * (env0 + n);
        assert!(
            voltage.len() == AXES * n && active.is_none_or(|m| m.len() == n),
            "a chunk's voltages and flags are its own"
        );
        let dt = match physics {
            Physics::Axes(whole) => {
                chunk_kernel(whole, axes.clone(), voltage, active).run(0, state.reborrow());
                whole.dt
            }
            Physics::Gimbal(g, inputs) => {
                let chunk = CoupledChunk {
                    rate: &mut *state.rate,
                    torque: &mut *state.torque,
                    relative_rate: &mut *state.relative_rate,
                    mode: &mut *state.mode,
                    angle: &mut *state.angle,
                    steps: &*state.steps,
                    voltage,
                    active,
                };
                g.step_chunk(env0, chunk, inputs);
                inputs.dt
            }
        };
        advance_clocks(state.steps, state.time, active, dt);
        ChunkView {
            env0,
            rate: state.rate,
            torque: state.torque,
            relative_rate: state.relative_rate,
            angle: state.angle,
            time: state.time,
            steps: state.steps,
            param_scale: scales.each_ref().map(|s| &s[axes.clone()]),
        }
    }
}

/// Adds one period of `dt` (s) to the clocks of the instances that moved (`active`, or
/// all): their step counts, and their times, as the count times `dt`.
fn advance_clocks(steps: &mut [u64], time: &mut [f64], active: Option<&[bool]>, dt: f64) {
    let n = steps.len();
    let selected = simd::selected();
    match active {
        None => lane_loop!(
            selected, n, width n,
            (n: usize = n, dt: f64 = dt, steps: &mut [u64] = steps, time: &mut [f64] = time),
            setup { let (steps, time) = (&mut steps[..n], &mut time[..n]); },
            |e| {
                steps[e] += 1;
                time[e] = steps[e] as f64 * dt;
            }
        ),
        Some(moved) => lane_loop!(
            selected, n, width n,
            (
                n: usize = n,
                dt: f64 = dt,
                moved: &[bool] = moved,
                steps: &mut [u64] = steps,
                time: &mut [f64] = time,
            ),
            setup { let (moved, steps, time) = (&moved[..n], &mut steps[..n], &mut time[..n]); },
            |e| {
                // Unconditional stores (the old values where it did not move) vectorize.
                let k = steps[e] + u64::from(moved[e]);
                steps[e] = k;
                time[e] = if moved[e] { k as f64 * dt } else { time[e] };
            }
        ),
    };
}

/// The kernel of the axes `axes` of `whole` (a whole number of instances) with the chunk's
/// `voltage` and `active` flags: every slice starts at the chunk's first axis, so the
/// kernel computes exactly what it would on the whole batch.
fn chunk_kernel<'v>(
    whole: &StepKernel<'v>,
    axes: Range<usize>,
    voltage: &'v [f64],
    active: Option<&'v [bool]>,
) -> StepKernel<'v> {
    let k = whole.stride;
    let rotors = k * axes.start..k * axes.end;
    StepKernel {
        dt: whole.dt,
        limit: whole.limit,
        coefficients: &whole.coefficients[axes.clone()],
        friction: whole.friction,
        substeps: &whole.substeps[axes],
        stride: k,
        amplitude: &whole.amplitude[rotors.clone()],
        omega: &whole.omega[rotors.clone()],
        phase: &whole.phase[rotors.clone()],
        half_turn: &whole.half_turn[rotors],
        voltage,
        active,
    }
}

/// The state of instances `env0..env0 + time.len()` after a step: per-axis slices
/// (`2 * len` entries, `(env, axis)` order) and per-instance clocks.
pub(crate) struct ChunkView<'a> {
    /// First instance of the chunk.
    pub env0: usize,
    /// Inertial rate x1, rad/s.
    pub rate: &'a [f64],
    /// Motor torque x2, N·m.
    pub torque: &'a [f64],
    /// Relative rate v = x1 + w, rad/s.
    pub relative_rate: &'a [f64],
    /// The coupled gimbal's `[θ, ψ]` per instance, rad (empty for the decoupled axes).
    pub angle: &'a [f64],
    /// Episode clocks, s.
    pub time: &'a [f64],
    /// Control periods since reset.
    pub steps: &'a [u64],
    /// The multipliers s_J, s_E, s_R per axis, indexed by [`ParamScale`].
    pub param_scale: [&'a [f64]; 3],
}
