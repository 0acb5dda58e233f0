//! The `pulsefit` command line: one file per subcommand (its clap `Args` and a `run` that
//! calls the library and prints), shared flag groups in [`flags`], printing and units in
//! [`out`], the progress observer in [`progress`]. A new subcommand is one file here and
//! one line in [`Cmd`] and [`run`].

pub mod flags;
pub mod out;
pub mod progress;

mod compare;
mod completions;
mod diagnose;
mod fit;
mod grid;
mod sensitivity;
mod simulate;
mod spectrum;
mod synth;
mod walk;

use anyhow::Result;
use clap::{Parser, Subcommand};

use pulsefit::observe::Obs;

#[derive(Parser)]
#[command(
    name = "pulsefit",
    version,
    about = "Identify gear-pump parameters (Eq. 12 of Li et al.) from outlet-pressure records"
)]
pub struct Cli {
    /// No progress bars and no notes on stderr (warnings and errors still print)
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    Synth(synth::Args),
    Spectrum(spectrum::Args),
    Fit(fit::Args),
    Simulate(simulate::Args),
    Compare(compare::Args),
    Diagnose(diagnose::Args),
    Walk(walk::Args),
    Sensitivity(sensitivity::Args),
    Grid(grid::Args),
    Completions(completions::CompletionsArgs),
    Man(completions::ManArgs),
}

/// Run one parsed command line; progress and notes go to the observer made here.
pub fn run(cli: Cli) -> Result<()> {
    let obs: Obs = progress::Bars::obs(cli.quiet);
    match cli.cmd {
        Cmd::Synth(a) => synth::run(a),
        Cmd::Spectrum(a) => spectrum::run(a, &obs),
        Cmd::Fit(a) => fit::run(a, &obs),
        Cmd::Simulate(a) => simulate::run(a, &obs),
        Cmd::Compare(a) => compare::run(a, &obs),
        Cmd::Diagnose(a) => diagnose::run(a, &obs),
        Cmd::Walk(a) => walk::run(a, &obs),
        Cmd::Sensitivity(a) => sensitivity::run(a, &obs),
        Cmd::Grid(a) => grid::run(a, &obs),
        Cmd::Completions(a) => completions::completions(a),
        Cmd::Man(a) => completions::man(a),
    }
}

/// An error's message and its first cause on one line (the `error:` line).
pub fn one_line(e: &anyhow::Error) -> String {
    let mut s = e.to_string();
    if let Some(c) = e.chain().nth(1) {
        if !s.contains(&c.to_string()) {
            s = format!("{s}: {c}");
        }
    }
    s.replace('\n', " ")
}

/// Whether an error is a refusal of the input (exit 2): a library [`pulsefit::Error`] that
/// says so, a record error or a model error (a spec or model file), anywhere in the chain.
pub fn is_input_error(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<pulsefit::Error>()
            .is_some_and(|e| e.is_input())
            || c.downcast_ref::<pulsefit::records::RecordError>()
                .is_some_and(pulsefit::error::record_is_input)
            || c.downcast_ref::<pulsefit::model::ModelError>().is_some()
    })
}

/// Load a record and run the checks every command makes before work (see
/// `app::check_record`; a record without a nameplate is searched within `--speed-range` and
/// `--teeth-range`, for the speed alone when the model's gear train sets z); prints the
/// record's warnings. Returns the orders to use.
pub fn open(
    file: &std::path::Path,
    rec: &flags::RecordFlags,
    model: &flags::ModelFlags,
) -> Result<(pulsefit::records::Record, pulsefit::app::Orders)> {
    let mut r = pulsefit::app::load_record(file, &rec.opts())?;
    // no nameplate: f_r and z from the record, within --speed-range / --teeth-range
    pulsefit::app::fill_nameplate_for(
        &mut r,
        rec.nameplate_search()?.as_ref(),
        model.model.as_deref(),
    )?;
    let o = pulsefit::app::check_record(&mut r, model.orders.orders())?;
    out::warn(&r);
    Ok((r, o))
}
