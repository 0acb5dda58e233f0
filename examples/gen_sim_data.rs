//! Generate the shipped simulated records (`data/sim/`) and the pump maps (`data/pumps/`):
//!
//!   cargo run --release --example gen_sim_data            # records and maps
//!   cargo run --release --example gen_sim_data -- records # records only
//!   cargo run --release --example gen_sim_data -- maps    # maps only
//!
//! Deterministic (fixed seeds). See data/sim/README.md.
use std::path::Path;

use pulsefit::app::build_and_write_maps;
use pulsefit::physics::maps::{simulate_record, MapOptions};
use pulsefit::physics::SimOptions;

const PUMP: &str = "data/pumps/cbw10.toml";

fn main() -> anyhow::Result<()> {
    let what = std::env::args().nth(1).unwrap_or_else(|| "all".into());
    if what == "all" || what == "records" {
        std::fs::create_dir_all("data/sim")?;
        // name, d_gap (None: the pump file's d_ref = 25 um), breakage, seed
        let runs: [(&str, Option<f64>, f64, u64); 4] = [
            ("cbw10_healthy", None, 0.0, 101),
            ("cbw10_worn_50um", Some(50e-6), 0.0, 102),
            ("cbw10_worn_80um", Some(80e-6), 0.0, 103),
            ("cbw10_broken_0p7", None, 0.7, 104),
        ];
        for (name, d, b, seed) in runs {
            let opts = SimOptions {
                duration: 30.0,
                d_gap: d,
                breakage: b,
                noise_pa: 1000.0,
                seed,
                ..SimOptions::default()
            };
            let out = format!("data/sim/{name}.npy");
            let r = simulate_record(Path::new(PUMP), &opts, Path::new(&out))?;
            println!(
                "{out}: {} samples, mean p {:.0} Pa, d_gap {:.0} um, breakage {}",
                r.pressure.len(),
                r.mean_pressure,
                r.d_gap * 1e6,
                r.breakage
            );
        }
    }
    if what == "all" || what == "maps" {
        let d: Vec<f64> = [
            15.0, 20.0, 30.0, 35.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0,
        ]
        .iter()
        .map(|v| v * 1e-6)
        .collect();
        let sev = [0.0, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];
        // clearance map: clean 2-s records; breakage map: 1-s records with 500 Pa noise.
        let copts = MapOptions {
            duration: 2.0,
            noise_pa: 0.0,
            ..MapOptions::default()
        };
        let bopts = MapOptions {
            duration: 1.0,
            noise_pa: 500.0,
            ..MapOptions::default()
        };
        let t = std::time::Instant::now();
        let map = build_and_write_maps(
            Path::new(PUMP),
            &d,
            &sev,
            &copts,
            &bopts,
            Path::new("data/pumps/cbw10"),
        )?;
        let c = &map.clearance;
        println!(
            "maps in {:.0} s: kappa(d_ref held) = {:.3e}, kappa = {:.3e}, d_ref = {:.2} um, cubic rms {:.2e}",
            t.elapsed().as_secs_f64(),
            c.kappa_at_d_ref,
            c.kappa,
            c.kappa_d_ref * 1e6,
            c.cubic_rms
        );
    }
    Ok(())
}
