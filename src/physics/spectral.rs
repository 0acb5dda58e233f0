//! Exact single-frequency DFT (amplitude and phase of one line) for checking simulated
//! records: no windowing, so the caller picks a record of whole periods of the line.

use std::f64::consts::PI;

/// Amplitude A and phase φ of x ≈ A cos(2π f t + φ), t = k/fs, by the direct sum
/// (2/N) Σ x_k e^{−i 2π f k/fs} (compensated summation of the rotating phasor).
pub fn tone(x: &[f64], fs: f64, f: f64) -> (f64, f64) {
    let n = x.len();
    if n == 0 {
        return (0.0, 0.0);
    }
    let w = 2.0 * PI * f / fs;
    let (mut re, mut im) = (0.0f64, 0.0f64);
    // recompute the phasor exactly every 1024 samples to bound the recurrence drift
    let (cw, sw) = (w.cos(), -w.sin());
    let mut k = 0;
    while k < n {
        let (mut c, mut s) = ((w * k as f64).cos(), -(w * k as f64).sin());
        let end = (k + 1024).min(n);
        for &xv in &x[k..end] {
            re += xv * c;
            im += xv * s;
            let c2 = c * cw - s * sw;
            s = c * sw + s * cw;
            c = c2;
        }
        k = end;
    }
    let a = 2.0 / n as f64 * (re * re + im * im).sqrt();
    (a, im.atan2(re))
}

/// Amplitude only.
pub fn tone_amplitude(x: &[f64], fs: f64, f: f64) -> f64 {
    tone(x, fs, f).0
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn tone_is_exact_on_whole_periods() {
        let fs = 20480.0;
        let x: Vec<f64> = (0..40960).map(|k| 3.0 * (2.0 * PI * 175.0 * k as f64 / fs + 0.7).cos() + 1.0).collect();
        let (a, ph) = tone(&x, fs, 175.0);
        assert!((a - 3.0).abs() < 1e-9 && (ph - 0.7).abs() < 1e-9, "{a} {ph}");
        assert!(tone_amplitude(&x, fs, 17.5) < 1e-9);
    }
}
