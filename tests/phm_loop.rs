//! The loop on real records: the PHM 2009 spur gearbox (`shared/data/gear-vibration`, see its
//! README.md): input accelerometer (column 0, volts), tachometer column 2 at 10 pulses/rev,
//! fs 66,666.67 Hz, 32-tooth input pinion. The second mesh (idler shaft, 48T on f_in/3)
//! sits at 16·f_in with idler sidebands k·f_in/3.
//!
//! 1. the nominal model (rotation, mesh) leaves mesh 2's lines unexplained at their true
//!    orders of f_in (16, 48, 16 ± 1/3);
//! 2. a model-file line family for mesh 2 lowers the relative error by a real margin;
//! 3. the chipped pinion (spur 2) shows more once-per-turn modulation of the input mesh than
//!    its control (spur 3), in the index the report prints (`report.json`, `index.html`,
//!    `ReportSummary`).
//!
//! Skipped (with a message) when the data directory is missing.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use pulsefit::app::{self, FitRequest};
use pulsefit::fit::driver::FitOutcome;
use pulsefit::records::{LoadOptions, Record};

const NOMINAL: &str = "rotation,mesh";

fn data_dir() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        manifest.join("../shared/data/gear-vibration"),
        PathBuf::from("/work/shared/data/gear-vibration"),
    ]
    .into_iter()
    .find(|d| d.join("phm09_spur1_30hz_High_1.txt.gz").is_file())
}

fn skip(test: &str) -> bool {
    if data_dir().is_none() {
        eprintln!("{test}: skipped: gear-vibration data directory not found (../shared/data/gear-vibration or /work/shared/data/gear-vibration)");
        return true;
    }
    false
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
        teeth: Some(32),
        ..Default::default()
    };
    app::load_record(&p, &opts).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()))
}

fn fit(rec: &Record, spec: &str) -> (pulsefit::model::Model, FitOutcome) {
    let req = FitRequest {
        spec: spec.to_string(),
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let out = app::fit_record(rec, &req).unwrap_or_else(|e| panic!("fit {spec}: {e:#}"));
    eprintln!(
        "{} [{spec}]: rel error {:.4}, BIC {:.1}, f_r {:.4} Hz (tach {:.4} Hz) ({:.1} s)",
        rec.path.file_name().unwrap().to_string_lossy(),
        out.1.result.rel_error,
        out.1.result.bic,
        out.1.result.params["f_r"],
        rec.tach.as_ref().map_or(f64::NAN, |t| t.f_r),
        t.elapsed().as_secs_f64()
    );
    out
}

/// The nominal fit of spur 1 (healthy), shared by tests 1 and 2.
fn spur1_nominal() -> &'static (Record, FitOutcome) {
    static S: OnceLock<(Record, FitOutcome)> = OnceLock::new();
    S.get_or_init(|| {
        let rec = load("spur1");
        let (_, o) = fit(&rec, NOMINAL);
        (rec, o)
    })
}

#[test]
fn nominal_fit_leaves_mesh2_lines_at_their_orders() {
    if skip("nominal_fit_leaves_mesh2_lines_at_their_orders") {
        return;
    }
    let (rec, fit) = spur1_nominal();
    let model =
        app::build_model(NOMINAL, app::config_for(rec, Default::default()).unwrap()).unwrap();
    let d = app::diagnose_fit(rec, NOMINAL, &model, fit, None).unwrap();
    eprintln!("unexplained lines (first 20 of {}):", d.unexplained.len());
    for u in d.unexplained.iter().take(20) {
        eprintln!(
            "  {:>10.3} Hz  order f_r {:>9.4}  amp {:.3e} V  {}",
            u.freq_hz, u.order_fr, u.amplitude_pa, u.name
        );
    }
    let has = |o: f64| {
        d.unexplained
            .iter()
            .find(|u| (u.order_fr - o).abs() < 0.05)
            .map(|u| u.order_fr)
    };
    for o in [16.0, 48.0, 16.0 - 1.0 / 3.0, 16.0 + 1.0 / 3.0] {
        let got = has(o);
        eprintln!("mesh 2 line at order {o:.4} of f_in: found {got:?}");
        assert!(
            got.is_some(),
            "no unexplained line within 0.05 order of {o:.4} f_in"
        );
    }
    // mesh 2 (16 f_in) is among the strongest unexplained lines
    let top: Vec<f64> = d.unexplained.iter().take(5).map(|u| u.order_fr).collect();
    assert!(
        top.iter().any(|o| (o - 16.0).abs() < 0.05),
        "16 f_in not among the 5 strongest unexplained lines: {top:?}"
    );
}

/// Mesh 2 as a model-file family: odd multiples of 16 f_r (even ones are mesh 1's) with
/// idler sidebands k f_r/3.
const MESH2_TOML: &str = r#"effects = ["rotation", "mesh"]
[[family]]
name = "mesh2"
freq = "(2*m-1)*16*f_r + k*f_r/3"
m = [1, 3]
k = [-3, 3]
"#;

#[test]
fn mesh2_family_lowers_the_error() {
    if skip("mesh2_family_lowers_the_error") {
        return;
    }
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("phm_loop");
    std::fs::create_dir_all(&dir).unwrap();
    let mf = dir.join("mesh2.toml");
    std::fs::write(&mf, MESH2_TOML).unwrap();
    let (rec, nom) = spur1_nominal();
    let (_, m2) = fit(rec, mf.to_str().unwrap());
    let (a, b) = (nom.result.rel_error, m2.result.rel_error);
    eprintln!(
        "spur 1: rel error nominal {a:.4} → with mesh2 family {b:.4} (−{:.2} points); BIC {:.1} → {:.1}",
        100.0 * (a - b),
        nom.result.bic,
        m2.result.bic
    );
    assert!(
        b < a - 0.04,
        "mesh2 family: rel error {a:.4} → {b:.4}, less than 4 points lower"
    );
    assert!(
        m2.result.bic < nom.result.bic - 1000.0,
        "mesh2 family does not pay for its parameters: BIC {} → {}",
        nom.result.bic,
        m2.result.bic
    );
}

#[test]
fn chipped_pinion_shows_more_once_per_turn_modulation() {
    if skip("chipped_pinion_shows_more_once_per_turn_modulation") {
        return;
    }
    let base = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("phm_loop");
    let mut idx = Vec::new();
    let mut idx_tach = Vec::new();
    for case in ["spur2", "spur3"] {
        let rec = load(case);
        let (model, o) = fit(&rec, NOMINAL);
        let dir = base.join(format!("report_{case}"));
        let _ = std::fs::remove_dir_all(&dir);
        let s = app::report_fit(&rec, NOMINAL, &model, &o, &dir, true, None, None).unwrap();
        let t = s.once_per_turn;
        eprintln!(
            "{case}: once-per-turn index {:.2} (line {:.3e} V over floor {:.3e} V at f_r {:.4} Hz, band {:.0}–{:.0} Hz = mesh orders {:.2}–{:.2}); on the residual {:.2}",
            t.record.index,
            t.record.line,
            t.record.floor,
            t.f_r,
            t.band_lo_hz,
            t.band_hi_hz,
            t.mesh_order_lo,
            t.mesh_order_hi,
            t.residual.index
        );
        // the report prints it: report.json field and a line of index.html
        let js: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap())
                .unwrap();
        let ji = js["once_per_turn"]["record"]["index"].as_f64().unwrap();
        assert!((ji - t.record.index).abs() <= 1e-9 * ji.abs().max(1.0));
        let html = std::fs::read_to_string(dir.join("index.html")).unwrap();
        let shown = format!(
            "once-per-turn modulation index of the input mesh <b>{:.1}</b>",
            t.record.index
        );
        assert!(html.contains(&shown), "index.html lacks '{shown}'");
        assert!(t.record.index.is_finite() && t.record.index > 0.0);
        idx.push(t.record.index);
        // the same index read at the tachometer's rate (independent of the fitted f_r)
        let ft = rec.tach.as_ref().expect("tachometer").f_r;
        let tt = pulsefit::report::once_per_turn(
            &rec.samples,
            &rec.samples,
            rec.fs,
            ft,
            32,
            pulsefit::report::TURN_BAND_HZ,
        );
        eprintln!(
            "{case}: at the tach rate {ft:.4} Hz the index is {:.2}",
            tt.record.index
        );
        idx_tach.push(tt.record.index);
    }
    let (s2, s3) = (idx[0], idx[1]);
    eprintln!("once-per-turn index: spur 2 (chipped pinion) {s2:.2}, spur 3 (control) {s3:.2}, ratio {:.2}", s2 / s3);
    assert!(
        s2 > 1.5 * s3,
        "chipped pinion (spur 2) index {s2:.2} not above 1.5 × the control's (spur 3) {s3:.2}"
    );
    let (t2, t3) = (idx_tach[0], idx_tach[1]);
    eprintln!(
        "at the tach rate: spur 2 {t2:.2}, spur 3 {t3:.2}, ratio {:.2}",
        t2 / t3
    );
    assert!(
        t2 > 1.5 * t3,
        "at the tach rate: spur 2 index {t2:.2} not above 1.5 × spur 3's {t3:.2}"
    );
}
