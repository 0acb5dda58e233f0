//! Issue 5: on a broken-tooth record of the lumped-parameter simulator (not drawn from
//! Eq. 12), `diagnose` with the nominal model names a breakage effect first.

use pulsefit::app::{diagnose_fit, fit_record, FitRequest};
use pulsefit::physics::maps::simulate_record;
use pulsefit::physics::SimOptions;
use pulsefit::records::{load, LoadOptions};

#[test]
fn broken_tooth_simulation_diagnosed_as_breakage() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("broken.npy");
    let pump = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/pumps/cbw10.toml");
    let opts = SimOptions {
        breakage: 0.7,
        duration: 3.0,
        noise_pa: 1000.0,
        seed: 5,
        ..Default::default()
    };
    simulate_record(&pump, &opts, &out).unwrap();
    let rec = load(&out, &LoadOptions::default()).unwrap();
    let spec = "rotation,mesh";
    let (model, fit) = fit_record(
        &rec,
        &FitRequest {
            spec: spec.into(),
            ..Default::default()
        },
    )
    .unwrap();
    let dg = diagnose_fit(&rec, spec, &model, &fit, None).unwrap();
    eprintln!("{}", dg.summary);
    let first = dg
        .suggestions
        .first()
        .map(|s| s.effect.as_str())
        .unwrap_or("none");
    assert!(
        first.starts_with("breakage"),
        "first suggestion {first}: {}",
        dg.summary
    );
    let best = &dg.suggestions[0];
    assert!(
        best.rel_error_after < 0.2 * dg.rel_error,
        "adding {first}: {} → {}",
        dg.rel_error,
        best.rel_error_after
    );
}
