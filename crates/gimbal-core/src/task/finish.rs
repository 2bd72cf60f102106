//! The step's pass after the physics: fault check, envelope errors, cost, reward, end
//! flags and observation of every instance that stepped.
//!
//! A chunk is finished in tiles of [`TILE`] instances. A short pass per instance looks up
//! the reference and the envelope (once per distinct episode time), and draws the gyro
//! noise and runs the gyro's filter and delay where the scenario has them; one SIMD pass
//! over the tile's axes (see [`lane_loop!`]) then computes the true and measured errors,
//! their divisions by the envelope, the fault test and the observation's per-axis fields;
//! a last pass per instance combines the two axes into cost, reward and end flags and
//! writes the rows. Every value comes from the same correctly rounded operations as one
//! instance at a time, so the tiling changes speed, never bits.

use std::cell::RefCell;
use std::ops::Range;

use crate::law::adrc::AdrcState;
use crate::physics::batch::{ChunkView, AXES};
use crate::physics::faults::STATE_BOUND;
use crate::physics::perturbation::uniform;
use crate::physics::simd::{self, lane_loop};
use crate::task::action::ActionChunk;
use crate::task::envelope::Envelope;
use crate::task::observation::{self, AxisField};
use crate::task::reference::Reference;
use crate::task::reward;
use crate::task::scenario::{Coupling, Scenario};
use crate::task::sensor::{FilterState, Gyro};
use crate::task::streams::{STREAM_NOISE, STREAM_RELATIVE_NOISE};

/// Instances per tile: the tile's arrays (about 14 KiB) stay in L1.
const TILE: usize = 64;
const TILE_AXES: usize = AXES * TILE;

/// Reference and envelope at one episode time.
pub(super) struct TaskPoint {
    t: f64,
    x_d: f64,
    bound: f64,
}

impl TaskPoint {
    pub(super) fn at(reference: &Reference, envelope: &Envelope, t: f64) -> Self {
        Self {
            t,
            x_d: reference.rate(t),
            bound: envelope.bound(t),
        }
    }

    /// Normalized errors and breach flags of an instance from its two axes' true rates.
    pub(super) fn errors(&self, rate: &[f64], normalized_error: &mut [f64], breach: &mut [bool]) {
        for axis in 0..AXES {
            let (_, nu) = envelope_error(rate[axis], self.x_d, self.bound);
            normalized_error[axis] = nu;
            breach[axis] = reward::breached(nu);
        }
    }
}

/// The rate error e1 = x1 - x_d of a true rate `rate` and its normalized value
/// e1 / (δ1 h1), where `bound` is δ1 h1 (rad/s).
#[inline(always)]
fn envelope_error(rate: f64, x_d: f64, bound: f64) -> (f64, f64) {
    let error = rate - x_d;
    (error, error / bound)
}

/// What the post-step pass reads: the task and the simulator after the physics step.
pub(super) struct Finish<'a> {
    pub(super) scenario: &'a Scenario,
    pub(super) envelope: &'a Envelope,
    pub(super) reference: &'a Reference,
    /// Each instance's reference frequency and phase (the batch's, two per instance)
    /// where the scenario draws them; `None` when every instance tracks `reference`.
    pub(super) reference_draws: Option<&'a [f64]>,
    pub(super) episode_steps: u64,
    pub(super) seeds: &'a [u64],
    pub(super) episode: &'a [u64],
    pub(super) gyro: &'a Gyro,
    /// The relative-rate sensor (`relative_rate`).
    pub(super) relative_gyro: &'a Gyro,
    /// The observation's optional fields.
    pub(super) layout: observation::Layout,
    pub(super) gyro_bias: &'a [f64],
}

/// The per-instance outputs of one chunk of instances.
pub(super) struct StepOutputs<'a> {
    pub(super) obs: &'a mut [f32],
    pub(super) gyro: GyroMemory<'a>,
    pub(super) normalized_error: &'a mut [f64],
    pub(super) integral: &'a mut [f64],
    pub(super) breach: &'a mut [bool],
    pub(super) reward: &'a mut [f64],
    pub(super) cost: &'a mut [f64],
    pub(super) terminated: &'a mut [bool],
    pub(super) truncated: &'a mut [bool],
    pub(super) numerical_fault: &'a mut [bool],
    pub(super) ended: &'a mut [bool],
}

/// The gyro filter states and delay slots of a range of instances, and the filter states
/// of their relative-rate sensors.
pub(super) struct GyroMemory<'a> {
    pub(super) filter: &'a mut [FilterState],
    pub(super) relative: &'a mut [FilterState],
    pub(super) ring: &'a mut [f64],
}

impl GyroMemory<'_> {
    /// Those of local axis `local` (`slots` ring entries per axis).
    fn axis(&mut self, local: usize, slots: usize) -> (&mut FilterState, &mut [f64]) {
        (
            &mut self.filter[local],
            &mut self.ring[local * slots..(local + 1) * slots],
        )
    }
}

/// One tile's values per lane (lane `AXES j + a`: axis `a` of the tile's instance `j`),
/// kept per worker thread so that a step neither allocates nor clears them.
struct Tile {
    /// Reference x_d and envelope half-width δ1 h1(t) of the lane's instance, rad/s.
    x_d: [f64; TILE_AXES],
    bound: [f64; TILE_AXES],
    /// Gyro noise, rad/s (read only when the scenario has noise).
    noise: [f64; TILE_AXES],
    /// Measured rate, rad/s: computed before the SIMD pass unless the gyro is a
    /// passthrough, then by it.
    measured: [f64; TILE_AXES],
    /// True rate error e1 = x1 - x_d (rad/s), ν = e1 / (δ1 h1) and its breach.
    error: [f64; TILE_AXES],
    nu: [f64; TILE_AXES],
    breach: [bool; TILE_AXES],
    /// The state is out of bounds or not finite.
    fault: [bool; TILE_AXES],
    /// Rate error of the measurement, rad/s.
    measured_error: [f64; TILE_AXES],
    /// The observation's per-axis fields of each lane, indexed by [`AxisField`]: two
    /// lanes side by side are the first fields of their instance's row.
    fields: [[f32; observation::AXIS_FIELDS]; TILE_AXES],
}

impl Tile {
    const ZERO: Self = Self {
        x_d: [0.0; TILE_AXES],
        bound: [1.0; TILE_AXES],
        noise: [0.0; TILE_AXES],
        measured: [0.0; TILE_AXES],
        error: [0.0; TILE_AXES],
        nu: [0.0; TILE_AXES],
        breach: [false; TILE_AXES],
        fault: [false; TILE_AXES],
        measured_error: [0.0; TILE_AXES],
        fields: [[0.0; observation::AXIS_FIELDS]; TILE_AXES],
    };
}

thread_local! {
    static TILE_VALUES: RefCell<Tile> = const { RefCell::new(Tile::ZERO) };
}

/// The per-axis fields of an observation, indexed by [`AxisField`], from the axis's
/// reference and envelope half-width (rad/s), measured rate (rad/s), torque (N·m) and
/// command.
#[inline(always)]
fn axis_fields(
    x_d: f64,
    bound: f64,
    measured: f64,
    torque: f64,
    command: f64,
) -> [f32; observation::AXIS_FIELDS] {
    let error = measured - x_d;
    let mut f = [0.0; observation::AXIS_FIELDS];
    f[AxisField::RateError as usize] = error as f32;
    f[AxisField::Reference as usize] = x_d as f32;
    f[AxisField::Rate as usize] = measured as f32;
    f[AxisField::Torque as usize] = torque as f32;
    f[AxisField::EnvelopeBound as usize] = bound as f32;
    f[AxisField::NormalizedError as usize] = (error / bound) as f32;
    f[AxisField::PreviousAction as usize] = command as f32;
    f
}

/// Whether an observation row counts as a numerical fault: a field that is not finite
/// (as f32: a finite f64 beyond f32's range is an infinity there), or a measured rate
/// with |rate| >= [`STATE_BOUND`] (a huge gyro bias or noise, say), as for the true state.
#[inline]
pub(super) fn observation_faulted(row: &[f32]) -> bool {
    let rate = |axis| row[observation::index(axis, AxisField::Rate)];
    non_finite(row) || (0..AXES).any(|axis| f64::from(rate(axis)).abs() >= STATE_BOUND)
}

/// Below this magnitude (half of f32's largest) an f64 and its sum with a rate below
/// [`STATE_BOUND`] convert to finite f32.
const F32_FINITE: f64 = f32::MAX as f64 * 0.5;

/// Whether any of `fields` is an infinity or NaN: the largest magnitude's bits are then at
/// or above +inf's (an integer max, which vectorizes and never branches per field).
#[inline(always)]
fn non_finite(fields: &[f32]) -> bool {
    let largest = fields
        .iter()
        .fold(0u32, |m, v| m.max(v.to_bits() & 0x7fff_ffff));
    largest >= f32::INFINITY.to_bits()
}

/// The per-instance outputs of [`Finish::ends`].
struct Ends {
    cost: f64,
    fault: bool,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

impl Finish<'_> {
    /// Fault check, errors, cost, reward, end flags and observation of every instance of
    /// `out` that stepped (the others are restarted afterwards, one by one); `act` is the
    /// chunk's action state after its action pass.
    pub(super) fn run(
        &self,
        view: &ChunkView<'_>,
        act: &ActionChunk<'_>,
        out: &mut StepOutputs<'_>,
    ) {
        let n = out.reward.len();
        if n == 0 {
            return;
        }
        // Instances stepped in lock-step share their clock: evaluate the reference and the
        // envelope once per distinct time, not once per instance.
        let mut point = TaskPoint::at(self.reference, self.envelope, view.time[0]);
        TILE_VALUES.with_borrow_mut(|tile| {
            for start in (0..n).step_by(TILE) {
                let envs = start..(start + TILE).min(n);
                self.run_tile(view, act, out, envs, &mut point, tile);
            }
        });
    }

    /// [`Finish::run`] for the chunk's instances `envs` (at most [`TILE`]).
    fn run_tile(
        &self,
        view: &ChunkView<'_>,
        act: &ActionChunk<'_>,
        out: &mut StepOutputs<'_>,
        envs: Range<usize>,
        point: &mut TaskPoint,
        tile: &mut Tile,
    ) {
        let s = self.scenario;
        let passthrough = self.gyro.is_passthrough();
        let noisy = s.gyro_noise > 0.0;
        let all_active = act.active[envs.clone()].iter().all(|&a| a);
        let times = &view.time[envs.clone()];
        let ideal = passthrough && !noisy;
        let shared_reference = self.reference_draws.is_none();
        if ideal && shared_reference && all_active && times.iter().all(|&t| t == times[0]) {
            // Lock-step instances with an ideal gyro: every lane has the same reference
            // and envelope.
            if times[0] != point.t {
                *point = TaskPoint::at(self.reference, self.envelope, times[0]);
            }
            tile.x_d[..AXES * times.len()].fill(point.x_d);
            tile.bound[..AXES * times.len()].fill(point.bound);
        } else {
            for (j, e) in envs.clone().enumerate() {
                if !act.active[e] {
                    continue;
                }
                let t = view.time[e];
                if let Some(draws) = self.reference_draws {
                    let i = 2 * (view.env0 + e);
                    let own = self.reference.with_timing(draws[i], draws[i + 1]);
                    *point = TaskPoint::at(&own, self.envelope, t);
                } else if t != point.t {
                    *point = TaskPoint::at(self.reference, self.envelope, t);
                }
                for axis in 0..AXES {
                    let (l, local) = (AXES * j + axis, AXES * e + axis);
                    tile.x_d[l] = point.x_d;
                    tile.bound[l] = point.bound;
                    if ideal {
                        continue;
                    }
                    let noise = self.noise(view.env0 + e, view.steps[e], axis);
                    tile.noise[l] = noise;
                    if !passthrough {
                        let offset = self.gyro_bias[AXES * view.env0 + local] + noise;
                        let (filter, ring) = out.gyro.axis(local, self.gyro.slots());
                        let (step, rate) = (view.steps[e], view.rate[local]);
                        tile.measured[l] = self.gyro.measure(filter, ring, step, rate, offset);
                    }
                }
            }
        }
        let axes = AXES * envs.start..AXES * envs.end;
        let lanes = axes.len();
        lane_loop!(
            simd::selected(), lanes, width lanes,
            (
                lanes: usize = lanes,
                passthrough: bool = passthrough,
                noisy: bool = noisy,
                rate: &[f64] = &view.rate[axes.clone()],
                torque: &[f64] = &view.torque[axes.clone()],
                bias: &[f64] = &self.gyro_bias[AXES * view.env0 + axes.start..],
                command: &[f64] = &act.command[axes.clone()],
                tile: &mut Tile = &mut *tile,
            ),
            setup {
                // A bound the compiler sees, so that no index into the tile needs a
                // bounds check.
                let lanes = lanes.min(TILE_AXES);
                let (rate, torque, bias) = (&rate[..lanes], &torque[..lanes], &bias[..lanes]);
                let command = &command[..lanes];
            },
            |l| {
                let (x_d, bound) = (tile.x_d[l], tile.bound[l]);
                let (error, nu) = envelope_error(rate[l], x_d, bound);
                tile.error[l] = error;
                tile.nu[l] = nu;
                tile.breach[l] = reward::breached(nu);
                // An ideal gyro's `Gyro::measure`, with the offset summed as `observe` does.
                let noise = if noisy { tile.noise[l] } else { 0.0 };
                let measured = if passthrough { rate[l] + (bias[l] + noise) } else { tile.measured[l] };
                tile.measured_error[l] = measured - x_d;
                // The state, the measured rate and every observed field of the axis: with
                // the rates and the torque below STATE_BOUND (and the command within ±1),
                // the f32 fields are finite where the reference, the envelope's half-width
                // and the normalized measured error are (the sum is NaN or large if any is).
                // The time and the extras are checked with the row.
                let nu_measured = (measured - x_d) / bound;
                tile.fault[l] = !(rate[l].abs() < STATE_BOUND
                    && torque[l].abs() < STATE_BOUND
                    && measured.abs() < STATE_BOUND
                    && x_d.abs() + bound + nu_measured.abs() < F32_FINITE);
                tile.fields[l] = axis_fields(x_d, bound, measured, torque[l], command[l]);
            }
        );
        if all_active {
            self.combine::<true>(view, act, out, envs, tile);
        } else {
            self.combine::<false>(view, act, out, envs, tile);
        }
    }

    /// The per-instance outputs of the tile's instances `envs` from its lanes: cost,
    /// reward and end flags from the two axes, and the rows. `ALL`: every instance of
    /// `envs` stepped, so no pass tests `act.active` and the per-axis outputs are copied
    /// whole. The flags and the rows have a pass each: one pass writing all of them keeps
    /// more slices live than there are registers.
    #[inline(always)]
    fn combine<const ALL: bool>(
        &self,
        view: &ChunkView<'_>,
        act: &ActionChunk<'_>,
        out: &mut StepOutputs<'_>,
        envs: Range<usize>,
        tile: &Tile,
    ) {
        let m = envs.len();
        let axes = AXES * envs.start..AXES * envs.end;
        let active = &act.active[envs.clone()];
        let stepped = |j: usize| ALL || active[j];
        let lanes = AXES * m;
        let (nu, breach) = (&tile.nu[..lanes], &tile.breach[..lanes]);
        let applied = &act.applied[axes.clone()];
        if ALL {
            out.normalized_error[axes.clone()].copy_from_slice(nu);
            out.breach[axes.clone()].copy_from_slice(breach);
        }
        let steps = &view.steps[envs.clone()];
        let d = out.obs.len() / out.reward.len();
        let cost = &mut out.cost[envs.clone()];
        let numerical_fault = &mut out.numerical_fault[envs.clone()];
        let reward = &mut out.reward[envs.clone()];
        let terminated = &mut out.terminated[envs.clone()];
        let truncated = &mut out.truncated[envs.clone()];
        let ended = &mut out.ended[envs.clone()];
        for j in 0..m {
            ended[j] = false;
            if !stepped(j) {
                continue;
            }
            let lane = AXES * j;
            if !ALL {
                let local = axes.start + lane..axes.start + lane + AXES;
                out.normalized_error[local.clone()].copy_from_slice(&nu[lane..lane + AXES]);
                out.breach[local].copy_from_slice(&breach[lane..lane + AXES]);
            }
            let o = self.ends(tile, applied, lane, steps[j]);
            (cost[j], numerical_fault[j], reward[j]) = (o.cost, o.fault, o.reward);
            (terminated[j], truncated[j]) = (o.terminated, o.truncated);
            ended[j] = o.terminated || o.truncated;
        }
        let rows = out.obs[d * envs.start..d * envs.end].chunks_exact_mut(d);
        let history = self.layout.history;
        for (j, row) in rows.enumerate().filter(|&(j, _)| stepped(j)) {
            let (lane, e) = (AXES * j, envs.start + j);
            if history > 0 {
                // The row still holds the observation the agent acted on: its per-axis
                // fields become the first block, the older blocks move one back.
                let (h, b) = (self.layout.history(0), observation::HISTORY_BLOCK);
                row.copy_within(h..h + b * (history - 1), h + b);
                row.copy_within(0..b, h);
            }
            row[..AXES * observation::AXIS_FIELDS]
                .copy_from_slice(tile.fields[lane..lane + AXES].as_flattened());
            row[observation::TIME] = view.time[e] as f32;
            let local = AXES * e;
            let integral = &mut out.integral[local..local + AXES];
            let measured_error = [tile.measured_error[lane], tile.measured_error[lane + 1]];
            let memory = Extras {
                integral,
                relative: &mut out.gyro.relative[local..local + AXES],
                adrc: &act.adrc[local..local + AXES],
            };
            self.write_extras(view, e, row, measured_error, memory, true);
            if !numerical_fault[j] && non_finite(&row[observation::TIME..]) {
                // The state is within bounds but what the controller would see is not:
                // the same fault, so no infinity reaches a policy unflagged.
                (numerical_fault[j], reward[j]) = (true, 0.0);
                (terminated[j], truncated[j], ended[j]) = (false, true, true);
            }
        }
    }

    /// The outputs of the instance whose axes are the tile's lanes `lane` and `lane + 1`,
    /// with the clipped actions `applied` (the tile's, two per instance) and `steps`
    /// control periods since its reset.
    #[inline(always)]
    fn ends(&self, tile: &Tile, applied: &[f64], lane: usize, steps: u64) -> Ends {
        let s = self.scenario;
        let pair = |x: &[f64]| [x[lane], x[lane + 1]];
        let breaches = u8::from(tile.breach[lane]) + u8::from(tile.breach[lane + 1]);
        let fault = tile.fault[lane] || tile.fault[lane + 1];
        let reward = if fault {
            0.0
        } else {
            let (nu, error, a) = (pair(&tile.nu), pair(&tile.error), pair(applied));
            reward::reward(
                s.reward,
                nu,
                error,
                s.reference_amplitude,
                a,
                s.effort_penalty,
            )
        };
        Ends {
            cost: f64::from(breaches),
            fault,
            reward,
            terminated: s.terminate_on_breach && breaches > 0 && !fault,
            truncated: fault || steps >= self.episode_steps,
        }
    }

    /// The first observation of instance `env` (the batch's index; `view` is the whole
    /// batch), per the layout of [`crate::task::observation`]: what a real controller
    /// measures, the rate through the gyro ([`Gyro::measure`]; `gyro` holds the batch's
    /// memory). `command` holds the agent's commands c of both axes, `integral` ∫e1 dt,
    /// `adrc` the ADRC observer states of both axes. Every history block repeats the
    /// observation's own per-axis fields.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn observe(
        &self,
        view: &ChunkView<'_>,
        env: usize,
        point: &TaskPoint,
        o: &mut [f32],
        command: &[f64],
        integral: &mut [f64],
        adrc: &[AdrcState],
        gyro: &mut GyroMemory<'_>,
    ) {
        let e = env - view.env0;
        let step = view.steps[e];
        let mut measured_error = [0.0; AXES];
        for (axis, fields) in o[..AXES * observation::AXIS_FIELDS]
            .chunks_exact_mut(observation::AXIS_FIELDS)
            .enumerate()
        {
            let (i, local) = (env * AXES + axis, e * AXES + axis);
            let (filter, ring) = gyro.axis(local, self.gyro.slots());
            let offset = self.gyro_bias[i] + self.noise(env, step, axis);
            let rate = self
                .gyro
                .measure(filter, ring, step, view.rate[local], offset);
            measured_error[axis] = rate - point.x_d;
            fields.copy_from_slice(&axis_fields(
                point.x_d,
                point.bound,
                rate,
                view.torque[local],
                command[axis],
            ));
        }
        o[observation::TIME] = point.t as f32;
        let (h, b) = (self.layout.history(0), observation::HISTORY_BLOCK);
        for j in 0..self.layout.history {
            o.copy_within(0..b, h + b * j);
        }
        let memory = Extras {
            integral,
            relative: &mut gyro.relative[AXES * e..AXES * (e + 1)],
            adrc,
        };
        self.write_extras(view, e, o, measured_error, memory, false);
    }

    /// The optional fields of chunk instance `e`'s row `o` but the history: the privileged
    /// carrier rates, ∫e1 dt of the measured errors (a step, `accumulate`, first adds
    /// e1 dt), the relative rates through their sensor, the ADRC observer states and the
    /// coupled gimbal's elevation.
    #[inline(always)]
    fn write_extras(
        &self,
        view: &ChunkView<'_>,
        e: usize,
        o: &mut [f32],
        measured_error: [f64; AXES],
        memory: Extras<'_>,
        accumulate: bool,
    ) {
        let s = self.scenario;
        let layout = &self.layout;
        let integral = memory.integral;
        if s.privileged {
            for axis in 0..AXES {
                let local = e * AXES + axis;
                let carrier = view.relative_rate[local] - view.rate[local];
                o[observation::carrier_rate(axis)] = carrier as f32;
            }
        }
        if s.integral_error {
            for axis in 0..AXES {
                if accumulate {
                    integral[axis] += measured_error[axis] * s.dt;
                }
                o[layout.integral_error(axis)] = integral[axis] as f32;
            }
        }
        if s.relative_rate {
            let (env, step) = (view.env0 + e, view.steps[e]);
            for axis in 0..AXES {
                let local = e * AXES + axis;
                let noise = self.relative_noise(env, step, axis);
                let v = self.relative_gyro.measure(
                    &mut memory.relative[axis],
                    &mut [],
                    step,
                    view.relative_rate[local],
                    noise,
                );
                o[layout.relative_rate(axis)] = v as f32;
            }
        }
        if s.adrc_states {
            for (axis, state) in memory.adrc.iter().enumerate() {
                for (k, &z) in state.estimate.iter().enumerate() {
                    o[layout.adrc_state(axis, k)] = z as f32;
                }
            }
        }
        if s.coupling == Coupling::Gimbal {
            o[observation::elevation(o.len())] = view.angle[AXES * e] as f32;
        }
    }

    /// The gyro noise of axis `axis` of instance `env` after control period `step`, rad/s
    /// (0 without noise).
    #[inline(always)]
    fn noise(&self, env: usize, step: u64, axis: usize) -> f64 {
        let s = self.scenario;
        if s.gyro_noise > 0.0 {
            let key = [STREAM_NOISE, self.episode[env], step, axis as u64];
            s.gyro_noise * standard_normal(self.seeds[env], key)
        } else {
            0.0
        }
    }

    /// The relative-rate sensor's noise of axis `axis` of instance `env` after control
    /// period `step`, rad/s (0 without noise): its own stream, so that turning it on
    /// changes no other draw.
    #[inline(always)]
    fn relative_noise(&self, env: usize, step: u64, axis: usize) -> f64 {
        let s = self.scenario;
        if s.relative_rate_noise > 0.0 {
            let key = [STREAM_RELATIVE_NOISE, self.episode[env], step, axis as u64];
            s.relative_rate_noise * standard_normal(self.seeds[env], key)
        } else {
            0.0
        }
    }
}

/// The per-axis memory behind an instance's optional fields (its two axes' entries).
struct Extras<'a> {
    /// ∫e1 dt, rad.
    integral: &'a mut [f64],
    /// The relative-rate sensor's filter states.
    relative: &'a mut [FilterState],
    /// The ADRC observer states after this period's update.
    adrc: &'a [AdrcState],
}

/// A standard normal draw keyed like [`uniform`] (Box-Muller).
fn standard_normal(seed: u64, key: [u64; 4]) -> f64 {
    let u1 = uniform(seed, &[key[0], key[1], key[2], key[3], 0]);
    let u2 = uniform(seed, &[key[0], key[1], key[2], key[3], 1]);
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
