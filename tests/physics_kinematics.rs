//! (a) Kinematic flow against the Manring–Kasaragadda closed forms.
use pulsefit::physics::*;
use std::f64::consts::PI;

fn spec() -> PumpSpec {
    PumpSpec::load(concat!(env!("CARGO_MANIFEST_DIR"), "/data/pumps/cbw10.toml")).unwrap()
}

#[test]
fn mean_peak_to_peak_and_harmonics_match_closed_form() {
    let s = spec();
    let z = s.gear.teeth as f64;
    let pitch = 2.0 * PI / z;
    let n = 200_000usize; // grid points per tooth pitch; includes s = 0 and s = -p_b/2
    let q: Vec<f64> = (0..n).map(|i| kinematic_flow(&s, i as f64 / n as f64 * pitch)).collect();
    // mean: trapezoid on a periodic grid (the ripple is continuous; kink at the switch)
    let mean = q.iter().sum::<f64>() / n as f64;
    let rel_mean = (mean / mean_flow(&s) - 1.0).abs();
    let (mx, mn) = q.iter().fold((f64::MIN, f64::MAX), |(a, b), &v| (a.max(v), b.min(v)));
    let rel_pp = ((mx - mn) / ripple_peak_to_peak(&s) - 1.0).abs();
    println!("mean rel err {rel_mean:.3e}, p-p rel err {rel_pp:.3e}, Q = {:.4e} m3/s, p-p = {:.4e} m3/s ({:.2} % of mean)",
        mean_flow(&s), ripple_peak_to_peak(&s), 100.0 * ripple_peak_to_peak(&s) / mean_flow(&s));
    assert!(rel_mean < 1e-6);
    assert!(rel_pp < 1e-6);
    // over a whole revolution the mean is D n as well
    let nr = 500_000usize;
    let mrev = (0..nr).map(|i| kinematic_flow(&s, (i as f64 + 0.5) / nr as f64 * 2.0 * PI)).sum::<f64>() / nr as f64;
    assert!((mrev / mean_flow(&s) - 1.0).abs() < 1e-6);

    let a1 = ripple_harmonic(&s, 1);
    for k in 1..=8usize {
        let c = 2.0 / n as f64
            * q.iter().enumerate().map(|(i, v)| v * (k as f64 * 2.0 * PI * i as f64 / n as f64).cos()).sum::<f64>();
        let sgn = if k % 2 == 1 { 1.0 } else { -1.0 };
        let closed = sgn * ripple_harmonic(&s, k);
        let ratio = c.abs() * (k * k) as f64 / c_first(&q, n);
        println!("k={k}: DFT {c:+.6e}, closed {closed:+.6e}, k^2 A_k/A_1 = {ratio:.6}");
        assert!((c / closed - 1.0).abs() < 1e-4, "harmonic {k}");
        assert!((ratio - 1.0).abs() < 0.02, "1/k^2 law at k={k}");
    }
    assert!((c_first(&q, n) / a1 - 1.0).abs() < 1e-4);
}

fn c_first(q: &[f64], n: usize) -> f64 {
    (2.0 / n as f64 * q.iter().enumerate().map(|(i, v)| v * (2.0 * PI * i as f64 / n as f64).cos()).sum::<f64>()).abs()
}

#[test]
fn broken_tooth_kinematics() {
    let s = spec();
    let (b1, b2) = breakage_thresholds(&s);
    let nr = 400_000usize;
    let rev_mean = |br: f64| {
        (0..nr).map(|i| kinematic_flow_broken(&s, (i as f64 + 0.5) / nr as f64 * 2.0 * PI, br, 3)).sum::<f64>()
            / nr as f64
    };
    let healthy = mean_flow(&s);
    // below the early-contact-end threshold the kinematic flow is exactly the healthy one
    let below = rev_mean(0.9 * b1);
    println!("thresholds: early contact end at breakage {b1:.4}, contact loss at {b2:.4}");
    assert!((below / healthy - 1.0).abs() < 1e-9);
    for br in [0.45, 0.7, 1.0] {
        let m = rev_mean(br);
        println!("breakage {br}: rev-mean kinematic flow change {:.4e} relative", m / healthy - 1.0);
        assert!(m < healthy);
    }
}
