//! The decimated form of a record, on which the long LM windows of a fit run.
//!
//! Eq. 12's lines all lie below the model's band f_band (its highest line with the combs of
//! its pulses and the smear of a drift), often a tenth of Nyquist. Least squares against a
//! band-limited model only sees the record's content inside that band: the rest is noise
//! orthogonal to every column of the Jacobian. So the long windows fit the record low-passed
//! and sampled at f_s / D, with D the largest factor that keeps f_band below
//! [`PASS`] × the new Nyquist: the same estimate and the same information (the lines are
//! where they were; only noise outside the band is gone) at 1/D of the samples, for every
//! Jacobian, QR and batch screen on those windows.
//!
//! How: `y_d[j] = p_ref(t_j) + (h ∗ r)(j D)`, r = y − p_ref at the full rate, p_ref the model at
//! the best path's point as each decimated window starts (the driver decimates anew), h a
//! Kaiser-windowed sinc (120 dB: passband flat and stopband down to 1e-6), zero outside the
//! record. Low-passing the residual instead of y keeps the filter's passband ripple off the
//! lines themselves (it acts on p − p_ref only) and lets the decimated record start at t = 0
//! (the residual is near zero at the edges, where h runs off the record), so t_j = j D / f_s
//! and the model, the LM problem and the batch engine take (y_d, f_s / D) as any record;
//! the few samples where h runs off the record see that near-noise residual truncated.
//!
//! Units of the decimated fit: its J sums N/D samples of noise of variance σ²/D (the
//! band's share), J_d = J_band / D for the band's part of the full-rate J; J_d differences
//! and σ̂²_d = J_d / (N/D) shrink alike, so the race's σ̂² rules keep their meaning. What a
//! fit reports is full-rate: the driver computes J on the whole record at the end and the
//! covariance from the decimated R scaled by √D with σ̂² = J / (N − P) ([`full_rate`]).
//!
//! The band is measured, not declared: the model at the current point, evaluated over a
//! probe of the record and Hann-windowed, has all but [`BAND_EPS`] of its AC energy below
//! f_band. A fit checks the band again after each decimated window (a pulse that grew
//! narrower widens it) and goes back to the full rate when it left the passband.

use rayon::prelude::*;
use rustfft::{num_complex::Complex64, FftPlanner};

use super::lm::Linearization;
use crate::model::Model;

/// The model's band may fill this share of the decimated Nyquist f_s / (2D): the filter's
/// transition runs from there to the mirror image above Nyquist (which folds onto the
/// out-of-band part of the new band, never onto the lines).
pub const PASS: f64 = 0.7;
/// Share of the model's AC energy allowed above its band (the aliased remainder is then
/// 1e-12 of the signal's power: at a 1 % noise floor over 10⁶ samples its energy is 1e-4 σ²,
/// which moves no parameter by more than 0.01 of its standard error).
pub const BAND_EPS: f64 = 1e-12;
/// Stopband attenuation of the decimation filter, dB (passband ripple 1e-6).
const ATTEN_DB: f64 = 120.0;
/// Largest factor used (the filter grows with D).
const MAX_FACTOR: usize = 64;
/// Windows at least this long (s) run decimated: the first LM windows (0.1 s, 0.4 s: from
/// the spectrum's start and its pulse multi-start, whose band is not yet known) keep the
/// record as it is.
pub const MIN_WINDOW_S: f64 = 1.0;
/// Samples of the probe the band is measured on (at most; the window's length if shorter).
const PROBE: usize = 1 << 15;

/// Upper edge of the model's content at `x`, Hz: all but [`BAND_EPS`] of the AC energy of
/// the model over the first `n` samples (at most 2¹⁵) lies below it. f_s/2 when the
/// model reaches Nyquist (then no decimation is possible).
pub fn model_band(model: &Model, x: &[f64], fs: f64, n: usize) -> f64 {
    let n = n.min(PROBE);
    if n < 64 {
        return fs / 2.0;
    }
    let mut v = vec![0.0; n];
    model.eval_range(x, fs, 0, &mut v);
    let mean = v.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<Complex64> = v
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            let w = 0.5 - 0.5 * (std::f64::consts::TAU * k as f64 / n as f64).cos();
            Complex64::new((s - mean) * w, 0.0)
        })
        .collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    let half = n / 2;
    let power: Vec<f64> = buf[..=half].iter().map(|c| c.norm_sqr()).collect();
    let total: f64 = power.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return if total == 0.0 { 0.0 } else { fs / 2.0 };
    }
    let mut above = 0.0;
    let mut k_top = 0;
    for k in (0..=half).rev() {
        above += power[k];
        if above > BAND_EPS * total {
            k_top = k;
            break;
        }
    }
    // + the Hann main lobe's two bins
    ((k_top + 2) as f64 * fs / n as f64).min(fs / 2.0)
}

/// The decimation factor for a model band `f_band` at `fs`: the largest D with f_band ≤
/// PASS · f_s/(2D); 1 when none is (no decimation).
pub fn factor_for(f_band: f64, fs: f64) -> usize {
    if f_band.is_nan() || f_band <= 0.0 {
        return MAX_FACTOR;
    }
    ((PASS * fs / (2.0 * f_band)).floor() as usize).clamp(1, MAX_FACTOR)
}

/// Whether `f_band` still fits the passband of factor `d` at `fs`.
pub fn fits(f_band: f64, fs: f64, d: usize) -> bool {
    f_band <= PASS * fs / (2.0 * d as f64)
}

/// Low-pass taps for factor `d`: Kaiser-windowed sinc, cutoff at the new Nyquist f_s/(2d),
/// transition (1 − PASS)·f_s/d wide centred on it, 120 dB down, DC gain exactly 1.
/// Returns the taps h_{−H..=H} (odd length, symmetric).
pub fn taps(d: usize) -> Vec<f64> {
    let d = d.max(1);
    if d == 1 {
        return vec![1.0];
    }
    let width = 2.0 * std::f64::consts::PI * (1.0 - PASS) / d as f64; // rad/sample
    let order = ((ATTEN_DB - 8.0) / (2.285 * width)).ceil() as usize;
    let half = order.div_ceil(2);
    let beta = 0.1102 * (ATTEN_DB - 8.7);
    let i0b = bessel_i0(beta);
    let fc = 0.5 / d as f64; // cycles/sample
    let mut h: Vec<f64> = (0..=2 * half)
        .map(|i| {
            let k = i as f64 - half as f64;
            let sinc = if k == 0.0 {
                2.0 * fc
            } else {
                (2.0 * std::f64::consts::PI * fc * k).sin() / (std::f64::consts::PI * k)
            };
            let r = k / half as f64;
            sinc * bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / i0b
        })
        .collect();
    let s: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= s);
    h
}

/// I₀ by its power series (converges for every argument; β ≈ 12 needs ~40 terms).
fn bessel_i0(x: f64) -> f64 {
    let q = x * x / 4.0;
    let (mut term, mut sum) = (1.0, 1.0);
    for k in 1..200 {
        term *= q / (k * k) as f64;
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    sum
}

/// A record low-passed and sampled at f_s / D (module docs).
#[derive(Debug, Clone)]
pub struct Decimated {
    /// `y_d[j]` at t_j = j D / f_s.
    pub y: Vec<f64>,
    /// f_s / D.
    pub fs: f64,
    /// D.
    pub factor: usize,
}

impl Decimated {
    /// Decimate `y` (at `fs`) by `d` around the model at `x_ref`.
    pub fn new(model: &Model, x_ref: &[f64], y: &[f64], fs: f64, d: usize) -> Self {
        let n = y.len();
        let d = d.max(1);
        let fs_d = fs / d as f64;
        let n_d = n.div_ceil(d);
        // residual against the reference at the full rate (RecordProblem's is model − data)
        let r: Vec<f64> = super::problem::RecordProblem::new(model, y, fs)
            .residuals(x_ref)
            .into_iter()
            .map(|v| -v)
            .collect();
        let h = taps(d);
        let half = h.len() / 2;
        const CH: usize = 8192;
        let mut out = vec![0.0; n_d];
        out.par_chunks_mut(CH).enumerate().for_each(|(c, o)| {
            let j0 = c * CH;
            model.eval_range(x_ref, fs_d, j0, o);
            for (i, v) in o.iter_mut().enumerate() {
                let k = (j0 + i) * d;
                // taps h[l] at sample k + half − l, inside the record
                let lo = (k + half + 1).saturating_sub(n);
                let hi = (k + half).min(2 * half);
                let mut acc = 0.0;
                for l in lo..=hi {
                    acc += h[l] * r[k + half - l];
                }
                *v += acc;
            }
        });
        Decimated {
            y: out,
            fs: fs_d,
            factor: d,
        }
    }

    /// Samples of the decimated record inside the first `n` full-rate samples.
    pub fn len_of(&self, n: usize) -> usize {
        n.div_ceil(self.factor).min(self.y.len())
    }
}

/// A decimated fit's last linearization (factor `d`) in full-rate terms, for the
/// covariance: R and Qᵀr times √D (JᵀJ over all samples is D times the decimated sum for a
/// band-limited model: its products stay below the decimated rate), the full record's cost
/// `j_full` over its `n_full` samples (so σ̂² = J / (N − P)).
pub fn full_rate(lin: &Linearization, d: usize, j_full: f64, n_full: usize) -> Linearization {
    let s = (d as f64).sqrt();
    Linearization {
        r: &lin.r * s,
        qtr: &lin.qtr * s,
        cost: j_full,
        n_obs: n_full,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The taps pass the band flat and stop the image: |H(f)| − 1 within 2e-6 up to the
    /// passband edge, |H| below 2e-6 beyond the stopband edge.
    #[test]
    fn taps_pass_and_stop() {
        for d in [2usize, 3, 5, 8] {
            let h = taps(d);
            let half = (h.len() / 2) as f64;
            let gain = |f: f64| {
                // f in cycles/sample; h symmetric: real response
                h.iter()
                    .enumerate()
                    .map(|(i, v)| v * (std::f64::consts::TAU * f * (i as f64 - half)).cos())
                    .sum::<f64>()
            };
            let f_pass = PASS * 0.5 / d as f64;
            let f_stop = 1.0 / d as f64 - f_pass;
            for i in 0..=200 {
                let f = f_pass * i as f64 / 200.0;
                assert!((gain(f) - 1.0).abs() < 2e-6, "d {d} f {f}: {}", gain(f));
                let g = f_stop + (0.5 - f_stop) * i as f64 / 200.0;
                assert!(gain(g).abs() < 2e-6, "d {d} stop f {g}: {}", gain(g));
            }
        }
    }

    /// A noiseless breakage record decimated around a point off the truth (f_r 1e-4 and
    /// every amplitude 2 % off) is the truth sampled at f_s/D, edges included: the filter's
    /// error acts on the residual only.
    #[test]
    fn decimated_record_is_the_model_at_the_lower_rate() {
        use crate::model::ModelConfig;
        use crate::synth::{preset_model, Preset};
        let fs = 20480.0;
        let (model, x) = preset_model(Preset::Breakage, 17.5, ModelConfig::default()).unwrap();
        let n = 3 * 8192 + 5;
        let mut y = vec![0.0; n];
        model.eval_range(&x, fs, 0, &mut y);
        let band = model_band(&model, &x, fs, n);
        let d = factor_for(band, fs);
        assert!((3..=8).contains(&d), "band {band} Hz gives factor {d}");
        let mut x_ref = x.clone();
        for (i, s) in model.params.specs.iter().enumerate() {
            if s.name.starts_with("a_") || s.name.starts_with("k_km") {
                x_ref[i] *= 1.02;
            }
        }
        x_ref[model.i_fr] *= 1.0 + 1e-4;
        let dec = Decimated::new(&model, &x_ref, &y, fs, d);
        assert_eq!(dec.y.len(), n.div_ceil(d));
        let mut want = vec![0.0; dec.y.len()];
        model.eval_range(&x, dec.fs, 0, &mut want);
        let rms = (y.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let worst = dec
            .y
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // interior: the filter's 1e-6 on a residual of a few % of the signal; the first and
        // last samples see only part of the filter on that residual
        let interior = dec.y[40..dec.y.len() - 40]
            .iter()
            .zip(&want[40..])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            interior < 1e-6 * rms,
            "interior error {interior} against rms {rms}"
        );
        assert!(worst < 0.05 * rms, "edge error {worst} against rms {rms}");
    }

    /// The measured band widens as the breakage pulse narrows (its comb reaches further).
    #[test]
    fn band_follows_the_pulse_width() {
        use crate::model::ModelConfig;
        use crate::synth::{preset_model, Preset};
        let fs = 20480.0;
        let (model, mut x) = preset_model(Preset::Breakage, 17.5, ModelConfig::default()).unwrap();
        let ik = model.params.idx("kappa_b");
        x[ik] = 4.0;
        let b4 = model_band(&model, &x, fs, 1 << 15);
        x[ik] = 200.0;
        let b200 = model_band(&model, &x, fs, 1 << 15);
        // 6 f_z = 1260 Hz: the comb adds ~√κ_b f_r on each side
        assert!(
            b4 > 1260.0 && b4 < b200,
            "band {b4} Hz at κ_b 4, {b200} Hz at 200"
        );
        assert!(factor_for(b200, fs) < factor_for(b4, fs));
    }

    #[test]
    fn factor_keeps_the_band_inside_the_passband() {
        assert_eq!(factor_for(1000.0, 20480.0), 7);
        assert!(fits(1000.0, 20480.0, 7) && !fits(1000.0, 20480.0, 8));
        assert_eq!(factor_for(9000.0, 20480.0), 1);
    }
}
