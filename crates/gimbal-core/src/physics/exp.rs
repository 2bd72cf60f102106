//! An exponential that the compiler can vectorize.
//!
//! The Stribeck term of eq. 2 needs `exp(-(v/v_s)^2)` four times per RK4 step, and the
//! stick phase's closed form one more. libm's `exp` is a call that stops the batch kernel
//! from running several axes per instruction; this one is straight-line arithmetic (range
//! reduction by ln 2, a degree-13 Taylor polynomial by Estrin's scheme, the power of two built from bits), so
//! a loop over axes becomes SIMD code.
//!
//! It uses only IEEE-754 additions and multiplications (no fused multiply-add), so its
//! result is the same bit pattern on every machine and at every vector width: the kernel
//! stays bitwise deterministic.

/// 1.5 · 2⁵²: adding it rounds a double of magnitude < 2⁵¹ to an integer and leaves that
/// integer in the low mantissa bits.
const ROUND_SHIFT: f64 = 6_755_399_441_055_744.0;
/// ln 2 split in two (fdlibm): `k · LN2_HI` is exact for |k| < 2¹¹.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Below this the true result is subnormal or zero; this returns zero.
const MIN_ARGUMENT: f64 = -708.0;
/// Above this the true result overflows.
const MAX_ARGUMENT: f64 = 709.0;

/// 1/k! for k = 0..=13.
const TAYLOR: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    1.666_666_666_666_666_6e-1,
    4.166_666_666_666_666_4e-2,
    8.333_333_333_333_333e-3,
    1.388_888_888_888_889e-3,
    1.984_126_984_126_984e-4,
    2.480_158_730_158_73e-5,
    2.755_731_922_398_589e-6,
    2.755_731_922_398_589_3e-7,
    2.505_210_838_544_172e-8,
    2.087_675_698_786_81e-9,
    1.605_904_383_682_161_3e-10,
];

/// e^x, within 2 ulp of the correctly rounded value on [-708, 709]; 0 below that range,
/// +inf above it, NaN for NaN.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(MIN_ARGUMENT, MAX_ARGUMENT);
    let shifted = xc * std::f64::consts::LOG2_E + ROUND_SHIFT;
    let k = shifted - ROUND_SHIFT;
    // |r| <= ln2 / 2 (plus rounding); 13 terms leave a truncation error below 1e-17.
    let r = (xc - k * LN2_HI) - k * LN2_LO;
    // Estrin's scheme: a shallow tree instead of Horner's chain of 13 dependent steps.
    let c = &TAYLOR;
    let (r2, r4) = (r * r, (r * r) * (r * r));
    let pair = |k: usize| c[k] + c[k + 1] * r;
    let low = (pair(0) + pair(2) * r2) + (pair(4) + pair(6) * r2) * r4;
    let high = (pair(8) + pair(10) * r2) + pair(12) * r4;
    let p = low + high * (r4 * r4);
    let exponent = (shifted.to_bits() as i64).wrapping_sub(ROUND_SHIFT.to_bits() as i64);
    let scale = f64::from_bits((exponent + 1023).wrapping_shl(52) as u64);
    let y = p * scale;
    if x < MIN_ARGUMENT {
        0.0
    } else if x > MAX_ARGUMENT {
        f64::INFINITY
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn matches_libm_within_two_ulp() {
        let mut worst = 0;
        // A dense sweep of the whole normal range, plus the kernel's range (x <= 0, small).
        for i in 0..=2_000_000 {
            let x = -708.0 + 1417.0 * i as f64 / 2e6;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        for i in 0..=1_000_000 {
            let x = -20.0 * i as f64 / 1e6;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        assert!(worst <= 2, "worst error {worst} ulp");
    }

    #[test]
    fn exact_and_special_values() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(-1e300), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(1e300), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        assert_eq!(exp(1.0), std::f64::consts::E);
    }
}
