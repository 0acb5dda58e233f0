//! Gear trains from a model file's `[[mesh]]` tables (src/model/train.rs): the tables alone
//! are a complete model (each shaft's harmonics at its exact ratio, each mesh's carriers
//! and their once-per-turn modulation by the shafts that carry its gears, no `--teeth`).
//!
//! 1. A record drawn from the spur train's model is fitted from the nameplate speed to the
//!    noise floor, f_r and the other shafts' lines within 4 standard errors.
//! 2. The real PHM 2009 gearboxes (`shared/data/gear-vibration`, see its README): the fit
//!    JSON's `shafts` locate the documented faults (spur 2's chipped input pinion, spur 4's
//!    broken output gear, helical 2's and 5's damaged idler gear) against the healthy and
//!    control records, and the train explains more of spur 1's energy than the one-shaft
//!    model. Skipped (with a message) when the data directory is missing.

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
    assert!(r.rel_error <= 1.10 * floor, "{:.4e} vs floor {floor:.4e}", r.rel_error);
    for k in ["f_r", "a_idler1", "a_output2", "am_idler1", "a_m2h1", "am_m2output1"] {
        let (e, se, want) = (r.params[k], r.stderr[k], v[k]);
        eprintln!("{k} = {e} ± {se} (truth {want})");
        assert!(se > 0.0 && (e.abs() - want.abs()).abs() <= 4.0 * se, "{k} = {e} ± {se}, truth {want}");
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

/// Each shaft's once-per-turn index (fit JSON `shafts`) of a record fitted with its train.
fn shaft_index(case: &str, train: &str) -> (BTreeMap<String, f64>, f64) {
    let rec = load(case);
    let req = FitRequest {
        spec: example(train),
        ..Default::default()
    };
    let (_, out) = app::fit_record(&rec, &req).unwrap_or_else(|e| panic!("{case}: {e:#}"));
    let r = out.result;
    let idx: BTreeMap<String, f64> = r
        .shafts
        .iter()
        .map(|s| (s.name.clone(), s.once_per_turn_index))
        .collect();
    eprintln!(
        "{case}: explained {:.1} %, f_r {:.5} Hz (tach {:.5} Hz), shafts {:?}",
        100.0 * (1.0 - r.rel_error),
        r.params["f_r"],
        rec.tach.as_ref().map_or(f64::NAN, |t| t.f_r),
        r.shafts
    );
    (idx, r.rel_error)
}

#[test]
fn phm_faults_stand_out_on_their_shafts() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found (../shared/data/gear-vibration or /work/shared/data/gear-vibration)");
        return;
    }
    let (s1, rel1) = shaft_index("spur1", SPUR);
    let (s2, _) = shaft_index("spur2", SPUR);
    let (s3, _) = shaft_index("spur3", SPUR);
    let (s4, _) = shaft_index("spur4", SPUR);
    // the chipped input pinion (spur 2) against its control (spur 3, the 48T eccentric
    // alone) and the healthy box; the broken output gear (spur 4) likewise
    assert!(s2["input"] > 1.5 * s3["input"].max(s1["input"]), "spur input {s1:?} {s2:?} {s3:?}");
    assert!(s4["output"] > 1.5 * s3["output"].max(s1["output"]), "spur output {s1:?} {s3:?} {s4:?}");
    let (h1, _) = shaft_index("helical1", HELICAL);
    let (h2, _) = shaft_index("helical2", HELICAL);
    let (h5, _) = shaft_index("helical5", HELICAL);
    assert!(h2["idler"] > 1.5 * h1["idler"], "helical idler {h1:?} {h2:?}");
    assert!(h5["idler"] > 1.5 * h1["idler"], "helical idler {h1:?} {h5:?}");
    // the train explains more of the healthy spur box than the one-shaft model
    let rec = load("spur1");
    let mut one = FitRequest {
        spec: "rotation,mesh".into(),
        ..Default::default()
    };
    one.spec = "rotation,mesh".into();
    let mut rec32 = rec.clone();
    rec32.teeth = Some(32);
    let (_, o) = app::fit_record(&rec32, &one).unwrap();
    eprintln!(
        "spur1: one shaft explains {:.1} %, the train {:.1} %",
        100.0 * (1.0 - o.result.rel_error),
        100.0 * (1.0 - rel1)
    );
    assert!(rel1 < o.result.rel_error - 0.02, "train {rel1} vs one shaft {}", o.result.rel_error);
}
