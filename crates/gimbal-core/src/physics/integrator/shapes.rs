//! The commonest friction-event periods as straight-line code, for lane loops over the
//! axes whose period holds an event: a slip phase whose RK4 step ends past v = 0, the
//! crossing located, and from there the axis stuck to the period's end, or stuck until a
//! break-away and then slipping, or slipping the other way at once
//! ([`crossing_period`]); and a stick phase whose torque leaves the static friction band
//! before the period's end, the break-away located, and the axis slipping from there to
//! the period's end ([`break_away_period`]).
//!
//! Each is [`AxisModel::advance_period`](super::AxisModel::advance_period) on its shapes
//! with every branch turned into arithmetic and every search run for a fixed number of
//! steps, each kept only while the scalar search would still be running; built from the
//! same helpers, it computes the same operations on the same values, so an axis it
//! finishes gets the scalar path's bits. An axis whose period takes another shape, or
//! whose search needs more trials than the fixed sequence holds, is reported unfinished
//! and must be redone on the scalar path from the period's start.

use nalgebra::Vector2;

use super::roots::{clamp, hermite_root_unrolled, CrossingSearch, RootSearch};
use super::{
    arrival, crossing_seed, crossing_trial, landing, rk4_step, stuck_torque, BreakAway,
    CarrierAcceleration, PeriodSamples,
};
use crate::physics::friction::Stribeck;
use crate::physics::plant::AxisCoefficients;

/// Slip period from `(v, x2)` on branch `sign` (±1) under voltage `u`, whose whole-period
/// RK4 step `step` (`[v, x2]` at the end, dv/dt at the start, as
/// [`quiet_period`](super::quiet_period) gives it) ends on the far side of v = 0: the
/// crossing is located with three trials of the scalar search; from there the axis either
/// sticks to the period's end, or sticks and breaks away ([`stick_phase`]), or slips the
/// other way at once, and then slips to the period's end ([`slip_tail`]).
///
/// Returns whether the period took one of those shapes within the fixed sequence, and
/// the state at the period's end: `(v, x2)`, rad/s and N·m, and the friction branch
/// (-1, 0, 1). Where it did not (a crossing exactly at the step's end, a search that
/// needs more steps or collapses, a second crossing), the state means nothing.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn crossing_period(
    c: &AxisCoefficients,
    f: &Stribeck,
    p: &PeriodSamples,
    v: f64,
    x2: f64,
    sign: f64,
    u: f64,
    [v1, x2_1, dv0]: [f64; 3],
) -> (bool, f64, f64, f64) {
    let h = p.h;
    // advance_interval's phase start, t0 plus the time elapsed (0) before it.
    let t = p.t0 + 0.0;
    let (y0, y1) = (Vector2::new(v, x2), Vector2::new(v1, x2_1));
    // A step ending exactly on v = 0 needs no search: the scalar path takes it.
    let shape = sign * v1 <= 0.0 && v1 != 0.0;
    let [s0, d0, s1, d1, _, start] = crossing_seed(c, f, p, sign, y0, dv0, u, t, h, y1);
    let seed = clamp(hermite_root_unrolled(s0, d0, s1, d1, h, start), 0.0, h);
    let k1 = c.slip_derivative(f, sign, y0, p.accel(t), u);
    let nan = Vector2::repeat(f64::NAN);
    let mut search = CrossingLockstep {
        search: CrossingSearch::new((0.0, sign * v), (h, sign * v1), (h, (y1, nan))),
        tau: seed,
        found: false,
        ended: false,
        landed: (h, y1),
    };
    let slip = SlipStart {
        c,
        f,
        p,
        sign,
        y0,
        k1,
        u,
        t,
    };
    // Three trials: with them the pass finishes ~99 % of its lanes under random actions,
    // with two ~92 %; an axis handed back costs the scalar path several times a trial.
    search.trial(&slip);
    search.trial(&slip);
    search.trial(&slip);
    let CrossingLockstep { found, landed, .. } = search;
    let (tc, yc) = landed;
    let next = arrival(f, sign, c.stick_torque(yc.y, p.accel(t + tc))).sign();
    let elapsed = 0.0 + tc;
    let over = h - elapsed <= 0.0;
    // Stuck from the crossing (to the end, or to a break-away), or slipping the other way
    // at once: one slip tail either way.
    let stuck = stick_phase(c, f, p, elapsed, yc.y, u);
    let sticks = next == 0.0;
    let (tail_start, tail_sign, tail_x2) = if sticks {
        (stuck.elapsed, stuck.sign, stuck.torque)
    } else {
        (elapsed, next, yc.y)
    };
    let tail = slip_tail(c, f, p, tail_start, tail_sign, tail_x2, u);
    let rest = if sticks {
        stuck.ok & (stuck.holds | tail.0)
    } else {
        tail.0
    };
    let out = if over {
        (0.0, yc.y, next)
    } else if sticks & stuck.holds {
        (0.0, stuck.x2_end, 0.0)
    } else {
        (tail.1, tail.2, tail_sign)
    };
    (shape & found & (over | rest), out.0, out.1, out.2)
}

/// Stick period with torque `x2` under voltage `u` whose quiet pass found that it does not
/// stay stuck: the break-away is located with two evaluations of the scalar search
/// ([`stick_phase`]) and the axis slips from there to the period's end ([`slip_tail`]).
///
/// Returns whether the period took exactly that shape within the two evaluations, and the
/// state at the period's end: `(v, x2)`, rad/s and N·m, and the friction branch. Where it
/// did not (a break-away at the period's start, a search that needs more evaluations, a
/// slip step that ends past v = 0 again), the state means nothing.
#[inline(always)]
pub fn break_away_period(
    c: &AxisCoefficients,
    f: &Stribeck,
    p: &PeriodSamples,
    x2: f64,
    u: f64,
) -> (bool, f64, f64, f64) {
    let stuck = stick_phase(c, f, p, 0.0, x2, u);
    let (ok, v, x2_tail) = slip_tail(c, f, p, stuck.elapsed, stuck.sign, stuck.torque, u);
    let finished = stuck.ok & (stuck.holds | ok);
    if stuck.holds {
        (finished, 0.0, stuck.x2_end, 0.0)
    } else {
        (finished, v, x2_tail, stuck.sign)
    }
}

/// What [`stick_phase`] found.
struct StickPhase {
    /// No break-away at the phase's start, and the break-away search (if any) ended.
    ok: bool,
    /// Stuck to the period's end, with this torque, N·m.
    holds: bool,
    x2_end: f64,
    /// Else the break-away: its time into the period (s), branch and torque (N·m).
    elapsed: f64,
    sign: f64,
    torque: f64,
}

/// The scalar stick phase from `elapsed` s into the period with torque `x2`: stuck to the
/// end if the torque sticking needs stays within F_s at both ends, else the break-away
/// located with two evaluations of the scalar search.
#[inline(always)]
fn stick_phase(
    c: &AxisCoefficients,
    f: &Stribeck,
    p: &PeriodSamples,
    elapsed: f64,
    x2: f64,
    u: f64,
) -> StickPhase {
    let t = p.t0 + elapsed;
    let h = p.h - elapsed;
    let excess = |x2: f64, t: f64| {
        let n = c.stick_torque(x2, p.accel(t));
        (n, n.abs() - f.stiction)
    };
    let (n0, e0) = excess(x2, t + 0.0);
    let x2_end = stuck_torque(c, u, x2, h);
    let (n1, e1) = excess(x2_end, t + h);
    // As the scalar phase tests them (NaN neither breaks away at the start nor holds).
    let breaks_at_start = e0 > 0.0;
    let holds = e1 <= 0.0;
    let phase = BreakAway {
        target: c.stuck_torque_equilibrium(u),
        x2_0: x2,
        t,
        direction: n1.signum(),
        stiction: f.stiction,
    };
    let g_lo = phase.direction * n0 - phase.stiction;
    let seed = phase.seed(c, p, h, g_lo, e1);
    let mut search = BreakAwayLockstep {
        search: RootSearch::new(seed, (0.0, g_lo), (h, e1)),
        ended: false,
        root: h,
    };
    // Two evaluations: what 99.8 % of the scalar searches take.
    search.evaluate(&phase, c, p);
    search.evaluate(&phase, c, p);
    let tau = search.root;
    StickPhase {
        ok: !breaks_at_start & (holds | search.ended),
        holds,
        x2_end,
        elapsed: elapsed + tau,
        sign: n1.signum(),
        torque: stuck_torque(c, u, x2, tau),
    }
}

/// The scalar slip phase from v = 0 with torque `x2` on branch `sign`, `elapsed` s into
/// the period, to its end: one RK4 step, which must keep v's sign (a step from v = 0 hides
/// no dip, see `dip_time`). Returns whether it did, and `(v, x2)` at the period's end.
#[inline(always)]
fn slip_tail(
    c: &AxisCoefficients,
    f: &Stribeck,
    p: &PeriodSamples,
    elapsed: f64,
    sign: f64,
    x2: f64,
    u: f64,
) -> (bool, f64, f64) {
    let remaining = p.h - elapsed;
    let ts = p.t0 + elapsed;
    let accel = [
        p.accel(ts),
        p.accel(ts + 0.5 * remaining),
        p.accel(ts + remaining),
    ];
    let (y1, _) = rk4_step(c, f, sign, Vector2::new(0.0, x2), u, remaining, accel);
    if remaining <= 0.0 {
        (true, 0.0, x2)
    } else {
        // As the scalar slip phase tests for a crossing (NaN is none).
        let crosses = sign * y1.x <= 0.0;
        (!crosses, y1.x, y1.y)
    }
}

/// The zero-crossing search of [`crossing`](super::crossing), one trial at a time for a
/// lane loop: a trial after the search has ended changes nothing.
struct CrossingLockstep {
    search: CrossingSearch<(Vector2<f64>, Vector2<f64>)>,
    /// The next trial's time, s.
    tau: f64,
    found: bool,
    ended: bool,
    /// The crossing's time and state, once found.
    landed: (f64, Vector2<f64>),
}

/// The arguments of [`crossing_trial`] but the trial's time.
struct SlipStart<'a> {
    c: &'a AxisCoefficients,
    f: &'a Stribeck,
    p: &'a PeriodSamples,
    sign: f64,
    y0: Vector2<f64>,
    k1: Vector2<f64>,
    u: f64,
    t: f64,
}

impl CrossingLockstep {
    /// One trial (no closure: the lane loop needs it inlined, which closures this large
    /// are not).
    #[inline(always)]
    fn trial(&mut self, s: &SlipStart<'_>) {
        let (c, f, p, sign, y0, k1, u, t) = (s.c, s.f, s.p, s.sign, s.y0, s.k1, s.u, s.t);
        let (rate, slope, y) = crossing_trial(c, f, p, sign, y0, k1, u, t, self.tau);
        let verdict = self.search.judge(self.tau, rate, slope, y);
        let land = landing(self.tau, y, verdict.correction);
        let accept = !self.ended & verdict.found;
        self.landed = if accept { land } else { self.landed };
        self.found |= accept;
        self.ended |= verdict.found | verdict.collapsed;
        self.tau = if self.ended { self.tau } else { verdict.next };
    }
}

/// The break-away search of [`find_root`](super::find_root), one evaluation at a time for
/// a lane loop: an evaluation after the search has ended changes nothing.
struct BreakAwayLockstep {
    search: RootSearch,
    ended: bool,
    /// The break-away's time into the phase, s, once the search has ended.
    root: f64,
}

impl BreakAwayLockstep {
    /// One evaluation of the excess of `phase`.
    #[inline(always)]
    fn evaluate(&mut self, phase: &BreakAway, c: &AxisCoefficients, p: &PeriodSamples) {
        let mut next = self.search;
        let point = next.next_point();
        let collapsed = point.is_none();
        let x = point.unwrap_or(next.hi);
        let (g_x, slope) = phase.excess(c, p, x);
        let found = !collapsed && next.take(g_x, slope);
        let root = if found { x } else { next.hi };
        let stop = collapsed | found;
        self.root = if self.ended || !stop { self.root } else { root };
        self.search = if self.ended { self.search } else { next };
        self.ended |= stop;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::disturbance::Disturbance;
    use crate::physics::friction::FrictionMode;
    use crate::physics::integrator::{quiet_period, AxisModel, AxisState};
    use crate::physics::params::PlantParams;
    use crate::physics::perturbation::uniform;

    #[test]
    fn finished_periods_have_the_scalar_paths_bits() {
        // Random slipping states, multipliers, voltages and carrier accelerations whose
        // period's RK4 step ends past v = 0: wherever the straight-line shape finishes, the
        // scalar path must end the period with the same state and branch, to the bit; and
        // both finished and handed-back periods must occur.
        let p = PlantParams::default();
        let friction = Stribeck::from(&p);
        let (mut finished, mut handed_back) = (0, 0);
        for k in 0..20_000u64 {
            let draw = |what: u64| uniform(41, &[k, what]);
            let c = AxisCoefficients::new(&p, 0.5 + draw(0), 0.5 + draw(1), 0.5 + draw(2));
            let sign = if draw(3) < 0.5 { -1.0 } else { 1.0 };
            let a0 = 6.0 * draw(4) - 3.0;
            let accel = [a0, a0 + 0.01 * draw(5), a0 + 0.02 * draw(6)];
            let samples = PeriodSamples {
                t0: 0.25,
                h: 1e-3,
                accel,
            };
            let (v, x2) = (sign * 0.3 * draw(7), 0.8 * draw(8) - 0.4);
            let u = 20.0 * draw(9) - 10.0;
            let (_, step) = quiet_period(&c, &friction, &samples, v, x2, sign, u);
            if sign * step[0] > 0.0 {
                continue;
            }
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
            m.advance_period(&mut s, u, 0.25, 1e-3, Some(accel), 1, Some(step));
            let (done, rate, torque, mode) =
                crossing_period(&c, &friction, &samples, v, x2, sign, u, step);
            if done {
                finished += 1;
                assert_eq!(s.mode.sign(), mode, "case {k}");
                assert_eq!(s.relative_rate.to_bits(), rate.to_bits(), "case {k}");
                assert_eq!(s.torque.to_bits(), torque.to_bits(), "case {k}");
            } else {
                handed_back += 1;
            }
        }
        assert!(
            finished > 1000 && handed_back > 100,
            "{finished} {handed_back}"
        );
    }

    #[test]
    fn finished_break_aways_have_the_scalar_paths_bits() {
        // Random stuck states, multipliers, voltages and carrier accelerations whose period
        // does not stay stuck: wherever the straight-line shape finishes, the scalar path
        // must end the period with the same state and branch, to the bit; and both
        // finished and handed-back periods must occur.
        let p = PlantParams::default();
        let friction = Stribeck::from(&p);
        let (mut finished, mut handed_back) = (0, 0);
        for k in 0..20_000u64 {
            let draw = |what: u64| uniform(43, &[k, what]);
            let c = AxisCoefficients::new(&p, 0.5 + draw(0), 0.5 + draw(1), 0.5 + draw(2));
            let a0 = 6.0 * draw(4) - 3.0;
            let accel = [a0, a0 + 0.01 * draw(5), a0 + 0.02 * draw(6)];
            let samples = PeriodSamples {
                t0: 0.25,
                h: 1e-3,
                accel,
            };
            // Some start beyond F_s: a break-away at the start, which the shape hands back.
            let x2 = 0.7 * draw(8) - 0.35;
            let u = 20.0 * draw(9) - 10.0;
            if quiet_period(&c, &friction, &samples, 0.0, x2, 0.0, u)
                .0
                .is_some()
            {
                continue;
            }
            let m = AxisModel {
                coefficients: c,
                friction,
                disturbance: Disturbance::NONE,
                period: None,
            };
            let mut s = AxisState {
                relative_rate: 0.0,
                torque: x2,
                mode: FrictionMode::Stick,
            };
            m.advance_period(&mut s, u, 0.25, 1e-3, Some(accel), 1, None);
            let (done, v, torque, sign) = break_away_period(&c, &friction, &samples, x2, u);
            if done {
                finished += 1;
                assert_eq!(s.mode.sign(), sign, "case {k}");
                assert_eq!(s.relative_rate.to_bits(), v.to_bits(), "case {k}");
                assert_eq!(s.torque.to_bits(), torque.to_bits(), "case {k}");
            } else {
                handed_back += 1;
            }
        }
        assert!(
            finished > 1000 && handed_back > 100,
            "{finished} {handed_back}"
        );
    }
}
