//! Residual lines: local peaks of the residual's Hann spectrum significantly above its
//! robust noise floor, located to sub-bin accuracy, and named by their orders of f_r and f_z.

use crate::spectrum::{noise_floor, NoiseFloor, Spectrum};

/// A significant peak of a residual spectrum.
#[derive(Debug, Clone, Copy)]
pub struct Peak {
    pub freq: f64,
    /// Amplitude of the line (Hann scalloping corrected), signal unit.
    pub amplitude: f64,
    /// Peak bin power over the mean noise bin power.
    pub power_ratio: f64,
}

/// Mean amplitude² of white noise of variance σ² in a Hann amplitude spectrum of n samples:
/// amp = 2|X|/S1, E|X|² = σ² S2, S1 = n/2, S2 = 3n/8 → 6σ²/n.
pub fn hann_noise_amp2(variance: f64, n: usize) -> f64 {
    6.0 * variance / n.max(1) as f64
}

/// The significance factor actually used: at least `threshold`, and high enough that
/// noise alone gives ~0.1 false peak over `n_bins` bins (exponential bin powers).
pub fn effective_threshold(threshold: f64, n_bins: usize) -> f64 {
    threshold.max((n_bins.max(2) as f64 / 0.1).ln())
}

/// The noise floor of the Hann spectrum `spec` (excluding `exclude` ± `excl_hw` Hz) and its
/// significant local peaks up to `fmax` (at most `max_lines`, strongest first); `spec` is
/// the record's, or a resampled record's flattened by its resampler's response.
pub fn find_peaks(
    spec: Spectrum,
    threshold: f64,
    exclude: &[f64],
    excl_hw: f64,
    fmax: f64,
    max_lines: usize,
) -> (Spectrum, NoiseFloor, f64, Vec<Peak>) {
    let floor = noise_floor(&spec, exclude, excl_hw);
    let nb = spec.amp.len();
    let imax = ((fmax / spec.df) as usize).min(nb.saturating_sub(2));
    let noise = hann_noise_amp2(floor.variance, spec.n).max(1e-300);
    let factor = effective_threshold(threshold, imax.max(2));
    let thr = factor * noise;
    let p: Vec<f64> = spec.amp.iter().map(|a| a * a).collect();
    const L: usize = 3;
    // bins over which a peak must dominate its sidelobes (−40 dB beyond ±3 bins)
    let side = 40usize;
    let mut peaks = Vec::new();
    for i in (L + 1)..imax.saturating_sub(L) {
        let v = p[i];
        if v <= thr {
            continue;
        }
        if (i - L..=i + L).any(|j| j != i && (p[j] > v || (p[j] == v && j < i))) {
            continue;
        }
        let lo = i.saturating_sub(side);
        let hi = (i + side).min(nb - 1);
        let local_max = p[lo..=hi].iter().copied().fold(0.0, f64::max);
        if v < 1e-4 * local_max {
            continue;
        }
        // log-parabolic interpolation of the Hann peak
        let (a, b, c) = (p[i - 1].max(1e-300).ln(), v.ln(), p[i + 1].max(1e-300).ln());
        let den = a - 2.0 * b + c;
        let d = if den.abs() > 0.0 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let amp = spec.amp[i] / hann_response(d);
        peaks.push(Peak {
            freq: (i as f64 + d) * spec.df,
            amplitude: amp,
            power_ratio: v / noise,
        });
    }
    peaks.sort_by(|a, b| b.power_ratio.total_cmp(&a.power_ratio));
    peaks.truncate(max_lines);
    (spec, floor, thr, peaks)
}

/// Hann amplitude response at an offset of d bins from a line (1 at d = 0).
fn hann_response(d: f64) -> f64 {
    if d.abs() < 1e-9 {
        return 1.0;
    }
    let x = std::f64::consts::PI * d;
    (x.sin() / x) / (1.0 - d * d)
}

/// How a line's frequency reads in orders of the shaft.
#[derive(Debug, Clone, PartialEq)]
pub struct LineName {
    /// e.g. "37 f_r", "3 f_z - 2 f_r", "2 f_z + 0.31 Hz", "7.5 f_r".
    pub name: String,
    /// "rotational" (n f_r, below f_z/2), "mesh" (m f_z ± k f_r), "shifted_mesh" (near m f_z,
    /// not at a rotational order), "fractional" (non-integer order of f_r).
    pub kind: String,
    pub n: Option<i64>,
    pub m: Option<i64>,
    pub k: Option<i64>,
}

/// Name a frequency by its orders: f_r shaft speed, f_mesh the mesh-line frequency
/// (z f_r, or z f_r + √K_m under breakage), z teeth, tol the frequency tolerance (Hz).
pub fn name_line(f: f64, f_r: f64, f_mesh: f64, z: u32, tol: f64) -> LineName {
    let half = (z as f64 / 2.0).floor() as i64;
    let m = (f / f_mesh).round() as i64;
    if m >= 1 {
        let k = ((f - m as f64 * f_mesh) / f_r).round() as i64;
        if k.abs() <= half.max(1) && (f - m as f64 * f_mesh - k as f64 * f_r).abs() <= tol {
            let name = match k {
                0 => format!("{m} f_z"),
                k if k > 0 => format!("{m} f_z + {k} f_r"),
                k => format!("{m} f_z - {} f_r", -k),
            };
            return LineName {
                name,
                kind: "mesh".into(),
                n: None,
                m: Some(m),
                k: Some(k),
            };
        }
    }
    let n = (f / f_r).round() as i64;
    if n >= 1 && (f - n as f64 * f_r).abs() <= tol {
        return LineName {
            name: format!("{n} f_r"),
            kind: "rotational".into(),
            n: Some(n),
            m: None,
            k: None,
        };
    }
    if m >= 1 && (f - m as f64 * f_mesh).abs() < 0.5 * f_r {
        let d = f - m as f64 * f_mesh;
        let name = if d >= 0.0 {
            format!("{m} f_z + {d:.3} Hz")
        } else {
            format!("{m} f_z - {:.3} Hz", -d)
        };
        return LineName {
            name,
            kind: "shifted_mesh".into(),
            n: None,
            m: Some(m),
            k: None,
        };
    }
    LineName {
        name: format!("{} f_r", fmt_order(f / f_r, tol / f_r)),
        kind: "fractional".into(),
        n: None,
        m: None,
        k: None,
    }
}

/// An order of f_r as a short decimal: simple fractions p/q (q ≤ 6) within `tol` exactly.
pub fn fmt_order(o: f64, tol: f64) -> String {
    for q in 1..=6 {
        let p = (o * q as f64).round();
        if (o - p / q as f64).abs() <= tol.max(1e-9) {
            let v = p / q as f64;
            // shortest decimal that reads back within 1e-9 of p/q (or 4 decimals)
            for d in 0..=4 {
                let s = format!("{v:.d$}");
                if (s.parse::<f64>().unwrap_or(f64::NAN) - v).abs() < 1e-9 {
                    return s;
                }
            }
            return format!("{v:.4}");
        }
    }
    format!("{o:.4}")
}
