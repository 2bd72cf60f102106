//! One control period of one axis, with the friction discontinuity resolved exactly.
//!
//! A fixed-step integrator that evaluates eq. 2 literally chatters through v = 0 and
//! misses stick phases, which costs 5-25 % normalized RMS at 1 ms. Instead each period is
//! split into phases:
//!
//! * **slip**: the friction sign is frozen, so the right-hand side is smooth and one RK4
//!   step is accurate. If v changes sign inside the step (at its end, or in a dip between
//!   its ends that a quadratic through them reveals), the crossing is located and the
//!   step is cut there. The search is seeded with the root of the cubic Hermite
//!   interpolant of v through the step's ends (values and slopes: one extra friction
//!   evaluation), found by Newton's method from the quadratic's root. Each trial time is
//!   checked on an RK4 step re-integrated from the step's start (the trials share their
//!   first stage), differentiated with respect to its length through its stages, so that
//!   the next trial is a Newton step on the re-integrated rate itself (the Illinois
//!   variant of regula falsi where that step leaves the bracket). The search ends at the
//!   first trial whose remaining Newton correction is linear to within the tolerance;
//!   the crossing state is that trial's moved along its derivative: about two trials;
//! * **stick**: v ≡ 0 and eq. 1 reduces to x2' = -c x2 + g u, solved in closed form. The
//!   phase lasts while the torque that sticking needs, x2 + (J_L/s_J) dw/dt, stays within
//!   F_s; its exit time is found on the closed form by Newton's method (the closed form
//!   gives its slope), seeded with the exact exit time for dw/dt held constant.
//!
//! A period without events costs one RK4 step (4 friction evaluations) when slipping and
//! one exponential when stuck.

use nalgebra::Vector2;

use crate::physics::disturbance::Disturbance;
use crate::physics::exp::exp;
use crate::physics::friction::{FrictionMode, Stribeck};
use crate::physics::ln::ln;
use crate::physics::plant::AxisCoefficients;
pub(crate) use roots::{crossing, find_root, hermite_root, quadratic_root};
pub use shapes::{break_away_period, crossing_period};

mod roots;
mod shapes;
#[cfg(feature = "event-stats")]
pub mod stats;

/// At most this many phase changes are resolved per control period; a period that would
/// need more (pathological parameters) finishes in its last phase without further events.
pub const MAX_EVENTS_PER_STEP: usize = 8;

/// Largest ρ h of one RK4 slip step, ρ a bound on the Jacobian's spectral radius (RK4 is
/// stable to about 2.8 on the real and imaginary axes; this keeps a margin).
pub const STABLE_STEP: f64 = 2.0;
/// Largest ω h of one RK4 step, rad, ω the fastest disturbance component's angular
/// frequency. RK4 samples the carrier only at its stages, an error of order (ω h)⁴ on the
/// carrier's increment, and a well isolated line-of-sight rate sits 30 dB or more below
/// the carrier, which magnifies it: one step per 1 ms period drifts by +0.1 dB at 125 Hz
/// and +1.8 dB at 200 Hz. At ω h <= 0.5 (80 Hz at 1 ms, so the default tasks are
/// unchanged) the isolation stays within 0.05 dB of the exact discrete loop up to 0.4 x
/// Nyquist (tests/test_response.py).
pub const DISTURBANCE_STEP: f64 = 0.5;
/// Cap on the substeps of one control period.
pub const MAX_SUBSTEPS: usize = 10_000;

/// Zero-crossing tolerance on the relative rate, rad/s: at the crossing |dv/dt| is tens
/// of rad/s² or more, so this places it within ~1e-12 s.
pub(crate) const RATE_TOLERANCE: f64 = 1e-10;
/// Event-time tolerance, s.
pub(crate) const TIME_TOLERANCE: f64 = 1e-14;
pub(crate) const ROOT_ITERATIONS: usize = 40;

/// Integration state of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisState {
    /// Relative rate v = x1 + w of the bearing, rad/s.
    pub relative_rate: f64,
    /// Motor torque x2, N·m.
    pub torque: f64,
    /// Friction branch the axis is on.
    pub mode: FrictionMode,
}

/// Everything that defines one axis's dynamics during a period.
#[derive(Debug, Clone, Copy)]
pub struct AxisModel<'a> {
    /// Coefficients of eq. 1 with the multipliers applied.
    pub coefficients: AxisCoefficients,
    /// Friction law.
    pub friction: Stribeck,
    /// Carrier-rate disturbance.
    pub disturbance: Disturbance<'a>,
    /// dw/dt sampled over the current control period, if known; queries inside the period
    /// then interpolate instead of evaluating cos.
    pub period: Option<PeriodSamples>,
}

/// dw/dt at the start, middle and end of one control period `[t0, t0 + h]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodSamples {
    /// Period start, s.
    pub t0: f64,
    /// Period length, s.
    pub h: f64,
    /// dw/dt at t0, t0 + h/2 and t0 + h, rad/s².
    pub accel: [f64; 3],
}

impl PeriodSamples {
    /// Quadratic interpolation of dw/dt at `t` in the period: exact at the three samples,
    /// within (ω h)³ / 12 of A ω elsewhere (3e-6 relative at ω = 30 rad/s, h = 1 ms).
    #[inline(always)]
    pub fn at(&self, t: f64) -> f64 {
        // The samples themselves are returned as they are, so that a whole-period phase
        // sees the same values as [`quiet_period`].
        if t == self.t0 {
            return self.accel[0];
        } else if t == self.t0 + 0.5 * self.h {
            return self.accel[1];
        } else if t == self.t0 + self.h {
            return self.accel[2];
        }
        let x = (t - self.t0) / self.h;
        let [a0, am, a1] = self.accel;
        a0 * ((1.0 - x) * (1.0 - 2.0 * x)) + am * (4.0 * x * (1.0 - x)) + a1 * (x * (2.0 * x - 1.0))
    }

    /// The derivative of [`PeriodSamples::at`] with respect to `t`, rad/s³.
    #[inline(always)]
    pub fn slope(&self, t: f64) -> f64 {
        let x = (t - self.t0) / self.h;
        let [a0, am, a1] = self.accel;
        (a0 * (4.0 * x - 3.0) + am * (4.0 - 8.0 * x) + a1 * (4.0 * x - 1.0)) / self.h
    }
}

/// dw/dt of the carrier and its rate of change, wherever a phase needs them: the crossing
/// search and the stick phase are written once for the scalar path (an [`AxisModel`],
/// which interpolates within a sampled period or evaluates the disturbance) and for the
/// lane loops (the [`PeriodSamples`] alone).
pub(crate) trait CarrierAcceleration {
    /// dw/dt at episode time `t`, rad/s².
    fn accel(&self, t: f64) -> f64;
    /// Its rate of change at `t`, rad/s³.
    fn accel_slope(&self, t: f64) -> f64;
}

impl CarrierAcceleration for PeriodSamples {
    #[inline(always)]
    fn accel(&self, t: f64) -> f64 {
        self.at(t)
    }

    #[inline(always)]
    fn accel_slope(&self, t: f64) -> f64 {
        self.slope(t)
    }
}

impl CarrierAcceleration for AxisModel<'_> {
    #[inline(always)]
    fn accel(&self, t: f64) -> f64 {
        AxisModel::accel(self, t)
    }

    #[inline(always)]
    fn accel_slope(&self, t: f64) -> f64 {
        AxisModel::accel_slope(self, t)
    }
}

impl AxisModel<'_> {
    /// The state of an axis with inertial rate `x1` and torque `x2` at episode time `t`.
    pub fn state_at(&self, x1: f64, x2: f64, t: f64) -> AxisState {
        let (w, accel) = self.disturbance.rate_and_acceleration(t);
        let v = x1 + w;
        let n = self.coefficients.stick_torque(x2, accel);
        AxisState {
            relative_rate: v,
            torque: x2,
            mode: self.friction.mode_at(v, n),
        }
    }

    /// Advances `state` from episode time `t0` by `h` seconds under constant voltage `u`.
    ///
    /// With the paper's plant and multipliers in [0.5, 1.5] one RK4 step per slip phase is
    /// well inside its stability region at h = 1 ms; stiffer configurations (a long period,
    /// a tiny inductance or inertia) are split into equal substeps so that they stay
    /// stable instead of diverging.
    pub fn advance(&self, state: &mut AxisState, u: f64, t0: f64, h: f64) {
        self.advance_period(state, u, t0, h, None, self.substeps(h), None);
    }

    /// dw/dt at `t`: interpolated within a sampled period, else evaluated.
    #[inline(always)]
    fn accel(&self, t: f64) -> f64 {
        match &self.period {
            Some(p) => p.at(t),
            None => self.disturbance.acceleration(t),
        }
    }

    /// The rate of change of [`AxisModel::accel`] at `t`, rad/s³.
    #[inline(always)]
    fn accel_slope(&self, t: f64) -> f64 {
        match &self.period {
            Some(p) => p.slope(t),
            None => self.disturbance.jerk(t),
        }
    }

    /// [`AxisModel::advance`] with what the batch already knows: the carrier acceleration
    /// dw/dt at t0, t0 + h/2 and t0 + h (it advances the disturbance by rotations instead of
    /// calling cos; the samples serve the period's first phase, while event sub-intervals
    /// and stiff substeps evaluate the disturbance directly), the substep count
    /// ([`AxisModel::substeps`], computed once per parameter change, not every period), and,
    /// if it took it ([`quiet_period`]), the whole-period RK4 step on the current slip
    /// branch: `[v, x2]` at `t0 + h` and dv/dt at `t0`.
    #[allow(clippy::too_many_arguments)]
    pub fn advance_period(
        &self,
        state: &mut AxisState,
        u: f64,
        t0: f64,
        h: f64,
        accel: Option<[f64; 3]>,
        substeps: usize,
        slip_step: Option<[f64; 3]>,
    ) {
        if substeps <= 1 {
            let period = accel.map(|accel| PeriodSamples { t0, h, accel });
            let model = AxisModel { period, ..*self };
            return model.advance_interval(state, u, t0, h, slip_step.filter(|_| accel.is_some()));
        }
        let hs = h / substeps as f64;
        let exact = AxisModel {
            period: None,
            ..*self
        };
        for j in 0..substeps {
            exact.advance_interval(state, u, t0 + j as f64 * hs, hs, None);
        }
    }

    /// Substeps needed so that ρ h_sub <= [`STABLE_STEP`], where ρ bounds the spectral
    /// radius of the slip dynamics' Jacobian: c + a (B_v + max Stribeck slope) + sqrt(a b),
    /// and ω h_sub <= [`DISTURBANCE_STEP`] for every disturbance component with a nonzero
    /// amplitude.
    pub fn substeps(&self, h: f64) -> usize {
        let (c, f) = (&self.coefficients, &self.friction);
        // max over v of |d/dv (F_s - F_c) exp(-(v/v_s)^2)| = sqrt(2/e) |F_s - F_c| / v_s
        let stribeck =
            0.857_763_884_960_706_8 * (f.stiction - f.coulomb).abs() / f.stribeck_velocity;
        let rho = c.resistance
            + c.inv_inertia * (f.viscous + stribeck)
            + (c.inv_inertia * c.back_emf).sqrt();
        let omega = self.disturbance.fastest_omega();
        let x = (rho * h / STABLE_STEP).max(omega * h / DISTURBANCE_STEP);
        if x <= 1.0 {
            1
        } else if x.is_finite() {
            (x.ceil() as usize).min(MAX_SUBSTEPS)
        } else {
            MAX_SUBSTEPS
        }
    }

    fn advance_interval(
        &self,
        state: &mut AxisState,
        u: f64,
        t0: f64,
        h: f64,
        slip_step: Option<[f64; 3]>,
    ) {
        let mut elapsed = 0.0;
        for event in 0..MAX_EVENTS_PER_STEP {
            let remaining = h - elapsed;
            if remaining <= 0.0 {
                return;
            }
            let last = event + 1 == MAX_EVENTS_PER_STEP;
            let t = t0 + elapsed;
            let phase = match state.mode {
                FrictionMode::Stick => self.stick(state, u, t, remaining, last),
                // The given step starts at t0: it serves only a slip phase there.
                _ => self.slip(
                    state,
                    u,
                    t,
                    remaining,
                    last,
                    slip_step.filter(|_| event == 0),
                ),
            };
            match phase {
                Some(duration) => elapsed += duration,
                None => return,
            }
        }
    }

    /// Holds v = 0 for up to `h`. Returns the time to break-away, or `None` if the axis
    /// stays stuck to the end.
    fn stick(&self, s: &mut AxisState, u: f64, t: f64, h: f64, last: bool) -> Option<f64> {
        let c = &self.coefficients;
        let target = c.stuck_torque_equilibrium(u);
        let x2_0 = s.torque;
        let torque_at = |tau: f64| stuck_torque(c, u, x2_0, tau);
        let excess = |tau: f64, x2: f64| {
            let n = c.stick_torque(x2, self.accel(t + tau));
            (n, n.abs() - self.friction.stiction)
        };
        s.relative_rate = 0.0;
        let (n0, e0) = excess(0.0, x2_0);
        if e0 > 0.0 {
            s.mode = FrictionMode::from_i8(n0.signum() as i8);
            return Some(0.0);
        }
        let x2_h = torque_at(h);
        let (n1, e1) = excess(h, x2_h);
        if e1 <= 0.0 || last {
            s.torque = x2_h;
            return None;
        }
        // The excess in the break-away direction: <= 0 at the start, > 0 at the end; with
        // its slope, so that the search takes Newton steps.
        let phase = BreakAway {
            target,
            x2_0,
            t,
            direction: n1.signum(),
            stiction: self.friction.stiction,
        };
        let g = |tau: f64| phase.excess(c, self, tau);
        let g_lo = phase.direction * n0 - phase.stiction;
        let seed = phase.seed(c, self, h, g_lo, e1);
        let tau = find_root(g, seed, (0.0, g_lo), (h, e1));
        s.torque = torque_at(tau);
        s.mode = FrictionMode::from_i8(n1.signum() as i8);
        Some(tau)
    }

    /// One RK4 step of length `h` on the frozen friction branch; if v crosses zero, cuts
    /// the step at the crossing and returns its time.
    /// `step`: this phase's RK4 step (`[v, x2]` at `t + h`, dv/dt at `t`), if known.
    #[allow(clippy::too_many_arguments)]
    fn slip(
        &self,
        s: &mut AxisState,
        u: f64,
        t: f64,
        h: f64,
        last: bool,
        step: Option<[f64; 3]>,
    ) -> Option<f64> {
        let sign = s.mode.sign();
        let y0 = Vector2::new(s.relative_rate, s.torque);
        let (y1, dv0) = match step {
            Some([v1, x2_1, dv0]) => (Vector2::new(v1, x2_1), dv0),
            None => self.rk4(sign, y0, u, t, h),
        };
        let phi = |v: f64| sign * v;
        if last {
            s.relative_rate = y1.x;
            s.torque = y1.y;
            let n = self.coefficients.stick_torque(y1.y, self.accel(t + h));
            s.mode = self.friction.mode_at(y1.x, n);
            return None;
        }
        let crossing_bracket = if phi(y1.x) <= 0.0 {
            Some((h, y1))
        } else if let Some(tau) = dip_time(sign, y0.x, dv0, y1.x, h) {
            let (y_dip, _) = self.rk4(sign, y0, u, t, tau);
            (phi(y_dip.x) < 0.0).then_some((tau, y_dip))
        } else {
            None
        };
        let Some((hi, y_hi)) = crossing_bracket else {
            s.relative_rate = y1.x;
            s.torque = y1.y;
            return None;
        };
        let (tau, y_cross) = if y_hi.x == 0.0 {
            (hi, y_hi)
        } else {
            self.locate_crossing(sign, y0, dv0, u, t, hi, y_hi)
        };
        s.relative_rate = 0.0;
        s.torque = y_cross.y;
        let n = self
            .coefficients
            .stick_torque(s.torque, self.accel(t + tau));
        s.mode = arrival(&self.friction, sign, n);
        Some(tau)
    }

    /// Time and state at which v reaches zero inside `(0, hi]`, where `sign * v` is >= 0 at
    /// the start and < 0 at `hi`.
    #[allow(clippy::too_many_arguments)]
    fn locate_crossing(
        &self,
        sign: f64,
        y0: Vector2<f64>,
        dv0: f64,
        u: f64,
        t: f64,
        hi: f64,
        y_hi: Vector2<f64>,
    ) -> (f64, Vector2<f64>) {
        let (c, f) = (&self.coefficients, &self.friction);
        let [v0, d0, v1, d1, hi, start] = crossing_seed(c, f, self, sign, y0, dv0, u, t, hi, y_hi);
        let seed = roots::clamp(hermite_root(v0, d0, v1, d1, hi, start), 0.0, hi);
        // Every trial step starts at y0: its first RK4 stage is computed once. The trials
        // take Newton steps on the re-integrated rate with its exact derivative, and the
        // search ends at the first trial whose remaining correction is linear to within
        // the tolerance: about two trials.
        let k1 = c.slip_derivative(f, sign, y0, self.accel(t), u);
        // The derivative of the state at `hi` is not that of the re-integrated step there;
        // only the trials give the latter, so `best` carries no derivative (NaN).
        let (tau, y, correction) = crossing(
            seed,
            (0.0, sign * y0.x),
            (hi, sign * y_hi.x),
            (hi, (y_hi, Vector2::repeat(f64::NAN))),
            |tau| crossing_trial(c, f, self, sign, y0, k1, u, t, tau),
        );
        landing(tau, y, correction)
    }

    /// Classical RK4 from `y0` at time `t` over `h` on branch `sign`; also returns dv/dt at
    /// the start.
    #[inline(always)]
    fn rk4(&self, sign: f64, y0: Vector2<f64>, u: f64, t: f64, h: f64) -> (Vector2<f64>, f64) {
        let accel = [self.accel(t), self.accel(t + 0.5 * h), self.accel(t + h)];
        rk4_step(&self.coefficients, &self.friction, sign, y0, u, h, accel)
    }
}

/// What seeds a zero-crossing search in `(0, hi]` of a slip step from `y0` (dv/dt `dv0`)
/// at time `t` to `y_hi`: the cubic Hermite interpolant of v through both ends (the slope
/// at `hi` costs one friction evaluation, a re-integration four), as the arguments of
/// [`hermite_root`] (or its unrolled twin), whose start is the quadratic's root. Its root
/// is exact to O(h⁴), typically 1e-3 of the period from the root of the re-integrated
/// rate.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn crossing_seed(
    c: &AxisCoefficients,
    f: &Stribeck,
    carrier: &impl CarrierAcceleration,
    sign: f64,
    y0: Vector2<f64>,
    dv0: f64,
    u: f64,
    t: f64,
    hi: f64,
    y_hi: Vector2<f64>,
) -> [f64; 6] {
    let q = (y_hi.x - y0.x - dv0 * hi) / (hi * hi);
    let root = roots::smallest_quadratic_root(y0.x, dv0, q, hi);
    let start = if root.is_nan() {
        hi * y0.x / (y0.x - y_hi.x)
    } else {
        root
    };
    let dv_hi = c.slip_derivative(f, sign, y_hi, carrier.accel(t + hi), u).x;
    [y0.x, dv0, y_hi.x, dv_hi, hi, start]
}

/// One trial of the zero-crossing search: the slip step from `y0` at `t` (first stage
/// `k1`) re-integrated over `tau`, as the signed rate, its derivative with respect to
/// `tau`, and the state with its derivative.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn crossing_trial(
    c: &AxisCoefficients,
    f: &Stribeck,
    carrier: &impl CarrierAcceleration,
    sign: f64,
    y0: Vector2<f64>,
    k1: Vector2<f64>,
    u: f64,
    t: f64,
    tau: f64,
) -> (f64, f64, (Vector2<f64>, Vector2<f64>)) {
    let (tm, t1) = (t + 0.5 * tau, t + tau);
    let accel = [carrier.accel(tm), carrier.accel(t1)];
    let accel_slope = [carrier.accel_slope(tm), carrier.accel_slope(t1)];
    let (y, dy) = rk4_and_slope(c, f, sign, y0, k1, u, tau, accel, accel_slope);
    (sign * y.x, sign * dy.x, (y, dy))
}

/// The crossing's time and state from the accepted trial at `tau` (state and derivative
/// `y`) and its remaining Newton `correction`, s.
#[inline(always)]
fn landing(
    tau: f64,
    (y, dy): (Vector2<f64>, Vector2<f64>),
    correction: f64,
) -> (f64, Vector2<f64>) {
    if correction == 0.0 {
        (tau, y)
    } else {
        (tau + correction, y + dy * correction)
    }
}

/// The mode an axis slipping on branch `sign` enters when v reaches zero, with `n` the
/// torque that sticking needs there: arriving from the `sign` side means the net torque
/// points back, so a break-away in the same direction is only round-off: it sticks.
#[inline(always)]
fn arrival(f: &Stribeck, sign: f64, n: f64) -> FrictionMode {
    let next = f.mode_at(0.0, n);
    if next.sign() == sign {
        FrictionMode::Stick
    } else {
        next
    }
}

/// A stick phase from time `t` (torque `x2_0`, N·m) whose torque sticking needs leaves the
/// static friction band in `direction` (±1) before its end: the break-away search's
/// function and seed.
#[derive(Clone, Copy)]
struct BreakAway {
    /// The stuck torque's equilibrium under the period's voltage, N·m.
    target: f64,
    x2_0: f64,
    t: f64,
    direction: f64,
    /// F_s, N·m.
    stiction: f64,
}

impl BreakAway {
    /// The excess of the torque sticking needs over F_s in the break-away direction `tau`
    /// s into the phase (the closed form of the stuck torque), N·m, and its slope, N·m/s.
    #[inline(always)]
    fn excess(
        &self,
        c: &AxisCoefficients,
        carrier: &impl CarrierAcceleration,
        tau: f64,
    ) -> (f64, f64) {
        let (target, x2_0, t) = (self.target, self.x2_0, self.t);
        let decay = exp(-c.resistance * tau);
        let x2 = target + (x2_0 - target) * decay;
        let n = c.stick_torque(x2, carrier.accel(t + tau));
        let slope =
            -c.resistance * (x2_0 - target) * decay + c.inertia * carrier.accel_slope(t + tau);
        (self.direction * n - self.stiction, self.direction * slope)
    }

    /// The search's first point for a phase of `h` s whose excess runs from `g_lo` <= 0 to
    /// `g_hi` > 0: the closed form solved for the time at which the torque meets F_s with
    /// dw/dt frozen at its value at the secant estimate of the root, which leaves only
    /// dw/dt's slow drift to Newton's method (NaN where the closed form has no such time:
    /// the search then starts from the secant).
    #[inline(always)]
    fn seed(
        &self,
        c: &AxisCoefficients,
        carrier: &impl CarrierAcceleration,
        h: f64,
        g_lo: f64,
        g_hi: f64,
    ) -> f64 {
        let (target, x2_0) = (self.target, self.x2_0);
        let secant = h * g_lo / (g_lo - g_hi);
        let accel = carrier.accel(self.t + secant);
        let reach = (self.direction * self.stiction - c.inertia * accel - target) / (x2_0 - target);
        -ln(reach) / c.resistance
    }
}

/// The stuck axis's torque `tau` s after it held `x2_0` under constant `u`: the closed
/// form of x2' = -c x2 + g u, N·m.
#[inline(always)]
fn stuck_torque(c: &AxisCoefficients, u: f64, x2_0: f64, tau: f64) -> f64 {
    let target = c.stuck_torque_equilibrium(u);
    target + (x2_0 - target) * exp(-c.resistance * tau)
}

/// Classical RK4 over `h` on slip branch `sign` from `y0 = (v, x2)` under voltage `u`, with
/// dw/dt at the step's start, middle and end; also returns dv/dt at the start.
#[inline(always)]
fn rk4_step(
    c: &AxisCoefficients,
    f: &Stribeck,
    sign: f64,
    y0: Vector2<f64>,
    u: f64,
    h: f64,
    [a0, am, a1]: [f64; 3],
) -> (Vector2<f64>, f64) {
    let k1 = c.slip_derivative(f, sign, y0, a0, u);
    rk4_after_first_stage(c, f, sign, y0, k1, u, h, [am, a1])
}

/// [`rk4_step`] with its first stage `k1` = f(y0) already known: steps of several lengths
/// from one start share it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rk4_after_first_stage(
    c: &AxisCoefficients,
    f: &Stribeck,
    sign: f64,
    y0: Vector2<f64>,
    k1: Vector2<f64>,
    u: f64,
    h: f64,
    [am, a1]: [f64; 2],
) -> (Vector2<f64>, f64) {
    let k2 = c.slip_derivative(f, sign, y0 + k1 * (0.5 * h), am, u);
    let k3 = c.slip_derivative(f, sign, y0 + k2 * (0.5 * h), am, u);
    let k4 = c.slip_derivative(f, sign, y0 + k3 * h, a1, u);
    (y0 + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0), k1.x)
}

/// [`rk4_after_first_stage`] over `h` and the derivative of its result with respect to
/// `h`, by forward differentiation through the stages (`accel_slope`: the rate of change
/// of dw/dt at the step's middle and end). The crossing search takes Newton steps on the
/// integrated rate itself with it; the result is the same as `rk4_after_first_stage`'s to
/// the bit.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rk4_and_slope(
    c: &AxisCoefficients,
    f: &Stribeck,
    sign: f64,
    y0: Vector2<f64>,
    k1: Vector2<f64>,
    u: f64,
    h: f64,
    [am, a1]: [f64; 2],
    [jm, j1]: [f64; 2],
) -> (Vector2<f64>, Vector2<f64>) {
    // Stage i is evaluated at y0 + c_i h k_(i-1), whose rate of change with h is
    // c_i (k_(i-1) + h dk_(i-1)/dh); dw/dt at t + c_i h changes at c_i times its slope.
    let (k2, dk2) =
        c.slip_derivative_along(f, sign, y0 + k1 * (0.5 * h), k1 * 0.5, am, 0.5 * jm, u);
    let d3 = (k2 + dk2 * h) * 0.5;
    let (k3, dk3) = c.slip_derivative_along(f, sign, y0 + k2 * (0.5 * h), d3, am, 0.5 * jm, u);
    let (k4, dk4) = c.slip_derivative_along(f, sign, y0 + k3 * h, k3 + dk3 * h, a1, j1, u);
    let sum = k1 + (k2 + k3) * 2.0 + k4;
    let dsum = (dk2 + dk3) * 2.0 + dk4;
    (y0 + sum * (h / 6.0), sum / 6.0 + dsum * (h / 6.0))
}

/// Where a slip step from `v0` (slope `dv0`) to `v1` over `h` may hide a sign change of v
/// (v dips to zero and back): the extremum of v ≈ v0 + v0' τ + q τ² fitted through the
/// step's ends, if it lies inside the step on the far side of zero.
///
/// A step from v0 = 0 starts at a break-away, where the excess torque, and so dv/dt, is
/// zero to within the break-away search's tolerance: a dip that the quadratic shows there
/// is that round-off (taken for a crossing, it would stick the axis again at once, and the
/// period would chatter between stick and slip until its phases ran out).
#[inline(always)]
pub(crate) fn dip_time(sign: f64, v0: f64, dv0: f64, v1: f64, h: f64) -> Option<f64> {
    let q = (v1 - v0 - dv0 * h) / (h * h);
    let tau = if q != 0.0 { -dv0 / (2.0 * q) } else { -1.0 };
    let dip = v0 + dv0 * tau + q * tau * tau;
    (v0 != 0.0 && tau > 0.0 && tau < h && sign * dip < 0.0).then_some(tau)
}

/// One whole control period of an axis in which nothing happens: it stays stuck, or it
/// slips without v reaching zero. Returns the new `(v, x2)`, or `None` when the period
/// holds a friction event (or the state is not finite) and needs
/// [`AxisModel::advance_period`]; and, for a slipping axis, the period's RK4 step that
/// `advance_period` can start from (`[v, x2]` at the end, dv/dt at the start).
///
/// This is the first phase of `advance_period` with every branch turned into arithmetic,
/// so that a loop over axes vectorizes; both compute the same operations on the same
/// values, so an axis gets the same bits whichever path ran it.
#[inline(always)]
pub fn quiet_period(
    c: &AxisCoefficients,
    f: &Stribeck,
    samples: &PeriodSamples,
    v: f64,
    x2: f64,
    sign: f64,
    u: f64,
) -> (Option<(f64, f64)>, [f64; 3]) {
    let h = samples.h;
    let [a0, _, a1] = samples.accel;
    // Stuck: the closed form, if the torque sticking needs stays within F_s at both ends.
    let x2_stuck = stuck_torque(c, u, x2, h);
    let holds = |n: f64| n.abs() - f.stiction <= 0.0;
    let stays_stuck = holds(c.stick_torque(x2, a0)) && holds(c.stick_torque(x2_stuck, a1));
    // Slipping: one RK4 step, if v keeps its sign.
    let (y1, dv0) = rk4_step(c, f, sign, Vector2::new(v, x2), u, h, samples.accel);
    let keeps_sign = sign * y1.x > 0.0 && dip_time(sign, v, dv0, y1.x, h).is_none();
    let quiet = if sign == 0.0 {
        stays_stuck.then_some((0.0, x2_stuck))
    } else {
        keeps_sign.then_some((y1.x, y1.y))
    };
    (quiet, [y1.x, y1.y, dv0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::params::PlantParams;

    fn model(d: Disturbance<'_>) -> AxisModel<'_> {
        let p = PlantParams::default();
        AxisModel {
            coefficients: AxisCoefficients::new(&p, 1.0, 1.0, 1.0),
            friction: Stribeck::from(&p),
            disturbance: d,
            period: None,
        }
    }

    #[test]
    fn stays_stuck_below_break_away() {
        // u = 0.5 V settles the stuck torque at 0.23 N·m < F_s.
        let m = model(Disturbance::NONE);
        let mut s = m.state_at(0.0, 0.0, 0.0);
        assert_eq!(s.mode, FrictionMode::Stick);
        for k in 0..2000 {
            m.advance(&mut s, 0.5, k as f64 * 1e-3, 1e-3);
        }
        assert_eq!(s.relative_rate, 0.0);
        assert_eq!(s.mode, FrictionMode::Stick);
        let expect = m.coefficients.stuck_torque_equilibrium(0.5);
        assert!((s.torque - expect).abs() < 1e-12);
    }

    #[test]
    fn breaks_away_when_torque_reaches_static_friction() {
        // u = 1 V drives the stuck torque towards 0.46 N·m; the axis must leave stick exactly
        // when x2 = F_s, i.e. at tau = -ln(1 - F_s / x2_ss) / c.
        let m = model(Disturbance::NONE);
        let mut s = m.state_at(0.0, 0.0, 0.0);
        let c = m.coefficients;
        let x2_ss = c.stuck_torque_equilibrium(1.0);
        let t_break = -(1.0 - 0.3 / x2_ss).ln() / c.resistance;
        let k_break = (t_break / 1e-3).floor() as usize;
        for k in 0..k_break {
            m.advance(&mut s, 1.0, k as f64 * 1e-3, 1e-3);
            assert_eq!(s.mode, FrictionMode::Stick, "left stick early at step {k}");
        }
        m.advance(&mut s, 1.0, k_break as f64 * 1e-3, 1e-3);
        assert_eq!(s.mode, FrictionMode::SlipPositive);
        assert!(s.relative_rate > 0.0);
        // Just after break-away, x2 - F ≈ 0 so v grows quadratically: tiny but positive.
        assert!(s.relative_rate < 1e-2, "{}", s.relative_rate);
    }

    #[test]
    fn breaks_away_inside_a_period_at_the_analytic_time_in_both_directions() {
        // One long period that contains the break-away: the phase boundary itself must land
        // on x2 = ±F_s, whichever the direction (the root finder sees the excess oriented).
        let m = model(Disturbance::NONE);
        let c = m.coefficients;
        for u in [1.0, -1.0] {
            let x2_ss = c.stuck_torque_equilibrium(u);
            let t_break = -(1.0 - 0.3 / x2_ss.abs()).ln() / c.resistance;
            let mut s = m.state_at(0.0, 0.0, 0.0);
            let mut stuck = s;
            // Advance to just before and just after the break-away with one call each.
            m.advance(&mut stuck, u, 0.0, t_break * (1.0 - 1e-9));
            m.advance(&mut s, u, 0.0, t_break * (1.0 + 1e-6));
            assert_eq!(stuck.mode, FrictionMode::Stick, "u = {u}");
            assert!((stuck.torque.abs() - 0.3).abs() < 1e-9, "{stuck:?}");
            let slip = if u > 0.0 {
                FrictionMode::SlipPositive
            } else {
                FrictionMode::SlipNegative
            };
            assert_eq!(s.mode, slip, "u = {u}");
            assert!(
                s.relative_rate * u > 0.0 && s.relative_rate.abs() < 1e-9,
                "{s:?}"
            );
        }
    }

    #[test]
    fn a_period_never_ends_stuck_beyond_static_friction() {
        // Random states and voltages under the paper's carrier: a period may end stuck only
        // where the torque that sticking needs is within F_s. (A break-away whose slip phase
        // took round-off in dv/dt for a dip back through zero would stick again at once,
        // chatter through the period's phases and end it stuck beyond F_s.)
        use crate::physics::perturbation::uniform;
        let d = Disturbance {
            amplitude: &[1.0],
            omega: &[3.0],
            phase: &[-0.5],
        };
        let m = model(d);
        let (mut stuck, mut broke) = (0, 0);
        for k in 0..20_000u64 {
            let draw = |what: u64| uniform(3, &[k, what]);
            let t0 = 1e-3 * (2000.0 * draw(0)).floor();
            let sign = [-1.0, 0.0, 1.0][(draw(1) * 3.0) as usize];
            let v = sign * 0.3 * draw(2);
            let x2 = 0.6 * draw(3) - 0.3;
            let u = 20.0 * draw(4) - 10.0;
            let mut s = AxisState {
                relative_rate: v,
                torque: x2,
                mode: FrictionMode::from_i8(sign as i8),
            };
            let accel = [t0, t0 + 5e-4, t0 + 1e-3].map(|t| d.acceleration(t));
            m.advance_period(&mut s, u, t0, 1e-3, Some(accel), 1, None);
            let n = m.coefficients.stick_torque(s.torque, accel[2]);
            if s.mode == FrictionMode::Stick {
                stuck += 1;
                assert!(
                    n.abs() <= m.friction.stiction,
                    "case {k}: stuck at {n}: {s:?}"
                );
            } else if sign == 0.0 {
                broke += 1;
            }
        }
        assert!(stuck > 1000 && broke > 1000, "{stuck} {broke}");
    }

    #[test]
    fn rk4_slope_is_the_derivative_of_the_step_and_leaves_the_step_as_it_was() {
        let p = PlantParams::default();
        let (c, f) = (AxisCoefficients::new(&p, 1.3, 0.7, 1.1), Stribeck::from(&p));
        let y0 = Vector2::new(0.15, 0.2);
        let u = 4.0;
        let k1 = c.slip_derivative(&f, 1.0, y0, 1.5, u);
        // dw/dt over the step, linear with slope 1000 rad/s³ from 1.5 at its start: the
        // samples at the middle and end of a step of length h, and their rates of change.
        let step = |h: f64| {
            let (am, a1) = (1.5 + 500.0 * h, 1.5 + 1000.0 * h);
            rk4_after_first_stage(&c, &f, 1.0, y0, k1, u, h, [am, a1]).0
        };
        let h = 4e-4;
        let (am, a1) = (1.5 + 500.0 * h, 1.5 + 1000.0 * h);
        let (y, dy) = rk4_and_slope(&c, &f, 1.0, y0, k1, u, h, [am, a1], [1000.0; 2]);
        assert_eq!(y, step(h));
        let e = 1e-9;
        let fd = (step(h + e) - step(h - e)) / (2.0 * e);
        assert!((dy - fd).norm() < 1e-6 * fd.norm(), "{dy} vs {fd}");
    }

    #[test]
    fn located_crossings_are_roots_of_the_reintegrated_rate() {
        // Random slipping states whose period ends past v = 0: the rate that an RK4 step
        // from the period's start to the located time reaches must be zero to within the
        // tolerance, and its torque the one the search returned, to within what that
        // tolerance allows (1e-10 rad/s is ~1e-12 s at these slopes, and x2 moves at
        // hundreds of N·m/s).
        use crate::physics::perturbation::uniform;
        let p = PlantParams::default();
        let mut found = 0;
        for k in 0..20_000u64 {
            let draw = |what: u64| uniform(11, &[k, what]);
            let c = AxisCoefficients::new(&p, 0.5 + draw(0), 0.5 + draw(1), 0.5 + draw(2));
            let sign = if draw(3) < 0.5 { -1.0 } else { 1.0 };
            let a0 = 6.0 * draw(4) - 3.0;
            let samples = PeriodSamples {
                t0: 0.25,
                h: 1e-3,
                accel: [a0, a0 + 0.01 * draw(5), a0 + 0.02 * draw(6)],
            };
            let m = AxisModel {
                coefficients: c,
                friction: Stribeck::from(&p),
                disturbance: Disturbance::NONE,
                period: Some(samples),
            };
            let y0 = Vector2::new(sign * 0.3 * draw(7), 0.8 * draw(8) - 0.4);
            let u = 20.0 * draw(9) - 10.0;
            let (y1, dv0) = m.rk4(sign, y0, u, 0.25, 1e-3);
            if sign * y1.x > 0.0 {
                continue;
            }
            found += 1;
            let (tau, y) = m.locate_crossing(sign, y0, dv0, u, 0.25, 1e-3, y1);
            let (check, _) = m.rk4(sign, y0, u, 0.25, tau);
            assert!(check.x.abs() <= RATE_TOLERANCE, "case {k}: v = {}", check.x);
            assert!(
                (check.y - y.y).abs() < 1e-10,
                "case {k}: {} vs {}",
                check.y,
                y.y
            );
        }
        assert!(found > 1000, "{found}");
    }

    #[test]
    fn crossing_lands_on_zero_and_sticks_when_torque_is_small() {
        // Spinning at 0.5 rad/s with no drive: friction stops the axis, then it sticks.
        let m = model(Disturbance::NONE);
        let mut s = m.state_at(0.5, 0.0, 0.0);
        let mut stopped_at = None;
        for k in 0..200 {
            m.advance(&mut s, 0.0, k as f64 * 1e-3, 1e-3);
            if s.mode == FrictionMode::Stick && stopped_at.is_none() {
                stopped_at = Some(k);
            }
        }
        assert!(stopped_at.is_some());
        assert_eq!(s.relative_rate, 0.0);
        assert!(s.torque.abs() < 0.3);
    }

    #[test]
    fn nominal_plant_needs_no_substeps_and_stiff_ones_stay_finite() {
        let m = model(Disturbance::NONE);
        assert_eq!(m.substeps(1e-3), 1);
        let p = PlantParams {
            inductance: 0.062e-3,
            ..PlantParams::default()
        };
        let stiff = AxisModel {
            coefficients: AxisCoefficients::new(&p, 1.0, 1.0, 1.0),
            ..m
        };
        assert!(stiff.substeps(1e-3) > 1);
        let mut s = stiff.state_at(0.0, 0.0, 0.0);
        for k in 0..2000 {
            stiff.advance(&mut s, 3.0, k as f64 * 1e-3, 1e-3);
        }
        let expect = stiff.coefficients.steady_rate(&stiff.friction, 3.0);
        assert!(
            (s.relative_rate - expect).abs() < 1e-6 * expect,
            "{s:?} vs {expect}"
        );
        // A 0.1 s control period on the nominal plant also stays on the equilibrium.
        let mut s = m.state_at(0.0, 0.0, 0.0);
        for k in 0..100 {
            m.advance(&mut s, 3.0, k as f64 * 0.1, 0.1);
        }
        let expect = m.coefficients.steady_rate(&m.friction, 3.0);
        assert!(
            (s.relative_rate - expect).abs() < 1e-6 * expect,
            "{s:?} vs {expect}"
        );
    }

    #[test]
    fn quiet_period_gives_the_bits_of_the_exact_path() {
        // Random states, voltages, multipliers and carrier accelerations: wherever the
        // branch-free quiet period accepts, the event-resolving path must agree to the bit,
        // and both kinds of period (stuck and slipping) must occur.
        use crate::physics::perturbation::uniform;
        let p = PlantParams::default();
        let friction = Stribeck::from(&p);
        let (mut stuck, mut slipping, mut events) = (0, 0, 0);
        for k in 0..20_000u64 {
            let draw = |what: u64| uniform(77, &[k, what]);
            let c = AxisCoefficients::new(&p, 0.5 + draw(0), 0.5 + draw(1), 0.5 + draw(2));
            let sign = [-1.0, 0.0, 1.0][(draw(3) * 3.0) as usize];
            let v = sign * 2.0 * draw(4);
            let x2 = 1.2 * draw(5) - 0.6;
            let u = 20.0 * draw(6) - 10.0;
            let a0 = 6.0 * draw(7) - 3.0;
            let accel = [a0, a0 + 0.01 * draw(8), a0 + 0.02 * draw(9)];
            let samples = PeriodSamples {
                t0: 0.25,
                h: 1e-3,
                accel,
            };
            let m = AxisModel {
                coefficients: c,
                friction,
                disturbance: Disturbance::NONE,
                period: None,
            };
            let mut s = AxisState {
                relative_rate: v,
                torque: x2,
                mode: FrictionMode::from_i8(sign as i8),
            };
            let (quiet, step) = quiet_period(&c, &friction, &samples, v, x2, sign, u);
            let mut reused = s;
            m.advance_period(&mut s, u, 0.25, 1e-3, Some(accel), 1, None);
            // Starting from the quiet pass's RK4 step changes nothing but the work.
            m.advance_period(&mut reused, u, 0.25, 1e-3, Some(accel), 1, Some(step));
            assert_eq!(format!("{s:?}"), format!("{reused:?}"), "case {k}");
            match quiet {
                Some((qv, qx2)) => {
                    assert_eq!(qv.to_bits(), s.relative_rate.to_bits(), "case {k}");
                    assert_eq!(qx2.to_bits(), s.torque.to_bits(), "case {k}");
                    assert_eq!(s.mode.sign(), sign, "case {k}");
                    if sign == 0.0 {
                        stuck += 1;
                    } else {
                        slipping += 1;
                    }
                }
                None => events += 1,
            }
        }
        assert!(
            stuck > 100 && slipping > 100 && events > 100,
            "{stuck} {slipping} {events}"
        );
    }
}
