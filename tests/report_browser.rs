//! The report as a user sees it, in headless Chromium (Debian `chromium`): the page's own
//! self-test (`index.html#selftest`, run by `scripts/screenshot-report.sh --check`) reads the
//! DOM back — every static figure's axis labels carry units, every budget bar has a band
//! label, θ_b is marked on the fold, a scripted zoom of the interactive spectrum changes its
//! visible range to full resolution — and the same script takes a screenshot.
//!
//! Skipped with a message where Chromium is absent; fails there when
//! PULSEFIT_REQUIRE_CHROMIUM=1 (CI installs it through scripts/setup).

use std::path::Path;
use std::process::Command;

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::ModelConfig;
use pulsefit::report::{append_ledger, write_report, LedgerEntry, ReportInput};
use pulsefit::synth::{preset_params, synthesize, Preset};

fn chromium() -> bool {
    ["chromium", "chromium-browser"].iter().any(|b| {
        Command::new("sh")
            .arg("-c")
            .arg(format!("command -v {b}"))
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

#[test]
fn report_in_chromium() {
    if !chromium() {
        if std::env::var("PULSEFIT_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1") {
            panic!("PULSEFIT_REQUIRE_CHROMIUM=1 but chromium is not installed (scripts/setup installs it)");
        }
        // straight to stderr: the harness captures eprintln! of passing tests
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED report_in_chromium: chromium not installed (apt-get install -y chromium, or scripts/setup)"
        );
        return;
    }
    // a broken tooth at θ_b = 1.1 rad: rotation + mesh + breakage pulse, 3 s
    let cfg = ModelConfig::default();
    let fs = 20480.0;
    let gen = parse_spec("rotation,mesh,breakage_pulse", &cfg).unwrap();
    let mut x = gen.defaults();
    let mut p = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    p.insert("theta_b".into(), 1.1);
    p.insert("kappa_b".into(), 8.0);
    for m in 1..=cfg.m {
        p.insert(format!("k_km{m}"), 0.1 * 20000.0 / (m as f64).powf(1.3));
    }
    gen.params.set_from_public(&mut x, &p);
    let y = synthesize(&gen, &x, fs, (3.0 * fs) as usize, 1000.0, 5);
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("rep");
    // two ledger steps: the nominal model, then the pulse added
    let mut fits = Vec::new();
    for spec in ["rotation,mesh", "rotation,mesh,breakage_pulse"] {
        let mut m = parse_spec(spec, &cfg).unwrap();
        let f = fit_samples(
            &mut m,
            &y,
            fs,
            &FitOptions {
                from: Some(p.clone()),
                ..Default::default()
            },
        );
        append_ledger(&d, LedgerEntry::from_fit("brk.npy", spec, &f.result)).unwrap();
        fits.push((spec, f));
    }
    let (spec, fit) = &fits[1];
    let inp = ReportInput {
        record: "brk.npy",
        y: &y,
        fs,
        spec,
        cfg: &cfg,
        fit,
        unit: "Pa",
        time_range: None,
        fmax: None,
        diagnosis: None,
    };
    write_report(&d, &inp).unwrap();
    let theta_b = fit.result.params["theta_b"];
    // the pulse is ~1/√κ_b = 0.35 rad wide; 3 s of noisy record pin θ_b to a fraction of it
    assert!((theta_b - 1.1).abs() < 0.2, "fitted θ_b {theta_b}");

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/screenshot-report.sh");
    let o = Command::new(&script)
        .arg("--check")
        .arg(&d)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    eprintln!("{text}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "self-test failed:\n{text}");
    assert!(
        text.contains("selftest: ") && text.contains(" 0 failed"),
        "{text}"
    );
    for want in [
        "time.svg: axis labels with units: pressure [kPa]",
        "fold.svg: angle axis in rad",
        "budget table:",
        "scripted zoom:",
        "zoomed view at full resolution",
        "interactive spectrum axes: frequency [Hz] | amplitude [dB re 1 Pa]",
    ] {
        assert!(text.contains(want), "self-test lacks '{want}':\n{text}");
    }
    // θ_b marked at the fitted value, in rad
    let shown = format!("θ_b = {theta_b:.3} rad (fit)");
    assert!(text.contains(&shown), "fold lacks '{shown}':\n{text}");

    let png = tmp.path().join("shot.png");
    let o = Command::new(&script)
        .arg(&d)
        .arg(&png)
        .arg("1400,1600")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = std::fs::read(&png).unwrap();
    assert!(
        b.len() > 20_000 && b.starts_with(b"\x89PNG"),
        "screenshot of {} bytes",
        b.len()
    );
}
