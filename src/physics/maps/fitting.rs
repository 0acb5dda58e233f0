//! How the maps simulate and fit each point: the options, the Eq. 12 fit of a simulated
//! record, and its exact start from the simulator's truth.

use std::collections::BTreeMap;

use crate::error::Result;
use crate::fail;
use serde::{Deserialize, Serialize};

use super::super::sim::SimOptions;
use super::super::spec::PumpSpec;
use crate::fit::driver::{fit_samples, FitOptions, FitResult};
use crate::model::{Model, ModelConfig};

/// How the maps simulate and fit each point.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MapOptions {
    /// Record length of each simulated point, s.
    pub duration: f64,
    pub fs: f64,
    /// Sensor noise of the simulated records, Pa (std).
    pub noise_pa: f64,
    pub seed: u64,
    /// Rotational and mesh orders of the fitted model.
    pub nl: usize,
    pub m: usize,
    /// Effects of the nominal part of the model (the clearance map adds `clearance_gain`;
    /// the breakage map uses its own list).
    pub nominal: Vec<String>,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            duration: 2.0,
            fs: 20480.0,
            noise_pa: 0.0,
            seed: 1,
            nl: 6,
            m: 6,
            nominal: vec!["rotation".into(), "mesh".into()],
        }
    }
}

impl MapOptions {
    pub(super) fn sim(&self, d_gap: Option<f64>, breakage: f64, seed: u64) -> SimOptions {
        SimOptions {
            fs: self.fs,
            duration: self.duration,
            d_gap,
            breakage,
            noise_pa: self.noise_pa,
            seed,
            ..SimOptions::default()
        }
    }
}

/// Fit the effects `names` to samples `y` of `spec`'s pump (speed hint from the spec),
/// starting from `from` (public values; the spectrum for the rest) when given.
#[allow(clippy::too_many_arguments)]
pub fn fit_effects(
    spec: &PumpSpec,
    names: &[&str],
    nl: usize,
    m: usize,
    y: &[f64],
    fs: f64,
    reference: Option<&FitResult>,
    from: Option<BTreeMap<String, f64>>,
) -> Result<FitResult> {
    let cfg = ModelConfig {
        nl,
        m,
        teeth: spec.gear.teeth as u32,
        m_high: m.max(10),
    };
    let mut model = Model::new(names, cfg).map_err(|e| fail!("model {names:?}: {e}"))?;
    let opts = FitOptions {
        f_r_hint: spec.f_r(),
        reference: reference.map(|r| r.params.clone()),
        from,
        ..FitOptions::default()
    };
    Ok(fit_samples(&mut model, y, fs, &opts).result)
}

/// Start values at the simulator's exact speed (the simulated shaft speed is constant and
/// known): c0, and every rotational and mesh line by the exact single-line DFT over whole
/// revolutions. Used where the spectrum's speed estimate fails on records without
/// rotational lines (healthy and worn simulated pumps: see the report of issue 5).
pub fn exact_start(
    spec: &PumpSpec,
    nl: usize,
    m: usize,
    y: &[f64],
    fs: f64,
) -> BTreeMap<String, f64> {
    let f_r = spec.f_r();
    let f_z = spec.f_z();
    let n = (((y.len() as f64 / fs) * f_r).floor() / f_r * fs).round() as usize;
    let x = &y[..n.clamp(1, y.len())];
    let mut p = BTreeMap::new();
    p.insert("f_r".to_string(), f_r);
    p.insert("c0".to_string(), x.iter().sum::<f64>() / x.len() as f64);
    for k in 1..=nl {
        let (a, ph) = crate::physics::spectral::tone(x, fs, k as f64 * f_r);
        p.insert(format!("a_l{k}"), a);
        p.insert(format!("psi{k}"), ph);
    }
    for k in 1..=m {
        let (a, ph) = crate::physics::spectral::tone(x, fs, k as f64 * f_z);
        p.insert(format!("a_h{k}"), a);
        p.insert(format!("zeta{k}"), ph);
    }
    p
}

/// The speed of a fit of a simulated record is right to 1e-4 Hz (else the fit failed).
pub(super) fn speed_ok(spec: &PumpSpec, f: &FitResult) -> bool {
    (f.params["f_r"] - spec.f_r()).abs() < 1e-4
}
