//! `pulsefit walk`: the loop, printed step by step: on the shipped data directory (the
//! default), or on any record from `--model` until nothing more pays.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{ModelFlags, RecordFlags, NOMINAL};
use super::open;
use super::out::{named, outln};
use pulsefit::app::{self, bad_input, FitRequest};
use pulsefit::observe::Obs;

/// The loop: fit, diagnose, add the missing effect, refit, ledger (a data directory, or one
/// record from --model)
#[derive(clap::Args)]
pub struct Args {
    /// A record (walked from --model), or a directory holding healthy.npy, wear.npy and
    /// breakage.npy with their sidecars (the shipped data's walk)
    #[arg(default_value = "data")]
    data: PathBuf,
    /// Output directory: the fits' JSON, the ledger and the report
    #[arg(long, default_value = super::out::DEFAULT_OUT)]
    out: PathBuf,
    /// Replace an earlier walk's results in --out (otherwise they are refused)
    #[arg(long)]
    force: bool,
    /// A record's walk: most effects added (it stops there and says so)
    #[arg(long, default_value_t = app::WALK_MAX_STEPS)]
    max_steps: usize,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    if a.data.is_dir() {
        walk_data(a, obs)
    } else {
        walk_record(a, obs)
    }
}

/// The shipped data directory's walk: its models are fixed, so the flags of a record's walk
/// are refused rather than ignored.
fn walk_data(a: Args, obs: &Obs) -> Result<()> {
    let r = &a.rec;
    let m = &a.model;
    let given: Vec<&str> = [
        ("--model", m.model.is_some()),
        ("--add", !m.add.is_empty()),
        ("--from", m.from.is_some()),
        ("--reference", m.reference.is_some()),
        ("--fs", r.fs.is_some()),
        ("--rpm", r.rpm.is_some()),
        ("--teeth", r.teeth.is_some()),
        ("--unit", r.unit.is_some()),
        ("--column", r.column.is_some()),
        ("--tach-column", r.tach_column.is_some()),
        ("--channel", r.channel.is_some()),
        ("--tach-channel", r.tach_channel.is_some()),
        ("--tach-ppr", r.tach_ppr.is_some()),
        ("--scale", r.scale.is_some()),
    ]
    .into_iter()
    .filter_map(|(f, on)| on.then_some(f))
    .collect();
    if !given.is_empty() {
        return Err(bad_input(format!(
            "walk {}: a directory is the shipped data's walk, with its own models and \
             sidecars; {} apply to a record file (walk RECORD --model START …)",
            a.data.display(),
            given.join(", ")
        ))
        .into());
    }
    let earlier = a.out.join("healthy.fit.json");
    if earlier.exists() && !a.force {
        return Err(bad_input(format!(
            "--out {}: holds an earlier walk ({}); name another folder, or pass --force to \
             replace it",
            a.out.display(),
            earlier.display()
        ))
        .into());
    }
    let (base, why) =
        FitRequest::new(NOMINAL, &[], Default::default()).backend(Some(a.model.backend))?;
    if let Some(why) = why {
        obs.message(&format!("walk: batch screen on {why}"));
    }
    let base = base.observed(obs.clone());
    Ok(app::walk(&a.data, &a.out, &base, &|l| outln!("{l}"))?)
}

/// One record's walk from --model (the nominal model by default).
fn walk_record(a: Args, obs: &Obs) -> Result<()> {
    let file = &a.data;
    let mut ins = app::record_inputs(file);
    ins.extend(named("--from", &a.model.from));
    ins.extend(named("--reference", &a.model.reference));
    let ledger = a.out.join("ledger.json");
    app::check_outputs(&ins, &[("--out".to_string(), ledger.clone())])?;
    if a.out.exists() && !a.out.is_dir() {
        return Err(bad_input(format!(
            "--out {}: is a file, expected a folder",
            a.out.display()
        ))
        .into());
    }
    let earlier = [
        ledger,
        app::walk_step_json(&a.out, 1),
        a.out.join("healthy.fit.json"),
    ]
    .into_iter()
    .find(|p| p.exists());
    if let (Some(e), false) = (&earlier, a.force) {
        return Err(bad_input(format!(
            "--out {}: holds an earlier walk or report ({}); name another folder, or pass \
             --force to replace it",
            a.out.display(),
            e.display()
        ))
        .into());
    }
    let (r, _) = open(file, &a.rec, &a.model)?;
    let req = a.model.request("walk", NOMINAL, obs)?;
    app::walk_record(&r, &a.out, &req, a.max_steps, &|l| outln!("{l}"))?;
    Ok(())
}
