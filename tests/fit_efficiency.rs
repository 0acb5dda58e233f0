//! Efficiency kept (issue 9): with the global search in every fit, the estimator still
//! reaches the Cramér–Rao bound. Over 40 noise seeds the empirical variance of f_r, k_m
//! (breakage preset) and g_d (wear against the true healthy A_mH) lies in the χ² sampling
//! band of the CRLB (from the model's Jacobian at the truth), and the mean reported standard
//! error over the empirical standard deviation is within 0.8–1.25.

use std::collections::BTreeMap;

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::fit::lm::{covariance, LeastSquaresProblem};
use pulsefit::fit::problem::RecordProblem;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

const SEEDS: u64 = 40;
/// χ²₃₉/39 central 99.8 % band: a run outside it is a real failure, not bad luck.
const BAND: (f64, f64) = (0.45, 1.75);

struct Stats {
    errors: Vec<f64>,
    stderrs: Vec<f64>,
    crlb_var: f64,
}

fn check(name: &str, s: &Stats) {
    let n = s.errors.len() as f64;
    let var = s.errors.iter().map(|e| e * e).sum::<f64>() / n;
    let ratio = var / s.crlb_var;
    let mean_se = s.stderrs.iter().sum::<f64>() / n;
    let se_ratio = mean_se / var.sqrt();
    eprintln!(
        "{name}: var/CRLB {ratio:.3}, mean stderr/empirical std {se_ratio:.3}, CRLB σ {:.3e}",
        s.crlb_var.sqrt()
    );
    assert!(
        ratio > BAND.0 && ratio < BAND.1,
        "{name}: var/CRLB {ratio} outside {BAND:?}"
    );
    assert!(
        (0.8..=1.25).contains(&se_ratio),
        "{name}: mean stderr / empirical std {se_ratio}"
    );
}

/// CRLB variance of each named parameter: σ² (JᵀJ)⁻¹ at the truth over the free parameters.
fn crlb(model: &Model, x: &[f64], y: &[f64], names: &[&str]) -> Vec<f64> {
    let prob = RecordProblem::new(model, y, RIG_FS);
    let lin = prob.linearize(x);
    let free: Vec<usize> = (0..model.n_params())
        .filter(|&i| !model.params.specs[i].fixed)
        .collect();
    let (cov, _) = covariance(&lin, &free);
    let cov = cov.expect("Jacobian at the truth has full rank");
    // σ² known: rescale s² = J/(n − p) to the true noise variance
    let s2 = lin.cost / (y.len() - free.len()) as f64;
    let k = RIG_NOISE_PA * RIG_NOISE_PA / s2;
    names
        .iter()
        .map(|n| {
            let i = model.params.idx(n);
            cov[(i, i)] * k
        })
        .collect()
}

#[test]
fn breakage_f_r_and_k_m_at_the_bound() {
    let secs = 1.0;
    let (model, x) = preset_model(Preset::Breakage, 17.5, ModelConfig::default()).unwrap();
    let n = (secs * RIG_FS) as usize;
    let y0 = synthesize(&model, &x, RIG_FS, n, RIG_NOISE_PA, 0);
    // k_m is fitted as s = √K_m: its CRLB through the delta method
    let v = crlb(&model, &x, &y0, &["f_r", "k_m"]);
    let s = x[model.params.idx("k_m")];
    let mut fr = Stats {
        errors: vec![],
        stderrs: vec![],
        crlb_var: v[0],
    };
    let mut km = Stats {
        errors: vec![],
        stderrs: vec![],
        crlb_var: v[1] * (2.0 * s).powi(2),
    };
    for seed in 0..SEEDS {
        let y = synthesize(&model, &x, RIG_FS, n, RIG_NOISE_PA, 500 + seed);
        let mut fm = Model::new(&Preset::Breakage.effects(), ModelConfig::default()).unwrap();
        let out = fit_samples(
            &mut fm,
            &y,
            RIG_FS,
            &FitOptions {
                f_r_hint: 17.5 * 1.02,
                ..Default::default()
            },
        );
        let r = &out.result;
        fr.errors.push(r.params["f_r"] - 17.5);
        fr.stderrs.push(r.stderr["f_r"]);
        km.errors.push(r.params["k_m"] - s * s);
        km.stderrs.push(r.stderr["k_m"]);
    }
    check("f_r (breakage, 1 s)", &fr);
    check("k_m (breakage, 1 s)", &km);
}

#[test]
fn wear_g_d_at_the_bound() {
    let secs = 1.0;
    let (model, x) = preset_model(Preset::Wear, 17.5, ModelConfig::default()).unwrap();
    let (hm, hx) = preset_model(Preset::Healthy, 17.5, ModelConfig::default()).unwrap();
    let reference: BTreeMap<String, f64> = hm.params.to_public_map(&hx);
    let n = (secs * RIG_FS) as usize;
    // the CRLB with A_mH held, as the fit holds them
    let mut held = Model::new(&Preset::Wear.effects(), ModelConfig::default()).unwrap();
    for spec in held.params.specs.iter_mut() {
        if spec.name.starts_with("a_h") {
            spec.fixed = true;
        }
    }
    let y0 = synthesize(&model, &x, RIG_FS, n, RIG_NOISE_PA, 0);
    let v = crlb(&held, &x, &y0, &["g_d"]);
    let mut gd = Stats {
        errors: vec![],
        stderrs: vec![],
        crlb_var: v[0],
    };
    let truth = x[model.params.idx("g_d")];
    for seed in 0..SEEDS {
        let y = synthesize(&model, &x, RIG_FS, n, RIG_NOISE_PA, 900 + seed);
        let mut fm = Model::new(&Preset::Wear.effects(), ModelConfig::default()).unwrap();
        let out = fit_samples(
            &mut fm,
            &y,
            RIG_FS,
            &FitOptions {
                f_r_hint: 17.5 * 0.98,
                reference: Some(reference.clone()),
                ..Default::default()
            },
        );
        gd.errors.push(out.result.params["g_d"] - truth);
        gd.stderrs.push(out.result.stderr["g_d"]);
    }
    check("g_d (wear, 1 s)", &gd);
}
