//! The fit recovers the truth of synthetic records (issue 2 tolerances): f_r within 1e-4 Hz,
//! k_m within 2 %, mesh amplitudes within 1 %, g_d within 1 % against the healthy reference.

use std::collections::BTreeMap;

use pulsefit::fit::driver::{fit_samples, FitOptions, FitOutcome};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_NOISE_PA};

struct Case {
    truth: BTreeMap<String, f64>,
    fit: FitOutcome,
}

fn run(
    preset: Preset,
    f_r: f64,
    teeth: u32,
    fs: f64,
    secs: f64,
    seed: u64,
    hint_off: f64,
    reference: Option<BTreeMap<String, f64>>,
) -> Case {
    let cfg = ModelConfig {
        teeth,
        ..Default::default()
    };
    let (model, x) = preset_model(preset, f_r, cfg.clone()).unwrap();
    let n = (secs * fs) as usize;
    let y = synthesize(&model, &x, fs, n, RIG_NOISE_PA, seed);
    let mut fm = Model::new(&preset.effects(), cfg).unwrap();
    let opts = FitOptions {
        f_r_hint: f_r * (1.0 + hint_off),
        reference,
        ..Default::default()
    };
    let fit = fit_samples(&mut fm, &y, fs, &opts);
    let mut truth = model.params.to_public_map(&x);
    let mut xc = x.clone();
    model.canonicalize(&mut xc);
    truth.extend(model.params.to_public_map(&xc));
    Case { truth, fit }
}

fn assert_recovered(c: &Case, what: &str) {
    let p = &c.fit.result.params;
    eprintln!(
        "{what}: rel_error {:.4e}, iterations {}, {:.1} s",
        c.fit.result.rel_error, c.fit.result.iterations, c.fit.result.seconds
    );
    let fr = (p["f_r"] - c.truth["f_r"]).abs();
    assert!(fr < 1e-4, "{what}: f_r off by {fr:e} Hz");
    for (k, &t) in &c.truth {
        if k.starts_with("a_h") && !c.fit.result.fixed.contains(k) {
            let rel = (p[k] - t).abs() / t.abs();
            assert!(
                rel < 0.01,
                "{what}: {k} = {} vs truth {t} ({:.3} %)",
                p[k],
                rel * 100.0
            );
        }
    }
    if let Some(&t) = c.truth.get("k_m") {
        if t >= 0.01 {
            let rel = (p["k_m"] - t).abs() / t;
            assert!(rel < 0.02, "{what}: k_m = {} vs {t}", p["k_m"]);
        }
    }
}

#[test]
fn healthy_preset_recovered() {
    let c = run(Preset::Healthy, 17.5, 12, 20480.0, 30.0, 1, 0.01, None);
    assert_recovered(&c, "healthy");
}

#[test]
fn breakage_preset_recovered() {
    let c = run(Preset::Breakage, 17.5, 12, 20480.0, 30.0, 2, -0.01, None);
    assert_recovered(&c, "breakage");
}

#[test]
fn wear_against_healthy_reference() {
    let h = run(Preset::Healthy, 17.5, 12, 20480.0, 30.0, 3, 0.0, None);
    let w = run(
        Preset::Wear,
        17.5,
        12,
        20480.0,
        30.0,
        4,
        0.0,
        Some(h.fit.result.params.clone()),
    );
    assert_recovered(&w, "wear");
    let g = w.fit.result.params["g_d"];
    assert!((g - 1.35).abs() / 1.35 < 0.01, "g_d = {g}");
}

#[test]
fn other_speed_teeth_rate() {
    let c = run(Preset::Breakage, 23.1, 9, 10000.0, 20.0, 5, 0.02, None);
    assert_recovered(&c, "23.1 Hz, z 9, 10 kHz");
}
