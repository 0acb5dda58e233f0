//! `pulsefit synth`: a record drawn from Eq. 12 with noise, and its sidecar.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{Named, OrderFlags};
use super::out::outln;
use pulsefit::app::{self, SynthRequest};
use pulsefit::synth::{self, Preset};

/// Write a record drawn from Eq. 12 with noise, and its sidecar holding the true parameters
#[derive(clap::Args)]
pub struct Args {
    /// Parameter set of the record
    #[arg(long, value_parser = Named::<Preset>::new())]
    preset: Preset,
    /// Record to write (.npy, .csv, .wav …); its sidecar TOML goes beside it
    #[arg(long)]
    out: PathBuf,
    /// Seed of the noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds
    #[arg(long, default_value_t = synth::RIG_DURATION)]
    duration: f64,
    /// Sampling rate, Hz
    #[arg(long, default_value_t = synth::RIG_FS)]
    fs: f64,
    /// Shaft speed, rev/min
    #[arg(long, default_value_t = synth::RIG_RPM)]
    rpm: f64,
    /// Tooth count z
    #[arg(long, default_value_t = synth::RIG_TEETH)]
    teeth: u32,
    /// Noise standard deviation, Pa
    #[arg(long, default_value_t = synth::RIG_NOISE_PA)]
    noise: f64,
    /// Add an effect to the preset's model (a model file or a catalog name): a hidden effect
    #[arg(long)]
    add: Vec<String>,
    /// Set a parameter (public units, e.g. rho_x=0.41), the added effects' above all
    #[arg(long, value_name = "NAME=VALUE", value_parser = name_value)]
    set: Vec<(String, f64)>,
    #[command(flatten)]
    orders: OrderFlags,
}

fn name_value(s: &str) -> std::result::Result<(String, f64), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("{s}: expected NAME=VALUE"))?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("{s}: {v} is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{s}: the value must be finite"));
    }
    Ok((k.trim().to_string(), v))
}

pub fn run(a: Args) -> Result<()> {
    // the model files --add names are inputs: the sidecar must not overwrite one
    let inputs: Vec<(String, std::path::PathBuf)> = a
        .add
        .iter()
        .map(std::path::PathBuf::from)
        .filter(|p| p.is_file())
        .map(|p| (format!("--add {}", p.display()), p))
        .collect();
    app::check_outputs(
        &inputs,
        &[
            ("--out".into(), a.out.clone()),
            (
                "the sidecar of --out".into(),
                pulsefit::records::sidecar_path(&a.out),
            ),
        ],
    )?;
    let n = app::synth_record(&SynthRequest {
        preset: a.preset,
        out: a.out.clone(),
        seed: a.seed,
        duration: a.duration,
        fs: a.fs,
        rpm: a.rpm,
        teeth: a.teeth,
        noise: a.noise,
        orders: a.orders.orders(),
        add: a.add.clone(),
        set: a.set.clone(),
    })?;
    outln!(
        "wrote {} ({n} samples, {:.1} s at {} Hz, preset {}) and its sidecar",
        a.out.display(),
        n as f64 / a.fs,
        a.fs,
        a.preset.name()
    );
    Ok(())
}
