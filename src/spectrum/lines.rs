//! Least-squares lines at given frequencies (`line_at`, `lines_at`) and sub-bin frequency
//! refinement (`refine_line`), all on the exact DTFT with closed-form normal equations.

use super::brent::brent_max;
use super::dtft::{dtft_many, ls_fit};
use super::fft::{padded_power, peak_bin};
use super::{centred, wrap_pi, Line};

/// Turn LS coefficients (a cos + b sin) into lines A cos(2π f t + φ).
pub(crate) fn coeffs_to_lines(freqs: &[f64], th: &[f64]) -> Vec<Line> {
    freqs
        .iter()
        .enumerate()
        .map(|(q, &f)| {
            let a = th[1 + 2 * q];
            let b = th[2 + 2 * q];
            Line {
                freq: f,
                amplitude: a.hypot(b),
                phase: wrap_pi((-b).atan2(a)),
            }
        })
        .collect()
}

/// Exact least-squares line at frequency f over the whole record: x ≈ c + A cos(2π f t + phase),
/// t_k = k/fs, with the constant fitted jointly (mean removed exactly); phase in (−π, π].
pub fn line_at(x: &[f64], fs: f64, f: f64) -> Line {
    lines_at(x, fs, &[f])[0]
}

/// Several lines jointly: least squares over a constant and one cos/sin column pair per
/// frequency (closed-form Gram matrix), so close lines don't leak into each other.
/// Frequencies closer than the record resolution make the problem ill-conditioned; exactly
/// coincident ones fall back to a minimum-norm split.
pub fn lines_at(x: &[f64], fs: f64, freqs: &[f64]) -> Vec<Line> {
    if freqs.is_empty() {
        return Vec::new();
    }
    if x.is_empty() {
        return freqs
            .iter()
            .map(|&f| Line {
                freq: f,
                amplitude: 0.0,
                phase: 0.0,
            })
            .collect();
    }
    // The constant column removes the mean exactly; no centred copy is needed.
    let sum_x: f64 = x.iter().sum();
    let (th, _) = ls_fit(x, fs, freqs, sum_x);
    coeffs_to_lines(freqs, &th)
}

/// Energy explained by one line at f (jointly with a constant): the exact generalized
/// periodogram, maximised by `refine_line`.
pub(crate) fn line_energy(xc: &[f64], fs: f64, f: f64) -> f64 {
    ls_fit(xc, fs, &[f], 0.0).1
}

/// Refine a line near `f0` within ±`half_width` Hz to sub-bin accuracy: coarse location
/// (exact DTFT grid at 1/(4T) steps for narrow searches, else a 2×-padded Hann FFT), then
/// Brent maximisation of the exact single-line least-squares energy (≈ |DTFT|² with the mean
/// and the negative-frequency image accounted for). Returns the line at the refined frequency.
pub fn refine_line(x: &[f64], fs: f64, f0: f64, half_width: f64) -> Line {
    let n = x.len();
    if n < 4 {
        return Line {
            freq: f0,
            amplitude: 0.0,
            phase: 0.0,
        };
    }
    let xc = centred(x);
    let t = n as f64 / fs;
    let hw = half_width.abs();
    let lo = (f0 - hw).max(0.0);
    let hi = (f0 + hw).min(fs / 2.0);
    let f = refine_centred(&xc, fs, lo, hi, None, t);
    let (th, _) = ls_fit(&xc, fs, &[f], 0.0);
    coeffs_to_lines(&[f], &th)[0]
}

/// Core of `refine_line` on a centred record; `power` optionally supplies a padded Hann
/// power spectrum (power, df) for the coarse step.
pub(crate) fn refine_centred(
    xc: &[f64],
    fs: f64,
    lo: f64,
    hi: f64,
    power: Option<(&[f64], f64)>,
    t: f64,
) -> f64 {
    if hi <= lo {
        return 0.5 * (lo + hi);
    }
    let step_exact = 0.25 / t;
    let n_grid = ((hi - lo) / step_exact).ceil() as usize + 1;
    let (coarse, step) = if power.is_none() && n_grid <= 64 {
        let grid: Vec<f64> = (0..n_grid)
            .map(|i| (lo + i as f64 * step_exact).min(hi))
            .collect();
        let xf = dtft_many(xc, fs, &grid);
        let best = (0..n_grid)
            .max_by(|&a, &b| xf[a].norm_sqr().total_cmp(&xf[b].norm_sqr()))
            .unwrap();
        (grid[best], step_exact)
    } else {
        let owned;
        let (pw, df) = match power {
            Some(p) => p,
            None => {
                owned = padded_power(xc, fs, 2);
                (&owned.0[..], owned.1)
            }
        };
        match peak_bin(pw, df, lo, hi) {
            Some(i) => (i as f64 * df, df),
            None => (0.5 * (lo + hi), hi - lo),
        }
    };
    let a = (coarse - 1.5 * step).max(lo);
    let b = (coarse + 1.5 * step).min(hi);
    let tol = 1e-6 / t; // 1e-6 bin
    brent_max(|f| line_energy(xc, fs, f), a, b, tol).0
}
