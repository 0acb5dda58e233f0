//! The report: files, error budget (Parseval split sums to J), folded envelope bump at the
//! broken tooth's angle, and the error ledger (appended per fit, table + curve).

use pulsefit::diagnose::{diagnose, DiagnoseOptions};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::{add_effect, parse_spec};
use pulsefit::model::ModelConfig;
use pulsefit::report::{append_ledger, read_ledger, write_report, LedgerEntry, ReportInput};
use pulsefit::synth::{preset_params, synthesize, Preset};

#[test]
fn report_breakage_pulse_record() {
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
    let y = synthesize(&gen, &x, fs, (6.0 * fs) as usize, 1000.0, 21);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("rep");

    let spec = "rotation,mesh";
    let mut m0 = parse_spec(spec, &cfg).unwrap();
    let f0 = fit_samples(&mut m0, &y, fs, &FitOptions::default());
    append_ledger(&d, LedgerEntry::from_fit("run.npy", spec, &f0.result)).unwrap();
    let diag = diagnose(&y, fs, spec, &cfg, &f0, &DiagnoseOptions::default()).unwrap();
    for t in &diag.tried {
        eprintln!(
            "  tried {:<15} rel {:.4e} ΔBIC {:>10.1} {} ({} it)",
            t.effect, t.rel_error_after, t.delta_bic, t.evidence, t.iterations
        );
    }
    let inp = ReportInput {
        record: "run.npy",
        y: &y,
        fs,
        spec,
        cfg: &cfg,
        fit: &f0,
        unit: "Pa",
        time_range: None,
        fmax: None,
        diagnosis: Some(&diag),
    };
    let s = write_report(&d, &inp).unwrap();
    for f in [
        "index.html",
        "time.svg",
        "spectrum.svg",
        "fold.svg",
        "budget.svg",
        "ledger.svg",
        "report.json",
        "ledger.csv",
        "ledger.json",
    ] {
        let p = d.join(f);
        assert!(
            p.exists() && std::fs::metadata(&p).unwrap().len() > 100,
            "{f} missing"
        );
    }
    let html = std::fs::read_to_string(d.join("index.html")).unwrap();
    for f in [
        "time.svg",
        "spectrum.svg",
        "fold.svg",
        "budget.svg",
        "ledger.svg",
    ] {
        assert!(
            html.contains(&format!("src=\"{f}\"")),
            "index.html lacks {f}"
        );
    }
    let b = &s.budget;
    let tot: f64 = b.bands.iter().map(|x| x.share).sum();
    assert!((tot - 1.0).abs() < 1e-9, "budget shares sum to {tot}");
    assert!((b.rel_error - f0.result.rel_error).abs() < 1e-6 * b.rel_error);
    // the missing pulse modulates the mesh: its sidebands carry most of the excess
    let sb: f64 = b
        .bands
        .iter()
        .filter(|x| x.band.contains("sidebands"))
        .map(|x| x.j)
        .sum();
    let excess = b.j - b.noise_floor_rel * b.j / b.rel_error;
    eprintln!(
        "budget: rel {:.3e}, noise {:.3e}, ×noise {:.2}, sidebands {:.3e} of excess {:.3e}",
        b.rel_error, b.noise_floor_rel, b.over_noise, sb, excess
    );
    for x in &b.bands {
        eprintln!(
            "  {:<22} {:>8.4} %  × noise {:>10.2}",
            x.band,
            100.0 * x.share,
            x.over_noise
        );
    }
    assert!(sb > 0.8 * excess);
    assert!(b.over_noise > 1.1);
    let broad = b.bands.iter().find(|x| x.band == "broadband").unwrap();
    assert!(
        (broad.over_noise - 1.0).abs() < 0.05,
        "broadband × noise {}",
        broad.over_noise
    );
    // bump at θ_b − φ = 1.1 − 0.7 rad of shaft angle
    let want = (1.1f64 - 0.7).to_degrees();
    let got = s.envelope_peak_deg.unwrap();
    eprintln!(
        "envelope peak at {got:.1}° (θ_b − φ = {want:.1}°); {}",
        diag.summary
    );
    assert!(
        (got - want).abs() < 6.0,
        "envelope peak at {got}°, expected {want}°"
    );

    // second step: the suggested effect; the ledger falls
    let spec2 = add_effect(spec, &diag.suggestions[0].effect);
    let mut m1 = parse_spec(&spec2, &cfg).unwrap();
    let f1 = fit_samples(
        &mut m1,
        &y,
        fs,
        &FitOptions {
            from: Some(f0.result.params.clone()),
            ..Default::default()
        },
    );
    let led = append_ledger(&d, LedgerEntry::from_fit("run.npy", &spec2, &f1.result)).unwrap();
    assert_eq!(led.len(), 2);
    assert_eq!(led[1].step, 2);
    assert!(led[1].rel_error < led[0].rel_error);
    let inp = ReportInput {
        spec: &spec2,
        fit: &f1,
        diagnosis: None,
        ..inp
    };
    let s2 = write_report(&d, &inp).unwrap();
    assert!(
        s2.budget.over_noise < 1.05,
        "after the pulse: × noise {}",
        s2.budget.over_noise
    );
    let csv = std::fs::read_to_string(d.join("ledger.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv
        .lines()
        .next()
        .unwrap()
        .starts_with("step,record,model,n_params,rel_error"));
    assert_eq!(read_ledger(&d).unwrap().len(), 2);
    let html = std::fs::read_to_string(d.join("index.html")).unwrap();
    assert!(html.contains("rotation,mesh,breakage_pulse"));
}
