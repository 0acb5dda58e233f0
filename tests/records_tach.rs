//! Tachometer speed: a synthetic pulse train with known speed and drift, noise robustness,
//! and the PHM 2009 records (`/work/shared/data/gear-vibration`) against the README table.

use std::path::PathBuf;
use std::time::Instant;

use pulsefit::records::*;

/// Trapezoid pulse train, `ppr` pulses per revolution, shaft frequency f0 + a·t, levels
/// −0.6 / 4.96 V, linear ramps `w` of a pulse period wide. Returns the signal and the exact
/// times of the rising-ramp midpoints (where the threshold sits).
fn trapezoid(
    fs: f64,
    n: usize,
    ppr: u32,
    f0: f64,
    a: f64,
    phi0: f64,
    w: f64,
) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi) = (-0.6, 4.96);
    let x = (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            let phi = phi0 + f0 * t + 0.5 * a * t * t;
            let u = (ppr as f64 * phi).fract();
            let y = if u < w {
                -1.0 + 2.0 * u / w
            } else if u < 0.5 {
                1.0
            } else if u < 0.5 + w {
                1.0 - 2.0 * (u - 0.5) / w
            } else {
                -1.0
            };
            lo + (hi - lo) * (y + 1.0) / 2.0
        })
        .collect();
    let t_end = (n - 1) as f64 / fs;
    let mut edges = Vec::new();
    let first = (ppr as f64 * phi0).ceil() as i64;
    for j in first.. {
        let c = (j as f64 + w / 2.0) / ppr as f64 - phi0; // f0 t + a t²/2 = c
        let t = if a == 0.0 {
            c / f0
        } else {
            (-f0 + (f0 * f0 + 2.0 * a * c).sqrt()) / a
        };
        if t < 0.0 {
            continue;
        }
        if t > t_end {
            break;
        }
        edges.push(t);
    }
    (x, edges)
}

#[test]
fn synthetic_speed_and_drift() {
    let fs = 50_000.0;
    let ppr = 10;
    for (f0, a) in [(29.9, 0.0), (29.9, 0.35), (17.5, -0.8)] {
        let (x, edges) = trapezoid(fs, 200_000, ppr, f0, a, 0.083, 0.05);
        let t = tach_speed(&x, fs, ppr).unwrap();
        let revs = (edges.len() - 1) / ppr as usize;
        let want_times: Vec<f64> = (0..=revs).map(|k| edges[k * ppr as usize]).collect();
        assert_eq!(t.rev_times.len(), want_times.len());
        for (g, w) in t.rev_times.iter().zip(&want_times) {
            assert!((g - w).abs() < 1e-9, "edge {g} vs {w}");
        }
        let span = want_times[revs] - want_times[0];
        let want_fr = revs as f64 / span;
        // for a linear speed the mean speed over the span is the speed at its middle
        let mid = 0.5 * (want_times[0] + want_times[revs]);
        assert!((want_fr - (f0 + a * mid)).abs() < 1e-9);
        assert!(
            ((t.f_r - want_fr) / want_fr).abs() < 1e-6,
            "f_r {} vs {}",
            t.f_r,
            want_fr
        );
        if a == 0.0 {
            assert!(t.drift_hz_per_s.abs() < 1e-6, "drift {}", t.drift_hz_per_s);
        } else {
            assert!(
                ((t.drift_hz_per_s - a) / a).abs() < 1e-6,
                "drift {} vs {a}",
                t.drift_hz_per_s
            );
        }
        assert_eq!(t.rev_speeds.len(), revs);
        for (k, s) in t.rev_speeds.iter().enumerate() {
            let m = 0.5 * (want_times[k] + want_times[k + 1]);
            assert!((s - (f0 + a * m)).abs() < 1e-6, "rev {k}: {s}");
        }
    }
}

#[test]
fn noisy_square_wave_no_double_edges() {
    // hard square wave (no ramps) with noise of ±8 % of the swing and a spike
    let fs = 40_000.0;
    let ppr = 4;
    let f = 12.5;
    let mut state: u64 = 12345;
    let mut rnd = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut x: Vec<f64> = (0..80_000)
        .map(|i| {
            let u = (i as f64 / fs * f * ppr as f64 + 0.3).fract();
            (if u < 0.5 { 5.0 } else { 0.0 }) + 0.4 * rnd()
        })
        .collect();
    x[600] = 60.0; // a spike during a high phase must not move the levels
    let t = tach_speed(&x, fs, ppr).unwrap();
    // 2 s at 12.5 Hz: 100 rising edges (the record starts high), so 24 full revolutions
    assert_eq!(t.rev_times.len(), 25, "{}", t.rev_times.len());
    assert!((t.f_r - f).abs() < 2e-3, "{}", t.f_r);
    assert!(t.drift_hz_per_s.abs() < 0.01, "{}", t.drift_hz_per_s);
}

#[test]
fn tach_errors() {
    let e = tach_speed(&[0.0; 100], 1000.0, 10).unwrap_err().to_string();
    assert!(e.contains("tach") && e.contains("flat"), "{e}");
    let x: Vec<f64> = (0..1000)
        .map(|i| if (i / 50) % 2 == 0 { 0.0 } else { 1.0 })
        .collect();
    let e = tach_speed(&x, 1000.0, 10).unwrap_err().to_string();
    assert!(e.contains("rising edge") && e.contains("11"), "{e}");
    assert!(tach_speed(&x, 0.0, 1).is_err());
    assert!(tach_speed(&x, 1000.0, 0).is_err());
    // 10 pulses, ppr 1: 9 revolutions of 100 samples each
    let t = tach_speed(&x, 1000.0, 1).unwrap();
    assert_eq!(t.rev_speeds.len(), 9);
    assert!((t.f_r - 10.0).abs() < 1e-9, "{}", t.f_r);
}

fn phm_dir() -> Option<PathBuf> {
    let rel = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/gear-vibration");
    let d = match std::env::var("PULSEFIT_PHM_DIR") {
        Ok(v) => PathBuf::from(v),
        Err(_) if rel.exists() => rel,
        Err(_) => PathBuf::from("/work/shared/data/gear-vibration"),
    };
    if d.join("phm09_spur1_30hz_High_1.txt.gz").exists() {
        Some(d)
    } else {
        eprintln!(
            "SKIPPED: PHM records not found in {} (set PULSEFIT_PHM_DIR)",
            d.display()
        );
        None
    }
}

fn phm_opts() -> LoadOptions {
    LoadOptions {
        fs: Some(66666.67),
        column: Some(0),
        tach_column: Some(2),
        tach_ppr: Some(10),
        unit: Some("V".into()),
        ..Default::default()
    }
}

#[test]
fn phm_spur1_loads_with_readme_speed() {
    let Some(dir) = phm_dir() else { return };
    let p = dir.join("phm09_spur1_30hz_High_1.txt.gz");
    let t0 = Instant::now();
    let r = load(&p, &phm_opts()).unwrap();
    eprintln!("spur1: loaded in {:.3} s", t0.elapsed().as_secs_f64());
    assert_eq!(r.samples.len(), 266_655);
    assert_eq!(r.fs, 66666.67);
    assert_eq!(r.unit, Unit::V);
    // first row: "  1.8463000e-002 -2.1362000e-003  4.9036000e+000"
    assert_eq!(r.samples[0], 1.8463e-2);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    let t = r.tach.unwrap();
    eprintln!(
        "spur1: f_r {:.5} Hz, drift {:.5} Hz/s, {} revolutions",
        t.f_r,
        t.drift_hz_per_s,
        t.rev_speeds.len()
    );
    assert!((t.f_r - 29.905).abs() < 0.005, "f_r {}", t.f_r);
    assert!(
        (118..=120).contains(&t.rev_speeds.len()),
        "{}",
        t.rev_speeds.len()
    );
    let spread = t
        .rev_speeds
        .iter()
        .map(|s| (s - t.f_r).abs())
        .fold(0.0, f64::max);
    assert!(spread < 0.2, "per-revolution spread {spread}");
    // the second accelerometer column
    let r2 = load(
        &p,
        &LoadOptions {
            column: Some(1),
            ..phm_opts()
        },
    )
    .unwrap();
    assert_eq!(r2.samples[0], -2.1362e-3);
}

#[test]
fn phm_all_records_match_readme_table() {
    let Some(dir) = phm_dir() else { return };
    let table = [
        ("spur1", 29.905, 266_655),
        ("spur2", 29.889, 266_656),
        ("spur3", 29.919, 266_656),
        ("spur4", 29.922, 266_656),
        ("helical1", 29.930, 266_656),
        ("helical2", 29.910, 266_656),
        ("helical5", 29.929, 266_656),
    ];
    for (case, f_r, n) in table {
        let p = dir.join(format!("phm09_{case}_30hz_High_1.txt.gz"));
        let r = load(&p, &phm_opts()).unwrap();
        assert_eq!(r.samples.len(), n, "{case}");
        let t = r.tach.unwrap();
        eprintln!(
            "{case}: f_r {:.4} (README {f_r}), drift {:.4} Hz/s",
            t.f_r, t.drift_hz_per_s
        );
        assert!((t.f_r - f_r).abs() < 0.005, "{case}: {} vs {f_r}", t.f_r);
    }
}
