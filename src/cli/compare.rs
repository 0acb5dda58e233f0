//! `pulsefit compare`: where the model fails (report with overlays, spectra, residual
//! folded on angle, error budget, ledger) and the largest error bands.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{ModelFlags, RecordFlags, NOMINAL};
use super::open;
use super::out::outln;
use pulsefit::app;
use pulsefit::observe::Obs;

/// Where the model fails: overlays, spectra, residual folded on angle, error budget, ledger
#[derive(clap::Args)]
pub struct Args {
    /// Record
    file: PathBuf,
    /// Report directory (index.html, figures, ledger)
    #[arg(long)]
    report: PathBuf,
    /// Overlay time range START:END in seconds (default: the first 4 revolutions)
    #[arg(long)]
    time_range: Option<String>,
    /// Replace a --report folder that holds another record's report
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let tr = a
        .time_range
        .as_deref()
        .map(app::parse_time_range)
        .transpose()?;
    super::out::check_report_dir("--report", &a.report, &a.file, a.force)?;
    let (r, _) = open(&a.file, &a.rec, &a.model)?;
    let (req, m, fit, fresh, spec) = fitted(&r, &a.model, "compare", obs)?;
    let s = app::report_fit(&r, &spec, &m, &fit, &a.report, fresh, None, tr)?;
    let _ = req;
    outln!(
        "{}: model {spec}: rel error {:.4} % (residual {:.2}× the noise floor)",
        a.file.display(),
        100.0 * fit.result.rel_error,
        s.budget.over_noise
    );
    let mut bands = s.budget.bands.clone();
    bands.sort_by(|a, b| b.share.total_cmp(&a.share));
    outln!(
        "  {:<24} {:>8} {:>10}",
        "band (largest shares)",
        "share",
        "× noise"
    );
    for b in bands.iter().take(8) {
        outln!(
            "  {:<24} {:>7.2}% {:>10.2}",
            b.band,
            100.0 * b.share,
            b.over_noise
        );
    }
    outln!("report: {}", s.index.display());
    Ok(())
}

/// The fit a report or a diagnosis starts from: `--from`, or a fit now with the model
/// flags. Returns the request, the model, the fit, whether it was fitted now, and the spec
/// (the `--from` fit's own model when it was read).
pub fn fitted(
    r: &pulsefit::records::Record,
    flags: &ModelFlags,
    cmd: &str,
    obs: &Obs,
) -> Result<(
    app::FitRequest,
    pulsefit::model::Model,
    pulsefit::fit::driver::FitOutcome,
    bool,
    String,
)> {
    // with --from and no --model, the fit's own model
    let req = flags.request(cmd, if flags.from.is_some() { "" } else { NOMINAL }, obs)?;
    let (m, fit, fresh) = app::fit_or_from(r, &req)?;
    let spec = req.spec.clone();
    Ok((req, m, fit, fresh, spec))
}
