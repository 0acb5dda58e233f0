//! A fit's report (figures, index.html, error ledger) and its diagnosis.

use std::path::Path;

use crate::error::Result;
use crate::fail;
use crate::fit::driver::FitResult;
use crate::model::Model;
use crate::records::Record;

use super::{checks::speed_hint, fitting::record_name};
use crate::observe::Obs;

/// Append a fit to the error ledger of `dir` and write the report (figures + index.html).
pub fn report_fit(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    dir: &Path,
    append: bool,
    diagnosis: Option<&crate::diagnose::Diagnosis>,
    time_range: Option<(f64, f64)>,
) -> Result<crate::report::ReportSummary> {
    std::fs::create_dir_all(dir).map_err(|e| fail!("{}: {e}", dir.display()))?;
    let name = record_name(rec);
    if append {
        crate::report::append_ledger(
            dir,
            crate::report::LedgerEntry::from_fit(&name, spec, &fit.result),
        )?;
    }
    let inp = crate::report::ReportInput {
        record: &name,
        y: &rec.samples,
        fs: rec.fs,
        spec,
        cfg: &model.config,
        fit,
        unit: rec.unit.label(),
        time_range,
        fmax: None,
        diagnosis,
    };
    Ok(crate::report::write_report(dir, &inp)?)
}

/// Diagnose a fitted record (silent; see [`diagnose_observed`]).
pub fn diagnose_fit(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    reference: Option<&FitResult>,
) -> Result<crate::diagnose::Diagnosis> {
    diagnose_observed(rec, spec, model, fit, reference, &Obs::default())
}

/// Diagnose a fitted record; the candidate refits report to `obs`.
pub fn diagnose_observed(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    reference: Option<&FitResult>,
    obs: &Obs,
) -> Result<crate::diagnose::Diagnosis> {
    diagnose_into(rec, spec, model, fit, reference, obs, None)
}

/// [`diagnose_observed`], writing the proposals' model files into `proposal_dir` (default:
/// a fresh temporary folder).
pub fn diagnose_into(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    reference: Option<&FitResult>,
    obs: &Obs,
    proposal_dir: Option<&Path>,
) -> Result<crate::diagnose::Diagnosis> {
    let mut opts = diagnose_options(rec, fit, reference, obs);
    opts.proposal_dir = proposal_dir.map(Path::to_path_buf);
    diagnose_with(rec, spec, model, fit, &opts)
}

/// The diagnosis options of a fitted record: its name and unit, the reference, and the
/// speed hint (the record's tachometer or nameplate, else the fit's f_r) for the refits.
pub fn diagnose_options(
    rec: &Record,
    fit: &crate::fit::driver::FitOutcome,
    reference: Option<&FitResult>,
    obs: &Obs,
) -> crate::diagnose::DiagnoseOptions {
    let mut opts = crate::diagnose::DiagnoseOptions {
        record: record_name(rec),
        unit: rec.unit.label().to_string(),
        obs: obs.clone(),
        ..Default::default()
    };
    opts.fit.reference = reference.map(|r| r.params.clone());
    let (hint, tach) =
        speed_hint(rec).unwrap_or((fit.result.params.get("f_r").copied().unwrap_or(17.5), true));
    opts.fit.f_r_hint = hint;
    opts.fit.tach = tach;
    opts
}

/// Diagnose a fitted record with the given options.
pub fn diagnose_with(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    opts: &crate::diagnose::DiagnoseOptions,
) -> Result<crate::diagnose::Diagnosis> {
    let mut d = crate::diagnose::diagnose(&rec.samples, rec.fs, spec, &model.config, fit, opts)?;
    d.nameplate = rec.nameplate.clone();
    Ok(d)
}
