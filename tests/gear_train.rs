//! Gear trains from a model file's `[[mesh]]` tables (src/model/train.rs): the tables alone
//! are a complete model (each shaft's harmonics at its exact ratio, each mesh's carriers
//! and their once-per-turn modulation by the shafts that carry its gears, no `--teeth`).
//!
//! 1. A record drawn from the spur train's model is fitted from the nameplate speed to the
//!    noise floor, f_r and the other shafts' lines within 4 standard errors.
//! 2. The error budget by shaft and mesh (the fit JSON's `train_budget`): on a short record
//!    where one shaft alone modulates a mesh strongly and one mesh's carriers dominate, the
//!    fit's shares match those of the true parameters and the parts add up.
//! 3. The real PHM 2009 gearboxes (`shared/data/gear-vibration`, see its README): the
//!    shafts' once-per-turn index and their synchronous averages' gear kurtosis (the fit
//!    JSON's `shafts`) put spur 2's chipped input pinion on the input shaft; the one-shaft model of spur 2 keeps the tachometer's speed
//!    instead of locking onto another shaft's lines; the train's fits of all seven records
//!    (ignored: minutes each) stay at the tachometer's speed. Skipped (with a message) when
//!    the data directory is missing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use pulsefit::app::{self, FitRequest, Orders};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::records::{LoadOptions, Record, Unit};
use pulsefit::report::{write_report, ReportInput};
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

/// The budget by shaft and mesh on a 2 s record of the spur train (NL = M = 3): the idler
/// alone modulates mesh 1 strongly (am_idler 0.25 against 0.01 for the other shafts'
/// modulation) and mesh 2's carriers are 3× mesh 1's. Fitted from the nameplate speed, the
/// shares agree with the budget of the true parameters on the same record (3 % relative for
/// parts above 0.1 % of the record, else 3e-5 absolute: a 0.01 Pa line's share moves by its
/// amplitude's standard error), the strong parts are attributed to the idler and to mesh 2,
/// and both views add up (model parts to the explained energy, residual bins to J, 1e-9).
#[test]
fn train_budget_by_shaft_and_mesh() {
    const FS: f64 = 8192.0;
    const NOISE: f64 = 0.02;
    let orders = Orders {
        nl: 3,
        m: 3,
        m_high: 10,
    };
    let cfg = ModelConfig {
        nl: 3,
        m: 3,
        ..ModelConfig::default()
    };
    let m = parse_spec(&example(SPUR), &cfg).unwrap();
    let f_r = 29.9;
    let mut v = BTreeMap::new();
    v.insert("c0".to_string(), 0.0);
    v.insert("f_r".to_string(), f_r);
    v.insert("phi".to_string(), 0.4);
    for (i, s) in m.params.specs.iter().enumerate() {
        let n = &s.name;
        let h = 1.0 + 0.3 * (i as f64 * 0.731).sin();
        let val = if s.unit == "rad" {
            2.5 * (i as f64 * 0.731).sin()
        } else if n.starts_with("a_l") {
            0.05 * h
        } else if n.starts_with("a_h") {
            0.2 * h
        } else if n.starts_with("a_m2h") {
            0.6 * h
        } else if n.starts_with("am_idler") {
            0.25 * h
        } else if n.starts_with("a_") {
            0.03 * h
        } else if n.starts_with("am") {
            0.01 * h
        } else {
            continue;
        };
        v.entry(n.clone()).or_insert(val);
    }
    let mut x = m.defaults();
    let unknown = m.params.set_from_public(&mut x, &v);
    assert!(unknown.is_empty(), "{unknown:?}");
    let y = synthesize(&m, &x, FS, (2.0 * FS) as usize, NOISE, 5);
    let truth = pulsefit::report::train_budget(&m, &x, &y, FS).unwrap();

    let rec = Record {
        path: PathBuf::from("spur_budget.npy"),
        samples: y.clone(),
        fs: FS,
        unit: Unit::Pa,
        rpm: Some(60.0 * f_r * 1.003),
        teeth: None,
        tach: None,
        truth: None,
        warnings: Vec::new(),
        nameplate: None,
    };
    let req = FitRequest::new(&example(SPUR), &[], orders);
    let (model, out) = app::fit_record(&rec, &req).unwrap();
    let r = &out.result;
    let b = r
        .train_budget
        .as_ref()
        .expect("a train's fit carries its budget");
    eprintln!(
        "fit rel {:.4e}, f_r {:.5} Hz; explained {:.5} (truth {:.5}), residual {:.4e}, other {:.1e}",
        r.rel_error,
        r.params["f_r"],
        b.explained_share,
        truth.explained_share,
        b.residual_share,
        b.other.share
    );
    // fit against truth, part by part
    let close = |what: String, fit: f64, want: f64| {
        let tol = if want.abs() >= 1e-3 {
            0.03 * want.abs()
        } else {
            3e-5
        };
        eprintln!("  {what:<28} {fit:.6e} (truth {want:.6e})");
        assert!(
            (fit - want).abs() <= tol,
            "{what}: {fit:.6e} vs truth {want:.6e}"
        );
    };
    assert_eq!(b.shafts.len(), 3);
    assert_eq!(b.meshes.len(), 2);
    for (s, t) in b.shafts.iter().zip(&truth.shafts) {
        assert_eq!(s.name, t.name);
        close(
            format!("{} harmonics", s.name),
            s.harmonics.share,
            t.harmonics.share,
        );
        close(
            format!("{} modulation", s.name),
            s.modulation.share,
            t.modulation.share,
        );
    }
    for (mb, t) in b.meshes.iter().zip(&truth.meshes) {
        close(
            format!("{} carriers", mb.name),
            mb.carriers.share,
            t.carriers.share,
        );
        close(
            format!("{} sidebands", mb.name),
            mb.sidebands.share,
            t.sidebands.share,
        );
    }
    close("explained".into(), b.explained_share, truth.explained_share);
    // the strong parts where they were put
    let modu: Vec<f64> = b.shafts.iter().map(|s| s.modulation.share).collect();
    assert!(
        modu[1] > 20.0 * modu[0].max(modu[2]),
        "the idler's modulation should stand out: {modu:?}"
    );
    assert!(
        b.meshes[1].carriers.share > 5.0 * b.meshes[0].carriers.share,
        "mesh 2's carriers should dominate: {:?}",
        b.meshes
    );
    // distinct lines: a part's projection on the model is its own energy (1 %)
    let n = y.len() as f64;
    let e_y = b.record_ms * n;
    for (what, p) in [
        ("idler modulation", b.shafts[1].modulation),
        ("mesh 1 carriers", b.meshes[0].carriers),
        ("mesh 2 carriers", b.meshes[1].carriers),
        ("input harmonics", b.shafts[0].harmonics),
    ] {
        let own = p.ms * n / e_y;
        assert!(
            (p.share / own - 1.0).abs() < 0.01,
            "{what}: share {} vs own {own}",
            p.share
        );
    }
    // the parts add up: the groups hold the whole model, each view sums to the explained
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        b.other.share.abs() <= 1e-9 * b.explained_share,
        "{:?}",
        b.other
    );
    let by_shaft: f64 = b.shafts.iter().map(|s| s.explained_share).sum::<f64>()
        + b.meshes.iter().map(|m| m.carriers.share).sum::<f64>()
        + b.other.share;
    let by_mesh: f64 = b.meshes.iter().map(|m| m.explained_share).sum::<f64>()
        + b.shafts.iter().map(|s| s.harmonics.share).sum::<f64>()
        + b.other.share;
    assert!(
        rel(by_shaft, b.explained_share) <= 1e-9,
        "{by_shaft} vs {}",
        b.explained_share
    );
    assert!(
        rel(by_mesh, b.explained_share) <= 1e-9,
        "{by_mesh} vs {}",
        b.explained_share
    );
    let res: f64 = b
        .shafts
        .iter()
        .map(|s| s.residual_orders.share + s.residual_sidebands.share)
        .sum::<f64>()
        + b.meshes
            .iter()
            .map(|m| m.residual_carriers.share)
            .sum::<f64>()
        + b.residual_elsewhere.share;
    assert!(
        rel(res, b.residual_share) <= 1e-9,
        "{res} vs {}",
        b.residual_share
    );
    assert!(
        rel(b.residual_share, r.rel_error) <= 1e-6,
        "{} vs {}",
        b.residual_share,
        r.rel_error
    );
    // converged: the residual is orthogonal to the model, explained + residual = the record
    assert!(
        (b.explained_share + b.residual_share - 1.0).abs() <= 1e-3,
        "{} + {}",
        b.explained_share,
        b.residual_share
    );
    // the residual at the floor is white: each residual part its bins' share of the noise
    let noise_share = NOISE * NOISE / b.record_ms;
    assert!(
        b.residual_share <= 1.10 * noise_share,
        "{} vs floor {noise_share}",
        b.residual_share
    );

    // the report: the two tables, the figure, report.json's `train_budget`
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("rep");
    let spec = example(SPUR);
    let inp = ReportInput {
        record: "spur_budget.npy",
        y: &y,
        fs: FS,
        spec: &spec,
        cfg: &model.config,
        fit: &out,
        unit: "Pa",
        time_range: None,
        fmax: None,
        diagnosis: None,
    };
    let s = write_report(&d, &inp).unwrap();
    let rb = s.train_budget.as_ref().unwrap();
    assert!(rel(rb.explained_share, b.explained_share) <= 1e-9);
    assert!(d.join("train_budget.svg").is_file());
    let html = std::fs::read_to_string(d.join("index.html")).unwrap();
    assert_eq!(html.matches("<tr class=train-shaft>").count(), 3);
    assert_eq!(html.matches("<tr class=train-mesh>").count(), 2);
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
    let names: Vec<&str> = js["train_budget"]["shafts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["input", "idler", "output"]);
    let fit_js = serde_json::to_value(r).unwrap();
    assert_eq!(fit_js["train_budget"]["meshes"][1]["gears"][1][0], "output");
    // each shaft's synchronous average over its whole turns of the 2-s record (the fit's
    // angle: no tachometer), one kurtosis per gear; no tooth hits, so none is impulsive
    assert_eq!(html.matches("<tr class=train-indicator>").count(), 3);
    let turns: Vec<u64> = fit_js["shafts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["revolutions_averaged"].as_u64().unwrap())
        .collect();
    assert_eq!(
        turns,
        [59, 19, 11],
        "2 s at {f_r} Hz: whole turns of each shaft"
    );
    for s in &r.shafts {
        let teeth: Vec<u32> = s.gears.iter().map(|g| g.teeth).collect();
        let want: &[u32] = match s.name.as_str() {
            "input" => &[32],
            "idler" => &[96, 48],
            _ => &[80],
        };
        assert_eq!(teeth, want, "{}", s.name);
        for g in &s.gears {
            assert!(
                g.kurtosis > 1.5 && g.kurtosis < 4.0,
                "{} {}T: {}",
                s.name,
                g.teeth,
                g.kurtosis
            );
        }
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

/// Each shaft's indicators of a record (what the fit JSON's `shafts` carry), at the
/// tachometer's speed and angle and the train's exact ratios.
fn shafts_of(case: &str, train: &str) -> Vec<pulsefit::fit::result::ShaftFit> {
    let rec = load(case);
    let m = parse_spec(&example(train), &ModelConfig::default()).unwrap();
    let tach = rec.tach.as_ref().unwrap();
    let rev = pulsefit::report::tsa::tach_revolutions(&tach.rev_times, rec.fs, rec.samples.len())
        .expect("tachometer revolutions");
    pulsefit::report::shaft_indices(
        &rec.samples,
        rec.fs,
        tach.f_r,
        &rev,
        m.train.as_ref().unwrap(),
    )
}

/// Each shaft's once-per-turn index of a record.
fn shaft_index(case: &str, train: &str) -> BTreeMap<String, f64> {
    let idx: BTreeMap<String, f64> = shafts_of(case, train)
        .into_iter()
        .map(|s| (s.name, s.once_per_turn_index))
        .collect();
    eprintln!("{case}: once-per-turn index by shaft {idx:.1?}");
    idx
}

/// Each shaft's highest gear kurtosis of its synchronous average.
fn shaft_kurtosis(case: &str, train: &str) -> BTreeMap<String, f64> {
    let sh = shafts_of(case, train);
    let k: BTreeMap<String, f64> = sh
        .iter()
        .map(|s| {
            let top = s.gears.iter().map(|g| g.kurtosis).fold(f64::NAN, f64::max);
            (s.name.clone(), top)
        })
        .collect();
    let turns: Vec<usize> = sh.iter().map(|s| s.revolutions_averaged).collect();
    eprintln!("{case}: synchronous-average kurtosis by shaft {k:.2?} over {turns:?} turns");
    k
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

/// The synchronous averages (tachometer angle) of the PHM records: spur 2's chipped input
/// pinion raises the input gear's excess kurtosis (over the 3 of noise) to over twice its
/// healthy box's and its control's, and against its control (spur 3, the eccentric idler
/// gear alone) the input shaft's excess rises most. What the other records show
/// (BENCHMARKS.md): spur 4's broken output gear is not separated from its control; on both
/// damaged helical boxes the output shaft's average stands out, not the idler's that the
/// data set documents.
#[test]
fn phm_synchronous_averages_locate_the_chipped_pinion() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found (../shared/data/gear-vibration or /work/shared/data/gear-vibration)");
        return;
    }
    let s1 = shaft_kurtosis("spur1", SPUR);
    let s2 = shaft_kurtosis("spur2", SPUR);
    let s3 = shaft_kurtosis("spur3", SPUR);
    let excess = |m: &BTreeMap<String, f64>, k: &str| m[k] - 3.0;
    assert!(
        excess(&s2, "input") > 2.0 * excess(&s1, "input").max(excess(&s3, "input")),
        "input gear: spur 1 {s1:?}, spur 2 {s2:?}, spur 3 {s3:?}"
    );
    let rise = |k: &str| excess(&s2, k) / excess(&s3, k).max(0.05);
    let top = ["input", "idler", "output"]
        .into_iter()
        .max_by(|a, b| rise(a).total_cmp(&rise(b)))
        .unwrap();
    assert_eq!(top, "input", "spur 2 against spur 3: {s2:?} {s3:?}");
    // the healthy box's averages are near Gaussian
    for (k, v) in &s1 {
        assert!(*v < 4.5, "spur 1 {k}: {v}");
    }
}

/// Every record's synchronous-average kurtosis by shaft, for BENCHMARKS.md.
#[test]
#[ignore]
fn phm_synchronous_averages_table() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found");
        return;
    }
    for c in ["spur1", "spur2", "spur3", "spur4"] {
        shaft_kurtosis(c, SPUR);
    }
    for c in ["helical1", "helical2", "helical5"] {
        shaft_kurtosis(c, HELICAL);
    }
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

/// The budget by shaft and mesh of the train's fits of spur 1 (healthy) and spur 2 (chipped
/// input pinion), ~5 min each on 2 cores: run by hand, figures in BENCHMARKS.md. Asserts the
/// parts add up (model parts to the explained energy, residual bins to J).
#[test]
#[ignore]
fn phm_budget_by_shaft() {
    if data_dir().is_none() {
        eprintln!("skipped: gear-vibration data directory not found");
        return;
    }
    for case in ["spur1", "spur2"] {
        let rec = load(case);
        let req = FitRequest {
            spec: example(SPUR),
            ..Default::default()
        };
        let (_, out) = app::fit_record(&rec, &req).unwrap_or_else(|e| panic!("{case}: {e:#}"));
        let r = out.result;
        let b = r.train_budget.as_ref().unwrap();
        let p = |v: f64| format!("{:.3} %", 100.0 * v);
        eprintln!(
            "{case}: explained {} (rel error {}), f_r {:.5} Hz, {} s; residual elsewhere {}, other {}",
            p(b.explained_share),
            p(r.rel_error),
            r.params["f_r"],
            r.seconds.round(),
            p(b.residual_elsewhere.share),
            p(b.other.share)
        );
        for s in &b.shafts {
            eprintln!(
                "  shaft {:<7} {:>9.4} Hz: harmonics {:>8}, modulation {:>8}; residual orders {:>8}, sidebands {:>8}",
                s.name,
                s.f_hz,
                p(s.harmonics.share),
                p(s.modulation.share),
                p(s.residual_orders.share),
                p(s.residual_sidebands.share)
            );
        }
        for m in &b.meshes {
            eprintln!(
                "  {} {:>9.3} Hz: carriers {:>8}, sidebands {:>8}; residual carriers {:>8}, sidebands {:>8}",
                m.name,
                m.f_hz,
                p(m.carriers.share),
                p(m.sidebands.share),
                p(m.residual_carriers.share),
                p(m.residual_sidebands.share)
            );
        }
        let by_shaft: f64 = b.shafts.iter().map(|s| s.explained_share).sum::<f64>()
            + b.meshes.iter().map(|m| m.carriers.share).sum::<f64>()
            + b.other.share;
        let res: f64 = b
            .shafts
            .iter()
            .map(|s| s.residual_orders.share + s.residual_sidebands.share)
            .sum::<f64>()
            + b.meshes
                .iter()
                .map(|m| m.residual_carriers.share)
                .sum::<f64>()
            + b.residual_elsewhere.share;
        assert!(((by_shaft - b.explained_share) / b.explained_share).abs() <= 1e-9);
        assert!(((res - b.residual_share) / b.residual_share).abs() <= 1e-9);
        assert!(b.other.share.abs() <= 1e-9 * b.explained_share);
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
