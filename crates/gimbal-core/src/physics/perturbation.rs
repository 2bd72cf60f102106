//! Seeded draws of the paper's "p perturbation" of s_J, s_E and s_R.
//!
//! Draws come from a counter-based generator keyed by (seed, instance, episode, axis,
//! coefficient), so a given seed yields the same multipliers whatever the thread count,
//! chunking or order in which instances reset.

use crate::error::{GimbalError, Result};

/// SplitMix64 finalizer: a bijective 64-bit mixer with good avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform draw in [0, 1) keyed by `seed` and a sequence of stream indices.
pub fn uniform(seed: u64, keys: &[u64]) -> f64 {
    let h = keys.iter().fold(mix64(seed), |h, &k| mix64(h ^ mix64(k)));
    // 53 high bits give every representable double in [0, 1) on a 2^-53 grid.
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Checks 0 <= p < 1 (a multiplier must stay positive).
pub fn validate(perturbation: f64) -> Result<()> {
    if perturbation.is_finite() && (0.0..1.0).contains(&perturbation) {
        Ok(())
    } else {
        Err(GimbalError::OutOfRange {
            name: "perturbation".into(),
            message: format!("must be in [0, 1) so multipliers stay positive, got {perturbation}"),
        })
    }
}

/// Multipliers `[axis][s_J, s_E, s_R]` of instance `env` in its `episode`-th episode, each
/// from U[1 - p, 1 + p]. `p = 0` gives exactly 1.
pub fn scales(seed: u64, perturbation: f64, env: u64, episode: u64) -> [[f64; 3]; 2] {
    std::array::from_fn(|axis| {
        std::array::from_fn(|coef| {
            if perturbation == 0.0 {
                return 1.0;
            }
            let u = uniform(seed, &[env, episode, axis as u64, coef as u64]);
            1.0 + perturbation * (2.0 * u - 1.0)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_range_and_fill_it() {
        let p = 0.5;
        let (mut lo, mut hi, mut sum, mut n) = (2.0f64, 0.0f64, 0.0, 0.0);
        for env in 0..2000 {
            for axis in scales(7, p, env, 0) {
                for s in axis {
                    assert!((0.5..1.5).contains(&s));
                    lo = lo.min(s);
                    hi = hi.max(s);
                    sum += s;
                    n += 1.0;
                }
            }
        }
        assert!(lo < 0.51 && hi > 1.49, "{lo} {hi}");
        assert!((sum / n - 1.0).abs() < 0.01);
    }

    #[test]
    fn independent_per_coefficient_axis_env_episode_and_seed() {
        let a = scales(1, 0.5, 0, 0);
        assert_ne!(a[0][0], a[0][1]);
        assert_ne!(a[0][0], a[1][0]);
        assert_ne!(a, scales(1, 0.5, 1, 0));
        assert_ne!(a, scales(1, 0.5, 0, 1));
        assert_ne!(a, scales(2, 0.5, 0, 0));
        assert_eq!(a, scales(1, 0.5, 0, 0));
        assert_eq!(scales(1, 0.0, 3, 4), [[1.0; 3]; 2]);
    }

    #[test]
    fn perturbation_range_is_checked() {
        assert!(validate(0.5).is_ok() && validate(0.0).is_ok());
        assert!(validate(1.0).is_err() && validate(-0.1).is_err() && validate(f64::NAN).is_err());
    }
}
