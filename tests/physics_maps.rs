//! Maps from the simulator's physical parameters to the identified Eq. 12 parameters
//! (issue 5): Eq. 12 fits of simulated healthy, worn and broken-tooth records of
//! `data/pumps/cbw10.toml`. Short records (1-2 s) keep the runtime ~2 min in release.
use std::path::Path;

use pulsefit::physics::maps::*;
use pulsefit::physics::*;

fn spec() -> PumpSpec {
    PumpSpec::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.toml"
    ))
    .unwrap()
}

/// Healthy record, nominal model: measured rel. error 1.03e-4 (noise-free, 2 s). The residual
/// is the mesh orders 7-10 the model leaves out (A_7..A_10 = 556, 360, 268, 209 Pa against
/// A_1 = 75.4 kPa), so the bound is not loose against a model that misses a term.
#[test]
fn healthy_record_fits_eq12_with_small_residual() {
    let s = spec();
    let r = simulate(
        &s,
        &SimOptions {
            duration: 2.0,
            ..SimOptions::default()
        },
    )
    .unwrap();
    let st = exact_start(&s, 6, 6, &r.pressure, r.fs);
    let f = fit_effects(
        &s,
        &["rotation", "mesh"],
        6,
        6,
        &r.pressure,
        r.fs,
        None,
        Some(st),
    )
    .unwrap();
    println!(
        "healthy: rel_error {:.3e}, f_r {:.9}, a_h1 {:.1} Pa",
        f.rel_error, f.params["f_r"], f.params["a_h1"]
    );
    assert!(f.rel_error < 1.5e-4, "rel_error {}", f.rel_error);
    assert!((f.params["f_r"] - 17.5).abs() < 1e-6);
    let a1 = tone_amplitude(&r.pressure_clean, r.fs, r.f_z);
    assert!((f.params["a_h1"] / a1 - 1.0).abs() < 1e-3);
    // no rotational lines in the healthy physics (identical teeth, constant speed)
    assert!(f.params["a_l1"] < 5.0, "a_l1 {}", f.params["a_l1"]);
}

/// Identified g_d falls monotonically with d_gap; held-out d_gap values (noisy records, not
/// in the table) invert to within 10 % (measured: 35 -> 35.2, 45 -> 45.2, 65 -> 65.0,
/// 85 -> 84.9 um, i.e. < 1 %). Also the JSON round trip and `d_gap_from_fit`.
#[test]
fn clearance_map_is_monotonic_and_inverts_held_out_clearances() {
    let s = spec();
    let ds: Vec<f64> = [15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0]
        .iter()
        .map(|d| d * 1e-6)
        .collect();
    let map = clearance_map(
        &s,
        &ds,
        &MapOptions {
            duration: 2.0,
            ..MapOptions::default()
        },
    )
    .unwrap();
    for p in &map.points {
        println!(
            "d {:5.1} um  g_d {:.6} ± {:.1e}  rel {:.2e}",
            p.d_gap * 1e6,
            p.g_d,
            p.g_d_stderr,
            p.rel_error
        );
    }
    println!(
        "kappa (d_ref held) {:.3e}; kappa {:.3e}, d_ref {:.2} um; cubic rms {:.2e}, max {:.2e}, no preimage {}",
        map.kappa_at_d_ref, map.kappa, map.kappa_d_ref * 1e6, map.cubic_rms, map.cubic_max_abs, map.cubic_no_preimage
    );
    assert_eq!(map.monotonic, -1, "g_d not strictly falling with d_gap");
    assert!(map.points.windows(2).all(|w| w[1].g_d < w[0].g_d));
    let at_ref = map
        .points
        .iter()
        .find(|p| (p.d_gap - s.clearance.d_gap).abs() < 1e-12)
        .unwrap();
    assert!((at_ref.g_d - 1.0).abs() < 1e-6);
    // physics: small and negative (mod.rs: -2.1e-3 from line amplitudes of order 1)
    assert!(
        map.kappa_at_d_ref < -1e-3 && map.kappa_at_d_ref > -3e-3,
        "kappa {}",
        map.kappa_at_d_ref
    );
    // the map round-trips through JSON
    let dir = tempfile::tempdir().unwrap();
    let pm = PumpMap {
        format: pulsefit::physics::maps::MAP_FORMAT,
        pump_file: "cbw10.toml".into(),
        pump_name: s.name.clone(),
        teeth: 10,
        rpm: 1050.0,
        clearance: map.clone(),
        breakage: None,
    };
    let path = dir.path().join("m.map.json");
    save_map(&path, &pm).unwrap();
    let back = load_map(&path).unwrap();
    // the shipped map file loads too
    load_map(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.map.json"
    )))
    .unwrap();
    assert_eq!(back.clearance.points.len(), map.points.len());
    for (a, b) in back.clearance.points.iter().zip(&map.points) {
        // serde_json's float parsing may differ in the last ulp
        assert!((a.g_d - b.g_d).abs() < 1e-12 && (a.d_gap / b.d_gap - 1.0).abs() < 1e-12);
    }
    for (k, (d_um, seed)) in [(35.0, 11u64), (45.0, 12), (65.0, 13), (85.0, 14)]
        .into_iter()
        .enumerate()
    {
        let d = d_um * 1e-6;
        let r = simulate(
            &s,
            &SimOptions {
                duration: 2.0,
                d_gap: Some(d),
                noise_pa: 1000.0,
                seed,
                ..SimOptions::default()
            },
        )
        .unwrap();
        let st = exact_start(&s, 6, 6, &r.pressure, r.fs);
        let f = fit_effects(
            &s,
            &["rotation", "mesh", "clearance_gain"],
            6,
            6,
            &r.pressure,
            r.fs,
            Some(&back.clearance.reference),
            Some(st),
        )
        .unwrap();
        let (di, se) = d_gap_from_fit(&back.clearance, &f).unwrap();
        let (dj, _) = invert_d_gap(&map, f.params["g_d"], f.stderr["g_d"]);
        assert!((di / dj - 1.0).abs() < 1e-9);
        println!(
            "held-out {d_um} um: g_d {:.6} -> {:.2} ± {:.2} um",
            f.params["g_d"],
            di * 1e6,
            se * 1e6
        );
        assert!(
            (di / d - 1.0).abs() < 0.10,
            "held-out {d_um} um inverted to {:.2} um",
            di * 1e6
        );
        assert!(se > 0.0 && se < 0.05 * d, "stderr {se}");
        let _ = k;
    }
    // a fit without g_d gives no d_gap
    assert!(d_gap_from_fit(&map, &map.reference).is_none());
}

/// Broken tooth: the once-per-revolution pulse grows with severity (measured on 1-s records,
/// 500 Pa noise: peak k_km K_m norm 50 / 645 / 949 kPa, once-per-rev content 2.7 / 25.7 /
/// 37.8 kPa at breakage 0.2 / 0.5 / 0.7); the frequency shift K_m of `breakage_shift` comes
/// out ~0 (measured 2e-6 / 3e-7 / 2e-7 Hz², within ~2 stderr of 0; √K_m < 2 mHz).
#[test]
fn breakage_pulse_grows_with_severity_and_k_m_is_zero() {
    let s = spec();
    let map = breakage_map(
        &s,
        &[0.2, 0.5, 0.7],
        &MapOptions {
            duration: 1.0,
            noise_pa: 500.0,
            ..MapOptions::default()
        },
    )
    .unwrap();
    for p in &map.points {
        println!(
            "breakage {:.2}: peak {:.0} Pa, rev1 {:.0} Pa, theta_b {:.3}, kappa_b {:.1}, rel {:.2e} (no pulse {:.2e}); K_m {:.2e} ± {:.1e} Hz² (rel {:.2e})",
            p.severity, p.pulse_norm, p.pulse_rev1_norm, p.theta_b, p.kappa_b, p.rel_error, p.rel_error_no_pulse, p.k_m, p.k_m_stderr, p.rel_error_shift
        );
    }
    let pts = &map.points;
    for w in pts.windows(2) {
        assert!(
            w[1].pulse_norm > w[0].pulse_norm,
            "pulse peak not growing: {} -> {}",
            w[0].severity,
            w[1].severity
        );
        assert!(
            w[1].pulse_rev1_norm > w[0].pulse_rev1_norm,
            "pulse content not growing: {} -> {}",
            w[0].severity,
            w[1].severity
        );
    }
    for p in pts {
        // the pulse explains the breakage lines where the kinematic regime acts (> 0.323)
        if p.severity >= 0.5 {
            assert!(
                p.rel_error < 0.2 * p.rel_error_no_pulse,
                "pulse does not help at {}",
                p.severity
            );
        }
        // no frequency shift: √K_m below 0.01 Hz (a shift of 0.01 Hz moves order 1 by 0.01 Hz)
        assert!(p.k_m < 1e-4, "K_m = {} Hz² at {}", p.k_m, p.severity);
        // (the shift fit is a superset; where it ends worse than the pulse fit it is a local
        // minimum of the s = √K_m / k_km,m degeneracy, reported in the map, not asserted)
    }
}

/// simulate_record writes a loadable record whose sidecar carries the physical truth.
#[test]
fn simulate_record_writes_record_and_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("worn.npy");
    let pump = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.toml"
    ));
    let opts = SimOptions {
        duration: 0.25,
        d_gap: Some(60e-6),
        breakage: 0.3,
        noise_pa: 100.0,
        seed: 5,
        ..SimOptions::default()
    };
    let r = simulate_record(pump, &opts, &out).unwrap();
    let rec = pulsefit::records::load(&out, &Default::default()).unwrap();
    assert_eq!(rec.samples.len(), 5120);
    assert_eq!(rec.fs, 20480.0);
    assert_eq!(rec.teeth, Some(10));
    assert_eq!(rec.rpm, Some(1050.0));
    for (a, b) in rec.samples.iter().zip(&r.pressure) {
        assert!((a - b).abs() <= 1e-6 * b.abs() + 1e-3); // f32 storage
    }
    let t = rec.truth.unwrap();
    assert_eq!(t.params["d_gap"], 60e-6);
    assert_eq!(t.params["f_r"], 17.5);
    assert_eq!(t.extra["breakage"].as_float(), Some(0.3));
    assert_eq!(t.extra["d_gap_um"].as_float(), Some(60.0));
    assert_eq!(t.extra["d_ref"].as_float(), Some(25e-6));
    assert!(t.extra["pump_file"]
        .as_str()
        .unwrap()
        .ends_with("cbw10.toml"));
    assert_eq!(t.seed, Some(5));
    assert_eq!(t.noise_pa, Some(100.0));
}
