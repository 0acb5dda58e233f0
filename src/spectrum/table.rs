//! Line tables of the Eq. 12 families (`line_table`: rotation n·f_r, mesh m·f_mesh, first
//! sidebands m·f_mesh ± f_r, fitted jointly) and the robust spectral noise floor (`noise_floor`).

use super::dtft::ls_fit;
use super::fft::window_sums;
use super::lines::coeffs_to_lines;
use super::{centred, LineRow, NoiseFloor, Spectrum};

/// Table of rotational harmonics n = 1..nl at n·f_r, mesh harmonics m = 1..mm at m·f_mesh and
/// first sidebands m·f_mesh ± f_r (k = ±1), all fitted jointly by least squares over the whole
/// record. Lines at or above Nyquist (or at ≤ 0 Hz) are left out; rows whose frequencies
/// coincide within 1/(4T) (healthy sidebands fall on rotational orders when z ≤ nl + 1) share
/// one fitted line. Row order: rotation, mesh, then sidebands by m with k = −1 before +1.
pub fn line_table(x: &[f64], fs: f64, f_r: f64, f_mesh: f64, nl: usize, mm: usize) -> Vec<LineRow> {
    let n = x.len();
    if n < 4 {
        return Vec::new();
    }
    let t = n as f64 / fs;
    let nyq = fs / 2.0;
    let mut rows: Vec<LineRow> = Vec::new();
    let mk = |kind: &str, nn: i32, m: i32, k: i32, f: f64| LineRow {
        kind: kind.into(),
        order_fr: if f_r > 0.0 { f / f_r } else { f64::NAN },
        order_fz: if f_mesh > 0.0 { f / f_mesh } else { f64::NAN },
        n: nn,
        m,
        k,
        freq: f,
        amplitude: 0.0,
        phase: 0.0,
    };
    for nn in 1..=nl {
        rows.push(mk("rotation", nn as i32, 0, 0, nn as f64 * f_r));
    }
    for m in 1..=mm {
        rows.push(mk("mesh", 0, m as i32, 0, m as f64 * f_mesh));
    }
    for m in 1..=mm {
        for k in [-1, 1] {
            rows.push(mk(
                "sideband",
                0,
                m as i32,
                k,
                m as f64 * f_mesh + k as f64 * f_r,
            ));
        }
    }
    rows.retain(|r| r.freq > 0.0 && r.freq < nyq && r.freq.is_finite());
    // unique frequencies
    let tol = 0.25 / t;
    let mut uniq: Vec<f64> = Vec::new();
    let mut which: Vec<usize> = Vec::with_capacity(rows.len());
    for r in &rows {
        match uniq.iter().position(|&u| (u - r.freq).abs() < tol) {
            Some(i) => which.push(i),
            None => {
                uniq.push(r.freq);
                which.push(uniq.len() - 1);
            }
        }
    }
    let xc = centred(x);
    let (th, _) = ls_fit(&xc, fs, &uniq, 0.0);
    let lines = coeffs_to_lines(&uniq, &th);
    for (r, &i) in rows.iter_mut().zip(&which) {
        r.amplitude = lines[i].amplitude;
        r.phase = lines[i].phase;
    }
    rows
}

/// Robust noise floor: median of the bin powers away from all lines (`exclude_freqs`
/// ± `exclude_half_width_hz`, plus DC and Nyquist by the same width), converted with the
/// χ²₂ median factor ln 2 and the window's noise bandwidth to a single-sided PSD and the
/// white-noise sample variance σ² = psd·fs/2.
pub fn noise_floor(
    spec: &Spectrum,
    exclude_freqs: &[f64],
    exclude_half_width_hz: f64,
) -> NoiseFloor {
    let nb = spec.amp.len();
    if nb == 0 || spec.n == 0 {
        return NoiseFloor {
            psd: f64::NAN,
            variance: f64::NAN,
        };
    }
    let mut keep = vec![true; nb];
    let w = (exclude_half_width_hz.abs() / spec.df).ceil() as i64;
    let mut excl = |f: f64, w: i64| {
        let c = (f / spec.df).round() as i64;
        for i in (c - w).max(0)..=(c + w).min(nb as i64 - 1) {
            keep[i as usize] = false;
        }
    };
    let edge = w.max(2);
    excl(0.0, edge);
    excl((nb - 1) as f64 * spec.df, edge);
    for &f in exclude_freqs {
        if f.is_finite() {
            excl(f, w);
        }
    }
    let mut p: Vec<f64> = spec
        .amp
        .iter()
        .zip(&keep)
        .filter(|(_, &k)| k)
        .map(|(a, _)| a * a)
        .collect();
    if p.is_empty() {
        return NoiseFloor {
            psd: f64::NAN,
            variance: f64::NAN,
        };
    }
    let mid = p.len() / 2;
    let (_, med, _) = p.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let med_amp2 = *med;
    // amp = 2|X|/S1 and E|X|² = σ² S2 for white noise; |X|² is σ² S2 · Exp(1), median ln 2.
    let (s1, s2) = window_sums(spec.window, spec.n);
    let mean_x2 = med_amp2 * s1 * s1 / 4.0 / std::f64::consts::LN_2;
    let variance = mean_x2 / s2;
    NoiseFloor {
        psd: 2.0 * variance / spec.fs,
        variance,
    }
}
