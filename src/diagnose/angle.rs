//! Shaft-angle tools shared by the diagnosis and the report: the model's shaft angle of
//! every sample, folding a signal on that angle, and the complex envelopes of the residual
//! around each mesh order (demodulated against the model's own carrier phase).

use rustfft::{num_complex::Complex64, FftPlanner};

use crate::model::{Block, BlockState, Model};

/// Shaft revolutions of each sample reduced to [0, 1) (with any speed drift), and the
/// carrier phase Φ_m (rad) of each mesh order the model carries (empty for absent orders).
pub struct ShaftAngle {
    pub rot_cyc: Vec<f64>,
    /// θ(t) = 2π rot_cyc + φ, rad (the angle of Eq. 12 and of θ_b).
    pub theta: Vec<f64>,
    pub carrier_phase: Vec<Vec<f64>>,
}

/// The model's shaft angle and carrier phases over samples 0..n.
pub fn shaft_angle(model: &Model, x: &[f64], fs: f64, n: usize) -> ShaftAngle {
    let mt = model.config.m_total();
    let mut rot_cyc = Vec::with_capacity(n);
    let mut theta = Vec::with_capacity(n);
    let mut carrier_phase: Vec<Vec<f64>> = vec![Vec::new(); mt];
    let mut st = BlockState::new(mt, crate::model::block::BLOCK);
    let mut k = 0;
    while k < n {
        let len = (n - k).min(crate::model::block::BLOCK);
        let b = Block::new(model, x, fs, k, len);
        model.eval_block(x, &b, &mut st);
        rot_cyc.extend_from_slice(&b.rot_cyc);
        theta.extend_from_slice(&b.theta);
        for o in 0..mt {
            if st.active[o] {
                if carrier_phase[o].is_empty() {
                    carrier_phase[o].reserve(n);
                }
                carrier_phase[o].extend_from_slice(&st.phase[o][..len]);
            }
        }
        k += len;
    }
    ShaftAngle {
        rot_cyc,
        theta,
        carrier_phase,
    }
}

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
