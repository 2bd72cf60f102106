//! Layout of the observation vector shared by the environments and the reference
//! policies, so classical and learned controllers see exactly the same information.
//!
//! Per instance, `float32`:
//!
//! | index | field |
//! |---|---|
//! | `7 a + 0` | rate error e1 = x1 - x_d of axis `a`, rad/s |
//! | `7 a + 1` | reference x_d, rad/s |
//! | `7 a + 2` | measured rate x1 (gyro), rad/s |
//! | `7 a + 3` | motor torque x2, N·m |
//! | `7 a + 4` | envelope half-width δ1 h1(t), rad/s |
//! | `7 a + 5` | normalized error e1 / (δ1 h1(t)) (inside while in (-1, 1)) |
//! | `7 a + 6` | previous action of axis `a`, in [-1, 1] |
//! | `14` | time since reset t, s |
//! | `15 + a` | (privileged, optional) carrier rate w of axis `a`, rad/s |
//! | `I + a` | (`integral_error`, optional) ∫e1 dt of axis `a` since reset, rad |
//! | `R + a` | (`relative_rate`, optional) relative rate v = x1 + w of axis `a` from a base-mounted gyro, rad/s |
//! | `Z + 3 a + k` | (`adrc_states`, optional) ADRC observer state z_{k+1} of axis `a`: z1 rate (rad/s), z2 its derivative (rad/s²), z3 total disturbance f (rad/s³) |
//! | `H + 14 j + i` | (`history = k`, optional, j < k) field `i` (< 14) of the observation j + 1 steps back |
//! | last | (coupled gimbal only) elevation angle θ, rad |
//!
//! Each optional block starts where the ones before it end ([`Layout`] holds the
//! offsets `I`, `R`, `Z`, `H`): 15, plus 2 with the privileged fields, 2 with the
//! integrals, 2 with the relative rates, 6 with the ADRC states, 14 k with the history.
//! The elevation is the encoder angle of the inner gimbal, which a controller needs for
//! the secant correction of yaw (the yaw gyro sees the azimuth motor through cos θ).
//! The relative rate is measured by its own sensor (`relative_rate_noise`,
//! `relative_rate_omega_n`, `relative_rate_zeta`: the gyro's filter with its own noise
//! stream). The ADRC states are those after the period's observer update, which the
//! action pass ran on the measured rate of the observation the agent acted on and the
//! voltage applied over the period before: the residual ADRC's own with
//! `residual = "adrc"`, otherwise an observer with the `residual_adrc` gains run beside
//! the task ([`crate::law::adrc::AdrcParams::observe`]); 0 in an episode's first
//! observation, before the observer's first sample. The history block j holds the
//! per-axis fields (indices 0 to 13) of the observation j + 1 steps back, most recent
//! first; an episode's first observation repeats its own fields in every block
//! (Gymnasium's `FrameStackObservation` with `padding_type = "reset"`).
//! `previous_action` is the agent's command after clipping (in increment mode, the
//! accumulated command that the increments move).
//!
//! Axis `a` is 0 for pitch and 1 for yaw.

use crate::task::envelope::Envelope;

/// One per-axis field of the observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum AxisField {
    /// e1 = x1 - x_d, rad/s.
    RateError = 0,
    /// x_d, rad/s.
    Reference = 1,
    /// x1, rad/s.
    Rate = 2,
    /// x2, N·m.
    Torque = 3,
    /// δ1 h1(t), rad/s.
    EnvelopeBound = 4,
    /// e1 / (δ1 h1(t)).
    NormalizedError = 5,
    /// Previous action, in [-1, 1].
    PreviousAction = 6,
}

/// Fields per axis.
pub const AXIS_FIELDS: usize = 7;
/// Index of the time since reset.
pub const TIME: usize = 2 * AXIS_FIELDS;
/// Length of the observation without privileged fields.
pub const BASE_DIM: usize = TIME + 1;
/// Length with the privileged carrier rate of both axes appended.
pub const PRIVILEGED_DIM: usize = BASE_DIM + 2;

/// Index of `field` of `axis` within one observation.
#[inline(always)]
pub const fn index(axis: usize, field: AxisField) -> usize {
    axis * AXIS_FIELDS + field as usize
}

/// Values per ADRC observer state block of one axis (z1, z2, z3).
pub const ADRC_STATES: usize = 3;
/// Values of one history block: the per-axis fields of both axes.
pub const HISTORY_BLOCK: usize = 2 * AXIS_FIELDS;
/// Largest `history` (blocks of past observations).
pub const MAX_HISTORY: usize = 16;

/// Which optional fields an observation has; the one home of their offsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    /// The privileged carrier rates.
    pub privileged: bool,
    /// ∫e1 dt of both axes.
    pub integral_error: bool,
    /// The base-mounted gyro's relative rates of both axes.
    pub relative_rate: bool,
    /// The ADRC observer's states of both axes.
    pub adrc_states: bool,
    /// Blocks of past per-axis fields (0 to [`MAX_HISTORY`]).
    pub history: usize,
    /// The coupled gimbal's elevation.
    pub elevation: bool,
}

impl Layout {
    /// Index of ∫e1 dt of `axis` (with `integral_error`).
    #[inline(always)]
    pub const fn integral_error(&self, axis: usize) -> usize {
        BASE_DIM + 2 * self.privileged as usize + axis
    }

    /// Index of the relative rate of `axis` (with `relative_rate`).
    #[inline(always)]
    pub const fn relative_rate(&self, axis: usize) -> usize {
        self.integral_error(0) + 2 * self.integral_error as usize + axis
    }

    /// Index of ADRC observer state `k` (0 for z1, 1 z2, 2 z3) of `axis` (with
    /// `adrc_states`).
    #[inline(always)]
    pub const fn adrc_state(&self, axis: usize, k: usize) -> usize {
        self.relative_rate(0) + 2 * self.relative_rate as usize + ADRC_STATES * axis + k
    }

    /// Index of the first value of history block `j` (the observation j + 1 steps back).
    #[inline(always)]
    pub const fn history(&self, j: usize) -> usize {
        self.adrc_state(0, 0) + 2 * ADRC_STATES * self.adrc_states as usize + HISTORY_BLOCK * j
    }

    /// Length of the observation.
    pub const fn dim(&self) -> usize {
        self.history(self.history) + self.elevation as usize
    }

    /// Field names in index order, for documentation and the Python side.
    pub fn field_names(&self) -> Vec<String> {
        let block: Vec<String> = AXIS_NAMES
            .iter()
            .flat_map(|a| AxisField::ALL.map(|f| format!("{a}.{}", f.name())))
            .collect();
        let mut names = block.clone();
        names.push("time".into());
        let per_axis = |names: &mut Vec<String>, field: &str| {
            names.extend(AXIS_NAMES.iter().map(|a| format!("{a}.{field}")));
        };
        if self.privileged {
            per_axis(&mut names, "carrier_rate");
        }
        if self.integral_error {
            per_axis(&mut names, "integral_error");
        }
        if self.relative_rate {
            per_axis(&mut names, "relative_rate");
        }
        if self.adrc_states {
            for a in AXIS_NAMES {
                names.extend((1..=ADRC_STATES).map(|k| format!("{a}.adrc_z{k}")));
            }
        }
        for j in 1..=self.history {
            names.extend(block.iter().map(|n| format!("history{j}.{n}")));
        }
        if self.elevation {
            names.push("elevation".into());
        }
        names
    }
}

/// Index of the elevation angle θ in a coupled observation of `obs_dim` entries: the
/// last.
#[inline(always)]
pub const fn elevation(obs_dim: usize) -> usize {
    obs_dim - 1
}

/// Index of the privileged carrier rate of `axis`.
#[inline(always)]
pub const fn carrier_rate(axis: usize) -> usize {
    BASE_DIM + axis
}

/// Marks, for each observation of `obs` (`obs_dim` entries each), whether it is the first of
/// an episode: its [`TIME`] field is exactly 0, as the environment writes it at every reset
/// (a clock that has run one step is at least dt > 0). Stateful policies use it to clear
/// their memory without being told about resets. `out` gets one entry per observation;
/// extra entries are left alone.
pub fn episode_starts(obs: &[f32], obs_dim: usize, out: &mut [bool]) {
    for (o, start) in obs.chunks_exact(obs_dim).zip(out.iter_mut()) {
        *start = o[TIME] == 0.0;
    }
}

impl AxisField {
    /// Every field, in index order.
    pub const ALL: [Self; AXIS_FIELDS] = [
        Self::RateError,
        Self::Reference,
        Self::Rate,
        Self::Torque,
        Self::EnvelopeBound,
        Self::NormalizedError,
        Self::PreviousAction,
    ];

    /// The public name, as in [`field_names`] (after the axis).
    pub const fn name(self) -> &'static str {
        match self {
            Self::RateError => "rate_error",
            Self::Reference => "reference",
            Self::Rate => "rate",
            Self::Torque => "torque",
            Self::EnvelopeBound => "envelope_bound",
            Self::NormalizedError => "normalized_error",
            Self::PreviousAction => "previous_action",
        }
    }
}

const AXIS_NAMES: [&str; 2] = ["pitch", "yaw"];

/// The `(low, high)` bounds of an observation of `layout`, float32: previous actions in
/// [-1, 1], time in [0, `time_limit`], the envelope half-width in
/// [0, 1.001 δ (csch θ + h_∞)] (its value at t = 0, with a margin for rounding) and the
/// reference within ±|`reference_amplitude`|, in the history blocks as in the current
/// fields. Rates, torques, errors, the privileged carrier rate, the relative rate and the
/// ADRC states have no physical bound short of the numerical-fault limit, so they span
/// the finite float32 range.
pub fn bounds(
    envelope: &Envelope,
    reference_amplitude: f64,
    time_limit: f64,
    layout: &Layout,
) -> (Vec<f32>, Vec<f32>) {
    let bound0 = envelope.delta * (1.0 / envelope.theta.sinh() + envelope.h_inf);
    let amplitude = reference_amplitude.abs();
    let history = layout.history(0)..layout.history(layout.history);
    let open = (f64::from(-f32::MAX), f64::from(f32::MAX));
    let axis_field = |field: usize| match AxisField::ALL[field % AXIS_FIELDS] {
        AxisField::PreviousAction => (-1.0, 1.0),
        AxisField::EnvelopeBound => (0.0, 1.001 * bound0),
        AxisField::Reference => (-amplitude, amplitude),
        _ => open,
    };
    (0..layout.dim())
        .map(|i| {
            let (low, high) = match i {
                TIME => (0.0, time_limit),
                i if i < TIME => axis_field(i),
                i if history.contains(&i) => axis_field(i - history.start),
                _ => open,
            };
            (low as f32, high as f32)
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every combination of the optional fields (history 0, 1 and 3).
    fn layouts() -> Vec<Layout> {
        let mut all = Vec::new();
        for bits in 0..32u32 {
            for history in [0, 1, 3] {
                let on = |b: u32| bits & (1 << b) != 0;
                all.push(Layout {
                    privileged: on(0),
                    integral_error: on(1),
                    relative_rate: on(2),
                    adrc_states: on(3),
                    history,
                    elevation: on(4),
                });
            }
        }
        all
    }

    #[test]
    fn indices_match_names() {
        let privileged = Layout {
            privileged: true,
            ..Layout::default()
        };
        let names = privileged.field_names();
        assert_eq!(names.len(), PRIVILEGED_DIM);
        assert_eq!(privileged.dim(), PRIVILEGED_DIM);
        assert_eq!(names[index(1, AxisField::Torque)], "yaw.torque");
        assert_eq!(
            names[index(0, AxisField::PreviousAction)],
            "pitch.previous_action"
        );
        assert_eq!(names[TIME], "time");
        assert_eq!(names[carrier_rate(1)], "yaw.carrier_rate");
        assert_eq!(Layout::default().field_names().len(), BASE_DIM);
        assert_eq!(Layout::default().dim(), BASE_DIM);
        for l in layouts() {
            let names = l.field_names();
            let d = l.dim();
            assert_eq!(names.len(), d, "{l:?}");
            let expected = BASE_DIM
                + 2 * (l.privileged as usize
                    + l.integral_error as usize
                    + l.relative_rate as usize)
                + 6 * l.adrc_states as usize
                + HISTORY_BLOCK * l.history
                + l.elevation as usize;
            assert_eq!(d, expected, "{l:?}");
            if l.integral_error {
                assert_eq!(names[l.integral_error(1)], "yaw.integral_error");
            }
            if l.relative_rate {
                assert_eq!(names[l.relative_rate(0)], "pitch.relative_rate");
                assert_eq!(names[l.relative_rate(1)], "yaw.relative_rate");
            }
            if l.adrc_states {
                assert_eq!(names[l.adrc_state(0, 0)], "pitch.adrc_z1");
                assert_eq!(names[l.adrc_state(1, 2)], "yaw.adrc_z3");
            }
            for j in 0..l.history {
                let at = l.history(j) + index(1, AxisField::Rate);
                assert_eq!(names[at], format!("history{}.yaw.rate", j + 1));
            }
            if l.elevation {
                assert_eq!(names[elevation(d)], "elevation");
            }
        }
    }

    #[test]
    fn bounds_hold_the_envelope_at_t0_and_leave_rates_open() {
        let e = Envelope {
            kappa: 10.0,
            theta: 0.1,
            h_inf: 0.03,
            delta: 1.0,
        };
        let privileged = Layout {
            privileged: true,
            ..Layout::default()
        };
        let (low, high) = bounds(&e, -2.0, 0.5, &privileged);
        assert_eq!((low.len(), high.len()), (PRIVILEGED_DIM, PRIVILEGED_DIM));
        let b = index(1, AxisField::EnvelopeBound);
        assert!(high[b] as f64 > e.bound(0.0) && low[b] == 0.0);
        assert_eq!((low[TIME], high[TIME]), (0.0, 0.5));
        let r = index(0, AxisField::Reference);
        assert_eq!((low[r], high[r]), (-2.0, 2.0));
        let a = index(1, AxisField::PreviousAction);
        assert_eq!((low[a], high[a]), (-1.0, 1.0));
        for i in [index(0, AxisField::Rate), carrier_rate(1)] {
            assert_eq!((low[i], high[i]), (-f32::MAX, f32::MAX));
        }
        // The history's blocks are bounded like the current fields.
        let l = Layout {
            relative_rate: true,
            adrc_states: true,
            history: 2,
            ..Layout::default()
        };
        let (low, high) = bounds(&e, -2.0, 0.5, &l);
        assert_eq!(low.len(), l.dim());
        for j in 0..2 {
            for i in 0..HISTORY_BLOCK {
                let at = l.history(j) + i;
                assert_eq!(
                    (low[at], high[at]),
                    (low[i], high[i]),
                    "block {j} field {i}"
                );
            }
        }
        for i in [l.relative_rate(1), l.adrc_state(1, 2)] {
            assert_eq!((low[i], high[i]), (-f32::MAX, f32::MAX));
        }
    }

    #[test]
    fn episode_starts_read_the_clock() {
        let mut obs = vec![0.0f32; 3 * BASE_DIM];
        obs[BASE_DIM + TIME] = 1e-3;
        obs[2 * BASE_DIM + TIME] = -0.0;
        let mut out = [false, true, false];
        episode_starts(&obs, BASE_DIM, &mut out);
        assert_eq!(out, [true, false, true]);
    }
}
