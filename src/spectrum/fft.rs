//! Windows and FFT spectra: `amplitude_spectrum` (single-sided, amplitude-corrected) and the
//! zero-padded power spectrum used internally for coarse line searches.

use rustfft::{num_complex::Complex64, FftPlanner};

use super::{centred, Spectrum, Window};

/// Periodic window value at sample k of n.
pub(crate) fn window_value(w: Window, k: usize, n: usize) -> f64 {
    let x = std::f64::consts::TAU * k as f64 / n as f64;
    match w {
        Window::Rect => 1.0,
        Window::Hann => 0.5 - 0.5 * x.cos(),
        Window::FlatTop => {
            // Matlab flattopwin coefficients.
            const A: [f64; 5] = [
                0.215_578_95,
                0.416_631_58,
                0.277_263_158,
                0.083_578_947,
                0.006_947_368,
            ];
            A[0] - A[1] * x.cos() + A[2] * (2.0 * x).cos() - A[3] * (3.0 * x).cos()
                + A[4] * (4.0 * x).cos()
        }
    }
}

/// (Σ w, Σ w²) of the window over n samples.
pub(crate) fn window_sums(w: Window, n: usize) -> (f64, f64) {
    let mut s1 = 0.0;
    let mut s2 = 0.0;
    for k in 0..n {
        let v = window_value(w, k, n);
        s1 += v;
        s2 += v * v;
    }
    (s1, s2)
}

/// Smallest 2^a 3^b 5^c ≥ n.
pub(crate) fn fast_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3, 5] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

/// FFT of the windowed, mean-removed record zero-padded to `nfft`; bins 0..=nfft/2.
pub(crate) fn windowed_fft(xc: &[f64], w: Window, nfft: usize) -> Vec<Complex64> {
    let n = xc.len();
    let mut buf: Vec<Complex64> = Vec::with_capacity(nfft);
    buf.extend(
        xc.iter()
            .enumerate()
            .map(|(k, v)| Complex64::new(v * window_value(w, k, n), 0.0)),
    );
    buf.resize(nfft, Complex64::new(0.0, 0.0));
    let mut planner = FftPlanner::<f64>::new();
    planner.plan_fft_forward(nfft).process(&mut buf);
    buf.truncate(nfft / 2 + 1);
    buf
}

/// Single-sided amplitude spectrum: mean removed, window `w`, zero-padded to the next
/// 2^a3^b5^c length, scaled by 2/Σw so that a cosine of amplitude A shows A at its bin.
pub fn amplitude_spectrum(x: &[f64], fs: f64, w: Window) -> Spectrum {
    let n = x.len();
    if n == 0 {
        return Spectrum {
            df: fs,
            amp: vec![],
            fs,
            n: 0,
            window: w,
        };
    }
    let xc = centred(x);
    let nfft = fast_len(n);
    let (s1, _) = window_sums(w, n);
    let spec = windowed_fft(&xc, w, nfft);
    let amp = spec
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let one_sided = if i == 0 || (nfft.is_multiple_of(2) && i == nfft / 2) {
                1.0
            } else {
                2.0
            };
            one_sided * c.norm() / s1
        })
        .collect();
    Spectrum {
        df: fs / nfft as f64,
        amp,
        fs,
        n,
        window: w,
    }
}

/// |FFT|² of the Hann-windowed centred record zero-padded by ≥ `pad`×; returns (power, df).
pub(crate) fn padded_power(xc: &[f64], fs: f64, pad: usize) -> (Vec<f64>, f64) {
    let nfft = fast_len(xc.len() * pad.max(1));
    let spec = windowed_fft(xc, Window::Hann, nfft);
    (
        spec.iter().map(|c| c.norm_sqr()).collect(),
        fs / nfft as f64,
    )
}

/// Index of the largest `power` bin with frequency in [lo, hi] (None if the band is empty).
pub(crate) fn peak_bin(power: &[f64], df: f64, lo: f64, hi: f64) -> Option<usize> {
    let i0 = (lo / df).ceil().max(0.0) as usize;
    let i1 = ((hi / df).floor() as usize).min(power.len().saturating_sub(1));
    (i0..=i1)
        .filter(|&i| i < power.len())
        .max_by(|&a, &b| power[a].total_cmp(&power[b]))
}
