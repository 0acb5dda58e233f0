//! synth: records drawn from Eq. 12 with Gaussian noise at the paper's rig settings
//! (MODEL.md §4), with presets for the healthy, worn and broken-tooth pump.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use crate::model::{Model, ModelConfig, ModelError};

/// Rig settings of the paper (MODEL.md §4) and this project's plausible levels.
pub const RIG_FS: f64 = 20480.0;
pub const RIG_RPM: f64 = 1050.0;
pub const RIG_DURATION: f64 = 30.0;
/// Tooth count used by the presets (the paper does not state z; records carry it).
pub const RIG_TEETH: u32 = 12;
/// Sensor noise, Pa (1 kPa std: well inside the 0–1.6 MPa sensor's ±8 kPa accuracy band,
/// which is a bias limit, not a white-noise level).
pub const RIG_NOISE_PA: f64 = 1000.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    Healthy,
    Wear,
    Breakage,
}

impl Preset {
    pub fn parse(s: &str) -> Option<Preset> {
        match s {
            "healthy" => Some(Preset::Healthy),
            "wear" => Some(Preset::Wear),
            "breakage" => Some(Preset::Breakage),
            _ => None,
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Preset::Healthy => "healthy",
            Preset::Wear => "wear",
            Preset::Breakage => "breakage",
        }
    }
    /// Effects of the generating model.
    pub fn effects(&self) -> Vec<&'static str> {
        let mut v = crate::model::nominal_effects();
        match self {
            Preset::Healthy => {}
            Preset::Wear => v.push("clearance_gain"),
            Preset::Breakage => v.extend(["breakage_shift", "breakage_pulse"]),
        }
        v
    }
}

/// The presets' parameter values (public units). Healthy and worn share the pump's
/// A_mH, so a wear record fitted against the healthy reference identifies g_d.
pub fn preset_params(p: Preset, f_r: f64, nl: usize, m: usize) -> BTreeMap<String, f64> {
    let mut v = BTreeMap::new();
    v.insert("c0".into(), 5.0e5);
    v.insert("f_r".into(), f_r);
    v.insert("phi".into(), 0.7);
    for n in 1..=nl {
        let nf = n as f64;
        v.insert(format!("a_l{n}"), 3000.0 / nf.powf(0.8));
        v.insert(format!("psi{n}"), (1.3 * nf + 0.4).sin() * 2.5);
    }
    for k in 1..=m {
        let mf = k as f64;
        let a = 20000.0 / mf.powf(1.3);
        v.insert(format!("a_h{k}"), a);
        v.insert(format!("zeta{k}"), (0.9 * mf - 0.3).cos() * 2.8);
        v.insert(format!("am{k}"), 0.08 * a);
        v.insert(format!("beta{k}"), 0.03 * mf);
    }
    match p {
        Preset::Healthy => {}
        Preset::Wear => {
            v.insert("g_d".into(), 1.35);
        }
        Preset::Breakage => {
            v.insert("k_m".into(), 0.04);
            v.insert("theta_b".into(), 1.1);
            v.insert("kappa_b".into(), 8.0);
            for k in 1..=m {
                // pulse of ~10 % of A_mH on the envelope: k_km,m K_m ≈ 0.1 A_mH
                v.insert(
                    format!("k_km{k}"),
                    0.1 * 20000.0 / (k as f64).powf(1.3) / 0.04,
                );
            }
        }
    }
    v
}

/// Evaluate the model over n samples in parallel (f64 reference) and add white noise.
pub fn synthesize(model: &Model, x: &[f64], fs: f64, n: usize, noise: f64, seed: u64) -> Vec<f64> {
    let mut y = vec![0.0; n];
    const CH: usize = 16384;
    y.par_chunks_mut(CH).enumerate().for_each(|(c, out)| {
        model.eval_range(x, fs, c * CH, out);
        if noise > 0.0 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(
                seed ^ (c as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let nd = Normal::new(0.0, noise).unwrap();
            out.iter_mut().for_each(|v| *v += nd.sample(&mut rng));
        }
    });
    y
}

/// Build the preset's model and internal parameter vector.
pub fn preset_model(
    p: Preset,
    f_r: f64,
    cfg: ModelConfig,
) -> Result<(Model, Vec<f64>), ModelError> {
    let model = Model::new(&p.effects(), cfg.clone())?;
    let mut x = model.defaults();
    let unknown = model
        .params
        .set_from_public(&mut x, &preset_params(p, f_r, cfg.nl, cfg.m));
    debug_assert!(
        unknown.is_empty(),
        "preset parameters the model lacks: {unknown:?}"
    );
    Ok((model, x))
}
