//! The fit recovers the truth of synthetic records (issue 2 tolerances): f_r within 1e-4 Hz,
//! k_m within 2 %, mesh amplitudes within 1 %, g_d within 1 % against the healthy reference.
//! The fits run as the CLI runs them: with the batch screen (CPU backend) before each window.

use std::collections::BTreeMap;

use pulsefit::backend::SharedBatch;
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
        screen: Some(SharedBatch::Cpu),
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

/// Random parameter draws: speeds, tooth counts and sampling rates other than the presets',
/// amplitudes, phases, modulation and breakage drawn at random (seeded), hint 1.5 % off.
#[test]
fn random_parameter_draws_recovered() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(2026);
    for draw in 0..3 {
        let f_r: f64 = rng.gen_range(12.0..30.0);
        let teeth: u32 = rng.gen_range(7..=15);
        // the 6th mesh order plus sidebands below 0.8 Nyquist
        let fs = (6.0 * teeth as f64 * f_r * 1.25 * 2.0 / 1000.0).ceil() * 1000.0;
        let cfg = ModelConfig {
            teeth,
            ..Default::default()
        };
        let effects = [
            "rotation",
            "mesh",
            "mesh_am",
            "mesh_fm",
            "breakage_shift",
            "breakage_pulse",
        ];
        let model = Model::new(&effects, cfg.clone()).unwrap();
        let mut x = model.defaults();
        let mut truth = BTreeMap::new();
        truth.insert("c0".to_string(), rng.gen_range(2e5..8e5));
        truth.insert("f_r".to_string(), f_r);
        truth.insert("phi".to_string(), rng.gen_range(-3.0..3.0));
        truth.insert("k_m".to_string(), rng.gen_range(0.01..0.09));
        truth.insert("theta_b".to_string(), rng.gen_range(-3.0..3.0));
        truth.insert("kappa_b".to_string(), rng.gen_range(3.0..20.0));
        for n in 1..=6 {
            truth.insert(format!("a_l{n}"), rng.gen_range(500.0..4000.0));
            truth.insert(format!("psi{n}"), rng.gen_range(-3.0..3.0));
        }
        for m in 1..=6 {
            let a: f64 = 25000.0 * rng.gen_range(0.5..1.0) / (m as f64).powf(1.2);
            truth.insert(format!("a_h{m}"), a);
            truth.insert(format!("zeta{m}"), rng.gen_range(-3.0..3.0));
            truth.insert(format!("am{m}"), a * rng.gen_range(0.02..0.12));
            truth.insert(format!("beta{m}"), rng.gen_range(0.0..0.08));
            truth.insert(
                format!("k_km{m}"),
                a * rng.gen_range(0.05..0.15) / truth["k_m"],
            );
        }
        model.params.set_from_public(&mut x, &truth);
        let secs = 20.0;
        let y = synthesize(
            &model,
            &x,
            fs,
            (secs * fs) as usize,
            RIG_NOISE_PA,
            100 + draw,
        );
        let mut fm = Model::new(&effects, cfg).unwrap();
        let hint = if draw % 2 == 0 { 1.015 } else { 0.985 };
        let fit = fit_samples(
            &mut fm,
            &y,
            fs,
            &FitOptions {
                f_r_hint: f_r * hint,
                screen: Some(SharedBatch::Cpu),
                ..Default::default()
            },
        );
        let mut xc = x.clone();
        model.canonicalize(&mut xc);
        let c = Case {
            truth: model.params.to_public_map(&xc),
            fit,
        };
        assert_recovered(
            &c,
            &format!("draw {draw}: f_r {f_r:.3} Hz, z {teeth}, fs {fs} Hz"),
        );
    }
}
