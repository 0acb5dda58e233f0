//! Hidden tooth breakage: mesh lines displaced to m (z f_r + √K_m) (and the breakage pulse).
//! The nominal fit pulls f_r toward f_mesh / z (f_r and √K_m correlate at −0.9998); the
//! diagnosis must still see the displacement from the measured line positions, rank
//! `breakage_shift` first, then `breakage_pulse`, then nothing, at the noise floor.

use std::collections::BTreeMap;

use pulsefit::diagnose::{diagnose, DiagnoseOptions, Diagnosis};
use pulsefit::fit::driver::{fit_samples, FitOptions, FitOutcome};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::synth::{preset_params, synthesize, Preset};

const FS: f64 = 20480.0;
const NOISE: f64 = 1000.0;
const K_M: f64 = 0.04;

fn record(spec: &str, secs: f64, seed: u64) -> (Vec<f64>, f64) {
    let cfg = ModelConfig::default();
    let gen = parse_spec(spec, &cfg).unwrap();
    let mut p: BTreeMap<String, f64> = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    p.insert("k_m".into(), K_M);
    p.insert("theta_b".into(), 1.1);
    p.insert("kappa_b".into(), 8.0);
    for m in 1..=cfg.m {
        // k_km,m K_m = 10 % of A_mH
        let a = p.get(&format!("a_h{m}")).copied().unwrap_or(0.0);
        p.insert(format!("k_km{m}"), 0.1 * a / K_M);
    }
    let mut x = gen.defaults();
    gen.params.set_from_public(&mut x, &p);
    let n = (secs * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    (y, NOISE * NOISE / var)
}

fn show(step: &str, d: &Diagnosis, secs: f64) {
    eprintln!("{step}: {} ({secs:.1} s)", d.summary);
    for s in &d.tried {
        eprintln!(
            "  tried {:<15} rel {:.4e}  ΔBIC {:>12.1} (rank {:>10.1}, full {})  {}  ({:.1} s, {} it)",
            s.effect,
            s.rel_error_after,
            s.delta_bic,
            s.delta_bic_rank,
            s.full_refit,
            s.evidence,
            s.seconds,
            s.iterations
        );
    }
}

/// diagnose → the first suggestion's whole-record refit (the diagnosis's own) as the next fit.
fn step(y: &[f64], spec: &str, fit: &FitOutcome, name: &str) -> (Diagnosis, f64) {
    let cfg = ModelConfig::default();
    let t = std::time::Instant::now();
    let d = diagnose(y, FS, spec, &cfg, fit, &DiagnoseOptions::default()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    show(name, &d, secs);
    (d, secs)
}

fn next_fit(d: &Diagnosis) -> (String, FitOutcome) {
    let best = &d.suggestions[0];
    assert!(
        best.full_refit,
        "the winner is refitted on the whole record"
    );
    let i = d
        .tried
        .iter()
        .position(|t| t.effect == best.effect)
        .unwrap();
    (
        best.spec.clone(),
        FitOutcome {
            result: d.refits[i].clone(),
            x: vec![],
        },
    )
}

fn nominal(y: &[f64], spec: &str) -> FitOutcome {
    let cfg = ModelConfig::default();
    let mut model = parse_spec(spec, &cfg).unwrap();
    fit_samples(&mut model, y, FS, &FitOptions::default())
}

#[test]
fn hidden_breakage_shift() {
    let (y, noise_rel) = record("rotation,mesh,breakage_shift", 10.0, 21);
    let spec = "rotation,mesh";
    let fit = nominal(&y, spec);
    let (d, _) = step(&y, spec, &fit, "shift");
    let best = d.suggestions.first().expect("a suggestion");
    assert_eq!(best.effect, "breakage_shift", "{}", d.summary);
    assert!(best.delta_bic < 0.0);
    assert!(
        best.rel_error_after <= 1.5 * noise_rel,
        "error after {:.4e} vs noise floor {noise_rel:.4e}",
        best.rel_error_after
    );
    let (_, f2) = next_fit(&d);
    let k_m = f2.result.params["k_m"];
    assert!((k_m - K_M).abs() < 0.01 * K_M, "k_m {k_m}");
    assert!((f2.result.params["f_r"] - 17.5).abs() < 1e-4);
}

#[test]
fn hidden_breakage_shift_and_pulse_walk() {
    let (y, noise_rel) = record(
        "rotation,mesh,mesh_am,mesh_fm,breakage_shift,breakage_pulse",
        10.0,
        22,
    );
    let spec = "rotation,mesh,mesh_am,mesh_fm";
    let fit = nominal(&y, spec);
    let (d1, t1) = step(&y, spec, &fit, "step 1");
    assert_eq!(
        d1.suggestions.first().map(|s| s.effect.as_str()),
        Some("breakage_shift"),
        "{}",
        d1.summary
    );
    let (spec2, f2) = next_fit(&d1);
    let (d2, t2) = step(&y, &spec2, &f2, "step 2");
    assert_eq!(
        d2.suggestions.first().map(|s| s.effect.as_str()),
        Some("breakage_pulse"),
        "{}",
        d2.summary
    );
    let (spec3, f3) = next_fit(&d2);
    let (d3, t3) = step(&y, &spec3, &f3, "step 3");
    assert!(
        d3.suggestions.is_empty(),
        "suggested {:?}",
        d3.suggestions.iter().map(|s| &s.effect).collect::<Vec<_>>()
    );
    assert!(
        d3.rel_error <= 1.5 * noise_rel,
        "final error {:.4e} vs noise floor {noise_rel:.4e}",
        d3.rel_error
    );
    let p = &f3.result.params;
    assert!((p["k_m"] - K_M).abs() < 0.02 * K_M, "k_m {}", p["k_m"]);
    assert!(
        (p["theta_b"] - 1.1).abs() < 0.05,
        "theta_b {}",
        p["theta_b"]
    );
    eprintln!("diagnoses: {t1:.1} s, {t2:.1} s, {t3:.1} s");
}
