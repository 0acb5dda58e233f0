//! A paper-length record (30 s at 20.48 kHz, 8 RK4 substeps) simulates in full; its time
//! is printed.
use pulsefit::physics::*;

#[test]
fn thirty_seconds_at_paper_rate() {
    let s = PumpSpec::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.toml"
    ))
    .unwrap();
    let t = std::time::Instant::now();
    let r = simulate(
        &s,
        &SimOptions {
            duration: 30.0,
            breakage: 0.45,
            noise_pa: 2000.0,
            quantization_pa: Some(50.0),
            seed: 7,
            ..SimOptions::default()
        },
    )
    .unwrap();
    let el = t.elapsed().as_secs_f64();
    println!(
        "30 s record: {} samples in {el:.2} s (mean p {:.0} Pa)",
        r.pressure.len(),
        r.mean_pressure
    );
    // its time is printed, not asserted (speed belongs in benches/)
    assert_eq!(r.pressure.len(), 614_400);
}
