//! Diagnosis finds the hidden effect: records drawn from nominal + E (20.48 kHz, 1 kPa
//! noise), fitted with the nominal model; the diagnosis must rank E first and adding it must
//! bring the error to the noise floor (≤ 1.5 × noise variance / signal variance).

use std::collections::BTreeMap;

use pulsefit::diagnose::{diagnose, DiagnoseOptions, Diagnosis};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::synth::{preset_params, synthesize, Preset};

const FS: f64 = 20480.0;
const NOISE: f64 = 1000.0;

fn params_for(effect: &str, cfg: &ModelConfig) -> BTreeMap<String, f64> {
    let mut p = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    p.retain(|k, _| !k.starts_with("am") && !k.starts_with("beta"));
    let base = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    match effect {
        "mesh_am" | "mesh_fm" => {
            let pre = if effect == "mesh_am" { "am" } else { "beta" };
            for (k, v) in &base {
                if k.starts_with(pre) {
                    p.insert(k.clone(), *v);
                }
            }
        }
        "breakage_pulse" => {
            p.insert("theta_b".into(), 1.1);
            p.insert("kappa_b".into(), 8.0);
            for m in 1..=cfg.m {
                // k_m is held at 1 Hz² without breakage_shift: k_km,m is the pulse in Pa
                p.insert(format!("k_km{m}"), 0.1 * 20000.0 / (m as f64).powf(1.3));
            }
        }
        "mesh_high" => {
            for m in cfg.m + 1..=cfg.m_high {
                p.insert(format!("a_h{m}"), 20000.0 / (m as f64).powf(1.3));
                p.insert(format!("zeta{m}"), 0.3 * m as f64);
            }
        }
        "rev_pulse" => {
            p.insert("a_rp".into(), 3000.0);
            p.insert("theta_rp".into(), 0.5);
            p.insert("kappa_rp".into(), 20.0);
        }
        "speed_drift" => {
            p.insert("drift".into(), 2e-3);
        }
        _ => {}
    }
    p
}

struct Case {
    diag: Diagnosis,
    noise_rel: f64,
}

fn run(hidden: Option<&str>, secs: f64, seed: u64) -> Case {
    let cfg = ModelConfig::default();
    let gen_spec = match hidden {
        Some(e) => format!("rotation,mesh,{e}"),
        None => "rotation,mesh".into(),
    };
    let gen = parse_spec(&gen_spec, &cfg).unwrap();
    let mut x = gen.defaults();
    gen.params
        .set_from_public(&mut x, &params_for(hidden.unwrap_or(""), &cfg));
    let n = (secs * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let noise_rel = NOISE * NOISE / var;
    let spec = "rotation,mesh";
    let mut model = parse_spec(spec, &cfg).unwrap();
    let fit = fit_samples(&mut model, &y, FS, &FitOptions::default());
    let t = std::time::Instant::now();
    let diag = diagnose(&y, FS, spec, &cfg, &fit, &DiagnoseOptions::default()).unwrap();
    eprintln!(
        "hidden {:?}: {} ({:.1} s)\n  noise_rel truth {:.3e} est {:.3e}; lines {}, unexplained {}",
        hidden,
        diag.summary,
        t.elapsed().as_secs_f64(),
        noise_rel,
        diag.noise_floor_rel,
        diag.lines.len(),
        diag.unexplained.len()
    );
    for s in &diag.tried {
        eprintln!(
            "  tried {:<15} rel {:.4e}  ΔBIC {:>12.1} (ranking {:.1}, +{} params)  {}  ({:.1} s, {} it)",
            s.effect,
            s.rel_error_after,
            s.delta_bic,
            s.delta_bic_rank,
            s.params_added,
            s.evidence,
            s.seconds,
            s.iterations
        );
    }
    let est = diag.noise_floor_rel / noise_rel;
    assert!(
        (0.85..1.15).contains(&est),
        "noise floor estimate off: {est}"
    );
    Case { diag, noise_rel }
}

fn check_hidden(e: &str, secs: f64, seed: u64) {
    let c = run(Some(e), secs, seed);
    let best = c
        .diag
        .suggestions
        .first()
        .unwrap_or_else(|| panic!("{e}: no suggestion"));
    assert_eq!(
        best.effect,
        e,
        "{e}: ranked {:?}",
        c.diag
            .suggestions
            .iter()
            .map(|s| &s.effect)
            .collect::<Vec<_>>()
    );
    assert!(best.delta_bic < 0.0);
    assert!(
        best.rel_error_after <= 1.5 * c.noise_rel,
        "{e}: error after {:.4e} vs noise floor {:.4e}",
        best.rel_error_after,
        c.noise_rel
    );
    assert!(
        c.diag.summary.starts_with(&format!("missing: {e}")),
        "{}",
        c.diag.summary
    );
    let js = serde_json::to_value(&c.diag).unwrap();
    for k in [
        "record",
        "model",
        "rel_error",
        "noise_floor_rel",
        "suggestions",
        "unexplained",
    ] {
        assert!(js.get(k).is_some(), "JSON lacks {k}");
    }
    for k in ["effect", "rel_error_after", "delta_bic", "evidence"] {
        assert!(
            js["suggestions"][0].get(k).is_some(),
            "suggestion JSON lacks {k}"
        );
    }
}

#[test]
fn hidden_mesh_am() {
    check_hidden("mesh_am", 10.0, 11);
}

#[test]
fn hidden_mesh_fm() {
    check_hidden("mesh_fm", 10.0, 12);
}

#[test]
fn hidden_breakage_pulse() {
    check_hidden("breakage_pulse", 10.0, 13);
}

#[test]
fn hidden_mesh_high() {
    check_hidden("mesh_high", 10.0, 14);
}

#[test]
fn hidden_rev_pulse() {
    check_hidden("rev_pulse", 10.0, 15);
}

#[test]
fn hidden_speed_drift() {
    check_hidden("speed_drift", 10.0, 16);
}

#[test]
fn nothing_hidden_no_suggestion() {
    let c = run(None, 10.0, 17);
    assert!(
        c.diag.suggestions.is_empty(),
        "suggested {:?}",
        c.diag.suggestions
    );
    assert!(c.diag.rel_error <= 1.1 * c.noise_rel);
    assert!(
        c.diag.summary.starts_with("no missing effect") || c.diag.summary.starts_with("no catalog"),
        "{}",
        c.diag.summary
    );
}

/// The FM behind the AM: with `mesh_am` in the model, mesh_fm's sidebands m f_z ± k f_r sit
/// on the model's own lines (mesh_am's), which match no line family at first; the
/// diagnosis' second look at those lines names `mesh_fm`, whose refit reaches the floor.
#[test]
fn hidden_mesh_fm_behind_mesh_am() {
    let cfg = ModelConfig::default();
    let gen = parse_spec("rotation,mesh,mesh_am,mesh_fm", &cfg).unwrap();
    let mut x = gen.defaults();
    gen.params
        .set_from_public(&mut x, &preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m));
    let n = (6.0 * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, 18);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let noise_rel = NOISE * NOISE / var;
    let spec = "rotation,mesh,mesh_am";
    let mut model = parse_spec(spec, &cfg).unwrap();
    let fit = fit_samples(&mut model, &y, FS, &FitOptions::default());
    let opts = DiagnoseOptions {
        propose: false,
        ..DiagnoseOptions::default()
    };
    let d = diagnose(&y, FS, spec, &cfg, &fit, &opts).unwrap();
    for s in &d.tried {
        eprintln!(
            "  tried {:<15} rel {:.4e} ΔBIC {:.1} | {}",
            s.effect, s.rel_error_after, s.delta_bic, s.evidence
        );
    }
    assert!(
        fit.result.rel_error > 1.2 * noise_rel,
        "the FM hides nothing"
    );
    let best = d.suggestions.first().expect("a suggestion");
    assert_eq!(best.effect, "mesh_fm", "{}", d.summary);
    assert!(
        best.rel_error_after <= 1.10 * noise_rel,
        "after {:.4e} vs floor {noise_rel:.4e}",
        best.rel_error_after
    );
}
