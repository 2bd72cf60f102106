//! Rewards and the constraint cost, from the envelope-normalized error of both axes.
//!
//! With ν_a = e1_a / (δ1 h1(t)) the normalized rate error of axis `a` (inside the envelope
//! while |ν_a| < 1), a_a ∈ [-1, 1] the action and λ = `effort_penalty`:
//!
//! * **envelope** (default): r = mean_a (1 - min(ν_a², 1)) - λ mean_a a_a².
//!   1 at zero error, 0 on or outside the envelope, so it pays for staying *deep* inside;
//!   bounded in [-λ, 1] for every state. Saturating the motor earns nothing by itself:
//!   the only way up is a smaller error, and full voltage costs λ.
//! * **tracking**: r = -mean_a min((e1_a / A)², 100) - λ mean_a a_a², A the reference
//!   amplitude; bounded in [-100 - λ, 0].
//!
//! The cost (Safety-Gymnasium convention) is the number of axes breaching the envelope,
//! |ν_a| >= 1, this step: 0, 1 or 2.

use crate::task::scenario::RewardKind;

/// Largest squared relative error the tracking reward counts, so it stays bounded.
pub const TRACKING_CLIP: f64 = 100.0;

/// Per-step reward of one instance.
#[inline]
pub fn reward(
    kind: RewardKind,
    normalized_error: [f64; 2],
    rate_error: [f64; 2],
    reference_amplitude: f64,
    action: [f64; 2],
    effort_penalty: f64,
) -> f64 {
    let effort = 0.5 * (action[0] * action[0] + action[1] * action[1]);
    let task = match kind {
        RewardKind::Envelope => {
            let inside = |nu: f64| 1.0 - (nu * nu).min(1.0);
            0.5 * (inside(normalized_error[0]) + inside(normalized_error[1]))
        }
        RewardKind::Tracking => {
            let sq = |e: f64| ((e / reference_amplitude).powi(2)).min(TRACKING_CLIP);
            -0.5 * (sq(rate_error[0]) + sq(rate_error[1]))
        }
    };
    task - effort_penalty * effort
}

/// Whether an axis is outside its envelope.
#[inline]
pub fn breached(normalized_error: f64) -> bool {
    // NaN compares false; the environment reports a numerical fault separately.
    normalized_error.abs() >= 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_reward_values() {
        let r = |nu, a| reward(RewardKind::Envelope, nu, [0.0; 2], 1.0, a, 0.01);
        assert_eq!(r([0.0, 0.0], [0.0, 0.0]), 1.0);
        assert!((r([0.5, 0.0], [0.0, 0.0]) - 0.875).abs() < 1e-15);
        assert_eq!(r([1.0, -3.0], [0.0, 0.0]), 0.0);
        assert!((r([5.0, 5.0], [1.0, -1.0]) + 0.01).abs() < 1e-15);
        assert!(r([f64::MAX, -f64::MAX], [1.0, 1.0]).is_finite());
    }

    #[test]
    fn tracking_reward_is_bounded() {
        let r = |e| reward(RewardKind::Tracking, [0.0; 2], e, 2.0, [0.0; 2], 0.0);
        assert_eq!(r([0.0, 0.0]), 0.0);
        assert!((r([1.0, 0.0]) + 0.125).abs() < 1e-15);
        assert_eq!(r([1e9, -1e9]), -TRACKING_CLIP);
    }

    #[test]
    fn breach_on_and_outside_the_bound() {
        assert!(!breached(0.999));
        assert!(breached(1.0) && breached(-1.5));
        assert!(!breached(f64::NAN));
    }
}
