//! The integrator's scalar root finders: the seeds of the zero-crossing search (a
//! quadratic's root, refined on the cubic Hermite interpolant) and the bracketed searches
//! that time a break-away and refine a crossing (shared by both integrators): Newton steps
//! where the caller gives slopes and they stay inside the bracket, the Illinois method
//! otherwise.

use super::{RATE_TOLERANCE, ROOT_ITERATIONS, TIME_TOLERANCE};

/// Break-away torque tolerance, N·m.
const TORQUE_TOLERANCE: f64 = 1e-14;

/// A root in `[0, h]` of the cubic Hermite interpolant with values `v0`, `v1` and slopes
/// `d0`, `d1` at 0 and `h` (which have opposite signs), by Newton's method from `start`,
/// kept inside the sign-change bracket, until a step is within [`TIME_TOLERANCE`] (at
/// most [`HERMITE_STEPS`] steps).
pub(crate) fn hermite_root(v0: f64, d0: f64, v1: f64, d1: f64, h: f64, start: f64) -> f64 {
    let mut search = HermiteSearch::new(v0, d0, v1, d1, h, start);
    for _ in 0..HERMITE_STEPS {
        if search.step() {
            break;
        }
    }
    search.tau
}

/// [`hermite_root`] as straight-line code for a lane loop: all [`HERMITE_STEPS`] steps are
/// taken, each kept only while the search has not ended, so the result has the same bits.
#[inline(always)]
pub(crate) fn hermite_root_unrolled(v0: f64, d0: f64, v1: f64, d1: f64, h: f64, start: f64) -> f64 {
    let mut search = HermiteSearch::new(v0, d0, v1, d1, h, start);
    let mut ended = false;
    // Written out, not looped: the lane loop vectorizes only a body without inner loops.
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.masked_step(&mut ended);
    search.tau
}

/// `x.clamp(lo, hi)` (NaN stays NaN) without its check that `lo <= hi`, whose panic would
/// stop a lane loop from vectorizing; the callers' `lo` is 0 and `hi` a step length.
#[inline(always)]
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x < lo { lo } else { x };
    if x > hi {
        hi
    } else {
        x
    }
}

/// Newton steps of [`hermite_root`] and its unrolled twin, at most.
const HERMITE_STEPS: usize = 8;

/// The state of [`hermite_root`]'s search: the cubic, the sign-change bracket and the
/// current point, all in s from the interval's start.
#[derive(Clone, Copy)]
struct HermiteSearch {
    v0: f64,
    d0: f64,
    v1: f64,
    d1: f64,
    h: f64,
    lo: f64,
    hi: f64,
    tau: f64,
}

impl HermiteSearch {
    #[inline(always)]
    fn new(v0: f64, d0: f64, v1: f64, d1: f64, h: f64, start: f64) -> Self {
        let tau = clamp(start, 0.0, h);
        Self {
            v0,
            d0,
            v1,
            d1,
            h,
            lo: 0.0,
            hi: h,
            tau,
        }
    }

    /// The cubic's value and slope at `tau`.
    #[inline(always)]
    fn cubic(&self, tau: f64) -> (f64, f64) {
        let Self {
            v0, d0, v1, d1, h, ..
        } = *self;
        let s = tau / h;
        let (s2, s3) = (s * s, s * s * s);
        let value = (2.0 * s3 - 3.0 * s2 + 1.0) * v0
            + (s3 - 2.0 * s2 + s) * h * d0
            + (3.0 * s2 - 2.0 * s3) * v1
            + (s3 - s2) * h * d1;
        let slope = (6.0 * s2 - 6.0 * s) * v0 / h
            + (3.0 * s2 - 4.0 * s + 1.0) * d0
            + (6.0 * s - 6.0 * s2) * v1 / h
            + (3.0 * s2 - 2.0 * s) * d1;
        (value, slope)
    }

    /// One Newton step (a bisection where it would leave the bracket); whether the search
    /// has ended: an exact zero (`tau` stays), a converged step or a collapsed bracket.
    #[inline(always)]
    fn step(&mut self) -> bool {
        let tau = self.tau;
        let (value, slope) = self.cubic(tau);
        if value == 0.0 {
            return true;
        }
        if (value > 0.0) == (self.v0 > 0.0) {
            self.lo = tau;
        } else {
            self.hi = tau;
        }
        let next = tau - value / slope;
        let (lo, hi) = (self.lo, self.hi);
        let inside = next > lo && next < hi;
        // Newton's method converges quadratically here: a step within the time tolerance
        // leaves nothing for the next ones to change.
        let converged = inside && (next - tau).abs() <= TIME_TOLERANCE;
        self.tau = if inside { next } else { 0.5 * (lo + hi) };
        converged || hi - lo <= TIME_TOLERANCE
    }

    /// [`HermiteSearch::step`] kept only while the search has not `ended`, as selects.
    #[inline(always)]
    fn masked_step(&mut self, ended: &mut bool) {
        let mut next = *self;
        let end = next.step();
        *self = if *ended { *self } else { next };
        *ended |= end;
    }
}

/// Smallest root in `(0, hi]` of v0 + d τ + q τ².
pub(crate) fn quadratic_root(v0: f64, d: f64, q: f64, hi: f64) -> Option<f64> {
    let root = smallest_quadratic_root(v0, d, q, hi);
    (!root.is_nan()).then_some(root)
}

/// [`quadratic_root`] without branches, NaN where there is none: a lane loop can run it.
#[inline(always)]
pub(crate) fn smallest_quadratic_root(v0: f64, d: f64, q: f64, hi: f64) -> f64 {
    let linear = q.abs() < 1e-300;
    // A negative discriminant makes both roots NaN, which the filter below drops.
    let sq = (d * d - 4.0 * q * v0).sqrt();
    // Numerically stable pair.
    let r = -0.5 * (d + d.signum() * sq);
    let roots = if linear {
        [-v0 / d, f64::NAN]
    } else {
        [r / q, v0 / r]
    };
    let admissible = |r: f64| r.is_finite() && r > 0.0 && r <= hi;
    let [a, b] = roots;
    match (admissible(a), admissible(b)) {
        (true, true) => a.min(b),
        (true, false) => a,
        (false, true) => b,
        (false, false) => f64::NAN,
    }
}

/// Root of `g` in `[lo, hi]` with `g(lo) <= 0 < g(hi)` (`g` in N·m: it stops once |g| is
/// within [`TORQUE_TOLERANCE`]). `g` returns its value and slope: each next point is the
/// Newton step from the last one where that lies inside the bracket, else the Illinois
/// point (with a slope of NaN, the plain Illinois method). The first point is `start`
/// where it lies inside the bracket.
pub(crate) fn find_root(
    g: impl Fn(f64) -> (f64, f64),
    start: f64,
    lo: (f64, f64),
    hi: (f64, f64),
) -> f64 {
    #[cfg(feature = "event-stats")]
    let tally = super::stats::Tally::new(super::stats::Search::BreakAway);
    #[cfg(feature = "event-stats")]
    let g = |x| {
        tally.add();
        g(x)
    };
    let mut search = RootSearch::new(start, lo, hi);
    for _ in 0..ROOT_ITERATIONS {
        let Some(x) = search.next_point() else {
            break;
        };
        let (g_x, slope) = g(x);
        if search.take(g_x, slope) {
            return x;
        }
    }
    search.hi
}

/// The bracket and next point of [`find_root`]'s search.
#[derive(Clone, Copy)]
pub(crate) struct RootSearch {
    lo: f64,
    g_lo: f64,
    /// The bracket's upper end: the search's result where the bracket collapses.
    pub(crate) hi: f64,
    g_hi: f64,
    /// Which side the last point fell on (1: above the root), for the Illinois halving.
    side: i8,
    /// The next point (before it is checked against the bracket).
    pub(crate) x: f64,
}

impl RootSearch {
    #[inline(always)]
    pub(crate) fn new(start: f64, (lo, g_lo): (f64, f64), (hi, g_hi): (f64, f64)) -> Self {
        Self {
            lo,
            g_lo,
            hi,
            g_hi,
            side: 0,
            x: start,
        }
    }

    /// The next point to evaluate: the Newton point where it lies inside the bracket, else
    /// the Illinois point, else the midpoint; `None` once the bracket has collapsed.
    #[inline(always)]
    pub(crate) fn next_point(&mut self) -> Option<f64> {
        let (lo, hi) = (self.lo, self.hi);
        if hi - lo <= TIME_TOLERANCE {
            return None;
        }
        let mut x = self.x;
        if !(x > lo && x < hi) {
            x = lo - self.g_lo * (hi - lo) / (self.g_hi - self.g_lo);
        }
        if !(x > lo && x < hi) {
            x = 0.5 * (lo + hi);
        }
        self.x = x;
        Some(x)
    }

    /// Takes `g` and its slope at the point [`RootSearch::next_point`] gave into the
    /// bracket; whether that point is the root (within [`TORQUE_TOLERANCE`]).
    #[inline(always)]
    pub(crate) fn take(&mut self, g_x: f64, slope: f64) -> bool {
        let x = self.x;
        if g_x.abs() <= TORQUE_TOLERANCE {
            return true;
        }
        if g_x > 0.0 {
            (self.hi, self.g_hi) = (x, g_x);
            if self.side == 1 {
                self.g_lo *= 0.5;
            }
            self.side = 1;
        } else {
            (self.lo, self.g_lo) = (x, g_x);
            if self.side == -1 {
                self.g_hi *= 0.5;
            }
            self.side = -1;
        }
        self.x = x - g_x / slope;
        false
    }
}

/// Zero crossing of a relative rate that falls from `f_lo > 0` at `lo` to `f_hi < 0` at
/// `hi` (`best` is the state at `hi`), from the seed `tau`. `trial(tau)` integrates to
/// `tau` and returns the signed rate there, its derivative with respect to `tau` and the
/// state. Each next trial is the Newton step from the last one where that lies inside the
/// bracket, else the Illinois point (with a slope of NaN, the plain Illinois method).
///
/// Returns `(tau, state, correction)`: the first trial within [`RATE_TOLERANCE`] of zero
/// (correction 0); or, with slopes, the first trial after the first whose Newton
/// correction is so small that the trial state moved along its derivative by it is
/// within the tolerance (its quadratic remainder, estimated with the slope's change
/// since the previous trial, with a factor 2 to spare); else the last trial past the
/// crossing, so the returned state never has the rate's old sign. The crossing is at
/// `tau + correction`.
pub(crate) fn crossing<S: Copy>(
    mut tau: f64,
    lo: (f64, f64),
    hi: (f64, f64),
    best: (f64, S),
    mut trial: impl FnMut(f64) -> (f64, f64, S),
) -> (f64, S, f64) {
    #[cfg(feature = "event-stats")]
    let tally = super::stats::Tally::new(super::stats::Search::Crossing);
    #[cfg(feature = "event-stats")]
    let mut trial = |tau| {
        tally.add();
        trial(tau)
    };
    let mut search = CrossingSearch::new(lo, hi, best);
    for _ in 0..ROOT_ITERATIONS {
        let (f, slope, y) = trial(tau);
        let verdict = search.judge(tau, f, slope, y);
        if verdict.found {
            return (tau, y, verdict.correction);
        }
        if verdict.collapsed {
            break;
        }
        tau = verdict.next;
    }
    (search.best.0, search.best.1, 0.0)
}

/// The bracket of [`crossing`]'s search and what it remembers between trials.
#[derive(Clone, Copy)]
pub(crate) struct CrossingSearch<S> {
    lo: f64,
    f_lo: f64,
    hi: f64,
    f_hi: f64,
    /// The last trial past the crossing (s, state).
    pub(crate) best: (f64, S),
    /// Which side the last trial fell on (-1: past the crossing), for the Illinois halving.
    side: i8,
    /// The previous trial's time and slope.
    previous: (f64, f64),
}

/// What one trial of [`crossing`] decides.
#[derive(Clone, Copy)]
pub(crate) struct Verdict {
    /// The trial is accepted: the crossing is at its time plus `correction`.
    pub(crate) found: bool,
    /// s; 0 where the trial itself is within the tolerance.
    pub(crate) correction: f64,
    /// The bracket is within the time tolerance: the search ends on `best`.
    pub(crate) collapsed: bool,
    /// The next trial's time, s.
    pub(crate) next: f64,
}

impl<S: Copy> CrossingSearch<S> {
    #[inline(always)]
    pub(crate) fn new((lo, f_lo): (f64, f64), (hi, f_hi): (f64, f64), best: (f64, S)) -> Self {
        Self {
            lo,
            f_lo,
            hi,
            f_hi,
            best,
            side: 0,
            // The slope's change from the start to the first trial says little about the
            // curvature at the root; between two trials near it, it does.
            previous: (f64::NAN, f64::NAN),
        }
    }

    /// Takes the trial at `tau` (signed rate `f`, its derivative `slope`, state `y`) into
    /// the bracket and decides.
    #[inline(always)]
    pub(crate) fn judge(&mut self, tau: f64, f: f64, slope: f64, y: S) -> Verdict {
        if f.abs() <= RATE_TOLERANCE {
            return Verdict {
                found: true,
                correction: 0.0,
                collapsed: false,
                next: tau,
            };
        }
        let correction = -f / slope;
        let newton = tau + correction;
        let curvature = ((slope - self.previous.1) / (tau - self.previous.0)).abs();
        self.previous = (tau, slope);
        if f < 0.0 {
            (self.hi, self.f_hi, self.best) = (tau, f, (tau, y));
            if self.side == -1 {
                self.f_lo *= 0.5;
            }
            self.side = -1;
        } else {
            (self.lo, self.f_lo) = (tau, f);
            if self.side == 1 {
                self.f_hi *= 0.5;
            }
            self.side = 1;
        }
        let (lo, f_lo, hi, f_hi) = (self.lo, self.f_lo, self.hi, self.f_hi);
        let inside = newton > lo && newton < hi;
        // The remainder of the linear step is about curvature * correction² / 2 (NaN, so
        // never within the tolerance, at the first trial).
        let found = inside && curvature * correction * correction <= RATE_TOLERANCE;
        let next = if inside {
            newton
        } else if f_lo > 0.0 {
            lo + f_lo * (hi - lo) / (f_lo - f_hi)
        } else {
            0.5 * (lo + hi)
        };
        Verdict {
            found,
            correction,
            collapsed: !found && hi - lo <= TIME_TOLERANCE,
            next,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_root_finds_smallest_positive() {
        // (τ - 1)(τ - 2) = 2 - 3τ + τ²
        assert!((quadratic_root(2.0, -3.0, 1.0, 5.0).unwrap() - 1.0).abs() < 1e-14);
        assert!(quadratic_root(2.0, -3.0, 1.0, 0.5).is_none());
        assert!((quadratic_root(1.0, -2.0, 0.0, 1.0).unwrap() - 0.5).abs() < 1e-15);
    }

    #[test]
    fn hermite_root_is_exact_on_a_cubic() {
        // The Hermite interpolant of v = τ³ - 1/2 on [0, 1] is v itself.
        let r = hermite_root(-0.5, 0.0, 0.5, 3.0, 1.0, 0.5);
        assert!((r - 0.5f64.cbrt()).abs() < 1e-14, "{r}");
    }

    #[test]
    fn illinois_converges_and_newton_steps_converge_faster() {
        // Counts the evaluations of x² - 2 on [0, 2], with and without its slope.
        let solve = |slope: bool, start: f64| {
            let calls = std::cell::Cell::new(0);
            let g = |x: f64| {
                calls.set(calls.get() + 1);
                (x * x - 2.0, if slope { 2.0 * x } else { f64::NAN })
            };
            (find_root(g, start, (0.0, -2.0), (2.0, 2.0)), calls.get())
        };
        let (illinois, illinois_calls) = solve(false, f64::NAN);
        let (newton, newton_calls) = solve(true, 1.5);
        for r in [illinois, newton] {
            assert!((r - 2f64.sqrt()).abs() < 1e-14, "{r}");
        }
        assert!(newton_calls <= 5, "{newton_calls}");
        assert!(
            newton_calls < illinois_calls,
            "{newton_calls} {illinois_calls}"
        );
    }
}
