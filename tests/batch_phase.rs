//! Fixed-point phases (host helpers mirrored in WGSL): exact against u128 arithmetic.

use pulsefit::batch::part::{inc64, phase64, quad96, quad_phase};

#[test]
fn phase64_is_exact_top_word() {
    for &(f, fs) in &[
        (17.5, 20480.0),
        (17.5 * 12.0 * 6.0, 20480.0),
        (0.2, 20480.0),
        (1234.567, 44100.0),
    ] {
        let (hi, lo) = inc64(f / fs);
        let inc = ((hi as u128) << 32) | lo as u128;
        for k in [0u32, 1, 999, 614_399, 12_287_999, u32::MAX] {
            let exact = ((inc * k as u128) >> 32) as u32;
            assert_eq!(phase64(hi, lo, k), exact);
            // and the phase in cycles matches f k / fs mod 1 to 2^-32·(1 + rounding)
            let want = (f / fs * k as f64).rem_euclid(1.0);
            let got = phase64(hi, lo, k) as f64 / 4294967296.0;
            let d = (got - want).abs().min(1.0 - (got - want).abs());
            assert!(
                d < 1e-9 * (1.0 + (f / fs * k as f64) * 1e-7),
                "f={f} k={k}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn quadratic_phase_accurate_over_10_min() {
    let fs = 20480.0;
    for drift in [0.004, -0.01, 3.0, -7.5] {
        let d = drift / (2.0 * fs * fs);
        let q = quad96(d);
        for k in [1u32, 1000, 614_399, 6_000_000, 12_287_999] {
            let kk = k as f64;
            // exact frac(D k²): split k² = a·2^24 + b to keep f64 products exact enough
            let want = (d * kk * kk).rem_euclid(1.0);
            let got = quad_phase(q, k) as f64 / 4294967296.0;
            let mut e = (got - want).abs();
            e = e.min(1.0 - e);
            // f64 reference error ~ |D k²|·1e-16; fixed point ≤ 3·2^-32
            assert!(
                e < 2e-9 + (d * kk * kk).abs() * 4e-16,
                "drift {drift} k {k}: {got} vs {want} ({e:e})"
            );
        }
    }
}
