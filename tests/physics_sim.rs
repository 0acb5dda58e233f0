//! (b)–(e) and the Eq. 12 checks on the simulator.
use pulsefit::physics::*;
use std::f64::consts::PI;

fn spec() -> PumpSpec {
    PumpSpec::load(concat!(env!("CARGO_MANIFEST_DIR"), "/data/pumps/cbw10.toml")).unwrap()
}

fn opts(duration: f64) -> SimOptions {
    SimOptions { duration, ..SimOptions::default() }
}

#[test]
fn mass_balance_and_mean_pressure() {
    let s = spec();
    let r = simulate(&s, &opts(2.0)).unwrap();
    // delivered flow computed independently from the pressure samples through the orifice law
    let k = r.orifice_k;
    let q_samples = r.pressure_clean.iter().map(|p| k * (p - s.circuit.tank_pressure).sqrt()).sum::<f64>()
        / r.pressure_clean.len() as f64;
    let expect = displacement(&s) * s.f_r() - r.leakage_mean;
    let rel = (q_samples / expect - 1.0).abs();
    println!(
        "mean p = {:.1} Pa, Q_load(samples) = {:.6e}, D n - leak = {:.6e}, rel {rel:.2e}; \
         RK4 mean_flow = {:.6e}, q_kin = {:.6e}, leak = {:.4e} (series {:.4e}, radial {:.4e}), storage {:.2e}, max|lam h| {:.3}",
        r.mean_pressure, q_samples, expect, r.mean_flow, r.q_kinematic_mean, r.leakage_mean,
        r.leakage_series_mean, r.leakage_radial_mean, r.storage_flow, r.max_lambda_h
    );
    assert!(rel < 1e-3);
    assert!((r.q_kinematic_mean / r.ideal_flow - 1.0).abs() < 1e-6);
    assert!(((r.mean_flow + r.leakage_mean + r.storage_flow) / r.q_kinematic_mean - 1.0).abs() < 1e-9);
    // (d) mean pressure at the operating point
    assert!((r.mean_pressure / 0.5e6 - 1.0).abs() < 0.02, "mean pressure {}", r.mean_pressure);
    assert!(r.max_lambda_h < 0.5);
}

fn slope(xs: &[f64], ys: &[f64]) -> f64 {
    let lx: Vec<f64> = xs.iter().map(|x| x.ln()).collect();
    let ly: Vec<f64> = ys.iter().map(|y| y.ln()).collect();
    let n = lx.len() as f64;
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = lx.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

#[test]
fn leakage_grows_as_d_cubed() {
    let s = spec();
    let dp = 0.5e6;
    let ds: Vec<f64> = (0..7).map(|i| 10e-6 * 10f64.powf(i as f64 / 6.0)).collect();
    // Leakage is affine in dp: Q = a(d) dp + c(d). The pressure-driven (Poiseuille) part that
    // depends on the clearance is (a(d) - a(0)) dp; the Couette part c(d) - c(0) is the dp = 0
    // leakage (Eq. 5's b_f w r_m d/2 term, linear in d).
    let q = |dp: f64, d: f64| mean_leakage(&s, dp, d);
    let pois: Vec<f64> = ds.iter().map(|&d| (q(dp, d) - q(0.0, d)) - (q(dp, 1e-9) - q(0.0, 1e-9))).collect();
    let couette: Vec<f64> = ds.iter().map(|&d| q(0.0, d) - q(0.0, 1e-9)).collect();
    let total: Vec<f64> = pois.iter().zip(&couette).map(|(a, b)| a + b).collect();
    for ((d, p), c) in ds.iter().zip(&pois).zip(&couette) {
        println!("d = {:6.2} um: clearance Poiseuille {:.4e} m3/s, Couette {:.4e} m3/s ({:.1} % of the clearance part)", d * 1e6, p, c, 100.0 * c / (p + c));
    }
    let sl = slope(&ds, &pois);
    let sl_total = slope(&ds, &total);
    println!("log-log slope over 10-100 um at dp = 0.5 MPa: Poiseuille part {sl:.4}, with the Couette part {sl_total:.4}");
    assert!((sl - 3.0).abs() < 0.05);
    // documented: with Eq. 5's Couette term the clearance leakage at 0.5 MPa is far from cubic
    assert!(sl_total < 2.5);
    // the simulator's Eq. 3 radial part, normalised by its mean dp, is exactly cubic
    let rs: Vec<SimResult> = [10e-6, 31.6e-6, 100e-6].iter().map(|&d| simulate(&s, &SimOptions { d_gap: Some(d), ..opts(0.4) }).unwrap()).collect();
    let g: Vec<f64> = rs.iter().map(|r| r.leakage_radial_mean / (r.mean_pressure - s.circuit.inlet_pressure)).collect();
    let sl2 = slope(&[10e-6, 31.6e-6, 100e-6], &g);
    println!("simulated radial conductance slope {sl2:.5}; mean p at 10/31.6/100 um: {:.0} {:.0} {:.0} Pa",
        rs[0].mean_pressure, rs[1].mean_pressure, rs[2].mean_pressure);
    assert!((sl2 - 3.0).abs() < 0.01);
}

#[test]
fn convergence_of_the_first_mesh_harmonic() {
    let s = spec();
    for br in [0.0, 0.5] {
        let amp = |sub: usize| {
            let r = simulate(&s, &SimOptions { substeps: sub, breakage: br, ..opts(1.0) }).unwrap();
            tone_amplitude(&r.pressure_clean, r.fs, r.f_z)
        };
        let (a4, a8, a16) = (amp(4), amp(8), amp(16));
        let (c1, c2) = ((a4 / a8 - 1.0).abs(), (a8 / a16 - 1.0).abs());
        println!("breakage {br}: A(f_z) at 4/8/16 substeps = {a4:.4} / {a8:.4} / {a16:.4} Pa; change 4->8 {c1:.2e}, 8->16 {c2:.2e}");
        assert!(c1 < 1e-3 && c2 < 1e-3);
    }
}

#[test]
fn breakage_adds_once_per_revolution_lines() {
    let s = spec();
    // 0 and three severities above the early-contact-end threshold (0.323); between 0.05 and
    // 0.45 the f_r line is set by the (saturated) leakage step and is not monotonic: see report
    let sev = [0.0, 0.5, 0.7, 0.9];
    let mut prev: Option<[f64; 3]> = None;
    for &b in &sev {
        let r = simulate(&s, &SimOptions { breakage: b, broken_tooth: 3, ..opts(2.0) }).unwrap();
        let (fr, fz) = (r.f_r, r.f_z);
        let x = &r.pressure_clean;
        let a = [tone_amplitude(x, r.fs, fr), tone_amplitude(x, r.fs, fz - fr), tone_amplitude(x, r.fs, fz + fr)];
        let a1 = tone_amplitude(x, r.fs, fz);
        let a2fr = tone_amplitude(x, r.fs, 2.0 * fr);
        println!(
            "breakage {b:4.2}: mean p {:.0} Pa, leak {:.4e} m3/s; A(f_r) {:.2} Pa, A(2f_r) {:.2} Pa, A(f_z-f_r) {:.2} Pa, A(f_z) {:.1} Pa, A(f_z+f_r) {:.2} Pa, contact loss {}",
            r.mean_pressure, r.leakage_mean, a[0], a2fr, a[1], a1, a[2], r.contact_loss
        );
        if let Some(p) = prev {
            for i in 0..3 {
                assert!(a[i] > p[i], "line {i} not growing at breakage {b}: {} <= {}", a[i], p[i]);
            }
        }
        prev = Some(a);
    }
}

/// Hann-windowed DFT magnitude at f.
fn hann_amp(x: &[f64], fs: f64, f: f64) -> f64 {
    let n = x.len();
    let (mut re, mut im) = (0.0, 0.0);
    for (k, v) in x.iter().enumerate() {
        let w = 0.5 - 0.5 * (2.0 * PI * k as f64 / n as f64).cos();
        let ph = 2.0 * PI * f * k as f64 / fs;
        re += w * v * ph.cos();
        im -= w * v * ph.sin();
    }
    (re * re + im * im).sqrt()
}

#[test]
fn broken_tooth_does_not_shift_the_mesh_frequency() {
    let s = spec();
    let r = simulate(&s, &SimOptions { breakage: 0.7, broken_tooth: 3, ..opts(4.0) }).unwrap();
    let (fr, fz) = (r.f_r, r.f_z);
    let x = &r.pressure_clean;
    // over 70 revolutions (k + 1/2) f_r is orthogonal to every k f_r line
    let on = tone_amplitude(x, r.fs, fz);
    let off = tone_amplitude(x, r.fs, fz + 0.5 * fr);
    let off2 = tone_amplitude(x, r.fs, 2.0 * fz - 0.5 * fr);
    println!("A(f_z) = {on:.2} Pa, A(f_z + f_r/2) = {off:.3e} Pa, A(2 f_z - f_r/2) = {off2:.3e} Pa");
    assert!(off / on < 1e-4 && off2 / on < 1e-4);
    // peak search around m f_z (Hann window, 0.005 Hz grid): the apparent sqrt(K_m) is 0
    for m in 1..=3 {
        let f0 = m as f64 * fz;
        let mut best = (0.0, f0);
        let mut f = f0 - 2.0;
        while f <= f0 + 2.0 {
            let a = hann_amp(x, r.fs, f);
            if a > best.0 {
                best = (a, f);
            }
            f += 0.005;
        }
        println!("order {m}: peak at {:.4} Hz, m f_z = {f0:.4} Hz, offset {:+.4} Hz", best.1, best.1 - f0);
        assert!((best.1 - f0).abs() < 0.006);
    }
}

#[test]
fn mesh_harmonics_versus_side_clearance() {
    let s = spec();
    let d_ref = s.clearance.d_gap;
    let ds = [15e-6, 40e-6, 60e-6, 80e-6];
    let pts = clearance_gain_curve(&s, &SimOptions { duration: 2.0, ..SimOptions::default() }, &ds, 3).unwrap();
    let r0 = simulate(&s, &opts(2.0)).unwrap();
    println!("d_ref = 25 um: mean p {:.0} Pa, A(f_z) {:.2} Pa", r0.mean_pressure, tone_amplitude(&r0.pressure_clean, r0.fs, r0.f_z));
    for p in &pts {
        let x = (p.d_gap / d_ref).powi(3) - 1.0;
        println!(
            "d = {:4.0} um: mean p {:8.0} Pa, leak {:.4e} m3/s, A1 {:8.2} A2 {:7.2} A3 {:6.2} Pa, g1 {:.5} g2 {:.5} g3 {:.5}, kappa_1 (pointwise) {:+.3e}",
            p.d_gap * 1e6, p.mean_pressure, p.leakage_mean, p.harmonics[0], p.harmonics[1], p.harmonics[2],
            p.gain[0], p.gain[1], p.gain[2], (p.gain[0] - 1.0) / x
        );
    }
    for m in 1..=3 {
        println!("least-squares kappa, order {m}: {:+.4e}", fit_kappa(&pts, d_ref, m));
    }
    // more clearance: lower mean pressure and smaller first mesh harmonic
    for w in pts.windows(2) {
        assert!(w[1].mean_pressure < w[0].mean_pressure);
        assert!(w[1].harmonics[0] < w[0].harmonics[0]);
    }
    assert!(fit_kappa(&pts, d_ref, 1) < 0.0);
}

#[test]
fn breakage_severity_table() {
    // The two regimes of the broken tooth: (1) breakage < 0.323 (early-contact-end threshold):
    // leakage only; the enlarged tip gap already removes the tooth from the sealing chain at
    // 5 % of the addendum, so the once-per-turn lines saturate; (2) above it, the early end
    // of the tooth's contact adds a kinematic flow jump once per turn and the lines grow.
    let s = spec();
    let sev = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
    let rows: Vec<(f64, [f64; 4])> = sev
        .iter()
        .map(|&b| {
            let r = simulate(&s, &SimOptions { breakage: b, broken_tooth: 3, ..opts(2.0) }).unwrap();
            let t = |f: f64| tone_amplitude(&r.pressure_clean, r.fs, f);
            let v = [t(r.f_r), t(r.f_z - r.f_r), t(r.f_z), t(r.f_z + r.f_r)];
            println!(
                "breakage {b:4.2}: A(f_r) {:8.1}  A(f_z-f_r) {:8.1}  A(f_z) {:8.0}  A(f_z+f_r) {:8.1} Pa  mean p {:.0} Pa  contact loss {}",
                v[0], v[1], v[2], v[3], r.mean_pressure, r.contact_loss
            );
            (b, v)
        })
        .collect();
    let leak_regime: Vec<f64> = rows.iter().filter(|r| r.0 <= 0.3).map(|r| r.1[0]).collect();
    let (mx, mn) = leak_regime.iter().fold((f64::MIN, f64::MAX), |(a, b), &v| (a.max(v), b.min(v)));
    assert!(mx / mn < 1.06, "leakage regime not saturated: {mn}..{mx}");
    let kin: Vec<&(f64, [f64; 4])> = rows.iter().filter(|r| r.0 >= 0.5).collect();
    for w in kin.windows(2) {
        for i in [0, 1, 3] {
            assert!(w[1].1[i] > w[0].1[i], "kinematic regime line {i} not growing at {}", w[1].0);
        }
    }
}
