//! Metrics of one run (docs/design.md section 5), shared by `evaluate`, `sweep` and
//! `reproduce`.
//!
//! Every series is one axis of one run sampled every `dt` seconds, sample `k` at
//! t_k = k dt (sample 0 is the state at the episode start, before the first action). A
//! voltage sample `k` is the voltage applied over [t_k, t_k + dt). Integrals are
//! rectangle sums over the samples: IAE = Σ |e_k| dt, ISE = Σ e_k² dt,
//! ITAE = Σ t_k |e_k| dt.
//!
//! Step metrics follow python-control's `step_info` (control/timeresp.py, v0.10) on the
//! sampled response with `T = [k dt]`: the same final-value rule, the same 2 % settling
//! threshold and comparison (`>=` is outside), the same sample chosen as the settling
//! time, the same overshoot and rise-time formulas; see [`step_info`].
//!
//! Disturbance isolation is the single-frequency DFT of the response and of the carrier
//! rate over the same final window of a whole number of disturbance periods; see
//! [`disturbance_isolation`].
//!
//! The envelope metrics after the transient (the late breach rate and the late
//! max |e|/bound) count the samples at t_k >= [`TRANSIENT_SECONDS`]. A run with no such
//! sample has no late window: its late metrics are NaN, which means "not measured" (a
//! run no longer than the transient), never "no breach".

use crate::error::{ensure_finite, GimbalError, Result};
use crate::task::envelope::Envelope;
use crate::task::reward;

/// Threshold of the settling band of [`step_info`]: python-control's default
/// `SettlingTimeThreshold`, ±2 % of the final value.
pub const SETTLING_THRESHOLD: f64 = 0.02;

/// Rise-time limits of [`step_info`]: python-control's default `RiseTimeLimits`, 10 % and
/// 90 % of the final value.
pub const RISE_TIME_LIMITS: (f64, f64) = (0.1, 0.9);

/// The transient, s: samples at t_k >= this are "late" ([`EnvelopeStats::late_breach_rate`],
/// [`EnvelopeStats::late_max_normalized_error`]), and the isolation window of the reports
/// holds the whole disturbance periods after it. At 0.5 s the paper's envelope
/// (κ1 = 10 /s, θ1 = 0.1) has decayed to within csch(5.1) = 0.012 of its steady
/// half-width.
pub const TRANSIENT_SECONDS: f64 = 0.5;

/// Integrals and norms of the rate error e = x1 - x_d over the whole run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingErrors {
    /// Integral of |e|, rad.
    pub iae: f64,
    /// Integral of e², rad²/s.
    pub ise: f64,
    /// Integral of t |e|, rad·s.
    pub itae: f64,
    /// Root mean square of e over the samples, rad/s.
    pub rmse: f64,
    /// Largest |e|, rad/s.
    pub max_abs: f64,
}

/// Step-response characteristics, as python-control's `step_info` returns them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The final value Y the others are relative to, in the response's unit (rad/s).
    pub steady_state_value: f64,
    /// Time from first reaching 10 % to first reaching 90 % of Y, s; `None` if the
    /// response never reaches one of them (python-control raises then).
    pub rise_time: Option<f64>,
    /// Time of the first sample after the last one outside the ±2 % band around Y, s
    /// (0 if no sample is outside); `None` if the last sample is outside (python-control
    /// returns NaN).
    pub settling_time: Option<f64>,
    /// Overshoot, % of |Y|: 100 (max(sgn(Y) y) - |Y|) / |Y| if positive, else 0.
    pub overshoot: f64,
    /// Largest |y|, in the response's unit.
    pub peak: f64,
    /// Time of the first sample where |y| is largest, s.
    pub peak_time: f64,
}

/// Breaches of the performance envelope |e| < δ1 h1(t).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeStats {
    /// Samples with |e_k| >= δ1 h1(t_k).
    pub breaches: usize,
    /// Fraction of samples breached, in [0, 1].
    pub breach_rate: f64,
    /// Time of the first breached sample, s; `None` if there is none.
    pub first_breach_time: Option<f64>,
    /// Largest |e_k| / (δ1 h1(t_k)) (< 1 exactly when no sample breaches).
    pub max_normalized_error: f64,
    /// Fraction of the samples at t_k >= [`TRANSIENT_SECONDS`] that breach, in [0, 1];
    /// NaN if the run has no such sample (not measured).
    pub late_breach_rate: f64,
    /// Largest |e_k| / (δ1 h1(t_k)) over the samples at t_k >= [`TRANSIENT_SECONDS`]; NaN
    /// if the run has no such sample.
    pub late_max_normalized_error: f64,
}

/// Size of the control signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlEffort {
    /// Root mean square voltage, V.
    pub rms: f64,
    /// Largest |u|, V.
    pub peak: f64,
}

/// Attenuation of a sinusoidal carrier-rate disturbance at its frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Isolation {
    /// Disturbance frequency ω_d, rad/s.
    pub omega: f64,
    /// Whole disturbance periods in the window.
    pub periods: usize,
    /// Samples in the window (round(periods 2π / (ω_d dt))).
    pub window_samples: usize,
    /// |X1(ω_d)|: amplitude of the response at ω_d, rad/s.
    pub response_amplitude: f64,
    /// |W(ω_d)|: amplitude of the carrier rate at ω_d, rad/s.
    pub disturbance_amplitude: f64,
    /// Disturbance isolation ratio DIR = 20 log10(|X1| / |W|), dB (negative is
    /// attenuation).
    pub dir_db: f64,
    /// Isolation = 100 (1 - |X1| / |W|), % (the paper's "95 % isolation").
    pub isolation_pct: f64,
}

/// One axis of one recorded run: the inputs of [`RunMetrics::compute`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Run<'a> {
    /// Sample period, s.
    pub dt: f64,
    /// Reference x_d per sample, rad/s.
    pub reference: &'a [f64],
    /// Inertial rate x1 per sample, rad/s.
    pub rate: &'a [f64],
    /// Applied voltage u per sample, V.
    pub voltage: &'a [f64],
    /// Carrier rate w per sample, rad/s, if recorded (needed for isolation).
    pub carrier_rate: Option<&'a [f64]>,
}

/// Which series [`RunMetrics::compute`] measures disturbance isolation on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IsolationSignal {
    /// The inertial rate x1 (X1 of docs/design.md section 5). With a constant reference this is
    /// the same as [`IsolationSignal::RateError`], since the window's mean is removed.
    #[default]
    Rate,
    /// The rate error e1 = x1 - x_d: what the rate does that was not commanded. Use it for
    /// a time-varying reference whose frequency is close to the disturbance's (the paper's
    /// sine task: π rad/s reference, 3 rad/s disturbance), where a window of a few seconds
    /// cannot separate the two in x1.
    RateError,
}

/// What [`RunMetrics::compute`] measures against: the task's specification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsSpec {
    /// The rate-error envelope of the task (the scenario's κ1, θ1, h1∞, δ1).
    pub envelope: Envelope,
    /// Reference amplitude the percentages are relative to (the step height), rad/s.
    pub amplitude: f64,
    /// The reference is a step of height `amplitude` from t = 0: compute [`StepInfo`] on
    /// the rate with final value `amplitude` (python-control's `yfinal`).
    pub step: bool,
    /// Length of the final window of the steady-state error, s. Default 1.
    pub final_window: f64,
    /// Settling band, fraction of the final value. Default [`SETTLING_THRESHOLD`].
    pub settling_threshold: f64,
    /// Disturbance frequency ω_d for isolation, rad/s; `None` skips isolation.
    pub disturbance_omega: Option<f64>,
    /// Whole disturbance periods in the isolation window, ending at the last sample.
    /// Default 1.
    pub isolation_periods: usize,
    /// The series isolation is measured on. Default [`IsolationSignal::Rate`].
    pub isolation_signal: IsolationSignal,
}

impl MetricsSpec {
    /// A spec for a step of `amplitude` rad/s with the task `envelope`, a 1 s final
    /// window, the 2 % settling band and no isolation.
    pub fn step(envelope: Envelope, amplitude: f64) -> Self {
        Self {
            envelope,
            amplitude,
            step: true,
            final_window: 1.0,
            settling_threshold: SETTLING_THRESHOLD,
            disturbance_omega: None,
            isolation_periods: 1,
            isolation_signal: IsolationSignal::Rate,
        }
    }
}

/// All section 5 metrics of one axis of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunMetrics {
    /// IAE, ISE, ITAE, RMSE of the rate error.
    pub tracking: TrackingErrors,
    /// Steady-state error: max |e| over the final window, % of |amplitude|.
    pub steady_state_error: f64,
    /// Step metrics of the rate, if the spec says the reference is a step.
    pub step: Option<StepInfo>,
    /// Isolation at the disturbance frequency, if the spec names one.
    pub isolation: Option<Isolation>,
    /// Envelope breaches.
    pub envelope: EnvelopeStats,
    /// Control effort.
    pub effort: ControlEffort,
}

impl RunMetrics {
    /// Computes every metric of `run` against `spec`. Errors on mismatched or empty
    /// series, non-finite samples, dt <= 0, a zero amplitude, or an isolation window that
    /// does not fit (see [`disturbance_isolation`]).
    pub fn compute(run: &Run<'_>, spec: &MetricsSpec) -> Result<Self> {
        let n = run.rate.len();
        check_dt(run.dt)?;
        check_series("rate", run.rate, n)?;
        check_series("reference", run.reference, n)?;
        check_series("voltage", run.voltage, n)?;
        if let Some(w) = run.carrier_rate {
            check_series("carrier_rate", w, n)?;
        }
        check_amplitude(spec.amplitude)?;
        spec.envelope.validate("1")?;

        // One pass: tracking errors, envelope, effort.
        let mut acc = TrackingAccumulator::default();
        let mut env = EnvelopeAccumulator::default();
        let (mut u2, mut u_peak) = (0.0, 0.0f64);
        for k in 0..n {
            let t = k as f64 * run.dt;
            let e = run.rate[k] - run.reference[k];
            acc.add(e, t);
            env.add(e, t, &spec.envelope);
            let u = run.voltage[k];
            u2 += u * u;
            u_peak = u_peak.max(u.abs());
        }
        let tracking = acc.finish(run.dt, n);
        let envelope = env.finish(n);
        let effort = ControlEffort {
            rms: (u2 / n as f64).sqrt(),
            peak: u_peak,
        };

        let window = window_len(spec.final_window, run.dt, n)?;
        let tail_max = (n - window..n)
            .map(|k| (run.rate[k] - run.reference[k]).abs())
            .fold(0.0, f64::max);
        let steady_state_error = 100.0 * tail_max / spec.amplitude.abs();

        let step = if spec.step {
            Some(step_info(
                run.rate,
                run.dt,
                Some(spec.amplitude),
                spec.settling_threshold,
            )?)
        } else {
            None
        };
        let isolation = match spec.disturbance_omega {
            None => None,
            Some(omega) => {
                let w = run.carrier_rate.ok_or_else(|| GimbalError::OutOfRange {
                    name: "carrier_rate".into(),
                    message: "isolation needs the recorded carrier rate".into(),
                })?;
                let error: Vec<f64>;
                let response = match spec.isolation_signal {
                    IsolationSignal::Rate => run.rate,
                    IsolationSignal::RateError => {
                        error = run
                            .rate
                            .iter()
                            .zip(run.reference)
                            .map(|(x, r)| x - r)
                            .collect();
                        &error
                    }
                };
                Some(disturbance_isolation(
                    response,
                    w,
                    run.dt,
                    omega,
                    spec.isolation_periods,
                )?)
            }
        };
        Ok(Self {
            tracking,
            steady_state_error,
            step,
            isolation,
            envelope,
            effort,
        })
    }
}

/// IAE, ISE, ITAE, RMSE and max |e| of the rate-error series `error` (rad/s) sampled every
/// `dt` s.
pub fn tracking_errors(error: &[f64], dt: f64) -> Result<TrackingErrors> {
    check_dt(dt)?;
    check_series("error", error, error.len())?;
    let mut acc = TrackingAccumulator::default();
    for (k, &e) in error.iter().enumerate() {
        acc.add(e, k as f64 * dt);
    }
    Ok(acc.finish(dt, error.len()))
}

/// Breach statistics of the rate-error series `error` (rad/s, sampled every `dt` s from
/// t = 0) against `envelope`.
pub fn envelope_breaches(error: &[f64], dt: f64, envelope: &Envelope) -> Result<EnvelopeStats> {
    check_dt(dt)?;
    check_series("error", error, error.len())?;
    envelope.validate("1")?;
    let mut acc = EnvelopeAccumulator::default();
    for (k, &e) in error.iter().enumerate() {
        acc.add(e, k as f64 * dt, envelope);
    }
    Ok(acc.finish(error.len()))
}

/// RMS and peak of the voltage series `voltage` (V).
pub fn control_effort(voltage: &[f64]) -> Result<ControlEffort> {
    check_series("voltage", voltage, voltage.len())?;
    let n = voltage.len() as f64;
    Ok(ControlEffort {
        rms: (voltage.iter().map(|u| u * u).sum::<f64>() / n).sqrt(),
        peak: voltage.iter().fold(0.0, |m, u| m.max(u.abs())),
    })
}

/// Max |e| over the last `window` seconds (round(window/dt) samples, at least 1), as % of
/// |amplitude|.
pub fn steady_state_error(error: &[f64], dt: f64, window: f64, amplitude: f64) -> Result<f64> {
    check_dt(dt)?;
    check_series("error", error, error.len())?;
    check_amplitude(amplitude)?;
    let w = window_len(window, dt, error.len())?;
    let tail = error[error.len() - w..]
        .iter()
        .fold(0.0, |m: f64, e| m.max(e.abs()));
    Ok(100.0 * tail / amplitude.abs())
}

/// Step characteristics of `response` sampled every `dt` s (sample k at k dt), as
/// python-control's `step_info(response, T, yfinal=final_value,
/// SettlingTimeThreshold=settling_threshold)`:
///
/// * Y = `final_value`, or the last sample if `None`; it must be finite and nonzero;
/// * rise time: `T[first k with sgn(Y)(y_k - 0.1 Y) >= 0]` to
///   `T[first k with sgn(Y)(y_k - 0.9 Y) >= 0]`;
/// * settling time: `T[j + 1]` for the last j with |y_j / Y - 1| >= threshold, `T[0]`
///   if there is none, `None` (NaN there) if j is the last sample;
/// * overshoot: 100 (max_k sgn(Y) y_k - |Y|) / |Y| when positive, else 0;
/// * peak, peak time: the largest |y_k| and the T of its first occurrence.
pub fn step_info(
    response: &[f64],
    dt: f64,
    final_value: Option<f64>,
    settling_threshold: f64,
) -> Result<StepInfo> {
    check_dt(dt)?;
    check_series("response", response, response.len())?;
    if !(settling_threshold.is_finite() && settling_threshold > 0.0) {
        return Err(GimbalError::OutOfRange {
            name: "settling_threshold".into(),
            message: format!("must be finite and > 0, got {settling_threshold}"),
        });
    }
    let y_final = final_value.unwrap_or(response[response.len() - 1]);
    if !(y_final.is_finite() && y_final != 0.0) {
        return Err(GimbalError::OutOfRange {
            name: "final_value".into(),
            message: format!("must be finite and nonzero, got {y_final}"),
        });
    }
    let sgn = y_final.signum();
    let time = |k: usize| k as f64 * dt;
    let first_reaching = |level: f64| {
        response
            .iter()
            .position(|&y| sgn * (y - level * y_final) >= 0.0)
    };
    let rise_time = match (
        first_reaching(RISE_TIME_LIMITS.0),
        first_reaching(RISE_TIME_LIMITS.1),
    ) {
        (Some(lo), Some(hi)) => Some(time(hi) - time(lo)),
        _ => None,
    };
    let settled = match response
        .iter()
        .rposition(|&y| (y / y_final - 1.0).abs() >= settling_threshold)
    {
        None => 0,
        Some(j) => j + 1,
    };
    let settling_time = (settled < response.len()).then(|| time(settled));
    let y_os = response
        .iter()
        .fold(f64::NEG_INFINITY, |m, &y| m.max(sgn * y));
    let dy = y_os.abs() - y_final.abs();
    let overshoot = if dy > 0.0 {
        (100.0 * dy / y_final).abs()
    } else {
        0.0
    };
    let (peak_index, peak) =
        response
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |(i, m), (k, &y)| {
                if y.abs() > m {
                    (k, y.abs())
                } else {
                    (i, m)
                }
            });
    Ok(StepInfo {
        steady_state_value: y_final,
        rise_time,
        settling_time,
        overshoot,
        peak,
        peak_time: time(peak_index),
    })
}

/// Isolation of the carrier-rate disturbance `disturbance` (w, rad/s) in `response` (x1,
/// rad/s) at `omega` (rad/s), both sampled every `dt` s from t = 0.
///
/// The window is the last N = round(`periods` 2π / (ω dt)) samples, a whole number of
/// disturbance periods (to within half a sample). Over it each signal's mean is removed
/// (so a constant reference leaks nothing into the bin) and its amplitude at ω is the
/// single-frequency DFT |X(ω)| = (2/N) |Σ_k (x_k - x̄) e^{-i ω t_k}|, which for a pure
/// sinusoid A sin(ω t + φ) is A to within O(1/N). Errors if the window does not fit,
/// holds fewer than 2 samples, or the disturbance has no component at ω.
pub fn disturbance_isolation(
    response: &[f64],
    disturbance: &[f64],
    dt: f64,
    omega: f64,
    periods: usize,
) -> Result<Isolation> {
    check_dt(dt)?;
    check_series("response", response, response.len())?;
    check_series("disturbance", disturbance, response.len())?;
    if !(omega.is_finite() && omega > 0.0) {
        return Err(GimbalError::OutOfRange {
            name: "omega".into(),
            message: format!("disturbance frequency must be finite and > 0 rad/s, got {omega}"),
        });
    }
    let n = response.len();
    let samples = periods as f64 * std::f64::consts::TAU / (omega * dt);
    let window = samples.round();
    if periods == 0 || window < 2.0 || window > n as f64 {
        return Err(GimbalError::OutOfRange {
            name: "isolation_periods".into(),
            message: format!(
                "{periods} periods of {omega} rad/s at dt = {dt} s need {window} samples; \
                 the run has {n} (and at least 2 are needed)"
            ),
        });
    }
    let window = window as usize;
    let start = n - window;
    let x1 = single_frequency_amplitude(&response[start..], start, dt, omega);
    let w = single_frequency_amplitude(&disturbance[start..], start, dt, omega);
    if w <= 0.0 {
        return Err(GimbalError::OutOfRange {
            name: "disturbance".into(),
            message: format!("has no component at {omega} rad/s in the final window"),
        });
    }
    let ratio = x1 / w;
    Ok(Isolation {
        omega,
        periods,
        window_samples: window,
        response_amplitude: x1,
        disturbance_amplitude: w,
        dir_db: 20.0 * ratio.log10(),
        isolation_pct: 100.0 * (1.0 - ratio),
    })
}

/// (2/N) |Σ (x_k - x̄) e^{-i ω t_k}| over `x`, whose first sample is sample `offset`.
fn single_frequency_amplitude(x: &[f64], offset: usize, dt: f64, omega: f64) -> f64 {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let (mut re, mut im) = (0.0, 0.0);
    for (j, &v) in x.iter().enumerate() {
        let (s, c) = (omega * (offset + j) as f64 * dt).sin_cos();
        re += (v - mean) * c;
        im -= (v - mean) * s;
    }
    2.0 * re.hypot(im) / n
}

#[derive(Default)]
struct TrackingAccumulator {
    abs: f64,
    sq: f64,
    time_abs: f64,
    max_abs: f64,
}

impl TrackingAccumulator {
    #[inline]
    fn add(&mut self, e: f64, t: f64) {
        self.abs += e.abs();
        self.sq += e * e;
        self.time_abs += t * e.abs();
        self.max_abs = self.max_abs.max(e.abs());
    }

    fn finish(&self, dt: f64, n: usize) -> TrackingErrors {
        TrackingErrors {
            iae: self.abs * dt,
            ise: self.sq * dt,
            itae: self.time_abs * dt,
            rmse: (self.sq / n as f64).sqrt(),
            max_abs: self.max_abs,
        }
    }
}

#[derive(Default)]
struct EnvelopeAccumulator {
    breaches: usize,
    first: Option<f64>,
    max_normalized: f64,
    late_samples: usize,
    late_breaches: usize,
    late_max_normalized: f64,
}

impl EnvelopeAccumulator {
    /// Adds the sample at `t`. A breach is `reward::breached` of the normalized error,
    /// the rule of the environments and of the rollout's `breach` signal.
    #[inline]
    fn add(&mut self, e: f64, t: f64, envelope: &Envelope) {
        let nu = envelope.normalized(e, t);
        let r = nu.abs();
        let breached = reward::breached(nu);
        self.max_normalized = self.max_normalized.max(r);
        if breached {
            self.breaches += 1;
            self.first.get_or_insert(t);
        }
        if t >= TRANSIENT_SECONDS {
            self.late_samples += 1;
            self.late_breaches += usize::from(breached);
            self.late_max_normalized = self.late_max_normalized.max(r);
        }
    }

    fn finish(&self, n: usize) -> EnvelopeStats {
        let late = self.late_samples > 0;
        EnvelopeStats {
            breaches: self.breaches,
            breach_rate: self.breaches as f64 / n as f64,
            first_breach_time: self.first,
            max_normalized_error: self.max_normalized,
            late_breach_rate: if late {
                self.late_breaches as f64 / self.late_samples as f64
            } else {
                f64::NAN
            },
            late_max_normalized_error: if late {
                self.late_max_normalized
            } else {
                f64::NAN
            },
        }
    }
}

fn check_dt(dt: f64) -> Result<()> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(GimbalError::OutOfRange {
            name: "dt".into(),
            message: format!("must be a finite number of seconds > 0, got {dt}"),
        })
    }
}

fn check_series(name: &str, values: &[f64], expected: usize) -> Result<()> {
    if values.is_empty() || values.len() != expected {
        return Err(GimbalError::Shape {
            name: name.into(),
            expected: format!(
                "{} samples (> 0, one per sample of the run)",
                expected.max(1)
            ),
            got: format!("{} values", values.len()),
        });
    }
    ensure_finite(name, values)
}

fn check_amplitude(amplitude: f64) -> Result<()> {
    if amplitude.is_finite() && amplitude != 0.0 {
        Ok(())
    } else {
        Err(GimbalError::OutOfRange {
            name: "amplitude".into(),
            message: format!("reference amplitude must be finite and nonzero, got {amplitude}"),
        })
    }
}

fn window_len(window: f64, dt: f64, n: usize) -> Result<usize> {
    if !(window.is_finite() && window > 0.0) {
        return Err(GimbalError::OutOfRange {
            name: "final_window".into(),
            message: format!("must be finite and > 0 s, got {window}"),
        });
    }
    Ok(((window / dt).round() as usize).clamp(1, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn sampled(n: usize, f: impl Fn(f64) -> f64) -> Vec<f64> {
        (0..n).map(|k| f(k as f64 * DT)).collect()
    }

    /// Unit step response of ω²/(s² + 2ζω s + ω²).
    fn second_order(zeta: f64, omega: f64) -> impl Fn(f64) -> f64 {
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        move |t| {
            1.0 - (-zeta * omega * t).exp()
                * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin())
        }
    }

    #[test]
    fn first_order_step_by_hand() {
        let tau = 0.1;
        let y = sampled(2001, |t| 1.0 - (-t / tau).exp());
        let s = step_info(&y, DT, Some(1.0), SETTLING_THRESHOLD).unwrap();
        // |y - 1| = e^{-t/τ} >= 0.02 up to τ ln 50 = 0.3912 s: settled at the next sample.
        let ts = tau * 50f64.ln();
        let expect = ((ts / DT).floor() + 1.0) * DT;
        assert!((s.settling_time.unwrap() - expect).abs() < 1e-12, "{s:?}");
        // 10 % at τ ln(10/9), 90 % at τ ln 10: rise τ ln 9, to a sample.
        assert!(
            (s.rise_time.unwrap() - tau * 9f64.ln()).abs() <= DT,
            "{s:?}"
        );
        assert_eq!(s.overshoot, 0.0);
        assert_eq!(s.peak_time, 2.0);
    }

    #[test]
    fn second_order_overshoot_by_hand() {
        let zeta = 0.3;
        let y = sampled(3001, second_order(zeta, 20.0));
        let s = step_info(&y, DT, Some(1.0), SETTLING_THRESHOLD).unwrap();
        let mp = 100.0 * (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
        assert!((s.overshoot - mp).abs() < 1e-3, "{} vs {mp}", s.overshoot);
        let tp = std::f64::consts::PI / (20.0 * (1.0 - zeta * zeta).sqrt());
        assert!((s.peak_time - tp).abs() <= DT);
        assert!((s.peak - (1.0 + mp / 100.0)).abs() < 1e-5);
    }

    #[test]
    fn matches_python_control_step_info() {
        // python-control 0.10.2: ct.step_info(y, T) with T = np.arange(3001) * 1e-3 and y
        // this same formula evaluated in numpy; values printed with repr().
        let y = sampled(3001, second_order(0.3, 20.0));
        let s = step_info(&y, DT, None, SETTLING_THRESHOLD).unwrap();
        assert!((s.rise_time.unwrap() - PC_RISE).abs() < 1e-12);
        assert!((s.settling_time.unwrap() - PC_SETTLING).abs() < 1e-12);
        assert!((s.overshoot - PC_OVERSHOOT).abs() < 1e-9);
        assert!((s.peak - PC_PEAK).abs() < 1e-12);
        assert!((s.peak_time - PC_PEAK_TIME).abs() < 1e-12);
        assert!((s.steady_state_value - PC_FINAL).abs() < 1e-15);
        // Negative step with an explicit final value (yfinal=-2).
        let z: Vec<f64> = y.iter().map(|v| -2.0 * v).collect();
        let s = step_info(&z, DT, Some(-2.0), SETTLING_THRESHOLD).unwrap();
        assert!((s.settling_time.unwrap() - PC_NEG_SETTLING).abs() < 1e-12);
        assert!((s.overshoot - PC_NEG_OVERSHOOT).abs() < 1e-9);
    }

    // python-control 0.10.2 step_info outputs (see the test above).
    const PC_RISE: f64 = 0.066;
    const PC_SETTLING: f64 = 0.562;
    const PC_OVERSHOOT: f64 = 37.23177395821748;
    const PC_PEAK: f64 = 1.372317719259961;
    const PC_PEAK_TIME: f64 = 0.165;
    const PC_FINAL: f64 = 0.9999999851913203;
    const PC_NEG_SETTLING: f64 = 0.562;
    const PC_NEG_OVERSHOOT: f64 = 37.23177192599609;

    #[test]
    fn unsettled_and_never_outside() {
        let y = [0.0, 0.5, 1.0, 1.5];
        let s = step_info(&y, DT, Some(1.0), SETTLING_THRESHOLD).unwrap();
        assert_eq!(s.settling_time, None);
        assert!((s.overshoot - 50.0).abs() < 1e-12);
        let flat = [1.0, 1.005, 0.995];
        let s = step_info(&flat, DT, None, SETTLING_THRESHOLD).unwrap();
        assert_eq!(s.settling_time, Some(0.0));
        assert!(step_info(&y, DT, Some(0.0), SETTLING_THRESHOLD).is_err());
        assert!(step_info(&[], DT, None, SETTLING_THRESHOLD).is_err());
        assert!(step_info(&[1.0, f64::NAN], DT, None, SETTLING_THRESHOLD).is_err());
    }

    #[test]
    fn tracking_integrals_by_hand() {
        let e = [1.0, -2.0, 0.5];
        let m = tracking_errors(&e, 0.5).unwrap();
        assert!((m.iae - 3.5 * 0.5).abs() < 1e-15);
        assert!((m.ise - 5.25 * 0.5).abs() < 1e-15);
        // t = 0, 0.5, 1.0
        assert!((m.itae - (0.0 + 0.5 * 2.0 + 1.0 * 0.5) * 0.5).abs() < 1e-15);
        assert!((m.rmse - (5.25f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(m.max_abs, 2.0);
        // First-order error e^{-t/τ}: IAE → τ, ISE → τ/2, ITAE → τ².
        let tau = 0.05;
        let e = sampled(5000, |t| (-t / tau).exp());
        let m = tracking_errors(&e, DT).unwrap();
        assert!((m.iae - tau).abs() < 0.6 * DT, "{}", m.iae);
        assert!((m.ise - tau / 2.0).abs() < 0.6 * DT);
        assert!((m.itae - tau * tau).abs() < 1e-5);
    }

    #[test]
    fn steady_state_error_uses_the_final_window() {
        let mut e = vec![0.5; 1000];
        e[990] = -0.02;
        for v in &mut e[900..990] {
            *v = 0.01;
        }
        for v in &mut e[991..] {
            *v = 0.0;
        }
        // Last 0.1 s = 100 samples: max |e| = 0.02 of a step of 2 → 1 %.
        let sse = steady_state_error(&e, DT, 0.1, 2.0).unwrap();
        assert!((sse - 1.0).abs() < 1e-12);
        assert!(steady_state_error(&e, DT, 0.0, 2.0).is_err());
        assert!(steady_state_error(&e, DT, 0.1, 0.0).is_err());
    }

    #[test]
    fn pure_sinusoid_isolation() {
        let (omega, n) = (3.0, 5000);
        let w = sampled(n, |t| (omega * t - 0.5).sin());
        // Response: a constant offset plus 5 % of the disturbance, phase shifted.
        let x1 = sampled(n, |t| 1.0 + 0.05 * (omega * t + 0.7).cos());
        let iso = disturbance_isolation(&x1, &w, DT, omega, 2).unwrap();
        assert_eq!(iso.window_samples, 4189); // 2 · 2π/3 / 1 ms = 4188.8
        assert!((iso.disturbance_amplitude - 1.0).abs() < 1e-3, "{iso:?}");
        assert!((iso.response_amplitude - 0.05).abs() < 1e-4, "{iso:?}");
        assert!((iso.isolation_pct - 95.0).abs() < 0.2, "{iso:?}");
        assert!(
            (iso.dir_db - 20.0 * 0.05f64.log10()).abs() < 0.02,
            "{iso:?}"
        );
        // A response at another frequency is isolated completely (to leakage).
        let other = sampled(n, |t| (9.0 * t).sin());
        let iso = disturbance_isolation(&other, &w, DT, omega, 2).unwrap();
        assert!(iso.isolation_pct > 99.5, "{iso:?}");
        // Window too long, no disturbance.
        assert!(disturbance_isolation(&x1, &w, DT, omega, 3).is_err());
        assert!(disturbance_isolation(&x1, &vec![0.0; n], DT, omega, 1).is_err());
        assert!(disturbance_isolation(&x1, &w, DT, omega, 0).is_err());
    }

    #[test]
    fn envelope_breach_rate_and_first_time() {
        let env = Envelope {
            kappa: 10.0,
            theta: 0.1,
            h_inf: 0.03,
            delta: 1.0,
        };
        // Inside, except samples 600 and 800.
        let mut e = vec![0.0; 1000];
        e[600] = env.bound(0.6);
        e[800] = -2.0 * env.bound(0.8);
        e[700] = 0.5 * env.bound(0.7);
        let s = envelope_breaches(&e, DT, &env).unwrap();
        assert_eq!(s.breaches, 2);
        assert!((s.breach_rate - 0.002).abs() < 1e-15);
        assert!((s.first_breach_time.unwrap() - 0.6).abs() < 1e-12);
        assert!((s.max_normalized_error - 2.0).abs() < 1e-12);
        // After the transient: samples 500..1000, of which 600 and 800 breach.
        assert_eq!(s.late_breach_rate, 2.0 / 500.0);
        assert!((s.late_max_normalized_error - 2.0).abs() < 1e-12);
        let s = envelope_breaches(&[0.0; 10], DT, &env).unwrap();
        assert_eq!((s.breaches, s.first_breach_time), (0, None));
        // Ten samples end at 9 ms: no late window, so not measured (NaN), not 0.
        assert!(s.late_breach_rate.is_nan() && s.late_max_normalized_error.is_nan());
    }

    #[test]
    fn late_window_starts_at_the_transient() {
        let env = Envelope {
            kappa: 10.0,
            theta: 0.1,
            h_inf: 0.03,
            delta: 1.0,
        };
        // Breach everywhere: a breach at t = 0.5 s exactly counts as late, one before
        // it does not, and the late rate divides by the late samples only.
        let mut e: Vec<f64> = (0..600).map(|k| 0.5 * env.bound(k as f64 * DT)).collect();
        e[499] = 10.0;
        e[500] = 10.0;
        let s = envelope_breaches(&e, DT, &env).unwrap();
        assert_eq!(s.breaches, 2);
        assert_eq!(s.late_breach_rate, 1.0 / 100.0);
        // The same rule as the environments' breach flag.
        assert!(reward::breached(env.normalized(e[500], 0.5)));
    }

    #[test]
    fn effort_rms_and_peak() {
        let c = control_effort(&[3.0, -4.0, 0.0, 0.0]).unwrap();
        assert!((c.rms - 2.5).abs() < 1e-15);
        assert_eq!(c.peak, 4.0);
        assert!(control_effort(&[]).is_err());
    }

    #[test]
    fn run_metrics_combine_the_parts() {
        let env = Envelope {
            kappa: 10.0,
            theta: 0.1,
            h_inf: 0.03,
            delta: 1.0,
        };
        let n = 5000;
        let w = sampled(n, |t| (3.0 * t - 0.5).sin());
        let rate = sampled(n, |t| {
            second_order(0.5, 30.0)(t) + 0.01 * (3.0 * t - 0.5).sin()
        });
        let reference = vec![1.0; n];
        let voltage = sampled(n, |t| 2.0 * (-t).exp());
        let run = Run {
            dt: DT,
            reference: &reference,
            rate: &rate,
            voltage: &voltage,
            carrier_rate: Some(&w),
        };
        let spec = MetricsSpec {
            disturbance_omega: Some(3.0),
            isolation_periods: 2,
            ..MetricsSpec::step(env, 1.0)
        };
        let m = RunMetrics::compute(&run, &spec).unwrap();
        let e: Vec<f64> = rate.iter().map(|x| x - 1.0).collect();
        assert_eq!(m.tracking, tracking_errors(&e, DT).unwrap());
        assert_eq!(m.envelope, envelope_breaches(&e, DT, &env).unwrap());
        assert_eq!(m.effort, control_effort(&voltage).unwrap());
        assert_eq!(
            m.step.unwrap(),
            step_info(&rate, DT, Some(1.0), SETTLING_THRESHOLD).unwrap()
        );
        assert_eq!(
            m.steady_state_error,
            steady_state_error(&e, DT, 1.0, 1.0).unwrap()
        );
        let iso = m.isolation.unwrap();
        assert!((iso.isolation_pct - 99.0).abs() < 0.05, "{iso:?}");
        // A constant reference: the error gives the same isolation as the rate.
        let on_error = RunMetrics::compute(
            &run,
            &MetricsSpec {
                isolation_signal: IsolationSignal::RateError,
                ..spec
            },
        )
        .unwrap();
        let e_iso = on_error.isolation.unwrap();
        assert!((e_iso.isolation_pct - iso.isolation_pct).abs() < 1e-9);
        // A sine reference near the disturbance frequency leaks into x1's bin, not e1's.
        let sine: Vec<f64> = sampled(n, |t| (std::f64::consts::PI * t).sin());
        let tracked: Vec<f64> = sine.iter().zip(&rate).map(|(s, x)| s + x - 1.0).collect();
        let sine_run = Run {
            reference: &sine,
            rate: &tracked,
            ..run
        };
        let sine_spec = MetricsSpec {
            step: false,
            ..spec
        };
        let leaky = RunMetrics::compute(&sine_run, &sine_spec)
            .unwrap()
            .isolation
            .unwrap();
        let clean = RunMetrics::compute(
            &sine_run,
            &MetricsSpec {
                isolation_signal: IsolationSignal::RateError,
                ..sine_spec
            },
        )
        .unwrap()
        .isolation
        .unwrap();
        assert!(leaky.isolation_pct < 90.0, "{leaky:?}");
        assert!(
            (clean.isolation_pct - iso.isolation_pct).abs() < 0.5,
            "{clean:?}"
        );
        // Missing carrier rate, mismatched lengths.
        let bad = Run {
            carrier_rate: None,
            ..run
        };
        assert!(RunMetrics::compute(&bad, &spec).is_err());
        let bad = Run {
            voltage: &voltage[1..],
            ..run
        };
        assert!(RunMetrics::compute(&bad, &spec).is_err());
    }
}
