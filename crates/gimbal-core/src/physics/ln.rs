//! A natural logarithm that the compiler can vectorize.
//!
//! The stick phase seeds its break-away search with one `ln` (the closed form's exit time);
//! libm's `ln` is a call that would stop the batch kernel's event pass from running
//! several axes per instruction. This one is straight-line arithmetic (fdlibm's method: the
//! argument split into 2^k m with m in [√2/2, √2) from its bits, then ln m from
//! s = (m - 1)/(m + 1) and a degree-14 even polynomial in s), with the same guarantees as
//! [`exp`](super::exp): only IEEE-754 additions, multiplications and divisions, no fused
//! multiply-add, so it gives the same bits on every machine and at every vector width.

/// ln 2 split in two (fdlibm): `k · LN2_HI` is exact for |k| < 2¹¹.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 2⁵⁴: scales a subnormal argument into the normal range.
const TWO_54: f64 = 18_014_398_509_481_984.0;
/// fdlibm's minimax coefficients of (ln(1 + s) - ln(1 - s) - 2 s) / s ≈ Σ LG[i] s^(2i + 2).
const LG: [f64; 7] = [
    6.666_666_666_666_735e-1,
    3.999_999_999_940_942e-1,
    2.857_142_874_366_239e-1,
    2.222_219_843_214_978_4e-1,
    1.818_357_216_161_805e-1,
    1.531_383_769_920_937_3e-1,
    1.479_819_860_511_658_6e-1,
];

/// ln x, within 1 ulp of the correctly rounded value for positive finite x; -inf at 0,
/// +inf at +inf, NaN below 0 and for NaN.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    let subnormal = x < f64::MIN_POSITIVE;
    let xs = if subnormal { x * TWO_54 } else { x };
    let bits = xs.to_bits();
    // Move the mantissa into [√2/2, √2) and count the power of two taken out.
    let high = (bits >> 32) as i64 + (0x3ff0_0000 - 0x3fe6_a09e);
    let k = (high >> 20) - 0x3ff - if subnormal { 54 } else { 0 };
    let high = (high & 0x000f_ffff) + 0x3fe6_a09e;
    let m = f64::from_bits(((high as u64) << 32) | (bits & 0xffff_ffff));
    let f = m - 1.0;
    let hfsq = 0.5 * f * f;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let t2 = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let r = t2 + t1;
    let dk = k as f64;
    let y = s * (hfsq + r) + dk * LN2_LO - hfsq + f + dk * LN2_HI;
    if x == 0.0 {
        f64::NEG_INFINITY
    } else if x.is_nan() || x < 0.0 {
        f64::NAN
    } else if x == f64::INFINITY {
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
    fn matches_libm_within_one_ulp() {
        let mut worst = 0;
        // Log-uniform over the whole positive range, subnormals included, and densely
        // around 1, where the break-away seed's arguments lie.
        for i in 0..=2_000_000 {
            let x = (-744.0 + 1453.0 * i as f64 / 2e6).exp();
            if x > 0.0 && x.is_finite() {
                worst = worst.max(ulps(ln(x), x.ln()));
            }
        }
        for i in 0..=1_000_000 {
            let x = 0.5 + 1.5 * i as f64 / 1e6;
            worst = worst.max(ulps(ln(x), x.ln()));
        }
        assert!(worst <= 1, "worst error {worst} ulp");
    }

    #[test]
    fn exact_and_special_values() {
        assert_eq!(ln(1.0), 0.0);
        assert_eq!(ln(std::f64::consts::E), 1.0);
        assert_eq!(ln(2.0), std::f64::consts::LN_2);
        assert_eq!(ln(0.0), f64::NEG_INFINITY);
        assert_eq!(ln(-0.0), f64::NEG_INFINITY);
        assert_eq!(ln(f64::INFINITY), f64::INFINITY);
        assert!(ln(-1.0).is_nan() && ln(f64::NAN).is_nan() && ln(f64::NEG_INFINITY).is_nan());
        assert_eq!(ln(f64::from_bits(1)), f64::from_bits(1).ln());
    }
}
