//! Spectrum module: amplitude spectra, exact least-squares lines at arbitrary frequencies,
//! sub-bin frequency refinement, shaft-speed / mesh-line estimation, line tables for the
//! Eq. 12 line families (n·f_r, m·f_mesh, m·f_mesh ± f_r), noise floors and spectrum plots.
//!
//! This file owns the public types and re-exports; the algorithms live in the submodules:
//! `dtft` (exact DTFT kernel and closed-form Gram sums), `fft` (windows, FFT spectra),
//! `lines` (line_at / lines_at / refine_line), `speed` (estimate_speed), `nameplate`
//! (detect_nameplate: f_r and z from the record alone), `table`
//! (line_table, noise_floor), `plot` (plot_spectrum), `signal` (fold, fft_real,
//! demodulate), `brent` (1-D maximiser), `ridge` (a strong order's ridge in a short-time
//! spectrum: the speed of a record whose speed varies).
//!
//! Conventions: signals are `&[f64]` sampled at `fs` Hz, sample times t_k = k / fs, lines are
//! x ≈ A cos(2π f t + phase) with A ≥ 0 and phase in (−π, π]. Phases are carried as cycles
//! in f64 (`frac(f·k/fs)`) and turned into radians at the last step.

mod brent;
mod dtft;
mod fft;
mod lines;
pub mod nameplate;
mod plot;
pub mod ridge;
pub mod signal;
mod speed;
mod table;

use serde::{Deserialize, Serialize};

pub(crate) use dtft::{hann_amplitudes, hann_weighted};
pub use fft::amplitude_spectrum;
pub use lines::{line_at, lines_at, refine_line};
pub use nameplate::{
    detect_nameplate, Nameplate, NameplateCandidate, NameplateReport, NameplateSearch,
};
pub use plot::plot_spectrum;
pub use signal::{demodulate, fft_real, fold};
pub use speed::estimate_speed;
pub use table::{line_table, noise_floor};

/// Analysis window of [`amplitude_spectrum`]. Periodic (DFT-even) windows over the record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Window {
    /// Hann: good leakage, up to −1.42 dB scalloping between bins.
    Hann,
    /// 5-term flat top (Matlab `flattopwin` coefficients): < 0.02 % scalloping, wide lobe.
    FlatTop,
    /// Rectangular (no window).
    Rect,
}

/// Single-sided, amplitude-corrected spectrum: a pure cosine of amplitude A at a bin
/// frequency shows A at that bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    /// Bin spacing, Hz (fs / FFT length; the FFT length may exceed `n` by zero padding).
    pub df: f64,
    /// Amplitudes of bins 0..=nfft/2, in the record's unit.
    pub amp: Vec<f64>,
    /// Sampling rate, Hz.
    pub fs: f64,
    /// Number of record samples that went into the spectrum (before zero padding).
    pub n: usize,
    /// Window the spectrum was computed with (needed for the noise bandwidth).
    pub window: Window,
}

impl Spectrum {
    /// Frequency of bin `i`, Hz.
    pub fn freq(&self, i: usize) -> f64 {
        i as f64 * self.df
    }

    /// Amplitude at frequency `f`: the maximum over the nearest bin ± 1 bin (0 outside).
    pub fn amp_at(&self, f: f64) -> f64 {
        if !f.is_finite() || self.amp.is_empty() || self.df <= 0.0 {
            return 0.0;
        }
        let c = (f / self.df).round();
        if c < -1.0 || c > self.amp.len() as f64 {
            return 0.0;
        }
        let c = c as i64;
        (c - 1..=c + 1)
            .filter(|&i| i >= 0 && (i as usize) < self.amp.len())
            .map(|i| self.amp[i as usize])
            .fold(0.0, f64::max)
    }

    /// FFT length the spectrum was computed with.
    pub fn nfft(&self) -> usize {
        (self.fs / self.df).round() as usize
    }
}

/// One sinusoidal line x ≈ amplitude · cos(2π freq t + phase).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Line {
    pub freq: f64,
    pub amplitude: f64,
    /// rad, in (−π, π].
    pub phase: f64,
}

/// Shaft-speed estimate of [`estimate_speed`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedEstimate {
    /// Shaft rotation frequency, Hz.
    pub f_r: f64,
    /// Standard error of `f_r` from the curvature of the joint least-squares objective, Hz.
    pub f_r_stderr: f64,
    /// Refined first mesh-line frequency (= f_z + √K_m under breakage), when teeth are given.
    pub f_mesh: Option<f64>,
    /// How the estimate was made (human readable).
    pub method: String,
}

/// One row of a line table ([`line_table`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineRow {
    /// "rotation" | "mesh" | "sideband".
    pub kind: String,
    /// freq / f_r.
    pub order_fr: f64,
    /// freq / f_mesh.
    pub order_fz: f64,
    /// Rotational order (rotation rows), else 0.
    pub n: i32,
    /// Mesh order (mesh and sideband rows), else 0.
    pub m: i32,
    /// Sideband index (±1 for sideband rows), else 0.
    pub k: i32,
    pub freq: f64,
    pub amplitude: f64,
    pub phase: f64,
}

/// Robust noise floor of a spectrum ([`noise_floor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseFloor {
    /// Single-sided power spectral density, unit²/Hz.
    pub psd: f64,
    /// White-noise sample variance ≈ psd · fs / 2, unit².
    pub variance: f64,
}

impl NoiseFloor {
    /// Noise variance relative to a signal variance (e.g. the record's variance about its mean).
    pub fn relative_variance(&self, signal_variance: f64) -> f64 {
        self.variance / signal_variance
    }
}

/// Errors of this module (only plotting can fail).
#[derive(Debug, thiserror::Error)]
pub enum SpectrumError {
    #[error("plot: {0}")]
    Plot(String),
    #[error("unsupported plot extension {0:?} (use .svg or .png)")]
    Extension(String),
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}

/// Record with its mean removed (the spectral functions work on the fluctuation).
pub(crate) fn centred(x: &[f64]) -> Vec<f64> {
    if x.is_empty() {
        return Vec::new();
    }
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    x.iter().map(|v| v - mean).collect()
}

/// Fractional part in [0, 1).
#[inline]
pub(crate) fn frac(v: f64) -> f64 {
    v - v.floor()
}

/// Wrap an angle to (−π, π].
pub(crate) fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut r = a - tau * (a / tau).round();
    if r <= -std::f64::consts::PI {
        r += tau;
    }
    if r > std::f64::consts::PI {
        r -= tau;
    }
    r
}
