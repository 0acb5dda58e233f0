//! A record's walk (`app::walk_record`, `pulsefit walk RECORD`): a synthesized record of the
//! nominal model (mesh_am and mesh_fm in it) walked from `rotation,mesh` adds both catalog
//! effects and ends at the noise floor (rel error ≤ 1.10 × noise variance / record
//! variance); walked from the nominal model it adds nothing. Each on the CPU backend and
//! on the GPU one where an adapter is (PULSEFIT_REQUIRE_GPU=1: it must be).

mod common;

use std::path::Path;

use pulsefit::app::{check_record, walk_record, walk_step_json, FitRequest, Orders, WalkStop};
use pulsefit::backend::SharedBatch;
use pulsefit::model::spec::parse_spec;
use pulsefit::model::{ModelConfig, NOMINAL};
use pulsefit::records::{Record, Unit};
use pulsefit::report::read_ledger;
use pulsefit::synth::{preset_params, synthesize, Preset, RIG_FS, RIG_NOISE_PA, RIG_RPM};

/// A few seconds: enough for the sidebands of mesh_am/mesh_fm to stand out, cheap to walk.
const SECS: f64 = 2.0;

/// The healthy preset's record (nominal model: rotation, mesh, mesh_am, mesh_fm; rig noise)
/// and its true noise floor (noise variance over the record's variance).
fn record(dir: &Path, seed: u64) -> (Record, f64) {
    let cfg = ModelConfig::default();
    let gen = parse_spec(NOMINAL, &cfg).unwrap();
    let mut x = gen.defaults();
    let unknown = gen.params.set_from_public(
        &mut x,
        &preset_params(Preset::Healthy, RIG_RPM / 60.0, cfg.nl, cfg.m),
    );
    assert!(unknown.is_empty(), "{unknown:?}");
    let n = (SECS * RIG_FS) as usize;
    let y = synthesize(&gen, &x, RIG_FS, n, RIG_NOISE_PA, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let mut rec = Record {
        path: dir.join("hidden.npy"),
        samples: y,
        fs: RIG_FS,
        unit: Unit::Pa,
        rpm: Some(RIG_RPM),
        teeth: Some(12),
        tach: None,
        truth: None,
        warnings: vec![],
        nameplate: None,
    };
    check_record(&mut rec, Orders::default()).unwrap();
    (rec, RIG_NOISE_PA * RIG_NOISE_PA / var)
}

use common::test_backends as backends;

fn walk(rec: &Record, out: &Path, start: &str, screen: SharedBatch) -> pulsefit::app::RecordWalk {
    let req = FitRequest {
        spec: start.into(),
        screen: Some(screen),
        ..Default::default()
    };
    walk_record(rec, out, &req, 6, &|l| eprintln!("{l}")).unwrap()
}

/// What every walk leaves under its folder: one fit JSON per step with that step's rel
/// error, the ledger as returned (noise floor on every step, the stop reason on the last),
/// the report.
fn check_outputs(w: &pulsefit::app::RecordWalk, out: &Path) {
    let led = read_ledger(out).unwrap();
    assert_eq!(led, w.ledger);
    for (i, e) in led.iter().enumerate() {
        assert_eq!(e.step, i + 1);
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(walk_step_json(out, e.step)).unwrap())
                .unwrap();
        assert_eq!(j["rel_error"].as_f64().unwrap(), e.rel_error);
        let floor = e
            .noise_floor_rel
            .expect("noise floor on every diagnosed step");
        assert!(floor > 0.0 && floor < e.rel_error * 1.5, "{e:?}");
        assert_eq!(e.stop.is_some(), i + 1 == led.len(), "{e:?}");
    }
    assert!(!walk_step_json(out, led.len() + 1).exists());
    assert_eq!(
        led.last().unwrap().stop.as_deref(),
        Some(w.stop.to_string().as_str())
    );
    let html = std::fs::read_to_string(&w.report).unwrap();
    assert!(
        html.contains("walk stopped: "),
        "no stop reason in the report"
    );
    assert!(out.join("ledger.csv").is_file() && out.join("ledger.svg").is_file());
}

#[test]
fn walk_adds_the_hidden_effects_down_to_the_floor() {
    let d = tempfile::tempdir().unwrap();
    let (rec, floor) = record(d.path(), 7);
    let mut finals = Vec::new();
    for (name, screen) in backends() {
        let out = d.path().join(format!("walk-{name}"));
        let w = walk(&rec, &out, "rotation,mesh", screen);
        check_outputs(&w, &out);
        assert_eq!(w.stop, WalkStop::NothingPays, "{name}");
        let led = &w.ledger;
        assert_eq!(led[0].model, "rotation,mesh");
        assert!(led[0].added.is_none());
        // each step names what it added, and its model is the previous one plus that
        let mut added: Vec<&str> = Vec::new();
        for s in led.windows(2) {
            let a = s[1]
                .added
                .as_deref()
                .expect("an added step names its effect");
            assert_eq!(s[1].model, format!("{},{a}", s[0].model), "{name}");
            assert!(s[1].delta_bic.unwrap() < 0.0, "{name}: {:?}", s[1]);
            assert!(!s[1].evidence.as_deref().unwrap_or("").is_empty());
            assert!(s[1].rel_error < s[0].rel_error, "{name}: {:?}", s[1]);
            added.push(a);
        }
        added.sort_unstable();
        assert_eq!(added, ["mesh_am", "mesh_fm"], "{name}");
        let last = w.fit.rel_error;
        assert!(
            last <= 1.10 * floor,
            "{name}: final rel error {last:.4e} above 1.10 × the noise floor {floor:.4e}"
        );
        assert!(
            led[0].rel_error > 2.0 * floor,
            "{name}: the start model is already at the floor: nothing was hidden"
        );
        eprintln!(
            "{name}: {} steps, rel error {:.4e} → {last:.4e}, floor {floor:.4e} (estimate {:.4e})",
            led.len(),
            led[0].rel_error,
            w.noise_floor_rel
        );
        finals.push(last);
    }
    // the screen's backend changes no result beyond the fit's own tolerance
    for f in &finals[1..] {
        assert!(
            (f / finals[0] - 1.0).abs() < 1e-3,
            "backends disagree: {finals:?}"
        );
    }
}

/// Started from a model file (the nominal effects) outside the walk's folder: nothing is
/// added, and the ledger's model names the file's copy in the folder.
#[test]
fn walk_of_a_complete_model_adds_nothing() {
    let d = tempfile::tempdir().unwrap();
    let (rec, floor) = record(d.path(), 11);
    let start = d.path().join("start.toml");
    let text = "effects = [\"rotation\", \"mesh\", \"mesh_am\", \"mesh_fm\"]\n";
    std::fs::write(&start, text).unwrap();
    for (name, screen) in backends() {
        let out = d.path().join(format!("walk-{name}"));
        let w = walk(&rec, &out, &start.to_string_lossy(), screen);
        check_outputs(&w, &out);
        assert_eq!(w.stop, WalkStop::NothingPays, "{name}");
        assert_eq!(w.ledger.len(), 1, "{name}: {:?}", w.ledger);
        let copy = out.join("start.toml");
        assert_eq!(w.spec, copy.display().to_string());
        assert_eq!(w.ledger[0].model, w.spec);
        assert_eq!(std::fs::read_to_string(&copy).unwrap(), text);
        assert_eq!(w.fit.model, NOMINAL.split(',').collect::<Vec<_>>());
        assert!(
            w.fit.rel_error <= 1.10 * floor,
            "{name}: {:.4e} vs {floor:.4e}",
            w.fit.rel_error
        );
    }
}
