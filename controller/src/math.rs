//! Elementary functions the solver's inner loop needs faster than `libm`
//! gives them.
//!
//! # Why not `libm::exp`
//! Every sphere of every stage of every NLP evaluation takes one exponential
//! (the sigmoid barrier): about 900 per solve at the baseline ξ. Sampled with
//! `perf record -e cpu-clock` over the closed-loop benchmark, `libm::exp`
//! (musl's algorithm: branches and a division on the critical path, never
//! inlined) was 17 % of the solve time while it was 3 % of the instructions.
//! [`exp`] below has no division and no data-dependent branch in range, and
//! inlines into the barrier loop, where independent spheres' exponentials
//! overlap.

/// `log2(e)`.
const LOG2_E: f64 = core::f64::consts::LOG2_E;
/// `ln 2` split in two (Cody and Waite): the high part has its 21 lowest
/// mantissa bits zero, so `k·LN2_HI` is exact for every `|k| ≤ 2¹¹` and the
/// reduced argument loses nothing to cancellation.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Adding and subtracting `1.5·2⁵²` rounds a double of magnitude below 2⁵¹
/// to the nearest integer (round-half-even) without `floor`, which `core`
/// lacks.
const ROUNDING_SHIFT: f64 = 6_755_399_441_055_744.0;
/// `ln(f64::MAX)`: above it the result overflows.
const MAX_ARGUMENT: f64 = 709.782_712_893_384;
/// Below it `e^x` is under half the smallest subnormal and rounds to zero.
const MIN_ARGUMENT: f64 = -745.2;
/// Beyond this exponent the scale `2^k` is split in two factors, so that
/// results in the subnormal range (and the last binade below overflow) need
/// no subnormal or infinite intermediate.
const SPLIT_EXPONENT: i32 = 1000;

/// Taylor coefficients `1/n!`, `n = 0..=13`. On the reduced range
/// `|r| ≤ ln2/2` the first neglected term, `r¹⁴/14!`, is below `5·10⁻¹⁸`
/// (0.04 ulp of the result).
const TAYLOR: [f64; 14] = taylor_coefficients();

const fn taylor_coefficients() -> [f64; 14] {
    let mut c = [1.0; 14];
    let mut n = 1;
    while n < 14 {
        c[n] = c[n - 1] / n as f64;
        n += 1;
    }
    c
}

/// `2^k` for `k` within the normal exponents `−1022..=1023`.
#[inline(always)]
fn pow2(k: i32) -> f64 {
    // In range, k + 1023 lies in 1..=2046: a valid biased exponent.
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// `e^x`, within 2 ulp of the correctly rounded value (the tests check it
/// against `libm` over the whole range). `NaN` gives `NaN`, large arguments
/// `+∞`, very negative ones `0`.
///
/// Method: `x = k·ln2 + r` with `k` the nearest integer to `x/ln2` and
/// `|r| ≤ ln2/2`, then `e^x = 2^k·e^r` with `e^r` from its Taylor polynomial
/// of degree 13, evaluated by Estrin's scheme (depth four instead of
/// Horner's thirteen dependent steps).
#[inline]
pub(crate) fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x < MIN_ARGUMENT {
        // Below half the smallest subnormal.
        return 0.0;
    }
    if x > MAX_ARGUMENT {
        return f64::INFINITY;
    }
    let kf = (x * LOG2_E + ROUNDING_SHIFT) - ROUNDING_SHIFT;
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    let c = &TAYLOR;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let low = (c[0] + c[1] * r + (c[2] + c[3] * r) * r2)
        + (c[4] + c[5] * r + (c[6] + c[7] * r) * r2) * r4;
    let high = (c[8] + c[9] * r + (c[10] + c[11] * r) * r2) + (c[12] + c[13] * r) * r4;
    let er = low + high * r8;
    // |x| ≤ 745.2, so |k| ≤ 1076 and the cast is exact.
    let k = kf as i32;
    if k.abs() <= SPLIT_EXPONENT {
        er * pow2(k)
    } else {
        let half = k / 2;
        er * pow2(half) * pow2(k - half)
    }
}

#[cfg(test)]
mod tests {
    use super::{LN2_HI, LN2_LO, exp};

    #[test]
    fn the_split_of_ln2_is_exact_where_it_must_be() {
        // k·LN2_HI is exact for |k| ≤ 1076 < 2¹¹ if at most 53 − 11 of its
        // significand bits are set.
        assert!(LN2_HI.to_bits().trailing_zeros() >= 11);
        assert_eq!(LN2_HI + LN2_LO, core::f64::consts::LN_2);
        assert!(LN2_LO.abs() < 1e-9);
    }

    /// Distance in units in the last place between two finite doubles of
    /// the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn agrees_with_libm_within_two_ulp_over_the_whole_range() {
        // A dense sweep of the normal range, the barrier's range, and the
        // subnormal tail, with an irrational step so that the points do not
        // sit on multiples of ln 2.
        let mut worst = 0;
        for (lo, hi, count) in [
            (-745.0, 709.7, 2_000_000u32),
            (-40.0, 0.0, 1_000_000),
            (-1.0, 1.0, 1_000_000),
        ] {
            for i in 0..=count {
                let x = lo + (hi - lo) * f64::from(i) / f64::from(count);
                let (ours, reference) = (exp(x), libm::exp(x));
                let error = ulps(ours, reference);
                // Subnormal results have fewer significant bits: compare
                // their absolute error instead.
                if reference < f64::MIN_POSITIVE {
                    assert!((ours - reference).abs() <= 4.0 * 5e-324, "x {x}");
                } else {
                    assert!(error <= 2, "x {x}: {ours:e} vs {reference:e}");
                    worst = worst.max(error);
                }
            }
        }
        // The test must be able to fail: the reduction is exact only to
        // within rounding, so a perfect match everywhere would mean the
        // reference was not consulted.
        assert!(worst >= 1);
    }

    #[test]
    fn exact_and_limiting_values() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert!(exp(f64::NAN).is_nan());
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert_eq!(exp(-746.0), 0.0);
        assert!(exp(709.78).is_finite());
        assert!(exp(-745.0) > 0.0);
        assert_eq!(exp(1.0), core::f64::consts::E);
        for x in [1e-300, -1e-300, 1e-17, -1e-17] {
            assert_eq!(exp(x), 1.0, "{x}");
        }
    }
}
