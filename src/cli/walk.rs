//! `pulsefit walk`: the main job on a data directory, printed step by step.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{Named, NOMINAL};
use super::out::outln;
use pulsefit::app::{self, FitRequest};
use pulsefit::batch::BackendKind;
use pulsefit::observe::Obs;

/// The main job on a data directory: fit, diagnose, add the missing effect, refit, ledger
#[derive(clap::Args)]
pub struct Args {
    /// Directory holding healthy.npy, wear.npy and breakage.npy (with their sidecars)
    #[arg(default_value = "data")]
    data: PathBuf,
    /// Output directory: the fits' JSON and the breakage record's report
    #[arg(long, default_value = super::out::DEFAULT_OUT)]
    out: PathBuf,
    /// Replace an earlier walk's results in --out (otherwise they are refused)
    #[arg(long)]
    force: bool,
    /// Batch backend of the screen before each LM window
    #[arg(long, default_value = "auto", value_parser = Named::<BackendKind>::new())]
    backend: BackendKind,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let earlier = a.out.join("healthy.fit.json");
    if earlier.exists() && !a.force {
        return Err(pulsefit::app::bad_input(format!(
            "--out {}: holds an earlier walk ({}); name another folder, or pass --force to \
             replace it",
            a.out.display(),
            earlier.display()
        ))
        .into());
    }
    let (base, why) = FitRequest::new(NOMINAL, &[], Default::default()).backend(Some(a.backend))?;
    if let Some(why) = why {
        obs.message(&format!("walk: batch screen on {why}"));
    }
    let base = base.observed(obs.clone());
    Ok(app::walk(&a.data, &a.out, &base, &|l| outln!("{l}"))?)
}
