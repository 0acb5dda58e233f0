//! No nameplate needed (issue 26 item 4): the shaft speed f_r and the tooth count z read from
//! the record alone (`spectrum::detect_nameplate`, through `app::check_record`).
//!
//! - the detector on line sets built by hand: the classic ambiguities (odd orders absent:
//!   2 f_r wins and says why f_r/2 lost; a mesh line without rotational lines or sidebands is
//!   not sure; given z it is), pure noise;
//! - random Eq. 12 records (`pulsefit::synth`; tooth counts 7–23, speeds 5–60 Hz, SNR 0–20 dB
//!   of overall signal-to-noise power, with and without AM, FM and breakage, f_s 5–12 kHz,
//!   1–2 s; fixed seeds) fitted with no speed and no tooth count: the right z and f_r within
//!   4 of the fit's own standard errors on ≥ 95 % of them (counted and asserted); a bigger
//!   run is `#[ignore]`d (its result in docs/INTERFACE.md);
//! - the CLI: `spectrum` and `fit` of a record without a nameplate succeed and print the
//!   detection line; the fit JSON's `nameplate` gives z (exact) and f_r (within 4 of its
//!   standard errors), the margin, the runner-up and which values were given (absent when
//!   all were); a record of pure noise is refused (exit 2) with a clear message;
//! - a gear train's model file gives z: a spur-train record fitted with no `--rpm` and no
//!   `--teeth` is searched for f_r alone and the fit's f_r is within 4 SE of the truth.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use pulsefit::app::{self, FitRequest, Orders};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::records::{Record, Unit};
use pulsefit::spectrum::{detect_nameplate, NameplateSearch};
use pulsefit::synth::synthesize;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

fn tone_sum(fs: f64, n: usize, lines: &[(f64, f64)], noise: f64, seed: u64) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let nd = Normal::new(0.0, noise.max(1e-300)).unwrap();
    (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            lines
                .iter()
                .enumerate()
                .map(|(i, &(f, a))| a * (std::f64::consts::TAU * f * t + i as f64).cos())
                .sum::<f64>()
                + if noise > 0.0 {
                    nd.sample(&mut rng)
                } else {
                    0.0
                }
        })
        .collect()
}

/// Rotational orders 1..6 of 17.5 Hz and mesh lines of z = 12 with ± f_r sidebands.
#[test]
fn healthy_comb_found() {
    let (f_r, z) = (17.5, 12u32);
    let mut lines: Vec<(f64, f64)> = (1..=6).map(|n| (n as f64 * f_r, 1.0 / n as f64)).collect();
    for m in 1..=4 {
        let c = m as f64 * z as f64 * f_r;
        lines.push((c, 5.0 / m as f64));
        lines.push((c - f_r, 0.3 / m as f64));
        lines.push((c + f_r, 0.25 / m as f64));
    }
    let x = tone_sum(10000.0, 20000, &lines, 0.5, 1);
    let np = detect_nameplate(&x, 10000.0, &NameplateSearch::default()).unwrap();
    eprintln!("{}", np.line());
    assert_eq!(np.teeth, z, "{}", np.line());
    assert!((np.f_r - f_r).abs() < 1e-3, "{}", np.line());
    assert!(np.sure, "{}", np.line());
    assert!(np.margin >= 2.0, "{}", np.line());
}

/// Only even orders of 8.75 Hz carry power (and the sidebands sit at ± 17.5 Hz): the record
/// says f_r = 17.5 Hz, z = 12, and the runner-up f_r = 8.75 Hz, z = 24 lost on its odd orders.
#[test]
fn odd_orders_decide_the_speed() {
    let f_r = 8.75;
    let mut lines: Vec<(f64, f64)> = [2, 4, 6, 8]
        .iter()
        .map(|&n| (n as f64 * f_r, 1.0))
        .collect();
    let fz = 24.0 * f_r;
    lines.push((fz, 5.0));
    lines.push((fz - 2.0 * f_r, 0.3));
    lines.push((fz + 2.0 * f_r, 0.3));
    lines.push((2.0 * fz, 2.0));
    let x = tone_sum(8000.0, 16000, &lines, 0.3, 2);
    let np = detect_nameplate(&x, 8000.0, &NameplateSearch::default()).unwrap();
    eprintln!("{}", np.line());
    assert_eq!(np.teeth, 12, "{}", np.line());
    assert!((np.f_r - 17.5).abs() < 1e-2, "{}", np.line());
    let halves = np
        .candidates
        .iter()
        .find(|c| c.teeth == 24 && (c.f_r - 8.75).abs() < 0.01)
        .unwrap_or_else(|| panic!("f_r/2 not among the candidates: {}", np.candidates_text()));
    assert!(halves.why.contains("odd orders"), "{}", halves.why);
    assert!(np.sure, "{}", np.line());
}

/// A 2z hypothesis loses when the odd mesh orders carry power; z/2 loses on its empty carriers.
#[test]
fn odd_mesh_orders_decide_the_tooth_count() {
    let (f_r, z) = (20.0, 9u32);
    let mut lines: Vec<(f64, f64)> = (1..=4).map(|n| (n as f64 * f_r, 0.5)).collect();
    for m in 1..=4 {
        let c = m as f64 * z as f64 * f_r;
        lines.push((c, 4.0 / m as f64));
        lines.push((c + f_r, 0.2));
        lines.push((c - f_r, 0.2));
    }
    let x = tone_sum(6000.0, 9000, &lines, 0.4, 5);
    let np = detect_nameplate(&x, 6000.0, &NameplateSearch::default()).unwrap();
    eprintln!("{}", np.line());
    assert_eq!(np.teeth, z, "{}", np.line());
    assert!((np.f_r - f_r).abs() < 1e-2, "{}", np.line());
    assert!(np.sure, "{}", np.line());
}

/// Mesh lines alone: nothing gives f_r, the detection is not sure; with z given it is.
#[test]
fn mesh_without_rotation_is_not_sure() {
    let lines: Vec<(f64, f64)> = (1..=3)
        .map(|m| (m as f64 * 210.0, 5.0 / m as f64))
        .collect();
    let x = tone_sum(8000.0, 16000, &lines, 0.3, 3);
    let np = detect_nameplate(&x, 8000.0, &NameplateSearch::default()).unwrap();
    eprintln!("{}", np.line());
    assert!(!np.sure, "{}", np.line());
    assert!(np.doubt.contains("no rotational lines"), "{}", np.doubt);
    let np = detect_nameplate(&x, 8000.0, &NameplateSearch::knowing(None, Some(12))).unwrap();
    assert!(np.sure, "{}", np.line());
    assert!((np.f_r - 17.5).abs() < 1e-3, "{}", np.line());
}

/// Pure noise: no structure (or none sure).
#[test]
fn noise_has_no_nameplate() {
    for seed in 0..4 {
        let x = tone_sum(8000.0, 16000, &[], 1.0, 40 + seed);
        let np = detect_nameplate(&x, 8000.0, &NameplateSearch::default());
        assert!(
            np.as_ref().is_none_or(|n| !n.sure),
            "{:?}",
            np.map(|n| n.line())
        );
    }
}

/// One random Eq. 12 record and its truth.
struct Draw {
    f_r: f64,
    z: u32,
    fs: f64,
    m: usize,
    snr_db: f64,
    effects: Vec<&'static str>,
    y: Vec<f64>,
}

fn draw(rng: &mut rand::rngs::StdRng, seed: u64, secs: (f64, f64), fs: (f64, f64)) -> Draw {
    let f_r: f64 = rng.gen_range(5.0..60.0);
    let z: u32 = rng.gen_range(7..=23);
    let fs: f64 = (rng.gen_range(fs.0..fs.1) / 100.0).round() * 100.0;
    let secs: f64 = rng.gen_range(secs.0..secs.1);
    let snr_db: f64 = rng.gen_range(0.0..20.0);
    let (am, fm, brk) = (rng.gen_bool(0.5), rng.gen_bool(0.5), rng.gen_bool(0.3));
    // mesh orders whose third sidebands stay below 0.45 f_s (no aliasing)
    let m = (1..=6usize)
        .take_while(|&m| (m as f64 * z as f64 + 3.0) * f_r < 0.45 * fs)
        .count()
        .max(1);
    let mut effects = vec!["rotation", "mesh"];
    if am {
        effects.push("mesh_am");
    }
    if fm {
        effects.push("mesh_fm");
    }
    if brk {
        effects.extend(["breakage_shift", "breakage_pulse"]);
    }
    let cfg = ModelConfig {
        teeth: z,
        nl: 6,
        m,
        m_high: 10,
    };
    let model = Model::new(&effects, cfg).unwrap();
    let mut x = model.defaults();
    let mut p = BTreeMap::new();
    let a1: f64 = 2e4 * rng.gen_range(0.5..2.0);
    let decay: f64 = rng.gen_range(0.8..1.5);
    let rot: f64 = rng.gen_range(0.1..0.4);
    p.insert("c0".to_string(), rng.gen_range(1e5..8e5));
    p.insert("f_r".to_string(), f_r);
    p.insert("phi".to_string(), rng.gen_range(-3.0..3.0));
    for n in 1..=6 {
        p.insert(format!("a_l{n}"), a1 * rot / (n as f64).powf(0.8));
        p.insert(format!("psi{n}"), rng.gen_range(-3.0..3.0));
    }
    let k_m: f64 = rng.gen_range(0.01..0.09);
    for k in 1..=m {
        let a = a1 / (k as f64).powf(decay);
        p.insert(format!("a_h{k}"), a);
        p.insert(format!("zeta{k}"), rng.gen_range(-3.0..3.0));
        p.insert(format!("am{k}"), rng.gen_range(0.04..0.15) * a);
        p.insert(format!("beta{k}"), rng.gen_range(0.02..0.06) * k as f64);
        p.insert(format!("k_km{k}"), rng.gen_range(0.05..0.15) * a / k_m);
    }
    p.insert("k_m".to_string(), k_m);
    p.insert("theta_b".to_string(), rng.gen_range(-3.0..3.0));
    p.insert("kappa_b".to_string(), rng.gen_range(4.0..12.0));
    p.retain(|k, _| model.params.index(k).is_some());
    let unknown = model.params.set_from_public(&mut x, &p);
    assert!(unknown.is_empty(), "{unknown:?}");
    let n = (secs * fs) as usize;
    let clean = synthesize(&model, &x, fs, n, 0.0, seed);
    let mean = clean.iter().sum::<f64>() / n as f64;
    let var = clean.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    let sigma = (var / 10f64.powf(snr_db / 10.0)).sqrt();
    let y = synthesize(&model, &x, fs, n, sigma, seed);
    Draw {
        f_r,
        z,
        fs,
        m,
        snr_db,
        effects,
        y,
    }
}

/// Fit `count` random records with no speed and no tooth count; returns (right, count).
fn random_fits(count: usize, seed0: u64, secs: (f64, f64)) -> (usize, usize) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed0);
    let mut right = 0;
    for i in 0..count {
        let d = draw(&mut rng, seed0 + i as u64, secs, (5000.0, 12000.0));
        let mut rec = Record {
            path: PathBuf::from(format!("random{i}.npy")),
            samples: d.y.clone(),
            fs: d.fs,
            unit: Unit::Pa,
            rpm: None,
            teeth: None,
            tach: None,
            truth: None,
            warnings: Vec::new(),
            nameplate: None,
        };
        let what = format!(
            "#{i}: f_r {:.4} Hz, z {}, f_s {} Hz, {:.2} s, SNR {:.1} dB, M {}, {}",
            d.f_r,
            d.z,
            d.fs,
            d.y.len() as f64 / d.fs,
            d.snr_db,
            d.m,
            d.effects.join(",")
        );
        let orders = Orders {
            nl: 6,
            m: d.m,
            m_high: 10,
        };
        let out = app::check_record(&mut rec, orders).and_then(|_| {
            let req = FitRequest::new(&d.effects.join(","), &[], orders);
            app::fit_record(&rec, &req)
        });
        match out {
            Err(e) => eprintln!("{what}: REFUSED: {e}"),
            Ok((_, o)) => {
                let r = &o.result;
                let (f, se) = (r.params["f_r"], r.stderr["f_r"]);
                let z = rec.teeth.unwrap();
                let ok = z == d.z && (f - d.f_r).abs() <= 4.0 * se;
                right += ok as usize;
                eprintln!(
                    "{what}: {} z {z}, f_r {f:.6} ± {se:.1e} ({:+.1} SE){}",
                    if ok { "ok" } else { "WRONG" },
                    (f - d.f_r) / se,
                    app::nameplate_note(&rec)
                        .map(|l| format!(" [{l}]"))
                        .unwrap_or_default()
                );
            }
        }
    }
    eprintln!("random records: {right} of {count} right (z, and f_r within 4 SE)");
    (right, count)
}

/// The CI run: 40 records of 1–2 s; ≥ 95 % right.
#[test]
fn random_records_fitted_without_nameplate() {
    let (right, count) = random_fits(40, 26_004, (1.0, 2.0));
    assert!(
        right as f64 >= 0.95 * count as f64,
        "{right} of {count} right: below 95 %"
    );
}

/// The bigger run: 300 records of 1–4 s (`cargo test --release --test no_nameplate -- --ignored`).
#[test]
#[ignore]
fn random_records_fitted_without_nameplate_large() {
    let (right, count) = random_fits(300, 926_004, (1.0, 4.0));
    assert!(
        right as f64 >= 0.95 * count as f64,
        "{right} of {count} right: below 95 %"
    );
}

/// Detection alone (no fit) on 200 random records of 1–2 s: z right and f_r within 0.5 %.
#[test]
fn random_records_detected() {
    detected(200, 77, (1.0, 2.0), (5000.0, 12000.0));
}

/// Detection alone on 40 long records (10–30 s, f_s 5–50 kHz; `-- --ignored`).
#[test]
#[ignore]
fn random_long_records_detected() {
    detected(40, 78, (10.0, 30.0), (5000.0, 50000.0));
}

fn detected(count: usize, seed: u64, secs: (f64, f64), fs: (f64, f64)) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut right = 0;
    for i in 0..count {
        let d = draw(&mut rng, 5000 + i as u64, secs, fs);
        let np = detect_nameplate(&d.y, d.fs, &NameplateSearch::default());
        let ok = np
            .as_ref()
            .is_some_and(|n| n.sure && n.teeth == d.z && (n.f_r - d.f_r).abs() < 0.005 * d.f_r);
        right += ok as usize;
        if !ok {
            eprintln!(
                "#{i}: f_r {:.4} z {} fs {} SNR {:.1} dB {}: {}",
                d.f_r,
                d.z,
                d.fs,
                d.snr_db,
                d.effects.join(","),
                np.map(|n| format!("{} | {}", n.line(), n.doubt))
                    .unwrap_or_else(|| "none".into())
            );
        }
    }
    eprintln!("detection: {right} of {count} right");
    assert!(right as f64 >= 0.95 * count as f64, "{right} of {count}");
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pulsefit"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let o = bin().args(args).output().expect("run pulsefit");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `spectrum` and `fit` of a record with no nameplate (no sidecar, no --rpm/--teeth) go on
/// and print the detection line; pure noise is refused naming what to pass.
#[test]
fn cli_without_nameplate() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    // a record of known truth: 1050 rpm, z = 12, healthy nominal model, 2 s at 8 kHz
    let cfg = ModelConfig {
        teeth: 12,
        nl: 6,
        m: 2,
        m_high: 10,
    };
    let (model, x) =
        pulsefit::synth::preset_model(pulsefit::synth::Preset::Healthy, 17.5, cfg).unwrap();
    let y = synthesize(&model, &x, 8000.0, 16000, 1000.0, rng.gen());
    let rec = dir.path().join("plate.npy");
    pulsefit::records::write_npy_f64(&rec, &y).unwrap();
    let rec_s = rec.to_string_lossy().into_owned();
    let out = dir.path().join("out").to_string_lossy().into_owned();
    let json = dir.path().join("spec.json").to_string_lossy().into_owned();
    let (code, stdout, stderr) = run(&[
        "spectrum", &rec_s, "--fs", "8000", "--m", "2", "--out", &out, "--json", &json,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let detected = |stderr: &str| -> f64 {
        let i = stderr
            .find("no nameplate: from the record f_r = ")
            .expect("the detection line")
            + 36;
        stderr[i..]
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!((detected(&stderr) - 17.5).abs() < 0.01, "{stderr}");
    assert!(stderr.contains("z = 12"), "{stderr}");
    assert!(
        stdout.contains("shaft speed f_r = 17.49") || stdout.contains("shaft speed f_r = 17.50"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["nameplate"]["source"], "record");
    assert_eq!(v["teeth"], 12);
    assert!((v["f_r"].as_f64().unwrap() - 17.5).abs() < 1e-3, "{v}");
    let fit_json = dir.path().join("fit.json").to_string_lossy().into_owned();
    let (code, stdout, stderr) = run(&[
        "fit",
        &rec_s,
        "--fs",
        "8000",
        "--m",
        "2",
        "--backend",
        "cpu",
        "--json",
        &fit_json,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("no nameplate: from the record"), "{stderr}");
    assert!(stdout.contains("f_r"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fit_json).unwrap()).unwrap();
    let f = v["params"]["f_r"].as_f64().unwrap();
    let se = v["stderr"]["f_r"].as_f64().unwrap();
    assert!((f - 17.5).abs() < 4.0 * se, "f_r {f} ± {se}");
    assert!(
        v["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().starts_with("no nameplate")),
        "{v}"
    );
    // the fit JSON's `nameplate`: what was detected, how sure, the runner-up, what was given
    let np = &v["nameplate"];
    eprintln!("fit JSON nameplate: {np}");
    assert_eq!(np["source"], "record", "{np}");
    assert_eq!(np["f_r_from"], "record", "{np}");
    assert_eq!(np["teeth_from"], "record", "{np}");
    assert_eq!(np["teeth"], 12, "{np}");
    assert_eq!(v["teeth"], 12, "{v}");
    let (nf, nse) = (
        np["f_r"].as_f64().unwrap(),
        np["f_r_stderr"].as_f64().unwrap(),
    );
    assert!(
        nse > 0.0 && (nf - 17.5).abs() <= 4.0 * nse,
        "detected f_r {nf} ± {nse}"
    );
    assert!(np["sure"].as_bool().unwrap(), "{np}");
    let margin = np["margin"].as_f64().unwrap();
    assert!(margin >= np["sure_margin"].as_f64().unwrap(), "{np}");
    assert!(np["score"].as_f64().unwrap() > margin, "{np}");
    let ru = &np["runner_up"];
    assert!(
        ru["teeth"].as_u64().is_some() && ru["f_r"].as_f64().is_some(),
        "{np}"
    );
    assert!(
        ru["teeth"] != 12 || (ru["f_r"].as_f64().unwrap() - 17.5).abs() > 0.01 * 17.5,
        "the runner-up is another answer: {np}"
    );
    assert!(!ru["why"].as_str().unwrap().is_empty(), "{np}");
    // the diagnosis JSON carries it too
    let diag = dir.path().join("diag.json").to_string_lossy().into_owned();
    let (code, _, stderr) = run(&[
        "diagnose",
        &rec_s,
        "--fs",
        "8000",
        "--m",
        "2",
        "--backend",
        "cpu",
        "--from",
        &fit_json,
        "--json",
        &diag,
        "--proposals",
        &out,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&diag).unwrap()).unwrap();
    assert_eq!(d["nameplate"]["teeth"], 12, "{d}");
    assert_eq!(d["nameplate"]["f_r"], np["f_r"], "{d}");
    // the JSON reads back as a fit (`--from`, `--reference`); then z given, f_r detected
    let fit2 = dir.path().join("fit2.json").to_string_lossy().into_owned();
    let (code, _, stderr) = run(&[
        "fit",
        &rec_s,
        "--fs",
        "8000",
        "--m",
        "2",
        "--teeth",
        "12",
        "--backend",
        "cpu",
        "--from",
        &fit_json,
        "--json",
        &fit2,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fit2).unwrap()).unwrap();
    assert_eq!(v2["nameplate"]["f_r_from"], "record", "{v2}");
    assert_eq!(v2["nameplate"]["teeth_from"], "given", "{v2}");
    assert_eq!(v2["nameplate"]["teeth"], 12, "{v2}");
    // everything given: no detection, no `nameplate`
    let (code, _, stderr) = run(&[
        "fit",
        &rec_s,
        "--fs",
        "8000",
        "--m",
        "2",
        "--teeth",
        "12",
        "--rpm",
        "1050",
        "--backend",
        "cpu",
        "--from",
        &fit_json,
        "--json",
        &fit2,
        "--force",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(!stderr.contains("no nameplate"), "{stderr}");
    let v2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fit2).unwrap()).unwrap();
    assert!(v2.get("nameplate").is_none(), "{v2}");
    // the search narrowed by the user: said in the line; a bad range is refused
    let (code, _, stderr) = run(&[
        "spectrum",
        &rec_s,
        "--fs",
        "8000",
        "--m",
        "2",
        "--out",
        &out,
        "--force",
        "--speed-range",
        "15:20",
        "--teeth-range",
        "10:14",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.contains("z = 12") && stderr.contains("searched f_r 15.0000–20.0000 Hz, z 10–14"),
        "{stderr}"
    );
    let (code, _, stderr) = run(&[
        "spectrum",
        &rec_s,
        "--fs",
        "8000",
        "--out",
        &out,
        "--force",
        "--speed-range",
        "20:15",
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--speed-range"), "{stderr}");
    // pure noise: refused (exit 2), the message says so and asks for the nameplate
    let noise: Vec<f64> = tone_sum(8000.0, 16000, &[], 1000.0, 12);
    let nrec = dir.path().join("noise.npy");
    pulsefit::records::write_npy_f64(&nrec, &noise).unwrap();
    let nrec_s = nrec.to_string_lossy().into_owned();
    for args in [
        vec!["spectrum", &nrec_s, "--fs", "8000", "--out", &out],
        vec!["fit", &nrec_s, "--fs", "8000", "--backend", "cpu"],
    ] {
        let cmd = args[0];
        let (code, _, stderr) = run(&args);
        assert_eq!(code, 2, "{cmd}: {stderr}");
        assert!(
            stderr.contains("shaft speed and tooth count unknown")
                && stderr.contains("pass --teeth"),
            "{cmd}: {stderr}"
        );
        assert_eq!(
            stderr.lines().filter(|l| l.starts_with("error:")).count(),
            1,
            "{stderr}"
        );
    }
}

/// A gear train's model file gives z: a record of the spur train (`examples/spur_train.toml`,
/// three shafts, z = 32 on the input shaft), fitted with no `--rpm` and no `--teeth`, is
/// searched for the speed alone (the JSON says z came from the train) and f_r lands within
/// 4 standard errors of the truth.
#[test]
fn train_gives_the_tooth_count() {
    const FS: f64 = 20480.0;
    const NOISE: f64 = 0.02;
    let f_r = 29.9;
    let train = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/spur_train.toml");
    let m = pulsefit::model::spec::parse_spec(train, &ModelConfig::default()).unwrap();
    assert_eq!(m.config.teeth, 32);
    // as tests/gear_train.rs: every line of the model, amplitudes falling with order
    let mut v = BTreeMap::new();
    v.insert("c0".to_string(), 0.0);
    v.insert("f_r".to_string(), f_r);
    v.insert("phi".to_string(), 0.4);
    for (i, s) in m.params.specs.iter().enumerate() {
        let h = (i as f64 * 0.731).sin();
        let n = &s.name;
        let val = if s.unit == "rad" {
            2.5 * h
        } else if n.starts_with("a_h") || n.starts_with("a_m") {
            0.5 / (1.0 + i as f64 * 0.02)
        } else if n.starts_with("a_") {
            0.08 * (1.0 + 0.5 * h)
        } else if n.starts_with("am") {
            0.03 * (1.0 + 0.5 * h)
        } else {
            continue;
        };
        v.entry(n.clone()).or_insert(val);
    }
    let mut x = m.defaults();
    let unknown = m.params.set_from_public(&mut x, &v);
    assert!(unknown.is_empty(), "{unknown:?}");
    let y = synthesize(&m, &x, FS, (2.0 * FS) as usize, NOISE, 78);
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("train.npy");
    pulsefit::records::write_npy_f64(&rec, &y).unwrap();
    let json = dir.path().join("train.json");
    let (rec_s, json_s) = (rec.to_string_lossy(), json.to_string_lossy());
    let (code, _, stderr) = run(&[
        "fit",
        &rec_s,
        "--fs",
        "20480",
        "--unit",
        "V",
        "--model",
        train,
        "--backend",
        "cpu",
        "--json",
        &json_s,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let np = &v["nameplate"];
    eprintln!("train fit: rel error {}, nameplate {np}", v["rel_error"]);
    assert_eq!(np["teeth_from"], "train", "{np}");
    assert_eq!(np["f_r_from"], "record", "{np}");
    assert_eq!(np["teeth"], 32, "{np}");
    assert_eq!(v["teeth"], 32, "{v}");
    assert!(stderr.contains("z = 32 (given)"), "{stderr}");
    let (f, se) = (
        v["params"]["f_r"].as_f64().unwrap(),
        v["stderr"]["f_r"].as_f64().unwrap(),
    );
    assert!(
        se > 0.0 && (f - f_r).abs() <= 4.0 * se,
        "f_r {f} ± {se}, truth {f_r}"
    );
    let (nf, nse) = (
        np["f_r"].as_f64().unwrap(),
        np["f_r_stderr"].as_f64().unwrap(),
    );
    assert!(
        nse > 0.0 && (nf - f_r).abs() <= 4.0 * nse,
        "detected f_r {nf} ± {nse}, truth {f_r}"
    );
}
