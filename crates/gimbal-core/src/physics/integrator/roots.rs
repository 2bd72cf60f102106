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
/// most 8 steps).
pub(crate) fn hermite_root(v0: f64, d0: f64, v1: f64, d1: f64, h: f64, start: f64) -> f64 {
    let cubic = |tau: f64| {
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
    };
    let (mut lo, mut hi) = (0.0, h);
    let mut tau = start.clamp(0.0, h);
    for _ in 0..8 {
        let (value, slope) = cubic(tau);
        if value == 0.0 {
            return tau;
        }
        if (value > 0.0) == (v0 > 0.0) {
            lo = tau;
        } else {
            hi = tau;
        }
        let next = tau - value / slope;
        if next > lo && next < hi {
            // Newton's method converges quadratically here: a step within the time
            // tolerance leaves nothing for the next ones to change.
            let converged = (next - tau).abs() <= TIME_TOLERANCE;
            tau = next;
            if converged {
                break;
            }
        } else {
            tau = 0.5 * (lo + hi);
        }
        if hi - lo <= TIME_TOLERANCE {
            break;
        }
    }
    tau
}

/// Smallest root in `(0, hi]` of v0 + d τ + q τ².
pub(crate) fn quadratic_root(v0: f64, d: f64, q: f64, hi: f64) -> Option<f64> {
    let roots = if q.abs() < 1e-300 {
        [-v0 / d, f64::NAN]
    } else {
        let disc = d * d - 4.0 * q * v0;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        // Numerically stable pair.
        let r = -0.5 * (d + d.signum() * sq);
        [r / q, v0 / r]
    };
    roots
        .into_iter()
        .filter(|r| r.is_finite() && *r > 0.0 && *r <= hi)
        .reduce(f64::min)
}

/// Root of `g` in `[lo, hi]` with `g(lo) <= 0 < g(hi)` (`g` in N·m: it stops once |g| is
/// within [`TORQUE_TOLERANCE`]). `g` returns its value and slope: each next point is the
/// Newton step from the last one where that lies inside the bracket, else the Illinois
/// point (with a slope of NaN, the plain Illinois method). The first point is `start`
/// where it lies inside the bracket.
pub(crate) fn find_root(
    g: impl Fn(f64) -> (f64, f64),
    start: f64,
    (lo, g_lo): (f64, f64),
    (hi, g_hi): (f64, f64),
) -> f64 {
    let (mut lo, mut g_lo, mut hi, mut g_hi) = (lo, g_lo, hi, g_hi);
    let mut side = 0i8;
    #[cfg(feature = "event-stats")]
    let tally = super::stats::Tally::new(super::stats::Search::BreakAway);
    #[cfg(feature = "event-stats")]
    let g = |x| {
        tally.add();
        g(x)
    };
    let mut x = start;
    for _ in 0..ROOT_ITERATIONS {
        if hi - lo <= TIME_TOLERANCE {
            break;
        }
        if !(x > lo && x < hi) {
            x = lo - g_lo * (hi - lo) / (g_hi - g_lo);
        }
        if !(x > lo && x < hi) {
            x = 0.5 * (lo + hi);
        }
        let (g_x, slope) = g(x);
        if g_x.abs() <= TORQUE_TOLERANCE {
            return x;
        }
        if g_x > 0.0 {
            (hi, g_hi) = (x, g_x);
            if side == 1 {
                g_lo *= 0.5;
            }
            side = 1;
        } else {
            (lo, g_lo) = (x, g_x);
            if side == -1 {
                g_hi *= 0.5;
            }
            side = -1;
        }
        x -= g_x / slope;
    }
    hi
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
    (mut lo, mut f_lo): (f64, f64),
    (mut hi, mut f_hi): (f64, f64),
    mut best: (f64, S),
    mut trial: impl FnMut(f64) -> (f64, f64, S),
) -> (f64, S, f64) {
    #[cfg(feature = "event-stats")]
    let tally = super::stats::Tally::new(super::stats::Search::Crossing);
    #[cfg(feature = "event-stats")]
    let mut trial = |tau| {
        tally.add();
        trial(tau)
    };
    let mut side = 0i8;
    // The slope's change from the start to the first trial says little about the
    // curvature at the root; between two trials near it, it does.
    let mut previous = (f64::NAN, f64::NAN);
    for _ in 0..ROOT_ITERATIONS {
        let (f, slope, y) = trial(tau);
        if f.abs() <= RATE_TOLERANCE {
            return (tau, y, 0.0);
        }
        let correction = -f / slope;
        let newton = tau + correction;
        let curvature = ((slope - previous.1) / (tau - previous.0)).abs();
        previous = (tau, slope);
        if f < 0.0 {
            (hi, f_hi, best) = (tau, f, (tau, y));
            if side == -1 {
                f_lo *= 0.5;
            }
            side = -1;
        } else {
            (lo, f_lo) = (tau, f);
            if side == 1 {
                f_hi *= 0.5;
            }
            side = 1;
        }
        let inside = newton > lo && newton < hi;
        // The remainder of the linear step is about curvature * correction² / 2 (NaN, so
        // never within the tolerance, at the first trial).
        if inside && curvature * correction * correction <= RATE_TOLERANCE {
            return (tau, y, correction);
        }
        if hi - lo <= TIME_TOLERANCE {
            break;
        }
        tau = if inside {
            newton
        } else if f_lo > 0.0 {
            lo + f_lo * (hi - lo) / (f_lo - f_hi)
        } else {
            0.5 * (lo + hi)
        };
    }
    (best.0, best.1, 0.0)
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
