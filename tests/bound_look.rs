//! A fit that ends with a parameter at a bound looks into the interior before it is done
//! (issue 27 item 4): s = √K_m = 0 is a stationary point of the parameterisation, so LM
//! stops there with f_r absorbing a small carrier shift. On a 2.1-s record of another rig
//! (17 teeth, 10 Hz, 12 dB, √K_m ≈ 0.017 Hz; seed 4 ends at k_m = 0 without the look) the
//! fit must end off the bound, s = √K_m within 4 of its standard errors of the truth, J within
//! 4 σ² of the truth's basin.

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset};

#[test]
fn a_small_shift_is_not_left_at_its_bound() {
    let fs = 20480.0;
    let f_r = 10.0;
    let cfg = ModelConfig {
        teeth: 17,
        ..Default::default()
    };
    let effects = Preset::Breakage.effects();
    let mut model = Model::new(&effects, cfg.clone()).unwrap();
    let mut truth = preset_params(Preset::Breakage, f_r, cfg.nl, cfg.m);
    let s_true: f64 = 0.017;
    let k_true = s_true * s_true;
    truth.insert("k_m".into(), k_true);
    // the same pulse amplitude as the preset's (k_km,m K_m fixed)
    for m in 1..=cfg.m {
        let k = format!("k_km{m}");
        let v = truth[&k] * 0.04 / k_true;
        truth.insert(k, v);
    }
    let mut xt = model.defaults();
    model.params.set_from_public(&mut xt, &truth);
    let n = (2.1 * fs) as usize;
    let clean = synthesize(&model, &xt, fs, n, 0.0, 0);
    let mean = clean.iter().sum::<f64>() / n as f64;
    let power = clean.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    // 12 dB: noise power 10^-1.2 of the signal's
    let sigma = (power / 10f64.powf(1.2)).sqrt();
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let y = synthesize(&model, &xt, fs, n, sigma, seed);
    let opts = FitOptions {
        f_r_hint: f_r,
        ..Default::default()
    };
    // J at the truth's basin: LM from the truth
    let prob = pulsefit::fit::problem::RecordProblem::new(&model, &y, fs);
    let at_truth = pulsefit::fit::lm::levenberg_marquardt(
        &prob,
        &xt,
        &pulsefit::fit::problem::lm_options(&model, 200),
    );
    // LM never ends above its start: a projected step uphill in the model (s pushed
    // below 0, clamped there, the pulse k_km,m s² gone) was once taken as a good one and
    // LM from the truth ended 263 σ² above it
    let j_truth: f64 = prob.residuals(&xt).iter().map(|v| v * v).sum();
    assert!(
        at_truth.cost <= j_truth,
        "LM from the truth ended at J {:e}, above the truth's {:e} ({:.1} σ²)",
        at_truth.cost,
        j_truth,
        (at_truth.cost - j_truth) / (j_truth / n as f64)
    );
    let out = fit_samples(&mut model, &y, fs, &opts);
    let r = &out.result;
    let k = r.params["k_m"];
    let se = r.stderr.get("k_m").copied().unwrap_or(f64::NAN);
    // in the fitted coordinate s = √K_m (the delta method's SE of K_m = s² shrinks to 0
    // with s, so "within 4 SE" is asked of s)
    let s = k.sqrt();
    let se_s = se / (2.0 * s);
    let sigma2 = at_truth.cost / n as f64;
    eprintln!(
        "k_m {k:e} ± {se:e} (s {s:.5} ± {se_s:.5} Hz, truth {s_true}), f_r {} (truth {f_r}), J − J(LM from truth) = {:.2} σ², at bound {:?}, notes {:?}",
        r.params["f_r"],
        (r.j - at_truth.cost) / sigma2,
        r.at_bound,
        r.warnings
    );
    assert!(!r.at_bound.iter().any(|p| p == "k_m"), "k_m at its bound");
    assert!(
        se_s.is_finite() && se_s > 0.0 && (s - s_true).abs() < 4.0 * se_s,
        "s = √k_m {s} ± {se_s}, truth {s_true}"
    );
    // the fit's J is not far above the truth's basin (the fit: 44 σ² above)
    assert!(
        r.j < at_truth.cost + 4.0 * sigma2,
        "J {:e} against {:e} at the truth's basin ({:.1} σ²)",
        r.j,
        at_truth.cost,
        (r.j - at_truth.cost) / sigma2
    );
}
