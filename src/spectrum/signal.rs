//! Signal tools of the residual analyses: folding a signal on an angle, the full complex FFT
//! of a real signal, the complex envelope of a band demodulated against a carrier phase, and
//! a signal resampled at uniform shaft revolutions (order analysis).

use rustfft::{num_complex::Complex64, FftPlanner};

/// Mean of `v` in `nbins` equal bins of the angle `cycles` (in revolutions, [0, 1)).
pub fn fold(v: &[f64], cycles: &[f64], nbins: usize) -> Vec<f64> {
    let mut s = vec![0.0; nbins];
    let mut c = vec![0usize; nbins];
    for (x, r) in v.iter().zip(cycles) {
        let b = ((r.rem_euclid(1.0)) * nbins as f64) as usize;
        let b = b.min(nbins - 1);
        s[b] += x;
        c[b] += 1;
    }
    s.iter()
        .zip(&c)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { f64::NAN })
        .collect()
}

/// Full complex FFT of a real signal (length n, no padding: Parseval holds exactly).
pub fn fft_real(r: &[f64]) -> Vec<Complex64> {
    let mut buf: Vec<Complex64> = r.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    FftPlanner::<f64>::new()
        .plan_fft_forward(buf.len())
        .process(&mut buf);
    buf
}

/// Complex envelope of the band [fc − half, fc + half] of the signal with FFT `spec`
/// (length n), demodulated by the carrier phase `phase` (rad, one per sample):
/// d(t) = 2 band⁺(t) e^{−iΦ(t)}. For r = E cos Φ + …, Re d ≈ E (in-phase envelope) and
/// Im d ≈ E δΦ (phase modulation).
pub fn demodulate(
    spec: &[Complex64],
    fs: f64,
    fc: f64,
    half: f64,
    phase: &[f64],
) -> Vec<Complex64> {
    let n = spec.len();
    let df = fs / n as f64;
    let lo = ((fc - half) / df).ceil().max(1.0) as usize;
    let hi = (((fc + half) / df).floor() as usize).min(n / 2);
    let mut buf = vec![Complex64::new(0.0, 0.0); n];
    if lo <= hi {
        buf[lo..=hi].copy_from_slice(&spec[lo..=hi]);
    }
    FftPlanner::<f64>::new()
        .plan_fft_inverse(n)
        .process(&mut buf);
    let sc = 2.0 / n as f64;
    buf.iter()
        .zip(phase)
        .map(|(c, &p)| c * sc * Complex64::from_polar(1.0, -p))
        .collect()
}

/// The record `y` at uniform revolutions (steps of `d_rev`) of the revolutions `rev` at its
/// samples (Catmull-Rom cubic between samples): each order q is then one line at q·f_r of
/// the virtual time rev / f_r.
pub fn at_uniform_revolutions(y: &[f64], rev: &[f64], d_rev: f64) -> Vec<f64> {
    let mut yr = Vec::with_capacity(y.len());
    let mut k = 0usize;
    let mut i = 0usize;
    loop {
        let target = i as f64 * d_rev;
        while k + 1 < rev.len() && rev[k + 1] <= target {
            k += 1;
        }
        if k + 2 >= rev.len() {
            break;
        }
        let u = (target - rev[k]) / (rev[k + 1] - rev[k]);
        let s = |j: isize| y[(k as isize + j).clamp(0, y.len() as isize - 1) as usize];
        let (ym, y0, y1, y2) = (s(-1), s(0), s(1), s(2));
        let v = y0
            + u * (0.5 * (y1 - ym)
                + u * ((ym - 2.5 * y0 + 2.0 * y1 - 0.5 * y2)
                    + u * 0.5 * (3.0 * (y0 - y1) + y2 - ym)));
        yr.push(v);
        i += 1;
    }
    yr
}
