//! The simulator's mapping from physical to spectral parameters (Eq. 7): mesh-harmonic
//! amplitudes of the outlet pressure versus side clearance, the gain g_d = A_m(d)/A_m(d_ref),
//! and the least-squares κ of the project's form g_d(d) = 1 + κ((d/d_ref)³ − 1).

use rayon::prelude::*;

use super::sim::{simulate, SimOptions};
use super::spec::PumpSpec;
use super::spectral::tone_amplitude;
use super::PhysicsError;

/// One point of the clearance sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct GainPoint {
    pub d_gap: f64,
    pub mean_pressure: f64,
    pub leakage_mean: f64,
    /// Amplitudes of the mesh harmonics m f_z, m = 1..orders, Pa.
    pub harmonics: Vec<f64>,
    /// harmonics / harmonics at d_ref.
    pub gain: Vec<f64>,
}

/// Simulate the healthy pump (noise off) at each d in `d_values` (plus d_ref = the spec's
/// d_gap for the reference) and measure the first `orders` mesh harmonics over a whole
/// number of revolutions. `base` supplies fs, duration, substeps; its d_gap/noise are ignored.
pub fn clearance_gain_curve(
    spec: &PumpSpec,
    base: &SimOptions,
    d_values: &[f64],
    orders: usize,
) -> Result<Vec<GainPoint>, PhysicsError> {
    let d_ref = spec.clearance.d_gap;
    let mut all: Vec<f64> = vec![d_ref];
    all.extend_from_slice(d_values);
    let fr = spec.f_r();
    let revs = (base.duration * fr).floor().max(1.0);
    let opts_for = |d: f64| SimOptions {
        d_gap: Some(d),
        noise_pa: 0.0,
        quantization_pa: None,
        breakage: 0.0,
        duration: revs / fr,
        ..base.clone()
    };
    let runs: Vec<_> = all.par_iter().map(|&d| simulate(spec, &opts_for(d))).collect();
    let mut pts = Vec::new();
    for (d, r) in all.iter().zip(runs) {
        let r = r?;
        let n = ((revs / fr) * r.fs).floor() as usize;
        let x = &r.pressure_clean[..n.min(r.pressure_clean.len())];
        let harmonics: Vec<f64> = (1..=orders).map(|m| tone_amplitude(x, r.fs, m as f64 * r.f_z)).collect();
        pts.push(GainPoint {
            d_gap: *d,
            mean_pressure: r.mean_pressure,
            leakage_mean: r.leakage_mean,
            harmonics,
            gain: vec![],
        });
    }
    let href = pts[0].harmonics.clone();
    for p in pts.iter_mut() {
        p.gain = p.harmonics.iter().zip(&href).map(|(a, b)| a / b).collect();
    }
    Ok(pts.split_off(1))
}

/// Least-squares κ for order `m` (1-based) of g_d − 1 = κ((d/d_ref)³ − 1) through the origin.
pub fn fit_kappa(points: &[GainPoint], d_ref: f64, m: usize) -> f64 {
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for p in points {
        let x = (p.d_gap / d_ref).powi(3) - 1.0;
        let y = p.gain[m - 1] - 1.0;
        sxy += x * y;
        sxx += x * x;
    }
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}
