//! Performance: a paper-length record (30 s at 20.48 kHz, 8 RK4 substeps).
use pulsefit::physics::*;

#[test]
fn thirty_seconds_at_paper_rate() {
    let s = PumpSpec::load(concat!(env!("CARGO_MANIFEST_DIR"), "/data/pumps/cbw10.toml")).unwrap();
    let t = std::time::Instant::now();
    let r = simulate(&s, &SimOptions { duration: 30.0, breakage: 0.45, noise_pa: 2000.0, quantization_pa: Some(50.0), seed: 7, ..SimOptions::default() }).unwrap();
    let el = t.elapsed().as_secs_f64();
    println!("30 s record: {} samples in {el:.2} s (mean p {:.0} Pa)", r.pressure.len(), r.mean_pressure);
    assert_eq!(r.pressure.len(), 614_400);
    if cfg!(debug_assertions) {
        return;
    }
    assert!(el < 10.0, "too slow: {el:.2} s");
}
