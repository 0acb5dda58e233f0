//! Diagnose proposes the effect the catalog lacks (issue: proposals): records with a hidden
//! effect no catalog entry holds (a belt's phase modulation of the mesh at a non-integer
//! ratio, mains hum at 60 Hz, a second machine with its own speed and tooth count), fitted
//! with the nominal model; diagnose's best suggestion is a proposal of the right kind, its
//! model file parses and its refit reaches the noise floor (rel error ≤ 1.10 × floor), with
//! the proposal's ratio or frequency within 4 standard errors of the truth; on the CPU and,
//! where there is an adapter (PULSEFIT_REQUIRE_GPU=1 makes a missing one fail), on the GPU
//! screen. A record with nothing missing gets no proposal; a record missing a catalog effect
//! still gets the catalog's name.

mod common;

use pulsefit::diagnose::{diagnose, DiagnoseOptions, Diagnosis};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::synth::{preset_params, synthesize, Preset};

const FS: f64 = 20480.0;
const NOISE: f64 = 1000.0;
const FLOOR_FACTOR: f64 = 1.10;
const BASE: &str = "rotation,mesh";

struct Rig {
    cfg: ModelConfig,
    f_r: f64,
    /// The model the record is drawn from and diagnosed with: `BASE` (no AM, FM) or
    /// `NOMINAL` (the preset's AM and FM in the record and the model).
    base: &'static str,
}

const NOMINAL: &str = "rotation,mesh,mesh_am,mesh_fm";

/// A record of the healthy preset at `rig` (no AM/FM) plus the user effect `text` at `truth`.
fn record(rig: &Rig, text: &str, truth: &[(&str, f64)], secs: f64, seed: u64) -> (Vec<f64>, f64) {
    let dir = tempfile::tempdir().unwrap();
    let base = rig.base;
    let spec = if text.is_empty() {
        base.to_string()
    } else {
        let f = dir.path().join("hidden.toml");
        std::fs::write(&f, text).unwrap();
        format!("{base},{}", f.display())
    };
    let gen = parse_spec(&spec, &rig.cfg).unwrap();
    let mut v = preset_params(Preset::Healthy, rig.f_r, rig.cfg.nl, rig.cfg.m);
    if base == BASE {
        v.retain(|k, _| !k.starts_with("am") && !k.starts_with("beta"));
    }
    for &(k, x) in truth {
        v.insert(k.into(), x);
    }
    let mut x = gen.defaults();
    gen.params.set_from_public(&mut x, &v);
    for &(k, want) in truth {
        let i = gen.params.index(k).unwrap();
        assert!((x[i] - want).abs() < 1e-12, "{k} not set");
    }
    let n = (secs * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    (y, NOISE * NOISE / var)
}

use common::test_backends as backends;

/// The nominal fit (from the nameplate) and its diagnosis on one backend's screen.
fn diagnosed(
    rig: &Rig,
    y: &[f64],
    screen: &pulsefit::backend::SharedBatch,
    dir: &std::path::Path,
) -> Diagnosis {
    diagnosed_as(rig, rig.base, y, screen, dir)
}

/// The fit of model `spec` (from the nameplate) and its diagnosis on one backend's screen.
fn diagnosed_as(
    rig: &Rig,
    spec: &str,
    y: &[f64],
    screen: &pulsefit::backend::SharedBatch,
    dir: &std::path::Path,
) -> Diagnosis {
    let mut m0 = parse_spec(spec, &rig.cfg).unwrap();
    let o = FitOptions {
        f_r_hint: rig.f_r,
        screen: Some(screen.clone()),
        ..FitOptions::default()
    };
    let fit0 = fit_samples(&mut m0, y, FS, &o);
    let mut opts = DiagnoseOptions {
        record: "hidden.npy".into(),
        proposal_dir: Some(dir.to_path_buf()),
        ..Default::default()
    };
    opts.fit.f_r_hint = rig.f_r;
    opts.fit.screen = Some(screen.clone());
    diagnose(y, FS, spec, &rig.cfg, &fit0, &opts).unwrap()
}

/// The best suggestion is a proposal of `kind`, refitted on the whole record to the floor,
/// its nonlinear parameter (`param` in the proposal's file, public value) within 4 SE of
/// `truth`; the model file it wrote reads back.
fn proposal_closes(rig: &Rig, y: &[f64], noise_rel: f64, kind: &str, param: &str, truth: f64) {
    for (name, screen) in backends() {
        let dir = tempfile::tempdir().unwrap();
        let d = diagnosed(rig, y, &screen, dir.path());
        eprintln!("{name}: {}", d.summary);
        for t in &d.tried {
            eprintln!(
                "{name}:   {} ΔBIC {:.1} rel {:.4e} ({})",
                t.effect, t.delta_bic, t.rel_error_after, t.evidence
            );
        }
        assert!(
            d.rel_error > 2.0 * noise_rel,
            "{name}: nominal {:.4e} vs noise {noise_rel:.4e}: nothing hidden",
            d.rel_error
        );
        let s = d
            .suggestions
            .first()
            .unwrap_or_else(|| panic!("{name}: no suggestion"));
        let p = s
            .proposal
            .as_ref()
            .unwrap_or_else(|| panic!("{name}: best is catalog {}", s.effect));
        assert_eq!(p.kind, kind, "{name}: {}", p.belief);
        assert!(
            s.full_refit,
            "{name}: the winner is refitted on the whole record"
        );
        let bound = FLOOR_FACTOR * noise_rel;
        assert!(
            s.rel_error_after <= bound,
            "{name}: error after {:.4e} vs {bound:.4e}",
            s.rel_error_after
        );
        let text = std::fs::read_to_string(&p.file).unwrap();
        assert_eq!(text, p.text);
        assert!(s.spec.contains(&p.file), "{}", s.spec);
        // the winner's refit is the first of `refits` (same order as `tried`)
        let i = d.tried.iter().position(|t| t.effect == s.effect).unwrap();
        let r = &d.refits[i];
        let (v, se) = (r.params[param], r.stderr[param]);
        eprintln!("{name}: {param} = {v} ± {se} (truth {truth})");
        assert!(se > 0.0 && se.is_finite(), "{name}: {param} has no SE");
        assert!(
            (v - truth).abs() <= 4.0 * se,
            "{name}: {param} = {v} ± {se}, truth {truth}"
        );
    }
}

/// A belt at 0.4123 of the shaft phase-modulating every carrier (index ∝ m), on a 13-tooth
/// pump at 23.4 Hz: proposed as a phase modulation at that ratio.
#[test]
fn belt_phase_modulation_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 13,
            ..Default::default()
        },
        f_r: 23.4,
        base: BASE,
    };
    let text = r#"
[[effect]]
name = "belt"
terms = [ { target = "phase", orders = [1, 6], formula = "{m} * beta_x * sin(order(r_x) + chi_x)" } ]
params = [
  { name = "beta_x", unit = "rad", lower = -2.0, upper = 2.0, default = 0.0 },
  { name = "r_x", unit = "1", lower = 0.1, upper = 0.9, default = 0.4 },
  { name = "chi_x", unit = "rad", default = 0.0 },
]
"#;
    let (y, noise_rel) = record(
        &rig,
        text,
        &[("beta_x", 0.08), ("r_x", 0.4123), ("chi_x", -0.7)],
        3.0,
        5,
    );
    proposal_closes(&rig, &y, noise_rel, "modulation", "rho_1", 0.4123);
}

/// The belt-AM rig: a 12-tooth pump at 1100 rpm with the preset's AM and FM.
fn belt_am_rig() -> Rig {
    Rig {
        cfg: ModelConfig {
            teeth: 12,
            ..ModelConfig::default()
        },
        f_r: 1100.0 / 60.0,
        base: NOMINAL,
    }
}

/// A belt's AM of every carrier at a ratio r_x of the shaft, as a model file (r_x starting
/// at `r_start`).
fn belt_am(r_start: f64) -> String {
    format!(
        r#"
[[effect]]
name = "beltam"
terms = [ {{ target = "envelope", orders = [1, 6], formula = "mu_x * cos(order(r_x) + chi_x)" }} ]
params = [
  {{ name = "mu_x", unit = "Pa", default = 0.0 }},
  {{ name = "r_x", unit = "1", default = {r_start} }},
  {{ name = "chi_x", unit = "rad", default = 0.0 }},
]
"#
    )
}

/// The belt's AM drawn in the records: 1500 Pa at 0.58 f_r.
const BELT_AM_TRUTH: [(&str, f64); 3] = [("mu_x", 1500.0), ("r_x", 0.58), ("chi_x", 1.0)];

/// A belt amplitude-modulating every carrier at 0.58 f_r (the same 1.5 kPa on each) on a
/// 12-tooth pump at 18.33 Hz with the preset's AM and FM, diagnosed from the nominal model:
/// proposed as an AM at 0.58 f_r, not at a third of it (the carriers' ±0.42 f_r combination
/// tones with the catalog's ±1 f_r sidebands fit a comb of 0.1933 f_r in the naming
/// tolerance).
#[test]
fn belt_amplitude_modulation_is_proposed() {
    let rig = belt_am_rig();
    let (y, noise_rel) = record(&rig, &belt_am(0.5), &BELT_AM_TRUTH, 3.0, 26);
    proposal_closes(&rig, &y, noise_rel, "modulation", "rho_1", 0.58);
}

/// Mains at 59.93 Hz with harmonics 1, 2, 4 beside a slow 16-tooth pump (13.33 Hz, the
/// preset's AM and FM): the 4th harmonic, 239.72 Hz, sits 0.28 Hz (0.8 bin) from
/// f_z + 2 f_r and is named so, yet hundreds of σ off it; read as mains' (not a 2.5-Hz clock
/// whose 24th and 48th harmonics the lines also are).
#[test]
fn mains_beside_a_mesh_sideband_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 16,
            ..Default::default()
        },
        f_r: 800.0 / 60.0,
        base: NOMINAL,
    };
    let text = r#"
[[effect]]
name = "hum"
term = "g1 * cos(clock(f_h) + s1) + g2 * cos(2 * clock(f_h) + s2) + g4 * cos(4 * clock(f_h) + s4)"
params = [
  { name = "f_h", unit = "Hz", default = 60.0 },
  { name = "g1", unit = "Pa", default = 0.0 }, { name = "s1", unit = "rad", default = 0.0 },
  { name = "g2", unit = "Pa", default = 0.0 }, { name = "s2", unit = "rad", default = 0.0 },
  { name = "g4", unit = "Pa", default = 0.0 }, { name = "s4", unit = "rad", default = 0.0 },
]
"#;
    let truth = [
        ("f_h", 59.93),
        ("g1", 1200.0),
        ("g2", 800.0),
        ("s2", 0.7),
        ("g4", 900.0),
        ("s4", -1.0),
    ];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 22);
    proposal_closes(&rig, &y, noise_rel, "clock", "f_c1", 59.93);
}

/// Mains at 50.00 Hz with harmonics 1, 2 beside a 10-tooth pump at 1013 rpm (the preset's
/// AM and FM): the fundamental lies 0.65 Hz (2 bins of the 3-s record) below 3 f_r and the
/// second harmonic 1.3 Hz below 6 f_r. Both are the clock's, resolved from the shaft's
/// lines; within four bins of a shaft order they were once taken for its misfit, and the
/// walk added breakage_shift instead (1.59 × the floor).
#[test]
fn mains_beside_a_shaft_order_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 10,
            ..Default::default()
        },
        f_r: 1013.0 / 60.0,
        base: NOMINAL,
    };
    let text = r#"
[[effect]]
name = "hum"
term = "g1 * cos(clock(f_h) + s1) + g2 * cos(2 * clock(f_h) + s2)"
params = [
  { name = "f_h", unit = "Hz", default = 50.0 },
  { name = "g1", unit = "Pa", default = 0.0 }, { name = "s1", unit = "rad", default = 0.0 },
  { name = "g2", unit = "Pa", default = 0.0 }, { name = "s2", unit = "rad", default = 0.0 },
]
"#;
    let truth = [("f_h", 50.0), ("g1", 1300.0), ("g2", 900.0), ("s2", -0.5)];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 50);
    proposal_closes(&rig, &y, noise_rel, "clock", "f_c1", 50.0);
}

/// Mains hum at 59.97 Hz with harmonics 1, 2, 3, 5 beside a 14.2-Hz, 11-tooth pump:
/// proposed as an electrical clock.
#[test]
fn mains_hum_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 11,
            ..Default::default()
        },
        f_r: 14.2,
        base: BASE,
    };
    let text = r#"
[[effect]]
name = "hum"
term = "g1 * cos(clock(f_h) + s1) + g2 * cos(2 * clock(f_h) + s2) + g3 * cos(3 * clock(f_h) + s3) + g5 * cos(5 * clock(f_h) + s5)"
params = [
  { name = "f_h", unit = "Hz", default = 60.0 },
  { name = "g1", unit = "Pa", default = 0.0 }, { name = "s1", unit = "rad", default = 0.0 },
  { name = "g2", unit = "Pa", default = 0.0 }, { name = "s2", unit = "rad", default = 0.0 },
  { name = "g3", unit = "Pa", default = 0.0 }, { name = "s3", unit = "rad", default = 0.0 },
  { name = "g5", unit = "Pa", default = 0.0 }, { name = "s5", unit = "rad", default = 0.0 },
]
"#;
    let truth = [
        ("f_h", 59.97),
        ("g1", 900.0),
        ("s1", 0.4),
        ("g2", 500.0),
        ("s2", -2.0),
        ("g3", 1200.0),
        ("s3", 1.1),
        ("g5", 700.0),
        ("s5", 2.5),
    ];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 6);
    proposal_closes(&rig, &y, noise_rel, "clock", "f_c1", 59.97);
}

/// A second machine at 26.13 Hz with 9 teeth (its rotational lines 1, 2 and its mesh line
/// 9 f_2 with sidebands) on the line of a 12-tooth pump at 17.5 Hz.
#[test]
fn second_machine_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig::default(),
        f_r: 17.5,
        base: BASE,
    };
    let text = r#"
[[effect]]
name = "other"
term = "c1 * cos(clock(f_o) + u1) + c2 * cos(2 * clock(f_o) + u2) + c9 * cos(9 * clock(f_o) + u9) + c8 * cos(8 * clock(f_o) + u8) + c10 * cos(10 * clock(f_o) + u10)"
params = [
  { name = "f_o", unit = "Hz", default = 26.0 },
  { name = "c1", unit = "Pa", default = 0.0 }, { name = "u1", unit = "rad", default = 0.0 },
  { name = "c2", unit = "Pa", default = 0.0 }, { name = "u2", unit = "rad", default = 0.0 },
  { name = "c9", unit = "Pa", default = 0.0 }, { name = "u9", unit = "rad", default = 0.0 },
  { name = "c8", unit = "Pa", default = 0.0 }, { name = "u8", unit = "rad", default = 0.0 },
  { name = "c10", unit = "Pa", default = 0.0 }, { name = "u10", unit = "rad", default = 0.0 },
]
"#;
    let truth = [
        ("f_o", 26.13),
        ("c1", 800.0),
        ("u1", 0.1),
        ("c2", 500.0),
        ("u2", 1.3),
        ("c9", 4000.0),
        ("u9", -0.5),
        ("c8", 900.0),
        ("u8", 2.2),
        ("c10", 800.0),
        ("u10", -1.9),
    ];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 7);
    proposal_closes(&rig, &y, noise_rel, "machine", "f_c1", 26.13);
}

/// Nothing missing: no proposal (and no suggestion).
/// A strong speed fluctuation (±0.5 % at 2.3 Hz on an 11-tooth pump at 20 Hz: the mesh
/// carriers' index reaches 2.8 rad, the 5th carrier keeps 6 % of its amplitude, the 6th is
/// turned round): proposed as a speed fluctuation whose refit, started from the lines read
/// again on the warped shaft angle, reaches the floor.
#[test]
fn strong_speed_fluctuation_is_proposed() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 11,
            ..ModelConfig::default()
        },
        f_r: 20.0,
        base: BASE,
    };
    let text = r#"
[[effect]]
name = "wobble"
terms = [ { target = "warp", formula = "wa * cos(clock(f_w)) + wb * sin(clock(f_w))" } ]
params = [
  { name = "f_w", unit = "Hz", default = 2.0 },
  { name = "wa", unit = "rev", default = 0.0 },
  { name = "wb", unit = "rev", default = 0.0 },
]
"#;
    let truth = [("f_w", 2.3), ("wa", 0.006), ("wb", 0.003)];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 35);
    proposal_closes(&rig, &y, noise_rel, "speed", "f_v1", 2.3);
}

#[test]
fn nothing_missing_gets_no_proposal() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 15,
            ..Default::default()
        },
        f_r: 21.0,
        base: BASE,
    };
    let (y, _) = record(&rig, "", &[], 3.0, 8);
    let dir = tempfile::tempdir().unwrap();
    let d = diagnosed(&rig, &y, &pulsefit::backend::SharedBatch::Cpu, dir.path());
    eprintln!("{}", d.summary);
    assert!(
        d.tried.iter().all(|t| t.proposal.is_none()),
        "{:?}",
        d.tried.iter().map(|t| &t.effect).collect::<Vec<_>>()
    );
    assert!(d.suggestions.is_empty());
}

/// A catalog effect missing (mesh_am): still the catalog's name, not a proposal.
#[test]
fn a_missing_catalog_effect_keeps_its_name() {
    let rig = Rig {
        cfg: ModelConfig::default(),
        f_r: 17.5,
        base: BASE,
    };
    let cfg = &rig.cfg;
    let gen = parse_spec("rotation,mesh,mesh_am", cfg).unwrap();
    let v = preset_params(Preset::Healthy, rig.f_r, cfg.nl, cfg.m);
    let mut x = gen.defaults();
    gen.params.set_from_public(&mut x, &v);
    let y = synthesize(&gen, &x, FS, (3.0 * FS) as usize, NOISE, 9);
    let dir = tempfile::tempdir().unwrap();
    let d = diagnosed(&rig, &y, &pulsefit::backend::SharedBatch::Cpu, dir.path());
    eprintln!("{}", d.summary);
    let s = d.suggestions.first().expect("a suggestion");
    assert_eq!(s.effect, "mesh_am", "{}", d.summary);
    assert!(s.proposal.is_none());
}

/// A run-up (+15 % over 3 s, cubic) fitted with `speed_profile` but without the preset's AM
/// and FM: the residual lines in every order's swept skirt are the model's own misfit, not
/// clocks; diagnose names the catalog's mesh_am or mesh_fm and proposes no clock.
#[test]
fn a_run_up_gets_no_clock_proposal() {
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 13,
            ..ModelConfig::default()
        },
        f_r: 22.0,
        base: NOMINAL,
    };
    let text = r#"
[[effect]]
name = "runup"
terms = [ { target = "warp", formula = "c3 * t^3" } ]
params = [ { name = "c3", unit = "rev", default = 0.0 } ]
"#;
    let (y, _) = record(&rig, text, &[("c3", 0.1222)], 3.0, 25);
    let dir = tempfile::tempdir().unwrap();
    let cpu = pulsefit::backend::SharedBatch::Cpu;
    let d = diagnosed_as(&rig, "rotation,mesh,speed_profile", &y, &cpu, dir.path());
    eprintln!("{}", d.summary);
    for t in &d.tried {
        eprintln!("  {} ΔBIC {:.1} ({})", t.effect, t.delta_bic, t.evidence);
    }
    // a proposal that does not pay (ΔBIC ≥ 0) is not named; the crossings of the missing
    // sidebands' swept orders paid as clocks of 3–8 harmonics (ΔBIC −573, −230, −193)
    let clocks: Vec<&String> = d
        .suggestions
        .iter()
        .filter(|t| t.proposal.as_ref().is_some_and(|p| p.kind != "modulation"))
        .map(|t| &t.effect)
        .collect();
    assert!(clocks.is_empty(), "clocks named on a run-up: {clocks:?}");
    let s = d.suggestions.first().expect("a suggestion");
    assert!(
        ["mesh_am", "mesh_fm"].contains(&s.effect.as_str()) && s.proposal.is_none(),
        "best {}: {}",
        s.effect,
        d.summary
    );
}

/// A belt's AM at 0.58 f_r in the model, the preset's FM missing: the lines at
/// m f_z ± f_r ± 0.58 f_r are products of the belt with the missing FM, not a new
/// modulation at (1 ± 0.58) f_r; diagnose names mesh_fm.
#[test]
fn products_of_a_modelled_modulation_name_the_catalog_effect() {
    let rig = belt_am_rig();
    let belt = belt_am(0.58);
    let (y, _) = record(&rig, &belt, &BELT_AM_TRUTH, 3.0, 26);
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("belt.toml");
    std::fs::write(&f, &belt).unwrap();
    let spec = format!("rotation,mesh,{},mesh_am", f.display());
    let cpu = pulsefit::backend::SharedBatch::Cpu;
    let d = diagnosed_as(&rig, &spec, &y, &cpu, dir.path());
    eprintln!("{}", d.summary);
    for t in &d.tried {
        eprintln!("  {} ΔBIC {:.1} ({})", t.effect, t.delta_bic, t.evidence);
    }
    let f_r = rig.f_r;
    let products: Vec<f64> = d
        .tried
        .iter()
        .filter_map(|t| t.proposal.as_ref())
        .map(|p| p.spacing_hz / f_r)
        .filter(|q| [0.42, 1.58].iter().any(|r| (q - r).abs() < 0.01))
        .collect();
    assert!(
        products.is_empty(),
        "modulations proposed at products (1 ± 0.58) f_r: {products:?} (× f_r)"
    );
    let s = d.suggestions.first().expect("a suggestion");
    assert_eq!(s.effect, "mesh_fm", "{}", d.summary);
}

/// Two hidden effects the catalog lacks (a belt's PM at 0.62 f_r and mains hum at 49.97 Hz,
/// a 14-tooth pump at 18.33 Hz): `walk` from `rotation,mesh` adds both proposals, one a
/// step, and ends at the noise floor, on the CPU and the GPU screen.
#[test]
fn walk_reaches_the_floor_by_proposals_alone() {
    use pulsefit::app::{check_record, walk_record, FitRequest, Orders};
    use pulsefit::records::{Record, Unit};
    let rig = Rig {
        cfg: ModelConfig {
            teeth: 14,
            ..Default::default()
        },
        f_r: 1100.0 / 60.0,
        base: BASE,
    };
    let text = r#"
[[effect]]
name = "belt"
terms = [ { target = "phase", orders = [1, 6], formula = "{m} * beta_x * sin(order(r_x) + chi_x)" } ]
params = [
  { name = "beta_x", unit = "rad", default = 0.0 },
  { name = "r_x", unit = "1", default = 0.6 },
  { name = "chi_x", unit = "rad", default = 0.0 },
]

[[effect]]
name = "hum"
term = "g1 * cos(clock(f_h) + s1) + g3 * cos(3 * clock(f_h) + s3) + g5 * cos(5 * clock(f_h) + s5)"
params = [
  { name = "f_h", unit = "Hz", default = 50.0 },
  { name = "g1", unit = "Pa", default = 0.0 }, { name = "s1", unit = "rad", default = 0.0 },
  { name = "g3", unit = "Pa", default = 0.0 }, { name = "s3", unit = "rad", default = 0.0 },
  { name = "g5", unit = "Pa", default = 0.0 }, { name = "s5", unit = "rad", default = 0.0 },
]
"#;
    let truth = [
        ("beta_x", 0.06),
        ("r_x", 0.62),
        ("chi_x", 0.3),
        ("f_h", 49.97),
        ("g1", 700.0),
        ("g3", 1000.0),
        ("s3", 1.0),
        ("g5", 600.0),
    ];
    let (y, noise_rel) = record(&rig, text, &truth, 3.0, 10);
    for (name, screen) in backends() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = Record {
            path: dir.path().join("two.npy"),
            samples: y.clone(),
            fs: FS,
            unit: Unit::Pa,
            rpm: Some(rig.f_r * 60.0),
            teeth: Some(rig.cfg.teeth),
            tach: None,
            truth: None,
            warnings: vec![],
            nameplate: None,
        };
        check_record(&mut rec, Orders::default()).unwrap();
        let req = FitRequest {
            spec: BASE.into(),
            screen: Some(screen),
            ..Default::default()
        };
        let out = dir.path().join("walk");
        let w = walk_record(&rec, &out, &req, 6, &|l| eprintln!("{name}: {l}")).unwrap();
        let added: Vec<&str> = w.ledger.iter().filter_map(|e| e.added.as_deref()).collect();
        eprintln!("{name}: added {added:?}, stop {}", w.stop);
        assert!(
            added.len() >= 2
                && added.iter().any(|a| a.starts_with("mod_"))
                && added.iter().any(|a| a.starts_with("clock_")),
            "{name}: added {added:?}"
        );
        let bound = FLOOR_FACTOR * noise_rel;
        assert!(
            w.fit.rel_error <= bound,
            "{name}: walk ends at {:.4e} vs {bound:.4e}",
            w.fit.rel_error
        );
    }
}
