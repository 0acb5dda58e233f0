//! The record's lines for the nameplate detector: the 2×-padded 4-term Blackman–Harris
//! power spectrum, its peaks above the noise threshold, and the scale of the score.

use rustfft::{num_complex::Complex64, FftPlanner};

use crate::spectrum::fft::fast_len;

/// Most peaks kept (strongest first).
const MAX_PEAKS: usize = 400;

/// A spectral peak.
#[derive(Debug, Clone, Copy)]
pub(super) struct Peak {
    pub(super) f: f64,
    /// Power over the mean noise power of a bin.
    pub(super) snr: f64,
}

/// The scale of the score: threshold, penalty, cap, tolerances.
pub(super) struct Scale {
    /// Penalty c of a predicted line without power.
    pub(super) c: f64,
    /// Cap of a line's gain.
    pub(super) cap: f64,
    /// Frequency tolerance of a match at order 0, Hz.
    pub(super) tol0: f64,
    /// Resolution 1/T, Hz.
    pub(super) res: f64,
    pub(super) nyq: f64,
}

/// Peaks sorted by frequency, with lookups.
pub(super) struct Peaks {
    pub(super) p: Vec<Peak>,
}

impl Peaks {
    /// Nearest peak to f within tol.
    pub(super) fn near(&self, f: f64, tol: f64) -> Option<usize> {
        let i = self.p.partition_point(|q| q.f < f);
        let mut best: Option<(usize, f64)> = None;
        for j in [i.wrapping_sub(1), i] {
            if let Some(q) = self.p.get(j) {
                let d = (q.f - f).abs();
                if d <= tol && best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((j, d));
                }
            }
        }
        best.map(|b| b.0)
    }
}

/// Power spectrum (2×-padded, 4-term Blackman–Harris) of the centred record: (power, df).
pub(super) fn bh_power(xc: &[f64], fs: f64) -> (Vec<f64>, f64) {
    const A: [f64; 4] = [0.35875, 0.48829, 0.14128, 0.01168];
    let n = xc.len();
    let nfft = fast_len(2 * n);
    let mut buf: Vec<Complex64> = Vec::with_capacity(nfft);
    buf.extend(xc.iter().enumerate().map(|(k, v)| {
        let x = std::f64::consts::TAU * k as f64 / n as f64;
        let w = A[0] - A[1] * x.cos() + A[2] * (2.0 * x).cos() - A[3] * (3.0 * x).cos();
        Complex64::new(v * w, 0.0)
    }));
    buf.resize(nfft, Complex64::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(nfft)
        .process(&mut buf);
    buf.truncate(nfft / 2 + 1);
    (buf.iter().map(|c| c.norm_sqr()).collect(), fs / nfft as f64)
}

/// The record's lines: local maxima above `thr` × the mean noise power (median / ln 2),
/// frequency by a parabola through the log powers, none within 4 bins of a line 30 dB
/// stronger (the skirt of a strong main lobe), strongest `MAX_PEAKS` kept.
pub(super) fn find_peaks(
    pw: &[f64],
    df: f64,
    res: f64,
    f_min: f64,
    f_max: f64,
    thr: f64,
) -> (Vec<Peak>, f64) {
    let i0 = ((f_min / df).ceil() as usize).max(1);
    let i1 = ((f_max / df) as usize).min(pw.len().saturating_sub(2));
    if i1 <= i0 + 2 {
        return (Vec::new(), f64::NAN);
    }
    let mut v: Vec<f64> = pw[i0..i1].to_vec();
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let mean = med / std::f64::consts::LN_2;
    if !(mean > 0.0) {
        return (Vec::new(), mean);
    }
    let mut raw: Vec<Peak> = Vec::new();
    for i in i0..=i1 {
        let (a, b, c) = (pw[i - 1], pw[i], pw[i + 1]);
        if b >= a && b > c && b > thr * mean {
            let (la, lb, lc) = (a.max(1e-300).ln(), b.ln(), c.max(1e-300).ln());
            let den = la - 2.0 * lb + lc;
            let d = if den < 0.0 {
                0.5 * (la - lc) / den
            } else {
                0.0
            };
            raw.push(Peak {
                f: (i as f64 + d.clamp(-0.5, 0.5)) * df,
                snr: b / mean,
            });
        }
    }
    raw.sort_by(|a, b| b.snr.total_cmp(&a.snr));
    let mut kept: Vec<Peak> = Vec::new();
    for p in raw {
        if kept.len() >= MAX_PEAKS {
            break;
        }
        let skirt = kept
            .iter()
            .any(|k| (k.f - p.f).abs() < 4.0 * res && p.snr * 1e3 < k.snr);
        if !skirt {
            kept.push(p);
        }
    }
    kept.sort_by(|a, b| a.f.total_cmp(&b.f));
    (kept, mean)
}
