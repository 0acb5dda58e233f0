//! Gear trains from a model file's `[[mesh]]` tables (src/model/train.rs): the tables alone
//! are a complete model (each shaft's harmonics at its exact ratio, each mesh's carriers
//! and their once-per-turn modulation by the shafts that carry its gears, no `--teeth`).
//!
//! 1. A record drawn from the spur train's model is fitted from the nameplate speed to the
//!    noise floor, f_r and the other shafts' lines within 4 standard errors.
//! 2. The real PHM 2009 gearboxes (`shared/data/gear-vibration`, see its README): the
//!    shafts' once-per-turn index (the fit JSON's `shafts`) puts spur 2's chipped input
//!    pinion on the input shaft; the one-shaft model of spur 2 keeps the tachometer's speed
//!    instead of locking onto another shaft's lines; the train's fits of all seven records
//!    (ignored: minutes each) stay at the tachometer's speed. Skipped (with a message) when
//!    the data directory is missing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use pulsefit::app::{self, FitRequest};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::records::{LoadOptions, Record};
use pulsefit::synth::synthesize;

const SPUR: &str = "examples/spur_train.toml";
const HELICAL: &str = "examples/helical_train.toml";

fn example(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn spur_train_record_fitted_to_the_floor() {
    const FS: f64 = 20480.0;
    const NOISE: f64 = 0.02;
    let cfg = ModelConfig::default();
    let m = parse_spec(&example(SPUR), &cfg).unwrap();
    assert_eq!(m.config.teeth, 32, "the train sets z");
    let t = m.train.as_ref().unwrap();
    assert_eq!(t.shafts.len(), 3);
    let f_r = 29.9;
    // a healthy-looking gearbox: every line of the model, amplitudes falling with order
    let mut v = BTreeMap::new();
    v.insert("c0".to_string(), 0.0);
    v.insert("f_r".to_string(), f_r);
    v.insert("phi".to_string(), 0.4);
    let mut x = m.defaults();
    for (i, s) in m.params.specs.iter().enumerate() {
        let n = &s.name;
        let h = (i as f64 * 0.731).sin();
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
    let unknown = m.params.set_from_public(&mut x, &v);
    assert!(unknown.is_empty(), "{unknown:?}");
    let n = (4.0 * FS) as usize;
    let y = synthesize(&m, &x, FS, n, NOISE, 77);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let floor = NOISE * NOISE / var;

    let mut m1 = parse_spec(&example(SPUR), &cfg).unwrap();
    let opts = FitOptions {
        f_r_hint: f_r * 1.003,
        ..FitOptions::default()
    };
    let fit = fit_samples(&mut m1, &y, FS, &opts);
    let r = &fit.result;
    eprintln!(
        "train fit: rel {:.4e} (floor {floor:.4e}), {} parameters, {} iterations",
        r.rel_error,
        m1.n_params(),
        r.iterations
    );
    assert!(
        r.rel_error <= 1.10 * floor,
        "{:.4e} vs floor {floor:.4e}",
        r.rel_error
    );
    for k in [
        "f_r",
        "a_idler1",
        "a_output2",
        "am_idler1",
        "a_m2h1",
        "am_m2output1",
    ] {
        let (e, se, want) = (r.params[k], r.stderr[k], v[k]);
        eprintln!("{k} = {e} ± {se} (truth {want})");
        assert!(
            se > 0.0 && (e.abs() - want.abs()).abs() <= 4.0 * se,
            "{k} = {e} ± {se}, truth {want}"
        );
    }
}

fn data_dir() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        manifest.join("../shared/data/gear-vibration"),
        PathBuf::from("/work/shared/data/gear-vibration"),
    ]
    .into_iter()
    .find(|d| d.join("phm09_spur1_30hz_High_1.txt.gz").is_file())
}

fn load(case: &str) -> Record {
    let p = data_dir()
        .unwrap()
        .join(format!("phm09_{case}_30hz_High_1.txt.gz"));
    let opts = LoadOptions {
        unit: Some("V".into()),
        column: Some(0),
        tach_column: Some(2),
        tach_ppr: Some(10),
        fs: Some(66666.67),
        ..Default::default()
    };
    app::load_record(&p, &opts).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()))
}

/// Each shaft's once-per-turn index of a record (what the fit JSON's `shafts` carry), at
/// the tachometer's speed and the train's exact ratios.
fn shaft_index(case: &str, train: &str) -> BTreeMap<String, f64> {
    let rec = load(case);
    let m = parse_spec(&example(train), &ModelConfig::default()).unwrap();
    let f_r = rec.tach.as_ref().unwrap().f_r;
    let idx: BTreeMap<String, f64> =
        pulsefit::report::shaft_indices(&rec.samples, rec.fs, f_r, m.train.as_ref().unwrap())
            .into_iter()
            .map(|s| (s.name, s.once_per_turn_index))
            .collect();
    eprintln!("{case}: f_r {f_r:.5} Hz (tachometer), once-per-turn index by shaft {idx:.1?}");
    idx
}

/// Spur 2's chipped input pinion: against its control (spur 3: the 48T eccentric alone) and
/// the healthy box, the input shaft's index rises most, and by over 1.5×. (The broken output
/// gear of spur 4 and the damaged helical idler gears are not located by this index: theirs
/// fall against the healthy box; BENCHMARKS.md has the figures.)
#[test]
fn phm_chipped_pinion_stands_out_on_the_input_shaft() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found (../shared/data/gear-vibration or /work/shared/data/gear-vibration)");
        return;
    }
    let s1 = shaft_index("spur1", SPUR);
    let s2 = shaft_index("spur2", SPUR);
    let s3 = shaft_index("spur3", SPUR);
    assert!(
        s2["input"] > 1.5 * s3["input"].max(s1["input"]),
        "spur input {s1:?} {s2:?} {s3:?}"
    );
    let rise = |k: &str| s2[k] / s3[k];
    let top = ["input", "idler", "output"]
        .into_iter()
        .max_by(|a, b| rise(a).total_cmp(&rise(b)))
        .unwrap();
    assert_eq!(top, "input", "spur 2 against spur 3: {s2:?} {s3:?}");
}

/// The train's fit of every PHM record (minutes each on 2 cores: run by hand, figures in
/// BENCHMARKS.md): energy explained against the one-shaft model, f_r against the
/// tachometer, the JSON's `shafts`.
#[test]
#[ignore]
fn phm_train_fits_explain_more() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found");
        return;
    }
    for (case, train) in [
        ("spur1", SPUR),
        ("spur2", SPUR),
        ("spur3", SPUR),
        ("spur4", SPUR),
        ("helical1", HELICAL),
        ("helical2", HELICAL),
        ("helical5", HELICAL),
    ] {
        let rec = load(case);
        let tach = rec.tach.as_ref().unwrap().f_r;
        let req = FitRequest {
            spec: example(train),
            ..Default::default()
        };
        let (_, out) = app::fit_record(&rec, &req).unwrap_or_else(|e| panic!("{case}: {e:#}"));
        let r = out.result;
        eprintln!(
            "{case}: the train explains {:.1} % ({} s), f_r {:.5} Hz (tach {tach:.5} Hz), shafts {:?}",
            100.0 * (1.0 - r.rel_error),
            r.seconds.round(),
            r.params["f_r"],
            r.shafts
        );
        assert!(r.j.is_finite());
        assert!(
            (r.params["f_r"] / tach - 1.0).abs() <= 0.005,
            "{case}: f_r off the tachometer"
        );
        assert_eq!(r.shafts.len(), 3);
    }
}

/// Spur 2 with the one-shaft model: its strongest lines pull f_r 1 % off the tachometer
/// (another shaft's), where the model explains a few percent of the record; the
/// tachometer is kept, within its band, and the fit says why.
#[test]
fn phm_one_shaft_model_keeps_the_tachometer() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found (../shared/data/gear-vibration or /work/shared/data/gear-vibration)");
        return;
    }
    let mut rec = load("spur2");
    rec.teeth = Some(32);
    let tach = rec.tach.as_ref().unwrap().f_r;
    let req = FitRequest {
        spec: "rotation,mesh".into(),
        ..Default::default()
    };
    let (_, out) = app::fit_record(&rec, &req).unwrap();
    let r = &out.result;
    eprintln!(
        "spur2 one shaft: f_r {:.5} Hz (tach {tach:.5} Hz), warnings {:?}",
        r.params["f_r"], r.warnings
    );
    assert!(r.j.is_finite());
    assert!(
        (r.params["f_r"] / tach - 1.0).abs() <= 0.005,
        "f_r {} vs tach {tach}",
        r.params["f_r"]
    );
    assert!(
        r.warnings.iter().all(|w| !w.contains("overruled"))
            && r.warnings.iter().any(|w| w.contains("tachometer kept")),
        "{:?}",
        r.warnings
    );
}
