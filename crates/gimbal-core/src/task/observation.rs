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
//! | `D + a` | (`integral_error`, optional) ∫e1 dt of axis `a` since reset, rad |
//! | last | (coupled gimbal only) elevation angle θ, rad |
//!
//! `D` is the length without the integral fields: 15, or 17 with the privileged ones.
//! The elevation is the encoder angle of the inner gimbal, which a controller needs for
//! the secant correction of yaw (the yaw gyro sees the azimuth motor through cos θ).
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

/// Length of an observation with the given optional fields (`elevation`: the coupled
/// gimbal's).
pub const fn dim(privileged: bool, integral_error: bool, elevation: bool) -> usize {
    BASE_DIM + 2 * privileged as usize + 2 * integral_error as usize + elevation as usize
}

/// Index of the elevation angle θ in a coupled observation of `obs_dim` entries: the
/// last.
#[inline(always)]
pub const fn elevation(obs_dim: usize) -> usize {
    obs_dim - 1
}

/// Index of ∫e1 dt of `axis` in an observation with `integral_error` fields.
#[inline(always)]
pub const fn integral_error(axis: usize, privileged: bool) -> usize {
    dim(privileged, false, false) + axis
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

/// Field names in index order, for documentation and the Python side.
pub fn field_names(privileged: bool, integral_error: bool, elevation: bool) -> Vec<String> {
    let mut names: Vec<String> = AXIS_NAMES
        .iter()
        .flat_map(|a| AxisField::ALL.map(|f| format!("{a}.{}", f.name())))
        .collect();
    names.push("time".into());
    if privileged {
        names.extend(AXIS_NAMES.iter().map(|a| format!("{a}.carrier_rate")));
    }
    if integral_error {
        names.extend(AXIS_NAMES.iter().map(|a| format!("{a}.integral_error")));
    }
    if elevation {
        names.push("elevation".into());
    }
    names
}

/// The `(low, high)` bounds of an observation of `obs_dim` fields, float32: previous
/// actions in [-1, 1], time in [0, `time_limit`], the envelope half-width in
/// [0, 1.001 δ (csch θ + h_∞)] (its value at t = 0, with a margin for rounding) and the
/// reference within ±|`reference_amplitude`|. Rates, torques, errors and the privileged
/// carrier rate have no physical bound short of the numerical-fault limit, so they span
/// the finite float32 range.
pub fn bounds(
    envelope: &Envelope,
    reference_amplitude: f64,
    time_limit: f64,
    obs_dim: usize,
) -> (Vec<f32>, Vec<f32>) {
    let bound0 = envelope.delta * (1.0 / envelope.theta.sinh() + envelope.h_inf);
    let amplitude = reference_amplitude.abs();
    (0..obs_dim)
        .map(|i| {
            let (low, high) = match i {
                TIME => (0.0, time_limit),
                i if i < TIME => match AxisField::ALL[i % AXIS_FIELDS] {
                    AxisField::PreviousAction => (-1.0, 1.0),
                    AxisField::EnvelopeBound => (0.0, 1.001 * bound0),
                    AxisField::Reference => (-amplitude, amplitude),
                    _ => (f64::from(-f32::MAX), f64::from(f32::MAX)),
                },
                _ => (f64::from(-f32::MAX), f64::from(f32::MAX)),
            };
            (low as f32, high as f32)
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_match_names() {
        let names = field_names(true, false, false);
        assert_eq!(names.len(), PRIVILEGED_DIM);
        assert_eq!(names[index(1, AxisField::Torque)], "yaw.torque");
        assert_eq!(
            names[index(0, AxisField::PreviousAction)],
            "pitch.previous_action"
        );
        assert_eq!(names[TIME], "time");
        assert_eq!(names[carrier_rate(1)], "yaw.carrier_rate");
        assert_eq!(field_names(false, false, false).len(), BASE_DIM);
        for privileged in [false, true] {
            let names = field_names(privileged, true, false);
            assert_eq!(names.len(), dim(privileged, true, false));
            assert_eq!(names[integral_error(1, privileged)], "yaw.integral_error");
            for integral in [false, true] {
                let names = field_names(privileged, integral, true);
                let d = dim(privileged, integral, true);
                assert_eq!(names.len(), d);
                assert_eq!(names[elevation(d)], "elevation");
                assert_eq!(d, dim(privileged, integral, false) + 1);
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
        let (low, high) = bounds(&e, -2.0, 0.5, PRIVILEGED_DIM);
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
