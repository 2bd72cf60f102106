//! The step of a contiguous range of axes, in blocks of plain arrays whose passes (gather,
//! rotor turn, quiet period, store) run as SIMD on the path that [`simd`] picks; the axes
//! whose period holds a friction event of a common shape are gathered across blocks into
//! the event pass, which runs as SIMD too, and the rest take the scalar exact path.

use std::cell::RefCell;

use super::storage::AxisSlices;
use super::AXES;
use crate::physics::disturbance::Disturbance;
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::integrator::{
    break_away_period, crossing_period, quiet_period, AxisModel, AxisState, PeriodSamples,
};
use crate::physics::plant::AxisCoefficients;
use crate::physics::simd::{self, lane_loop, Selected, SimdPath, VECTOR_LANES};

/// Rotors are re-synchronized with sin_cos every this many steps, so rounding in the
/// rotations never accumulates over long runs.
const ROTOR_RESYNC_STEPS: u64 = 4096;

/// Read-only inputs of one step, shared by all workers.
pub(super) struct StepKernel<'a> {
    pub(super) dt: f64,
    pub(super) limit: f64,
    pub(super) coefficients: &'a [AxisCoefficients],
    pub(super) friction: [Stribeck; AXES],
    pub(super) substeps: &'a [u32],
    pub(super) stride: usize,
    pub(super) amplitude: &'a [f64],
    pub(super) omega: &'a [f64],
    pub(super) phase: &'a [f64],
    pub(super) half_turn: &'a [[f64; 2]],
    pub(super) voltage: &'a [f64],
    pub(super) active: Option<&'a [bool]>,
}

/// Axes per block of [`StepKernel::run`]: enough for full SIMD registers, small enough that
/// a block's scratch arrays stay in L1.
const BLOCK: usize = 64;

/// Where a block lies: axes `start + j0 ..` of the batch, `n` of them (`j0` counts from
/// the chunk's first axis `start`).
#[derive(Clone, Copy)]
struct Block {
    start: usize,
    j0: usize,
    n: usize,
}

/// Per-axis inputs of one block as plain arrays, so that the quiet-period pass vectorizes.
struct BlockInputs {
    inv_inertia: [f64; BLOCK],
    inertia: [f64; BLOCK],
    back_emf: [f64; BLOCK],
    resistance: [f64; BLOCK],
    input_gain: [f64; BLOCK],
    coulomb: [f64; BLOCK],
    stiction: [f64; BLOCK],
    viscous: [f64; BLOCK],
    stribeck_velocity: [f64; BLOCK],
    inv_stribeck_velocity: [f64; BLOCK],
    t0: [f64; BLOCK],
    accel: [[f64; BLOCK]; 3],
    v: [f64; BLOCK],
    x2: [f64; BLOCK],
    sign: [f64; BLOCK],
    u: [f64; BLOCK],
    /// Carrier rate w at the period's end, rad/s.
    carrier: [f64; BLOCK],
    /// Whether the lane's instance is stepped (the others keep their state).
    moving: [bool; BLOCK],
    /// Whether the lane's rotors are re-synchronized at the period's end.
    resync: [bool; BLOCK],
}

impl BlockInputs {
    /// Zeros, with the friction of each lane's axis: blocks start on an instance, so lane
    /// `l` is axis `l % AXES` in every block.
    fn new(friction: &[Stribeck; AXES]) -> Self {
        let f = |field: fn(&Stribeck) -> f64| std::array::from_fn(|l| field(&friction[l % AXES]));
        Self {
            inv_inertia: [0.0; BLOCK],
            inertia: [0.0; BLOCK],
            back_emf: [0.0; BLOCK],
            resistance: [0.0; BLOCK],
            input_gain: [0.0; BLOCK],
            coulomb: f(|f| f.coulomb),
            stiction: f(|f| f.stiction),
            viscous: f(|f| f.viscous),
            stribeck_velocity: f(|f| f.stribeck_velocity),
            inv_stribeck_velocity: f(|f| f.inv_stribeck_velocity),
            t0: [0.0; BLOCK],
            accel: [[0.0; BLOCK]; 3],
            v: [0.0; BLOCK],
            x2: [0.0; BLOCK],
            sign: [0.0; BLOCK],
            u: [0.0; BLOCK],
            carrier: [0.0; BLOCK],
            moving: [false; BLOCK],
            resync: [false; BLOCK],
        }
    }

    /// Copies lane `l` of `from` into lane `m`.
    #[inline(always)]
    fn copy_lane(&mut self, m: usize, from: &BlockInputs, l: usize) {
        self.inv_inertia[m] = from.inv_inertia[l];
        self.inertia[m] = from.inertia[l];
        self.back_emf[m] = from.back_emf[l];
        self.resistance[m] = from.resistance[l];
        self.input_gain[m] = from.input_gain[l];
        self.coulomb[m] = from.coulomb[l];
        self.stiction[m] = from.stiction[l];
        self.viscous[m] = from.viscous[l];
        self.stribeck_velocity[m] = from.stribeck_velocity[l];
        self.inv_stribeck_velocity[m] = from.inv_stribeck_velocity[l];
        self.t0[m] = from.t0[l];
        for q in 0..3 {
            self.accel[q][m] = from.accel[q][l];
        }
        self.v[m] = from.v[l];
        self.x2[m] = from.x2[l];
        self.sign[m] = from.sign[l];
        self.u[m] = from.u[l];
        self.carrier[m] = from.carrier[l];
        self.moving[m] = from.moving[l];
        self.resync[m] = from.resync[l];
    }

    /// Lane `l` as the integrator's types.
    #[inline(always)]
    fn lane(&self, l: usize, h: f64) -> (AxisCoefficients, Stribeck, PeriodSamples) {
        (
            AxisCoefficients {
                inv_inertia: self.inv_inertia[l],
                inertia: self.inertia[l],
                back_emf: self.back_emf[l],
                resistance: self.resistance[l],
                input_gain: self.input_gain[l],
            },
            Stribeck {
                coulomb: self.coulomb[l],
                stiction: self.stiction[l],
                viscous: self.viscous[l],
                stribeck_velocity: self.stribeck_velocity[l],
                inv_stribeck_velocity: self.inv_stribeck_velocity[l],
            },
            PeriodSamples {
                t0: self.t0[l],
                h,
                accel: [self.accel[0][l], self.accel[1][l], self.accel[2][l]],
            },
        )
    }
}

/// The quiet-period results of a block: new `(v, x2)`, whether the lane was quiet, and
/// the lane's whole-period RK4 step ([`quiet_period`]); and which lanes need the exact
/// path.
struct BlockOutputs {
    v: [f64; BLOCK],
    x2: [f64; BLOCK],
    quiet: [bool; BLOCK],
    step: [[f64; BLOCK]; 3],
    exact: [bool; BLOCK],
}

/// The event shapes that the event pass resolves, one queue each (a lane loop computes
/// every step of its shape for all its lanes, so the shapes are not mixed).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Shape {
    /// Slipping past v = 0 by the period's end ([`crossing_period`]).
    Crossing,
    /// Stuck at the period's start but not through it ([`break_away_period`]).
    BreakAway,
}

/// Event lanes of one [`Shape`] gathered from the chunk's blocks until there are [`BLOCK`]
/// of them, so that the event pass runs on full SIMD registers although only about one
/// axis in ten holds an event: each lane's inputs, its quiet pass's RK4 step and its axis
/// in the chunk; and what the pass made of them.
struct EventBatch {
    shape: Shape,
    inputs: BlockInputs,
    step: [[f64; BLOCK]; 3],
    /// The lane's axis, counted from the chunk's first axis.
    axis: [usize; BLOCK],
    len: usize,
    /// Whether the pass finished the lane, and its state at the period's end: relative
    /// rate (rad/s), torque (N·m) and friction branch (-1, 0, 1).
    finished: [bool; BLOCK],
    v: [f64; BLOCK],
    torque: [f64; BLOCK],
    sign: [f64; BLOCK],
}

impl EventBatch {
    fn new(shape: Shape, friction: &[Stribeck; AXES]) -> Self {
        Self {
            shape,
            inputs: BlockInputs::new(friction),
            step: [[0.0; BLOCK]; 3],
            axis: [0; BLOCK],
            len: 0,
            finished: [false; BLOCK],
            v: [0.0; BLOCK],
            torque: [0.0; BLOCK],
            sign: [0.0; BLOCK],
        }
    }

    /// Appends lane `l` of a block (chunk axis `j`, quiet step `step`).
    #[inline(always)]
    fn push(&mut self, inputs: &BlockInputs, l: usize, j: usize, step: [f64; 3]) {
        let m = self.len;
        self.inputs.copy_lane(m, inputs, l);
        for (q, x) in step.into_iter().enumerate() {
            self.step[q][m] = x;
        }
        self.axis[m] = j;
        self.len += 1;
    }
}

/// A worker thread's block and event arrays (~50 KiB), kept from one step to the next:
/// building them in every chunk call cost more than a small batch's whole step. Lanes past
/// a block's or a queue's end compute on whatever finite inputs they last held (zeros at
/// first, then earlier lanes'); their results are never read.
struct Scratch {
    /// The friction that `inputs` was built with (it holds it per lane).
    friction: [Stribeck; AXES],
    inputs: BlockInputs,
    out: BlockOutputs,
    events: [EventBatch; 2],
}

impl Scratch {
    fn new(friction: &[Stribeck; AXES]) -> Self {
        Self {
            friction: *friction,
            inputs: BlockInputs::new(friction),
            out: BlockOutputs {
                v: [0.0; BLOCK],
                x2: [0.0; BLOCK],
                quiet: [false; BLOCK],
                step: [[0.0; BLOCK]; 3],
                exact: [false; BLOCK],
            },
            events: [Shape::Crossing, Shape::BreakAway]
                .map(|shape| EventBatch::new(shape, friction)),
        }
    }
}

thread_local! {
    static SCRATCH: RefCell<Option<Scratch>> = const { RefCell::new(None) };
}

impl StepKernel<'_> {
    /// Advances the axes `start..start + state.rate.len()`, in blocks of [`BLOCK`].
    pub(super) fn run(&self, start: usize, mut state: AxisSlices<'_>) {
        SCRATCH.with_borrow_mut(|slot| {
            if slot.as_ref().is_none_or(|s| s.friction != self.friction) {
                *slot = Some(Scratch::new(&self.friction));
            }
            if let Some(scratch) = slot {
                self.run_with(start, &mut state, scratch);
            }
        });
    }

    fn run_with(&self, start: usize, state: &mut AxisSlices<'_>, scratch: &mut Scratch) {
        let Scratch {
            inputs,
            out,
            events,
            ..
        } = scratch;
        debug_assert!(start.is_multiple_of(AXES) && BLOCK.is_multiple_of(AXES));
        let selected = simd::selected();
        let mut passes = [0; 3];
        let len = state.rate.len();
        let mut j = 0;
        while j < len {
            let n = BLOCK.min(len - j);
            let block = Block { start, j0: j, n };
            self.run_block(block, selected, &mut passes, state, inputs, out, events);
            j += n;
        }
        for queue in events {
            self.finish_events(start, selected, &mut passes, state, queue);
        }
        simd::record(&passes);
    }

    /// Axes `start + j0 ..` (`n` of them): inputs gathered and rotors turned, then one
    /// branch-free pass computes every axis's quiet period and the results are stored,
    /// then the axes whose period holds a friction event (or needs stability substeps)
    /// take the exact path. The gather, the rotor turn (one component per axis), the
    /// quiet pass and the store run as SIMD; clocks, coefficients, several components,
    /// the rotors' re-synchronization and the exact path run per axis, except that the
    /// axes whose event may take one of the common shapes are queued for the event pass.
    #[allow(clippy::too_many_arguments)]
    fn run_block(
        &self,
        block: Block,
        selected: Selected,
        passes: &mut [u64; 3],
        state: &mut AxisSlices<'_>,
        inputs: &mut BlockInputs,
        out: &mut BlockOutputs,
        events: &mut [EventBatch; 2],
    ) {
        let Block { start, j0, n } = block;
        let (i0, k) = (start + j0, self.stride);
        let mut resync = false;
        let block_steps = &state.steps[j0 / AXES..(j0 + n) / AXES];
        let first = block_steps.first().copied().unwrap_or(0);
        let all_move = self.active.is_none_or(|m| {
            let moving = &m[i0 / AXES..(i0 + n) / AXES];
            moving.iter().fold(true, |all, &a| all & a)
        });
        if all_move
            && block_steps
                .iter()
                .fold(true, |same, &s| same & (s == first))
        {
            // Every instance moves, on one clock (lock-step episodes): the loop below,
            // with its values computed once.
            let t0 = first as f64 * self.dt;
            resync = (first + 1).is_multiple_of(ROTOR_RESYNC_STEPS);
            inputs.moving[..n].fill(true);
            inputs.t0[..n].fill(t0);
            inputs.resync[..n].fill(resync);
        } else {
            for (e, &steps) in block_steps.iter().enumerate() {
                let moving = self.active.is_none_or(|m| m[i0 / AXES + e]);
                let t0 = steps as f64 * self.dt;
                let r = moving && (steps + 1).is_multiple_of(ROTOR_RESYNC_STEPS);
                resync |= r;
                for l in AXES * e..AXES * (e + 1) {
                    (inputs.moving[l], inputs.t0[l], inputs.resync[l]) = (moving, t0, r);
                }
            }
        }
        let axes = i0..i0 + n;
        let local = j0..j0 + n;
        passes[self.gather(selected, block, state, inputs) as usize] += 1;
        if k == 1 {
            let rotor = &mut state.rotor[local.clone()];
            passes[self.turn_rotors(selected, block, rotor, inputs) as usize] += 1;
        } else {
            for l in 0..n {
                if inputs.moving[l] {
                    let rotor = &mut state.rotor[(j0 + l) * k..(j0 + l + 1) * k];
                    self.advance_rotors((i0 + l) * k, rotor, inputs, l);
                }
            }
        }
        if resync {
            for l in 0..n {
                if inputs.resync[l] {
                    let rotor = &mut state.rotor[(j0 + l) * k..(j0 + l + 1) * k];
                    self.resync_rotors((i0 + l) * k, rotor, inputs, l);
                }
            }
        }
        passes[quiet_block(selected, inputs, self.dt, n, out) as usize] += 1;
        let substeps = &self.substeps[axes];
        passes[store_quiet(selected, n, substeps, inputs, out, state, local) as usize] += 1;
        for l in 0..n {
            if !out.exact[l] {
                continue;
            }
            let j = j0 + l;
            // By reference: `map` on the array itself would copy all of its lanes.
            let step = out.step.each_ref().map(|q| q[l]);
            let (sign, v1) = (inputs.sign[l], step[0]);
            // The shapes the event pass resolves start stuck, or slipping past v = 0 by the
            // period's end (a dip inside the period is left to the scalar path).
            let queue = if self.substeps[start + j] > 1 {
                None
            } else if sign == 0.0 {
                Some(&mut events[1])
            } else if sign * v1 <= 0.0 && v1 != 0.0 {
                Some(&mut events[0])
            } else {
                None
            };
            if let Some(queue) = queue {
                queue.push(inputs, l, j, step);
                if queue.len == BLOCK {
                    self.finish_events(start, selected, passes, state, queue);
                }
            } else {
                self.exact_lane(start, state, j, inputs, l, step);
            }
        }
    }

    /// The exact (scalar) path of lane `l` of `inputs`, chunk axis `j`, whose quiet pass
    /// gave the RK4 step `step`.
    fn exact_lane(
        &self,
        start: usize,
        state: &mut AxisSlices<'_>,
        j: usize,
        inputs: &BlockInputs,
        l: usize,
        step: [f64; 3],
    ) {
        let (i, k) = (start + j, self.stride);
        let (coefficients, friction, p) = inputs.lane(l, self.dt);
        let r = i * k..(i + 1) * k;
        let model = AxisModel {
            coefficients,
            friction,
            disturbance: Disturbance {
                amplitude: &self.amplitude[r.clone()],
                omega: &self.omega[r.clone()],
                phase: &self.phase[r],
            },
            period: None,
        };
        let mut s = AxisState {
            relative_rate: inputs.v[l],
            torque: inputs.x2[l],
            mode: FrictionMode::from_i8(state.mode[j]),
        };
        let (u, accel) = (inputs.u[l], Some(p.accel));
        let substeps = self.substeps[i] as usize;
        model.advance_period(&mut s, u, p.t0, p.h, accel, substeps, Some(step));
        state.mode[j] = s.mode as i8;
        state.relative_rate[j] = s.relative_rate;
        state.torque[j] = s.torque;
        state.rate[j] = s.relative_rate - inputs.carrier[l];
    }

    /// Runs the event pass over the queued lanes and stores what it finished; the lanes it
    /// did not finish take the exact path from their period's start. Empties the queue.
    fn finish_events(
        &self,
        start: usize,
        selected: Selected,
        passes: &mut [u64; 3],
        state: &mut AxisSlices<'_>,
        events: &mut EventBatch,
    ) {
        let n = events.len;
        if n == 0 {
            return;
        }
        passes[event_pass(selected, self.dt, n, events) as usize] += 1;
        #[cfg(feature = "event-stats")]
        let mut finished = 0u64;
        for m in 0..n {
            let j = events.axis[m];
            if events.finished[m] {
                let v = events.v[m];
                state.mode[j] = events.sign[m] as i8;
                state.relative_rate[j] = v;
                state.torque[j] = events.torque[m];
                state.rate[j] = v - events.inputs.carrier[m];
                #[cfg(feature = "event-stats")]
                {
                    finished += 1;
                }
            } else {
                let step = events.step.each_ref().map(|q| q[m]);
                self.exact_lane(start, state, j, &events.inputs, m, step);
            }
        }
        #[cfg(feature = "event-stats")]
        crate::physics::integrator::stats::record_event_pass(finished, n as u64 - finished);
        events.len = 0;
    }

    /// Gathers the block's per-axis coefficients, state and clamped voltages into
    /// `inputs` (voltage 0 for lanes that do not move, whose voltage may be anything).
    fn gather(
        &self,
        selected: Selected,
        block: Block,
        state: &AxisSlices<'_>,
        inputs: &mut BlockInputs,
    ) -> SimdPath {
        let Block { start, j0, n } = block;
        let (axes, local) = (start + j0..start + j0 + n, j0..j0 + n);
        // Out of the SIMD pass: LLVM does not vectorize these stride-5 loads from an array of
        // structs, and with them in the loop it vectorized none of it.
        for (l, c) in self.coefficients[axes.clone()].iter().enumerate() {
            inputs.inv_inertia[l] = c.inv_inertia;
            inputs.inertia[l] = c.inertia;
            inputs.back_emf[l] = c.back_emf;
            inputs.resistance[l] = c.resistance;
            inputs.input_gain[l] = c.input_gain;
        }
        lane_loop!(
            selected, n, width n,
            (
                n: usize = n,
                limit: f64 = self.limit,
                voltage: &[f64] = &self.voltage[axes],
                relative_rate: &[f64] = &state.relative_rate[local.clone()],
                torque: &[f64] = &state.torque[local.clone()],
                mode: &[i8] = &state.mode[local],
                b: &mut BlockInputs = inputs,
            ),
            setup {
                let voltage = &voltage[..n];
                let (relative_rate, torque, mode) = (&relative_rate[..n], &torque[..n], &mode[..n]);
            },
            |l| {
                let m = mode[l];
                // FrictionMode::from_i8(m).sign(), as arithmetic.
                b.sign[l] = f64::from(i8::from(m == 1) - i8::from(m == -1));
                b.v[l] = relative_rate[l];
                b.x2[l] = torque[l];
                let u = voltage[l].clamp(-limit, limit);
                b.u[l] = if b.moving[l] { u } else { 0.0 };
            }
        )
    }

    /// [`StepKernel::advance_rotors`] for one component per axis, as a SIMD pass over the
    /// block (`rotor` holds the block's rotors); the rotors of lanes that do not move stay.
    fn turn_rotors(
        &self,
        selected: Selected,
        block: Block,
        rotor: &mut [[f64; 2]],
        inputs: &mut BlockInputs,
    ) -> SimdPath {
        let (i0, n) = (block.start + block.j0, block.n);
        lane_loop!(
            selected, n, width n,
            (
                n: usize = n,
                amplitude: &[f64] = &self.amplitude[i0..],
                omega: &[f64] = &self.omega[i0..],
                half_turn: &[[f64; 2]] = &self.half_turn[i0..],
                rotor: &mut [[f64; 2]] = rotor,
                b: &mut BlockInputs = inputs,
            ),
            setup {
                let (amplitude, omega, half_turn) = (&amplitude[..n], &omega[..n], &half_turn[..n]);
                let rotor = &mut rotor[..n];
            },
            |l| {
                let (a, w) = (amplitude[l], omega[l]);
                let [hc, hs] = half_turn[l];
                let [s0, c0] = rotor[l];
                let (s1, c1) = (s0 * hc + c0 * hs, c0 * hc - s0 * hs);
                let (s2, c2) = (s1 * hc + c1 * hs, c1 * hc - s1 * hs);
                // The sums start at 0.0 as in `advance_rotors` (0.0 + -0.0 is +0.0).
                b.accel[0][l] = 0.0 + a * w * c0;
                b.accel[1][l] = 0.0 + a * w * c1;
                b.accel[2][l] = 0.0 + a * w * c2;
                b.carrier[l] = 0.0 + a * s2;
                rotor[l] = if b.moving[l] { [s2, c2] } else { [s0, c0] };
            }
        )
    }

    /// Turns the rotors of lane `l` (components from flat index `g0`) through one period,
    /// storing dw/dt at t0, t0 + dt/2, t0 + dt and w(t0 + dt) in `inputs`: no
    /// trigonometric calls.
    fn advance_rotors(
        &self,
        g0: usize,
        rotor: &mut [[f64; 2]],
        inputs: &mut BlockInputs,
        l: usize,
    ) {
        let mut accel = [0.0; 3];
        let mut carrier = 0.0;
        for (q, slot) in rotor.iter_mut().enumerate() {
            let g = g0 + q;
            let (a, w) = (self.amplitude[g], self.omega[g]);
            let [hc, hs] = self.half_turn[g];
            let [mut sn, mut cs] = *slot;
            accel[0] += a * w * cs;
            (sn, cs) = (sn * hc + cs * hs, cs * hc - sn * hs);
            accel[1] += a * w * cs;
            (sn, cs) = (sn * hc + cs * hs, cs * hc - sn * hs);
            accel[2] += a * w * cs;
            carrier += a * sn;
            *slot = [sn, cs];
        }
        for (q, a) in accel.into_iter().enumerate() {
            inputs.accel[q][l] = a;
        }
        inputs.carrier[l] = carrier;
    }

    /// Sets the rotors of lane `l` (components from flat index `g0`) to the exact phase at
    /// the period's end, and w and dw/dt there to match.
    fn resync_rotors(&self, g0: usize, rotor: &mut [[f64; 2]], inputs: &mut BlockInputs, l: usize) {
        let t1 = inputs.t0[l] + self.dt;
        let (mut accel, mut carrier) = (0.0, 0.0);
        for (q, slot) in rotor.iter_mut().enumerate() {
            let g = g0 + q;
            let (a, w) = (self.amplitude[g], self.omega[g]);
            let (sn, cs) = (w * t1 + self.phase[g]).sin_cos();
            accel += a * w * cs;
            carrier += a * sn;
            *slot = [sn, cs];
        }
        inputs.accel[2][l] = accel;
        inputs.carrier[l] = carrier;
    }
}

/// [`quiet_period`] of every lane of a block: straight-line code over arrays, so that the
/// compiler runs several axes per instruction.
fn quiet_block(
    selected: Selected,
    b: &BlockInputs,
    h: f64,
    n: usize,
    out: &mut BlockOutputs,
) -> SimdPath {
    lane_loop!(
        selected, n, width BLOCK,
        (b: &BlockInputs = b, h: f64 = h, out: &mut BlockOutputs = out),
        |l| {
            let (c, f, p) = b.lane(l, h);
            let (r, step) = quiet_period(&c, &f, &p, b.v[l], b.x2[l], b.sign[l], b.u[l]);
            out.quiet[l] = r.is_some();
            (out.v[l], out.x2[l]) = r.unwrap_or((0.0, 0.0));
            for q in 0..3 {
                out.step[q][l] = step[q];
            }
        }
    )
}

/// The event pass: [`crossing_period`] or [`break_away_period`], by the queue's shape,
/// of every queued lane of `events` (lanes past `n`, up to a whole vector register,
/// compute on the finite inputs they last held, or zeros; nobody reads their results).
///
/// A chunk ends with a partly filled queue of each shape, so small chunks (many threads,
/// or a mid-sized batch) flush mostly partial queues. The SIMD paths therefore run only
/// the registers that hold queued lanes, and do so for any number of lanes: a lane of
/// these shapes costs several times more lane by lane than in a register shared with
/// seven others.
fn event_pass(selected: Selected, h: f64, n: usize, events: &mut EventBatch) -> SimdPath {
    let EventBatch {
        shape,
        inputs,
        step,
        finished,
        v,
        torque,
        sign,
        ..
    } = events;
    let width = n.next_multiple_of(VECTOR_LANES);
    match shape {
        Shape::Crossing => lane_loop!(
            selected, n, width width, min 1,
            (
                width: usize = width,
                b: &BlockInputs = inputs,
                step: &[[f64; BLOCK]; 3] = step,
                h: f64 = h,
                finished: &mut [bool; BLOCK] = finished,
                v: &mut [f64; BLOCK] = v,
                torque: &mut [f64; BLOCK] = torque,
                sign: &mut [f64; BLOCK] = sign,
            ),
            setup {
                // width <= BLOCK, known to the compiler, drops the arrays' bounds checks.
                let width = width.min(BLOCK);
            },
            |l| {
                let (c, f, p) = b.lane(l, h);
                let step = [step[0][l], step[1][l], step[2][l]];
                let (x, s, u) = (b.x2[l], b.sign[l], b.u[l]);
                (finished[l], v[l], torque[l], sign[l]) =
                    crossing_period(&c, &f, &p, b.v[l], x, s, u, step);
            }
        ),
        Shape::BreakAway => lane_loop!(
            selected, n, width width, min 1,
            (
                width: usize = width,
                b: &BlockInputs = inputs,
                h: f64 = h,
                finished: &mut [bool; BLOCK] = finished,
                v: &mut [f64; BLOCK] = v,
                torque: &mut [f64; BLOCK] = torque,
                sign: &mut [f64; BLOCK] = sign,
            ),
            setup {
                // width <= BLOCK, known to the compiler, drops the arrays' bounds checks.
                let width = width.min(BLOCK);
            },
            |l| {
                let (c, f, p) = b.lane(l, h);
                (finished[l], v[l], torque[l], sign[l]) =
                    break_away_period(&c, &f, &p, b.x2[l], b.u[l]);
            }
        ),
    }
}

/// Stores the quiet results of the moving lanes that need nothing more (`local`: the
/// block's axes in the chunk's slices) and marks the lanes that need the exact path: a
/// friction event in the period, or stability substeps.
fn store_quiet(
    selected: Selected,
    n: usize,
    substeps: &[u32],
    inputs: &BlockInputs,
    out: &mut BlockOutputs,
    state: &mut AxisSlices<'_>,
    local: std::ops::Range<usize>,
) -> SimdPath {
    lane_loop!(
        selected, n, width n,
        (
            n: usize = n,
            substeps: &[u32] = substeps,
            b: &BlockInputs = inputs,
            out: &mut BlockOutputs = out,
            rate: &mut [f64] = &mut state.rate[local.clone()],
            torque: &mut [f64] = &mut state.torque[local.clone()],
            relative_rate: &mut [f64] = &mut state.relative_rate[local],
        ),
        setup {
            let substeps = &substeps[..n];
            let (rate, torque) = (&mut rate[..n], &mut torque[..n]);
            let relative_rate = &mut relative_rate[..n];
        },
        |l| {
            // Bitwise `&`, not `&&`: no branches in the loop. The lanes that take the exact
            // path overwrite what is stored here.
            let moving = b.moving[l];
            out.exact[l] = moving & !(out.quiet[l] & (substeps[l] <= 1));
            let v = out.v[l];
            relative_rate[l] = if moving { v } else { relative_rate[l] };
            torque[l] = if moving { out.x2[l] } else { torque[l] };
            rate[l] = if moving { v - b.carrier[l] } else { rate[l] };
        }
    )
}
