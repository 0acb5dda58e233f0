//! Once-per-turn modulation index of the input mesh: how strongly the high mesh harmonics
//! are modulated once per revolution of the shaft that carries the meshing gear (a chipped or
//! cracked tooth hits once per turn).
//!
//! The signal is band-passed to a band of high mesh harmonics (default 2–12 kHz, clamped to
//! Nyquist), its envelope is taken (magnitude of the analytic signal), and the envelope's
//! amplitude spectrum (Hann, mean removed) is read at 1·f_r: the index is that line's
//! height over the median of the envelope spectrum between 0.25·f_r and 20·f_r (the line's
//! own ±2 bins left out). It is computed on the record (the model's mesh sidebands, when
//! fitted, would otherwise take the modulation out of the residual) and, for comparison, on
//! the residual.

use serde::Serialize;

use crate::diagnose::angle;
use crate::spectrum::{amplitude_spectrum, Window};

/// Default band of the envelope, Hz.
pub const TURN_BAND_HZ: (f64, f64) = (2000.0, 12000.0);

/// The once-per-turn modulation index of one signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TurnIndex {
    /// Line of the envelope spectrum at 1·f_r, in the signal's unit.
    pub line: f64,
    /// Median floor of the envelope spectrum (0.25–20 f_r), in the signal's unit.
    pub floor: f64,
    /// line / floor.
    pub index: f64,
}

/// The index of the record and of the residual, with what it was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OncePerTurn {
    /// Shaft rate the line is read at, Hz (the fit's f_r).
    pub f_r: f64,
    /// Tooth count of the shaft's gear (the band holds mesh orders band/(z f_r)).
    pub teeth: u32,
    pub band_lo_hz: f64,
    pub band_hi_hz: f64,
    /// Lowest and highest mesh order (of z·f_r) inside the band.
    pub mesh_order_lo: f64,
    pub mesh_order_hi: f64,
    /// On the record: the index the report quotes.
    pub record: TurnIndex,
    /// On the residual (measured − model).
    pub residual: TurnIndex,
}

/// Envelope of the band [lo, hi] Hz of `y` (magnitude of the analytic band signal).
pub fn band_envelope(y: &[f64], fs: f64, lo: f64, hi: f64) -> Vec<f64> {
    let n = y.len();
    if n == 0 || hi <= lo {
        return vec![0.0; n];
    }
    let spec = angle::fft_real(y);
    let zero = vec![0.0; n];
    angle::demodulate(&spec, fs, 0.5 * (lo + hi), 0.5 * (hi - lo), &zero)
        .iter()
        .map(|c| c.norm())
        .collect()
}

/// Line at `f_r` of the envelope spectrum of `env` over its median floor.
pub fn envelope_line(env: &[f64], fs: f64, f_r: f64) -> TurnIndex {
    let s = amplitude_spectrum(env, fs, Window::Hann);
    let nan = TurnIndex {
        line: f64::NAN,
        floor: f64::NAN,
        index: f64::NAN,
    };
    if s.amp.len() < 8 || !(f_r > 0.0) || s.df <= 0.0 {
        return nan;
    }
    let c = (f_r / s.df).round() as i64;
    let line = (c - 2..=c + 2)
        .filter(|&i| i >= 1 && (i as usize) < s.amp.len())
        .map(|i| s.amp[i as usize])
        .fold(0.0, f64::max);
    let lo = ((0.25 * f_r / s.df).ceil() as usize).max(1);
    let hi = ((20.0 * f_r / s.df).floor() as usize).min(s.amp.len() - 1);
    let mut v: Vec<f64> = (lo..=hi)
        .filter(|&i| (i as i64 - c).abs() > 2)
        .map(|i| s.amp[i])
        .collect();
    if v.is_empty() {
        return nan;
    }
    v.sort_by(f64::total_cmp);
    let floor = v[v.len() / 2];
    TurnIndex {
        line,
        floor,
        index: if floor > 0.0 { line / floor } else { f64::NAN },
    }
}

/// The once-per-turn modulation index of the record `y` and of the residual `res` at shaft
/// rate `f_r` (tooth count `teeth`), envelope band `band` Hz (clamped below Nyquist).
pub fn once_per_turn(
    y: &[f64],
    res: &[f64],
    fs: f64,
    f_r: f64,
    teeth: u32,
    band: (f64, f64),
) -> OncePerTurn {
    let lo = band.0.max(0.0);
    let hi = band.1.min(0.49 * fs);
    let fz = teeth as f64 * f_r;
    let on = |v: &[f64]| envelope_line(&band_envelope(v, fs, lo, hi), fs, f_r);
    OncePerTurn {
        f_r,
        teeth,
        band_lo_hz: lo,
        band_hi_hz: hi,
        mesh_order_lo: if fz > 0.0 { lo / fz } else { f64::NAN },
        mesh_order_hi: if fz > 0.0 { hi / fz } else { f64::NAN },
        record: on(y),
        residual: on(res),
    }
}

/// Each shaft's once-per-turn index of the record `y` in a gear train: the envelopes of the
/// harmonics of every mesh the shaft carries a gear in (each band ±0.45 of that mesh's
/// frequency around its harmonic; a harmonic that is another mesh's lower harmonic left out,
/// and those above 0.45 f_s), summed, read at the shaft's speed ratio × `f_r` over the median floor as in
/// [`envelope_line`]. A damaged tooth modulates its own mesh once per turn of its shaft; the
/// other mesh's lines would hide it in a common band. With them, each gear's indicator of
/// the shaft's synchronous average ([`super::tsa::gear_indicators`]) on the reference
/// shaft's revolutions `rev` at the samples (the tachometer's or the fit's angle).
pub fn shaft_indices(
    y: &[f64],
    fs: f64,
    f_r: f64,
    rev: &[f64],
    train: &crate::model::train::Train,
) -> Vec<crate::fit::result::ShaftFit> {
    let mut tsa = super::tsa::gear_indicators(y, fs, rev, train).into_iter();
    let spec = angle::fft_real(y);
    let n = y.len();
    let zero = vec![0.0; n];
    let q: Vec<f64> = (0..train.meshes.len())
        .map(|j| {
            let (a, b) = train.mesh_order(j);
            a as f64 / b as f64
        })
        .collect();
    // harmonic k of mesh j is another mesh's lower (stronger) harmonic k' < k
    let on_other = |j: usize, k: f64| {
        (0..q.len()).any(|i| {
            let r = k * q[j] / q[i];
            i != j && (r - r.round()).abs() < 1e-9 && r.round() < k
        })
    };
    // each mesh's summed harmonic envelope once: a shaft on two meshes reads both
    let mesh_env: Vec<Vec<f64>> = (0..train.meshes.len())
        .map(|j| {
            let fm = q[j] * f_r;
            let half = 0.45 * fm;
            let mut env = vec![0.0; n];
            let mut k = 1.0;
            while k * fm + half < 0.45 * fs {
                if !on_other(j, k) {
                    let d = angle::demodulate(&spec, fs, k * fm, half, &zero);
                    for (e, c) in env.iter_mut().zip(&d) {
                        *e += c.norm();
                    }
                }
                k += 1.0;
            }
            env
        })
        .collect();
    train
        .shafts
        .iter()
        .enumerate()
        .map(|(si, s)| {
            let (gears, revolutions_averaged) = tsa.next().unwrap_or_default();
            let f = s.ratio() * f_r;
            let mut env = vec![0.0; n];
            for (m, me) in train.meshes.iter().zip(&mesh_env) {
                if m.gears.iter().any(|g| g.0 == si) {
                    for (e, v) in env.iter_mut().zip(me) {
                        *e += v;
                    }
                }
            }
            crate::fit::result::ShaftFit {
                name: s.name.clone(),
                ratio: s.ratio(),
                f_hz: f,
                once_per_turn_index: envelope_line(&env, fs, f).index,
                gears,
                revolutions_averaged,
            }
        })
        .collect()
}
