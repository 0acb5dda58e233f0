//! sin, cos and fract of the model's phases, inlined. The phases the model evaluates per
//! sample are small (a reduced shaft angle plus a phase: |x| of tens of rad), so the
//! general-purpose libm routines (not inlined, not vectorized, built for any argument) cost
//! a third of a fit's CPU. These reduce by the nearest quarter turn (Cody–Waite, fdlibm's
//! `__ieee754_rem_pio2` constants) and evaluate fdlibm's minimax kernels `__kernel_sin` and
//! `__kernel_cos` on [−π/4, π/4] (error below 1 ulp there); the result is within 2 ulp of
//! the correctly rounded value (tested against std below). Arguments beyond
//! [`REDUCE_MAX`] or not finite go to std. `fract` and `floor` likewise: std's call libm's
//! trunc and floor on a target without SSE4.1.

// (the fdlibm constants as fdlibm prints them, a digit or two past f64's)
#![allow(clippy::excessive_precision)]

/// Largest |x| (rad) reduced here: the quotient by π/2 stays below 2²⁰, so q·`PIO2_1` is exact.
pub const REDUCE_MAX: f64 = 1.0e6;

// π/2 in two parts: the first 33 bits, and the rest (fdlibm pio2_1, pio2_1t).
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e+00;
const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
// 1.5·2⁵²: x + SHIFT − SHIFT rounds x to the nearest integer (|x| < 2⁵¹), and the low bits
// of x + SHIFT hold that integer.
const SHIFT: f64 = 6_755_399_441_055_744.0;

const S1: f64 = -1.666_666_666_666_663_243_48e-01;
const S2: f64 = 8.333_333_333_322_489_461_24e-03;
const S3: f64 = -1.984_126_982_985_794_931_34e-04;
const S4: f64 = 2.755_731_370_707_006_767_89e-06;
const S5: f64 = -2.505_076_025_340_686_341_95e-08;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

const C1: f64 = 4.166_666_666_666_660_190_37e-02;
const C2: f64 = -1.388_888_888_887_410_957_49e-03;
const C3: f64 = 2.480_158_728_947_672_941_78e-05;
const C4: f64 = -2.755_731_435_139_066_330_35e-07;
const C5: f64 = 2.087_572_321_298_174_827_90e-09;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// sin and cos of r, |r| ≤ π/4 (fdlibm's kernels with a zero tail).
#[inline(always)]
fn kernel(r: f64) -> (f64, f64) {
    let z = r * r;
    let w = z * z;
    let v = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let s = r + r * z * (S1 + z * v);
    let q = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_m = 1.0 - hz;
    // (1 − hz) rounded, plus what its rounding lost: cos to < 1 ulp up to π/4
    let c = one_m + (((1.0 - one_m) - hz) + z * q);
    (s, c)
}

/// (sin, cos) of r rotated by quadrant n (the angle r + n π/2).
#[inline(always)]
fn quadrant(s: f64, c: f64, n: u64) -> (f64, f64) {
    let (a, b) = if n & 1 == 0 { (s, c) } else { (c, s) };
    // sin: negative in quadrants 2, 3; cos: negative in quadrants 1, 2
    let sa = (n & 2) << 62;
    let sb = ((n + 1) & 2) << 62;
    (
        f64::from_bits(a.to_bits() ^ sa),
        f64::from_bits(b.to_bits() ^ sb),
    )
}

/// (sin x, cos x) for |x| ≤ [`REDUCE_MAX`] (beyond it the reduction is not exact).
#[inline(always)]
fn sin_cos_reduced(x: f64) -> (f64, f64) {
    let t = x * TWO_OVER_PI + SHIFT;
    let q = t - SHIFT;
    let r = (x - q * PIO2_1) - q * PIO2_1T;
    let (s, c) = kernel(r);
    quadrant(s, c, t.to_bits())
}

/// (sin x, cos x), x in rad.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    // (NaN fails the test too: std then)
    if x.abs() > REDUCE_MAX || x.is_nan() {
        return x.sin_cos();
    }
    sin_cos_reduced(x)
}

/// [`sin_cos`] of each x (sin into `s`, cos into `c`): where every |x| is within
/// [`REDUCE_MAX`], one loop without the fallback's branch (the compiler vectorizes it).
#[inline]
pub fn sin_cos_slice(x: &[f64], s: &mut [f64], c: &mut [f64]) {
    let n = x.len().min(s.len()).min(c.len());
    let (x, s, c) = (&x[..n], &mut s[..n], &mut c[..n]);
    if x.iter().all(|v| v.abs() <= REDUCE_MAX) {
        for i in 0..n {
            (s[i], c[i]) = sin_cos_reduced(x[i]);
        }
    } else {
        for i in 0..n {
            (s[i], c[i]) = sin_cos(x[i]);
        }
    }
}

/// cos x, x in rad.
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    sin_cos(x).1
}

/// (sin 2πu, cos 2πu) of u turns: the reduction by quarter turns is exact (4u − q), one
/// rounding in the turn-to-rad product.
#[inline(always)]
pub fn sin_cos_turns(u: f64) -> (f64, f64) {
    let v = 4.0 * u;
    if v.abs() > REDUCE_MAX || v.is_nan() {
        return (std::f64::consts::TAU * u.fract()).sin_cos();
    }
    let t = v + SHIFT;
    let q = t - SHIFT;
    let (s, c) = kernel((v - q) * std::f64::consts::FRAC_PI_2);
    quadrant(s, c, t.to_bits())
}

/// Calls `f(k, re, im)` with the powers z^k, k = 1..=count, of a phasor per sample
/// (z = c1 + i s1), each from the one before by z^k = z^{k−1}·z across the samples
/// (independent: pipelined and vectorized; rounding ~k·1e-16 for the few tens of orders a
/// model has).
pub fn powers_across(
    c1: &[f64],
    s1: &[f64],
    count: usize,
    mut f: impl FnMut(usize, &[f64], &[f64]),
) {
    let (mut re, mut im) = (c1.to_vec(), s1.to_vec());
    for k in 1..=count {
        if k > 1 {
            for i in 0..re.len() {
                let c = re[i] * c1[i] - im[i] * s1[i];
                im[i] = im[i] * c1[i] + re[i] * s1[i];
                re[i] = c;
            }
        }
        f(k, &re, &im);
    }
}

/// x − trunc(x) (as `f64::fract`, inlined: without SSE4.1 std's calls libm's trunc).
#[inline(always)]
pub fn fract(x: f64) -> f64 {
    if x.abs() < 4.0e15 {
        x - (x as i64) as f64
    } else {
        x.fract()
    }
}

/// ⌊x⌋ (as `f64::floor`, inlined like [`fract`]).
#[inline(always)]
pub fn floor(x: f64) -> f64 {
    if x.abs() < 4.0e15 {
        let t = (x as i64) as f64;
        if t > x {
            t - 1.0
        } else {
            t
        }
    } else {
        x.floor()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in ulps of the larger magnitude (absolute near zero crossings: 1 ulp of 1).
    fn ulps(a: f64, b: f64) -> f64 {
        let scale = a.abs().max(b.abs()).max(f64::MIN_POSITIVE);
        let ulp = f64::EPSILON * scale.max(0.25);
        (a - b).abs() / ulp
    }

    #[test]
    fn matches_std_within_two_ulps() {
        // a deterministic spread over the range the model uses and beyond (LCG)
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..400_000 {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            let scale = [1.0, 10.0, 1e3, 1e5, 9e5][i % 5];
            let x = (2.0 * u - 1.0) * scale;
            let (s1, c1) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            let e = ulps(s1, s0).max(ulps(c1, c0));
            if e > worst.0 {
                worst = (e, x);
            }
            assert_eq!(cos(x), c1);
        }
        assert!(worst.0 <= 2.0, "worst {} ulp at x = {}", worst.0, worst.1);
        // quadrant boundaries and signs
        for k in -8..=8 {
            let x = k as f64 * std::f64::consts::FRAC_PI_4;
            let (s1, c1) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(ulps(s1, s0) <= 2.0 && ulps(c1, c0) <= 2.0, "x = {x}");
        }
        assert!(sin_cos(f64::NAN).0.is_nan());
        // the slice form: the same values, in range and with an argument past REDUCE_MAX
        for xs in [vec![0.1, -3.0, 77.7, 1e5], vec![0.1, 3e6, -2.5]] {
            let (mut s, mut c) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
            sin_cos_slice(&xs, &mut s, &mut c);
            for (i, &x) in xs.iter().enumerate() {
                assert_eq!((s[i], c[i]), sin_cos(x));
            }
        }
        assert_eq!(sin_cos(2e6), 2e6f64.sin_cos());
    }

    #[test]
    fn turns_match_std_within_two_ulps() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        for i in 0..400_000 {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            let scale = [1.0, 0.5, 100.0, 1e4][i % 4];
            let c = (2.0 * u - 1.0) * scale;
            // the reference: the same exact reduction to the nearest quarter turn, then std
            // and the quadrant by hand (TAU · fract(u) would round by up to 4e-16 rad)
            let q = (4.0 * c).round();
            let (sr, cr) = ((4.0 * c - q) * std::f64::consts::FRAC_PI_2).sin_cos();
            let (s0, c0) = match (q as i64).rem_euclid(4) {
                0 => (sr, cr),
                1 => (cr, -sr),
                2 => (-sr, -cr),
                _ => (-cr, sr),
            };
            let (s1, c1) = sin_cos_turns(c);
            assert!(
                ulps(s1, s0) <= 2.0 && ulps(c1, c0) <= 2.0,
                "u = {c}: {s1} {c1} against {s0} {c0}"
            );
        }
        // exact quarter turns
        assert_eq!(sin_cos_turns(0.25), (1.0, 0.0));
        assert_eq!(sin_cos_turns(-0.5).1, -1.0);
        assert_eq!(sin_cos_turns(3.0), (0.0, 1.0));
    }

    #[test]
    fn fract_and_floor_are_std_s() {
        let xs = [
            0.0,
            -0.0,
            1.5,
            -1.5,
            2.0,
            -2.0,
            123456.789,
            -9.99e14,
            5e15,
            -7e300,
            0.3,
            -0.3,
            1e-300,
            -1e-300,
            3.999_999_999_999_999_6,
        ];
        for &x in &xs {
            assert_eq!(fract(x), x.fract(), "fract {x}");
            assert_eq!(floor(x), x.floor(), "floor {x}");
        }
        assert!(fract(f64::NAN).is_nan() && floor(f64::NAN).is_nan());
    }
}
