//! `pulsefit diagnose`: which effect the model lacks, ranked by ΔBIC, and the residual
//! lines nothing explains.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::compare::fitted;
use super::flags::{ModelFlags, RecordFlags};
use super::open;
use super::out::{fmt_amp, named, outln, write_json};
use pulsefit::app;
use pulsefit::diagnose::{Diagnosis, LineDomain};
use pulsefit::observe::Obs;

/// Which effect is missing, ranked by how far adding it lowers the error (ΔBIC)
#[derive(clap::Args)]
pub struct Args {
    /// Record
    file: PathBuf,
    /// Diagnosis JSON to write
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write the report (with the diagnosis) here
    #[arg(long)]
    report: Option<PathBuf>,
    /// Folder for the proposals' model files, `<record>.<effect>.toml` (default: the
    /// --json file's folder, else `out`); a file there of the same name is replaced
    #[arg(long)]
    proposals: Option<PathBuf>,
    /// Replace outputs of an earlier run (otherwise an existing --json, or a --report
    /// folder of another record, is refused)
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let file = &a.file;
    let mut ins = app::record_inputs(file);
    ins.extend(named("--from", &a.model.from));
    ins.extend(named("--reference", &a.model.reference));
    let outs = named("--json", &a.json);
    app::check_outputs(&ins, &outs)?;
    super::out::no_overwrite(&outs, a.force)?;
    if let Some(dir) = &a.report {
        super::out::check_report_dir("--report", dir, file, a.force)?;
    }
    let (r, _) = open(file, &a.rec, &a.model)?;
    let (req, m, fit, fresh, spec) = fitted(&r, &a.model, "diagnose", obs)?;
    obs.message("diagnose: residual lines, signatures, candidate refits …");
    let pdir = a.proposals.clone().unwrap_or_else(|| {
        a.json
            .as_ref()
            .and_then(|j| j.parent())
            .filter(|p| !p.as_os_str().is_empty())
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(super::out::DEFAULT_OUT))
    });
    let d = app::diagnose_into(
        &r,
        &spec,
        &m,
        &fit,
        req.reference.as_ref(),
        obs,
        Some(&pdir),
    )?;
    outln!("{}", d.summary);
    outln!(
        "model {spec}: rel error {:.4} %, noise floor {:.4} %",
        100.0 * d.rel_error,
        100.0 * d.noise_floor_rel
    );
    print_suggestions(&d, file, &spec, r.fs);
    // a proposal that does not pay for its parameters is not named
    for sg in d.suggestions.iter().filter(|t| t.proposal.is_some()) {
        let p = sg.proposal.as_ref().unwrap();
        outln!(
            "proposed {} (ΔBIC {:.1}): {}",
            sg.effect,
            sg.delta_bic,
            p.belief
        );
        outln!("  model file: {}", p.file);
    }
    print_unexplained(&d, r.unit.label());
    if let Some(j) = a.json {
        write_json(&j, &d)?;
    }
    if let Some(dir) = a.report {
        let s = app::report_fit(&r, &spec, &m, &fit, &dir, fresh, Some(&d), None)?;
        outln!("report: {}", s.index.display());
    }
    Ok(())
}

/// The suggestions' table (the rows refitted on the ranking stretch only noted), and the
/// command that adds the first.
fn print_suggestions(d: &Diagnosis, file: &Path, spec: &str, fs: f64) {
    if d.suggestions.is_empty() {
        return;
    }
    outln!(
        "{:<16} {:>12} {:>14} {:>14}  evidence",
        "effect",
        "error after",
        "ΔBIC",
        "refit on"
    );
    let mut short = None;
    for sg in &d.suggestions {
        let on = if sg.full_refit {
            "whole record".to_string()
        } else {
            let s = sg.rank_samples as f64 / fs;
            short = Some(s);
            format!("first {s:.1} s")
        };
        outln!(
            "{:<16} {:>11.4}% {:>14.1} {:>14}  {}",
            sg.effect,
            100.0 * sg.rel_error_after,
            sg.delta_bic,
            on,
            sg.evidence
        );
    }
    if let Some(s) = short {
        // the ranking stretch is why a lower ΔBIC can come with a higher "error after"
        outln!(
            "(rows refitted on the first {s:.1} s only: their ΔBIC is on that stretch, and \
             their error after is that short fit extrapolated over the whole record; the \
             rows refitted on the whole record rank first)"
        );
    }
    outln!(
        "next: pulsefit fit {} --model {} --add {}",
        file.display(),
        spec,
        if d.suggestions[0].add.is_empty() {
            &d.suggestions[0].effect
        } else {
            &d.suggestions[0].add
        }
    );
}

/// The first 20 residual lines nothing explains.
fn print_unexplained(d: &Diagnosis, unit: &str) {
    if d.unexplained.is_empty() {
        return;
    }
    outln!("unexplained lines ({}):", d.unexplained.len());
    outln!(
        "{:>11} {:>10} {:>10} {:>14}  name",
        "freq Hz",
        "order f_r",
        "order f_z",
        "amplitude"
    );
    for u in d.unexplained.iter().take(20) {
        let at = match u.domain {
            LineDomain::Angle => "  (angle)",
            LineDomain::Time => "",
        };
        outln!(
            "{:>11.4} {:>10.4} {:>10.4} {:>14}  {}{at}",
            u.freq_hz,
            u.order_fr,
            u.order_fz,
            fmt_amp(u.amplitude_pa, unit),
            u.name
        );
    }
    if let Some(u) = d.unexplained.iter().find(|u| u.domain == LineDomain::Angle) {
        outln!(
            "(angle): read at uniform shaft revolutions, where the speed's sweep does not smear an order; its Hz is the order times f_r = {:.4} Hz",
            u.freq_hz / u.order_fr
        );
    }
}
