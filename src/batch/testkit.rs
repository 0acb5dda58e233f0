//! Helpers for the batch tests and bench: models with every parameter active, records,
//! and random candidates near and far from the truth.

use rand::{Rng, SeedableRng};

use crate::model::{Model, ModelConfig};
use crate::synth::{preset_params, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

/// The full model of the bench: rotation+mesh+mesh_am+mesh_fm+breakage_shift+breakage_pulse,
/// the breakage preset's model (a composition like the presets, checked against it below;
/// the values come from the preset and each effect's `Effect::test_values`).
pub const FULL: &[&str] = &[
    "rotation",
    "mesh",
    "mesh_am",
    "mesh_fm",
    "breakage_shift",
    "breakage_pulse",
];

/// Model of `effects` with the breakage preset's values and every extra parameter nonzero.
pub fn model_with_truth(effects: &[&str], cfg: ModelConfig) -> (Model, Vec<f64>) {
    let model = Model::new(effects, cfg.clone()).unwrap();
    let mut x = model.defaults();
    model.params.set_from_public(
        &mut x,
        &preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m_total()),
    );
    // every effect names the values that make its parameters active (Effect::test_values)
    let extra: std::collections::BTreeMap<String, f64> = model
        .effects
        .iter()
        .flat_map(|e| e.test_values())
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    model.params.set_from_public(&mut x, &extra);
    (model, x)
}

/// [`FULL`] with `speed_drift` and `rev_pulse` (every relaxed term kind but a line family:
/// lines of both sideband signs, shifted carriers, a drift warp, pulse lines and a second,
/// additive pulse), by [`model_with_truth`].
pub fn every_term_model(cfg: ModelConfig) -> (Model, Vec<f64>) {
    let mut effects = FULL.to_vec();
    effects.extend(["speed_drift", "rev_pulse"]);
    model_with_truth(&effects, cfg)
}

/// Record of n samples at the rig's rate (1 kPa noise).
pub fn record(model: &Model, x: &[f64], n: usize, seed: u64) -> Vec<f64> {
    synthesize(model, x, RIG_FS, n, RIG_NOISE_PA, seed)
}

/// `n` candidates (row-major): the first is the truth, then alternately near (relative
/// 1e-3 perturbations, f_r by 1e-6 Hz) and far (amplitudes ×0.5..1.5, angles anywhere,
/// f_r ± 0.02 Hz).
pub fn candidates(model: &Model, truth: &[f64], n: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n * truth.len());
    // pulse widths κ (Effect::pulse) are scaled, never shifted
    let widths: Vec<&str> = model
        .effects
        .iter()
        .filter_map(|e| e.pulse())
        .map(|p| p.1)
        .collect();
    for c in 0..n {
        let near = c % 2 == 1;
        for (i, p) in model.params.specs.iter().enumerate() {
            let v = truth[i];
            let nv = if c == 0 || p.fixed {
                v
            } else if p.name == "f_r" {
                v + if near { 1e-6 } else { 0.02 } * rng.gen_range(-1.0..1.0)
            } else if p.name == "drift" {
                v * rng.gen_range(if near { 0.999..1.001 } else { 0.0..2.0 })
            } else if p.unit == "rad" && p.wrap {
                if near {
                    v + 1e-3 * rng.gen_range(-1.0..1.0)
                } else {
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI)
                }
            } else if widths.contains(&p.name.as_str()) {
                v * rng.gen_range(if near { 0.999..1.001 } else { 0.5..2.0 })
            } else {
                v * rng.gen_range(if near { 0.999..1.001 } else { 0.5..1.5 })
                    + if near {
                        0.0
                    } else {
                        rng.gen_range(-1.0..1.0) * (0.01 * v.abs()).max(0.01)
                    }
            };
            out.push(nv);
        }
    }
    out
}

/// Largest relative difference between two J vectors.
pub fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1e-300))
        .fold(0.0, f64::max)
}

/// All valid effect combinations of the catalog (effects needing `mesh` only with it),
/// `speed_profile` left out: it doubles the 2^n subsets (with it the GPU test of 30-s records
/// took 917 s on lavapipe); it runs in [`key_combinations`] (alone on the nominal model and
/// in everything, beside `speed_drift`) and in tests/speed_profile.rs.
pub fn all_combinations() -> Vec<Vec<&'static str>> {
    let cat: Vec<&'static str> = crate::model::CATALOG
        .iter()
        .copied()
        .filter(|&e| e != "speed_profile")
        .collect();
    let mut v = Vec::new();
    for mask in 1u32..(1 << cat.len()) {
        let names: Vec<&'static str> = (0..cat.len())
            .filter(|i| mask >> i & 1 == 1)
            .map(|i| cat[i])
            .collect();
        if Model::new(&names, ModelConfig::default()).is_ok() {
            v.push(names);
        }
    }
    v
}

/// The relative tolerance of the agreement tests (issue: below 1e-5).
pub const TOL: f64 = 1e-5;

/// Effect sets checked on full-length records: the nominal model, each effect added to it,
/// the bench's full model, and everything.
pub fn key_combinations() -> Vec<Vec<&'static str>> {
    let mut v: Vec<Vec<&'static str>> = vec![vec!["rotation", "mesh"]];
    for e in crate::model::CATALOG.iter().skip(2) {
        v.push(vec!["rotation", "mesh", e]);
    }
    v.push(FULL.to_vec());
    v.push(crate::model::CATALOG.to_vec());
    v
}

#[cfg(test)]
mod tests {
    /// FULL is the breakage preset's model, and every catalog effect builds a model with
    /// the nominal one (its test values then make its parameters active).
    #[test]
    fn full_is_the_breakage_preset_and_the_catalog_builds() {
        assert_eq!(
            super::FULL.to_vec(),
            crate::synth::Preset::Breakage.effects()
        );
        for v in super::key_combinations() {
            let (m, x) = super::model_with_truth(&v, crate::model::ModelConfig::default());
            assert_eq!(x.len(), m.n_params(), "{v:?}");
        }
    }
}

/// J (Eq. 14) of each candidate (rows of `cands`) by the f64 reference `Model::eval_range`:
/// what the batch paths are checked against.
pub fn reference_j(m: &Model, y: &[f64], fs: f64, cands: &[f64]) -> Vec<f64> {
    cands
        .chunks(m.n_params())
        .map(|x| {
            let mut p = vec![0.0; y.len()];
            m.eval_range(x, fs, 0, &mut p);
            y.iter().zip(&p).map(|(a, b)| (a - b) * (a - b)).sum()
        })
        .collect()
}
