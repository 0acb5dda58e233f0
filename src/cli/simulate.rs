//! `pulsefit simulate`: the lumped-parameter pump (not Eq. 12), a record and its truth.

use std::path::PathBuf;

use anyhow::Result;

use super::out::outln;
use pulsefit::app::{self, bad_input};
use pulsefit::observe::Obs;

/// Simulate the lumped-parameter pump (not Eq. 12): a record and its physical truth
#[derive(clap::Args)]
pub struct Args {
    /// Pump description (TOML), e.g. data/pumps/cbw10.toml
    #[arg(long)]
    pump: PathBuf,
    /// Record to write; its sidecar (with the truth) goes beside it
    #[arg(long)]
    out: PathBuf,
    /// Side clearance, m (default: the pump file's healthy value)
    #[arg(long)]
    d_gap: Option<f64>,
    /// Broken-tooth severity: fraction of the tooth's tip height lost, 0..1
    #[arg(long, default_value_t = 0.0)]
    breakage: f64,
    /// Seed of the sensor noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Sensor noise std, Pa
    #[arg(long, default_value_t = 1000.0)]
    noise: f64,
    /// Sampling rate, Hz
    #[arg(long, default_value_t = 20480.0)]
    fs: f64,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    app::check_synth_size("simulate", a.duration, a.fs)?;
    let refuse = |m: String| -> Result<()> { Err(bad_input(m).into()) };
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        return refuse(format!(
            "simulate: --noise {} Pa must be finite and ≥ 0",
            a.noise
        ));
    }
    if !(0.0..=1.0).contains(&a.breakage) {
        return refuse(format!(
            "simulate: --breakage {} must be in [0, 1]",
            a.breakage
        ));
    }
    if let Some(d) = a.d_gap {
        if !(d.is_finite() && d > 0.0 && d < 1e-3) {
            return refuse(format!(
                "simulate: --d-gap {d} m must be positive and below 1 mm"
            ));
        }
    }
    app::check_outputs(
        &[("--pump".into(), a.pump.clone())],
        &[
            ("--out".into(), a.out.clone()),
            (
                "the sidecar of --out".into(),
                pulsefit::records::sidecar_path(&a.out),
            ),
        ],
    )?;
    let opts = pulsefit::physics::SimOptions {
        d_gap: a.d_gap,
        breakage: a.breakage,
        seed: a.seed,
        duration: a.duration,
        noise_pa: a.noise,
        fs: a.fs,
        ..Default::default()
    };
    obs.begin(&format!("simulate: {} s of the pump", a.duration), 0);
    let r = pulsefit::physics::maps::simulate_record(&a.pump, &opts, &a.out);
    obs.end();
    let r = r?;
    outln!(
        "wrote {} ({} samples at {} Hz): d_gap {:.1} µm, breakage {:.2}, mean pressure {:.4} MPa, f_r {:.4} Hz, z {}",
        a.out.display(),
        r.pressure.len(),
        r.fs,
        r.d_gap * 1e6,
        r.breakage,
        r.mean_pressure / 1e6,
        r.f_r,
        r.teeth
    );
    Ok(())
}
