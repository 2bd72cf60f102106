//! The rate gyro and the power amplifier between the plant and the controller, as
//! scenario options that default to ideal (docs/environment.md, "Sensors and actuators").
//!
//! The gyro turns the true rate x1 of each axis (the line-of-sight rate in the coupled
//! model) into the measured rate that the observation, the residual PID and therefore
//! every reference policy see, in this order:
//!
//! 1. bandwidth: ω_n² / (s² + 2 ζ ω_n s + ω_n²), unit DC gain, discretized exactly for a
//!    first-order hold of the sampled true rate (the input is taken as linear between
//!    control instants), so a ramp passes with the continuous filter's lag 2ζ/ω_n and a
//!    step held since reset follows the continuous step response to rounding;
//! 2. plus the episode's bias and the white noise of `gyro_noise`;
//! 3. rounded to the nearest multiple of the quantization step;
//! 4. delayed by k control periods (a ring buffer; the first k measurements of an
//!    episode repeat the reset value, as a settled gyro would report it).
//!
//! The amplifier turns the commanded voltage u_c (the action times u_max, within ±u_max)
//! into the voltage the motor gets: a dead zone of half-width d, u = sgn(u_c)
//! max(|u_c| - d, 0) (unit slope outside, so the amplifier loses d of its range), then a
//! slew limit, |u_k - u_{k-1}| <= S dt, with u = 0 before an episode's first period.
//!
//! Reward, cost, breach flags and every metric are computed on the true rate and the
//! applied voltage: they score what the platform did, not what its sensors said.

use crate::error::{GimbalError, Result};

/// An exactly discretized second-order low-pass (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroFilter {
    /// State transition e^{A T} of (y, ẏ).
    phi: [[f64; 2]; 2],
    /// Response to the input held at its value at the start of the period.
    hold: [f64; 2],
    /// Response to the input's change over the period, taken as linear.
    ramp: [f64; 2],
}

/// The memory of one axis's gyro filter between samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterState {
    /// Filter output y, rad/s.
    pub output: f64,
    /// Its time derivative ẏ, rad/s².
    pub derivative: f64,
    /// The true rate at the previous sample, rad/s.
    pub input: f64,
}

impl GyroFilter {
    /// The filter with natural frequency `omega_n` (rad/s) and damping ratio `zeta` for
    /// control period `dt` (s), all finite and > 0 (checked by the scenario).
    pub fn new(omega_n: f64, zeta: f64, dt: f64) -> Self {
        // exp of the augmented system [ẋ; u̇; v̇] = [A x + B u; v / T; 0] over one period
        // holds Φ, the hold response and the ramp response in its first two rows.
        let w2 = omega_n * omega_n;
        let mut m = [[0.0; 4]; 4];
        m[0][1] = dt;
        m[1][0] = -w2 * dt;
        m[1][1] = -2.0 * zeta * omega_n * dt;
        m[1][2] = w2 * dt;
        m[2][3] = 1.0;
        let e = expm4(m);
        Self {
            phi: [[e[0][0], e[0][1]], [e[1][0], e[1][1]]],
            // = e[0..2][2]: A^{-1} (Φ - I) B with A^{-1} B = -(1, 0), written so that a
            // settled state stays settled to rounding (unit DC gain).
            hold: [1.0 - e[0][0], -e[1][0]],
            ramp: [e[0][3], e[1][3]],
        }
    }

    /// Whether every coefficient is finite (false where ω_n² or the matrix exponential
    /// overflows).
    pub fn is_finite(&self) -> bool {
        self.phi
            .iter()
            .flatten()
            .chain(&self.hold)
            .chain(&self.ramp)
            .all(|x| x.is_finite())
    }

    /// The state of a gyro that has read `rate` for a long time.
    pub fn settled(rate: f64) -> FilterState {
        FilterState {
            output: rate,
            derivative: 0.0,
            input: rate,
        }
    }

    /// Advances one period to the new true rate `input`; returns the output.
    #[inline]
    pub fn step(&self, s: &mut FilterState, input: f64) -> f64 {
        let change = input - s.input;
        let [p, q] = self.phi;
        let y =
            p[0] * s.output + p[1] * s.derivative + self.hold[0] * s.input + self.ramp[0] * change;
        let v =
            q[0] * s.output + q[1] * s.derivative + self.hold[1] * s.input + self.ramp[1] * change;
        *s = FilterState {
            output: y,
            derivative: v,
            input,
        };
        y
    }
}

/// Most squarings [`expm4`] does: enough for any finite norm (log2(f64::MAX / 0.5) is
/// 1025), so the count stays bounded whatever the matrix.
const MAX_SQUARINGS: u32 = 1100;

/// e^M of a 4×4 matrix by scaling and squaring with a Taylor polynomial: after scaling
/// the norm is below 1/2, where 18 terms leave a truncation error below 1e-19. A matrix
/// with a non-finite entry gives all NaN (the scenario refuses such a filter).
fn expm4(mut m: [[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let norm = m
        .iter()
        .map(|r| r.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if !norm.is_finite() {
        return [[f64::NAN; 4]; 4];
    }
    let squarings = if norm > 0.5 {
        ((norm / 0.5).log2().ceil() as u32).min(MAX_SQUARINGS)
    } else {
        0
    };
    let scale = 0.5f64.powi(squarings as i32);
    for x in m.iter_mut().flatten() {
        *x *= scale;
    }
    let mul = |a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]| {
        let mut c = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        c
    };
    let mut e = [[0.0; 4]; 4];
    let mut term = [[0.0; 4]; 4];
    for i in 0..4 {
        e[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    for k in 1..=18 {
        term = mul(&term, &m);
        for x in term.iter_mut().flatten() {
            *x /= f64::from(k);
        }
        for (ei, ti) in e.iter_mut().flatten().zip(term.iter().flatten()) {
            *ei += ti;
        }
    }
    for _ in 0..squarings {
        e = mul(&e, &e);
    }
    e
}

/// The gyro options of a scenario (bias and noise are drawn by the task).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gyro {
    /// The bandwidth filter; `None` for an ideal gyro.
    pub filter: Option<GyroFilter>,
    /// Quantization step, rad/s; 0 for none.
    pub quantum: f64,
    /// Measurement delay, control periods.
    pub delay: usize,
}

impl Gyro {
    /// Ring-buffer slots per axis: `delay + 1`, or none without a delay.
    pub fn slots(&self) -> usize {
        if self.delay == 0 {
            0
        } else {
            self.delay + 1
        }
    }

    /// Whether [`Gyro::measure`] is `rate + offset` at every step, with no memory: no
    /// filter, quantization or delay.
    pub fn is_passthrough(&self) -> bool {
        self.filter.is_none() && self.quantum == 0.0 && self.delay == 0
    }

    /// The measurement after control period `step` (0 at reset) of an axis whose true
    /// rate is `rate`, with `offset` (bias plus noise) added before quantization.
    /// `state` is the axis's filter memory and `ring` its [`Gyro::slots`] delay slots; at
    /// `step` 0 both are set to a gyro settled on `rate`.
    #[inline]
    pub fn measure(
        &self,
        state: &mut FilterState,
        ring: &mut [f64],
        step: u64,
        rate: f64,
        offset: f64,
    ) -> f64 {
        let filtered = match &self.filter {
            None => rate,
            Some(_) if step == 0 => {
                *state = GyroFilter::settled(rate);
                rate
            }
            Some(f) => f.step(state, rate),
        };
        let mut y = filtered + offset;
        if self.quantum > 0.0 {
            y = self.quantum * (y / self.quantum).round();
        }
        if self.delay == 0 {
            return y;
        }
        if step == 0 {
            ring.fill(y);
            return y;
        }
        let n = ring.len() as u64;
        ring[(step % n) as usize] = y;
        // The slot after this one was written k periods ago (or at reset).
        ring[((step + 1) % n) as usize]
    }
}

/// The amplifier's dead zone and slew limit (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Amplifier {
    /// Dead-zone half-width d, V (>= 0).
    pub dead_zone: f64,
    /// Largest change of the voltage per control period, S dt, V (> 0; infinite for none).
    pub max_change: f64,
}

impl Amplifier {
    /// The voltage applied for command `command` (V) after `previous` (V, the last
    /// period's output, 0 at an episode's start).
    #[inline]
    pub fn output(&self, command: f64, previous: f64) -> f64 {
        let u = (command.abs() - self.dead_zone).max(0.0).copysign(command);
        if self.max_change.is_finite() {
            previous + (u - previous).clamp(-self.max_change, self.max_change)
        } else {
            u
        }
    }
}

/// Largest measurement delay, control periods (the ring buffer holds delay + 1 values
/// per axis and instance).
pub const MAX_DELAY: u32 = 1000;

/// Largest ω_n·dt of the gyro's filter. The exact discretization ([`GyroFilter::new`])
/// squares a matrix whose norm grows as (ω_n dt)² / dt; up to this bound (with ζ up to
/// [`MAX_GYRO_ZETA`]) its coefficients stay finite and its step response within the
/// continuous one's range for every dt from 1e-6 s to 10 s, and beyond it the rounding of
/// the squarings grows into NaN (from ω_n dt of about 1e12 at dt = 1 ms). At ω_n dt = 1e4
/// the filter's ringing decays by e^(-1e4 ζ) per period: the gyro is ideal for this dt.
pub const MAX_GYRO_OMEGA_N_DT: f64 = 1e4;

/// Largest damping ratio of the gyro's filter (see [`MAX_GYRO_OMEGA_N_DT`]); at ζ = 1e3
/// the filter is a first-order lag of bandwidth ω_n / (2ζ).
pub const MAX_GYRO_ZETA: f64 = 1e3;

/// Checks the sensor and actuator keys of a scenario: `gyro_omega_n` finite and > 0 with
/// ω_n·dt <= [`MAX_GYRO_OMEGA_N_DT`], `gyro_zeta` in (0, [`MAX_GYRO_ZETA`]],
/// `gyro_quantization` finite and >= 0, `gyro_delay` <= [`MAX_DELAY`],
/// `amplifier_dead_zone` in [0, u_max), `amplifier_slew_rate` finite and > 0; and that the
/// filter for control period `dt` has finite coefficients.
#[allow(clippy::too_many_arguments)]
pub fn validate(
    omega_n: Option<f64>,
    zeta: f64,
    quantization: f64,
    delay: u32,
    dead_zone: f64,
    slew_rate: Option<f64>,
    u_max: f64,
    dt: f64,
) -> Result<()> {
    let bad = |msg: String| Err(GimbalError::Scenario(msg));
    validate_filter("gyro_omega_n", omega_n, "gyro_zeta", zeta, dt)?;
    if let Some(v) = slew_rate {
        if !(v.is_finite() && v > 0.0) {
            return bad(format!(
                "amplifier_slew_rate must be finite and > 0 (omit it for none), got {v}"
            ));
        }
    }
    if !(quantization.is_finite() && quantization >= 0.0) {
        return bad(format!(
            "gyro_quantization must be finite and >= 0 (0: none), got {quantization}"
        ));
    }
    if delay > MAX_DELAY {
        return bad(format!(
            "gyro_delay must be at most {MAX_DELAY} control periods, got {delay}"
        ));
    }
    if !(dead_zone.is_finite() && dead_zone >= 0.0 && dead_zone < u_max) {
        return bad(format!(
            "amplifier_dead_zone must be in [0, u_max = {u_max}) V, got {dead_zone}"
        ));
    }
    Ok(())
}

/// Checks a gyro filter's keys `omega_name` (ω_n, rad/s: finite and > 0 where given, with
/// ω_n·dt <= [`MAX_GYRO_OMEGA_N_DT`]) and `zeta_name` (ζ in (0, [`MAX_GYRO_ZETA`]]), and
/// that the filter for control period `dt` has finite coefficients.
pub fn validate_filter(
    omega_name: &str,
    omega_n: Option<f64>,
    zeta_name: &str,
    zeta: f64,
    dt: f64,
) -> Result<()> {
    let bad = |msg: String| Err(GimbalError::Scenario(msg));
    if let Some(v) = omega_n {
        if !(v.is_finite() && v > 0.0) {
            return bad(format!(
                "{omega_name} must be finite and > 0 (omit it for none), got {v}"
            ));
        }
    }
    if !(zeta.is_finite() && zeta > 0.0 && zeta <= MAX_GYRO_ZETA) {
        return bad(format!(
            "{zeta_name} must be in (0, {MAX_GYRO_ZETA:e}] (beyond that the gyro filter's \
             discretization is not accurate in double precision), got {zeta}"
        ));
    }
    if let Some(w) = omega_n {
        if w * dt > MAX_GYRO_OMEGA_N_DT {
            return bad(format!(
                "{omega_name} * dt must be at most {MAX_GYRO_OMEGA_N_DT:e} (beyond that the \
                 gyro filter's discretization overflows in double precision, and the gyro is \
                 ideal at this dt anyway: omit {omega_name}), got {omega_name} = {w:e} with dt = {dt:e}"
            ));
        }
        if !GyroFilter::new(w, zeta, dt).is_finite() {
            return bad(format!(
                "{omega_name} = {w:e} with dt = {dt:e} gives a gyro filter that overflows in \
                 double precision (omega_n squared is not finite): use a larger dt or a \
                 smaller {omega_name}"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1e-3;

    /// Continuous unit-step response of the underdamped filter.
    fn step_response(omega_n: f64, zeta: f64, t: f64) -> f64 {
        let wd = omega_n * (1.0 - zeta * zeta).sqrt();
        let decay = (-zeta * omega_n * t).exp();
        1.0 - decay * ((wd * t).cos() + zeta * omega_n / wd * (wd * t).sin())
    }

    #[test]
    fn filter_follows_the_continuous_step_response_with_unit_dc_gain() {
        let (omega_n, zeta) = (2.0 * std::f64::consts::PI * 50.0, 0.3);
        let f = GyroFilter::new(omega_n, zeta, T);
        // Input 1 held since t = 0, output and its derivative 0 there.
        let mut s = FilterState {
            input: 1.0,
            ..FilterState::default()
        };
        let mut peak: f64 = 0.0;
        for k in 1..=2000 {
            let y = f.step(&mut s, 1.0);
            let exact = step_response(omega_n, zeta, k as f64 * T);
            assert!((y - exact).abs() < 1e-12, "k {k}: {y} vs {exact}");
            peak = peak.max(y);
        }
        // Overshoot exp(-ζπ/√(1-ζ²)) = 37 % for ζ = 0.3: the filter really is second order.
        assert!(peak > 1.3 && peak < 1.4, "{peak}");
        assert!((s.output - 1.0).abs() < 1e-15, "DC gain: {}", s.output);
    }

    #[test]
    fn filter_passes_a_ramp_with_the_continuous_lag() {
        // First-order hold: a ramp input is exact, so the lag is 2ζ/ω_n (a zero-order
        // hold would add half a period).
        let (omega_n, zeta) = (600.0, 0.7);
        let f = GyroFilter::new(omega_n, zeta, T);
        let mut s = GyroFilter::settled(0.0);
        let slope = 3.0;
        let mut y = 0.0;
        let steps = 500;
        for k in 1..=steps {
            y = f.step(&mut s, slope * k as f64 * T);
        }
        let lag = slope * steps as f64 * T - y;
        assert!((lag - slope * 2.0 * zeta / omega_n).abs() < 1e-12, "{lag}");
    }

    #[test]
    fn expm_matches_a_rotation() {
        let w = 7.3;
        let mut m = [[0.0; 4]; 4];
        m[0][1] = w;
        m[1][0] = -w;
        let e = expm4(m);
        assert!((e[0][0] - w.cos()).abs() < 1e-14 && (e[0][1] - w.sin()).abs() < 1e-14);
        assert!((e[2][2] - 1.0).abs() < 1e-15 && e[0][2] == 0.0);
    }

    #[test]
    fn expm_squarings_are_bounded_for_any_matrix() {
        // An overflowing ω_n² once made the squaring count saturate at 2^32 - 1 (a hang).
        let mut m = [[0.0; 4]; 4];
        m[1][0] = f64::INFINITY;
        assert!(expm4(m).iter().flatten().all(|x| x.is_nan()));
        m[1][0] = -f64::MAX;
        let started = std::time::Instant::now();
        let _ = expm4(m);
        assert!(started.elapsed().as_secs() < 1);
        assert!(!GyroFilter::new(1e300, 0.7, T).is_finite());
    }

    #[test]
    fn filter_stays_finite_and_bounded_across_the_valid_range() {
        for dt in [1e-6, 1e-3, 0.1, 10.0] {
            for zeta in [1e-3, 0.7, 10.0, MAX_GYRO_ZETA] {
                for omega_dt in [1e-6, 1.0, 100.0, MAX_GYRO_OMEGA_N_DT] {
                    let (w, args) = (omega_dt / dt, (zeta, 0.0, 0, 0.0, None, 10.0, dt));
                    validate(
                        Some(w),
                        args.0,
                        args.1,
                        args.2,
                        args.3,
                        args.4,
                        args.5,
                        args.6,
                    )
                    .unwrap();
                    let f = GyroFilter::new(w, zeta, dt);
                    assert!(f.is_finite(), "{dt} {zeta} {omega_dt}");
                    let mut s = FilterState {
                        input: 1.0,
                        ..FilterState::default()
                    };
                    for _ in 0..300 {
                        let y = f.step(&mut s, 1.0);
                        assert!(y.abs() <= 2.0 + 1e-9, "{dt} {zeta} {omega_dt}: {y}");
                    }
                }
            }
        }
    }

    fn ideal() -> Gyro {
        Gyro {
            filter: None,
            quantum: 0.0,
            delay: 0,
        }
    }

    #[test]
    fn delay_shifts_the_signal_by_exactly_k_periods() {
        let k = 3;
        let g = Gyro {
            delay: k,
            ..ideal()
        };
        let mut ring = vec![f64::NAN; g.slots()];
        let mut s = FilterState::default();
        let signal = |n: u64| (n as f64 * 0.37).sin() + 2.0;
        let out: Vec<f64> = (0..40)
            .map(|n| g.measure(&mut s, &mut ring, n, signal(n), 0.0))
            .collect();
        for (n, y) in out.iter().enumerate() {
            let source = n.saturating_sub(k) as u64;
            assert_eq!(*y, signal(source), "sample {n}");
        }
        // Without delay the measurement is the (offset) rate itself, bit for bit.
        let mut empty = [];
        assert_eq!(ideal().measure(&mut s, &mut empty, 5, 0.3, 0.1), 0.3 + 0.1);
    }

    #[test]
    fn only_a_gyro_without_memory_or_rounding_is_a_passthrough() {
        let mut s = FilterState::default();
        for step in [0, 1, 7] {
            for (rate, offset) in [(0.3, 0.1), (-0.0, 0.0), (1e5, -2.5e-3)] {
                let y = ideal().measure(&mut s, &mut [], step, rate, offset);
                assert_eq!(y.to_bits(), (rate + offset).to_bits());
            }
        }
        assert!(ideal().is_passthrough());
        for g in [
            Gyro {
                delay: 1,
                ..ideal()
            },
            Gyro {
                quantum: 1e-3,
                ..ideal()
            },
            Gyro {
                filter: Some(GyroFilter::new(300.0, 0.7, T)),
                ..ideal()
            },
        ] {
            assert!(!g.is_passthrough(), "{g:?}");
        }
    }

    #[test]
    fn quantization_rounds_to_the_nearest_step() {
        let g = Gyro {
            quantum: 0.01,
            ..ideal()
        };
        let mut s = FilterState::default();
        let mut q = |x: f64| g.measure(&mut s, &mut [], 1, x, 0.0);
        assert_eq!(q(0.0), 0.0);
        assert_eq!(q(0.0049), 0.0);
        assert_eq!(q(0.0051), 0.01);
        assert_eq!(q(-0.0151), -0.02);
        assert!((q(1.2345) - 1.23).abs() < 1e-15);
        // A slow ramp comes out as a staircase of 0.01 rad/s treads.
        let mut levels: Vec<f64> = (0..1000).map(|n| q(n as f64 * 1e-4)).collect();
        levels.dedup();
        assert_eq!(levels.len(), 11);
        for w in levels.windows(2) {
            assert!((w[1] - w[0] - 0.01).abs() < 1e-12);
        }
    }

    #[test]
    fn filter_starts_settled_at_reset() {
        let g = Gyro {
            filter: Some(GyroFilter::new(300.0, 0.7, T)),
            ..ideal()
        };
        let mut s = FilterState::default();
        assert_eq!(g.measure(&mut s, &mut [], 0, 0.4, 0.0), 0.4);
        // Held, the settled filter stays put.
        for n in 1..50 {
            assert!((g.measure(&mut s, &mut [], n, 0.4, 0.0) - 0.4).abs() < 1e-14);
        }
        // A bias offsets the measurement, after the filter.
        assert!((g.measure(&mut s, &mut [], 50, 0.4, 0.05) - 0.45).abs() < 1e-15);
    }

    #[test]
    fn amplifier_dead_zone_and_slew_limit() {
        let dz = Amplifier {
            dead_zone: 0.5,
            max_change: f64::INFINITY,
        };
        assert_eq!(dz.output(0.3, 0.0), 0.0);
        assert_eq!(dz.output(-0.5, 0.0), 0.0);
        assert_eq!(dz.output(2.0, 0.0), 1.5);
        assert_eq!(dz.output(-10.0, 0.0), -9.5);
        let slew = Amplifier {
            dead_zone: 0.0,
            max_change: 0.2,
        };
        let mut u = 0.0;
        let mut out = Vec::new();
        for c in [10.0, 10.0, 10.0, 0.5, 0.5, -10.0] {
            u = slew.output(c, u);
            out.push(u);
        }
        let expected = [0.2, 0.4, 0.6, 0.5, 0.5, 0.3];
        for (u, e) in out.iter().zip(expected) {
            assert!((u - e).abs() < 1e-15, "{out:?}");
        }
        // Without a slew limit and dead zone the command passes bit for bit.
        let ideal = Amplifier {
            dead_zone: 0.0,
            max_change: f64::INFINITY,
        };
        for c in [0.1234, -7.0, -0.0, 10.0] {
            assert_eq!(ideal.output(c, 3.0).to_bits(), c.to_bits());
        }
    }

    #[test]
    fn validation_names_the_key() {
        let ok = |o, z, q, d, dz, s| validate(o, z, q, d, dz, s, 10.0, T);
        ok(None, 0.7, 0.0, 0, 0.0, None).unwrap();
        ok(Some(500.0), 0.2, 1e-3, 5, 0.5, Some(1000.0)).unwrap();
        for (case, key) in [
            (ok(Some(0.0), 0.7, 0.0, 0, 0.0, None), "gyro_omega_n"),
            (ok(Some(f64::NAN), 0.7, 0.0, 0, 0.0, None), "gyro_omega_n"),
            (ok(None, 0.0, 0.0, 0, 0.0, None), "gyro_zeta"),
            (ok(Some(500.0), 1e300, 0.0, 0, 0.0, None), "gyro_zeta"),
            (ok(Some(1e300), 0.7, 0.0, 0, 0.0, None), "gyro_omega_n * dt"),
            (ok(Some(5e15), 0.7, 0.0, 0, 0.0, None), "gyro_omega_n * dt"),
            (ok(None, 0.7, -1.0, 0, 0.0, None), "gyro_quantization"),
            (ok(None, 0.7, 0.0, MAX_DELAY + 1, 0.0, None), "gyro_delay"),
            (ok(None, 0.7, 0.0, 0, 10.0, None), "amplifier_dead_zone"),
            (ok(None, 0.7, 0.0, 0, -0.1, None), "amplifier_dead_zone"),
            (
                ok(None, 0.7, 0.0, 0, 0.0, Some(-5.0)),
                "amplifier_slew_rate",
            ),
        ] {
            assert!(case.unwrap_err().to_string().contains(key), "{key}");
        }
    }
}
