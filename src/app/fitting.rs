//! One record's fit: the request (model spec, orders, reference, start, hold, backend,
//! observer) built once by the CLI or the Python binding, reading fit JSONs, fitting one
//! record or many in parallel, and the multi-record summary CSV.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{bad_input, Result};
use crate::fail;
use crate::fit::driver::{fit_samples, FitOptions, FitOutcome, FitResult};
use crate::model::Model;
use crate::records::{self, LoadOptions, Record};

use super::checks::{
    build_model, check_n_samples, check_record, config_for_spec, load_record, speed_hint,
    validate_record, validate_samples, write_file, Orders,
};
use crate::observe::Obs;

/// Largest fit JSON read (`--from`, `--reference`), bytes.
pub const MAX_FIT_JSON_BYTES: u64 = 64 << 20;

/// Read a fit JSON (one object, or the first fitted one of an array: entries of records that
/// failed carry an `error` and are skipped). Refused: not a fit, or a non-finite rel_error.
pub fn read_fit_json(path: &Path) -> Result<FitResult> {
    let name = path.display();
    let meta =
        std::fs::metadata(path).map_err(|e| bad_input(format!("{name}: cannot read: {e}")))?;
    if meta.len() > MAX_FIT_JSON_BYTES {
        return Err(bad_input(format!(
            "{name}: fit JSON of {} bytes, above the limit of {MAX_FIT_JSON_BYTES} bytes",
            meta.len()
        )));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{name}: cannot read: {e}")))?;
    read_fit_json_text(&name.to_string(), &text)
}

/// [`read_fit_json`] of JSON text already in memory (`name` for messages).
pub fn read_fit_json_text(name: &str, text: &str) -> Result<FitResult> {
    let v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| bad_input(format!("{name}: not a fit JSON: {e}")))?;
    let v = match v {
        serde_json::Value::Array(a) => a
            .into_iter()
            .find(|e| e.get("error").is_none())
            .ok_or_else(|| bad_input(format!("{name}: no fitted record in this JSON array")))?,
        v => v,
    };
    let r: FitResult =
        serde_json::from_value(v).map_err(|e| bad_input(format!("{name}: not a fit JSON: {e}")))?;
    if let Some((k, v)) = r.params.iter().find(|(_, v)| !v.is_finite()) {
        return Err(bad_input(format!(
            "{name}: parameter {k} = {v} is not finite"
        )));
    }
    Ok(r)
}

/// Everything a fit of one record needs besides the record.
#[derive(Debug, Clone, Default)]
pub struct FitRequest {
    pub spec: String,
    pub orders: Orders,
    pub reference: Option<FitResult>,
    pub from: Option<FitResult>,
    pub hold: BTreeMap<String, f64>,
    /// Where the fit reports its windows and notes (default: nowhere).
    pub obs: Obs,
    /// Backend of the fit's batch screen (`fit --backend`); None: no screen.
    pub screen: Option<crate::backend::SharedBatch>,
    /// Where [`fit_many`] searches a record without a nameplate for f_r and z
    /// (`--speed-range`, `--teeth-range`); None: the defaults.
    pub nameplate: Option<crate::spectrum::NameplateSearch>,
}

impl FitRequest {
    /// The request every command and the Python binding build, once: the model spec with
    /// each `--add` appended ([`add_effect`](crate::model::spec::add_effect): an effect
    /// already there is not added twice) and the orders; no reference, start, hold or screen.
    pub fn new(model: &str, add: &[String], orders: Orders) -> FitRequest {
        let spec = add.iter().fold(model.to_string(), |s, a| {
            crate::model::spec::add_effect(&s, a)
        });
        FitRequest {
            spec,
            orders,
            ..Default::default()
        }
    }

    /// The spec the model is built from: the request's, or with none the `--from` fit's
    /// own ([`FitResult::spec`]).
    pub fn model_spec(&self) -> String {
        match &self.from {
            Some(prev) if self.spec.is_empty() => prev.spec(),
            _ => self.spec.clone(),
        }
    }

    /// With `--reference FIT.json` (its mesh amplitudes held: identifies g_d).
    pub fn reference(mut self, path: Option<&Path>) -> Result<FitRequest> {
        self.reference = path.map(read_fit_json).transpose()?;
        Ok(self)
    }

    /// With `--from FIT.json` (start from a previous fit).
    pub fn start_from(mut self, path: Option<&Path>) -> Result<FitRequest> {
        self.from = path.map(read_fit_json).transpose()?;
        Ok(self)
    }

    /// With the batch screen before each LM window on `backend` (None: no screen). Returns
    /// the request and which device runs the screen, for the user.
    pub fn backend(
        mut self,
        backend: Option<crate::batch::BackendKind>,
    ) -> Result<(FitRequest, Option<String>)> {
        let Some(kind) = backend else {
            return Ok((self, None));
        };
        let (screen, why) =
            crate::backend::SharedBatch::select(kind).map_err(|e| fail!("batch screen: {e}"))?;
        self.screen = Some(screen);
        Ok((self, Some(why)))
    }

    /// With the observer that gets the fit's progress and notes.
    pub fn observed(mut self, obs: Obs) -> FitRequest {
        self.obs = obs;
        self
    }
}

/// Fit one record.
pub fn fit_record(rec: &Record, req: &FitRequest) -> Result<(Model, FitOutcome)> {
    fit_record_samples(rec, &rec.samples, req)
}

/// Fit the samples `y` with `rec`'s metadata (fs, speed hint, teeth, unit, name, warnings;
/// `rec.samples` is not read): the Python binding passes numpy's buffer without a copy.
pub fn fit_record_samples(
    rec: &Record,
    y: &[f64],
    req: &FitRequest,
) -> Result<(Model, FitOutcome)> {
    validate_samples(rec, y, req.orders)?;
    let cfg = config_for_spec(rec, req.orders, &req.spec)?;
    let mut model = build_model(&req.spec, cfg)?;
    // an effect identifiable only against a reference (held A_mH stand in for one)
    if let Some((e, why)) = model
        .effects
        .iter()
        .find_map(|e| e.needs_reference().map(|why| (e.name(), why)))
        .filter(|_| req.reference.is_none() && !req.hold.keys().any(|k| k.starts_with("a_h")))
    {
        return Err(bad_input(format!(
            "{}: {e} needs --reference HEALTHY_FIT.json ({why})",
            rec.path.display()
        )));
    }
    // held parameters do not count against the samples
    let held: Vec<&str> = req.hold.keys().map(String::as_str).collect();
    check_n_samples(rec, y.len(), &model, &held)?;
    let (hint, tach) = speed_hint(rec)?;
    let opts = FitOptions {
        f_r_hint: hint,
        tach,
        reference: req.reference.as_ref().map(|r| r.params.clone()),
        hold: req.hold.clone(),
        from: req.from.as_ref().map(|r| r.params.clone()),
        obs: req.obs.clone(),
        screen: req.screen.clone(),
        tach_revs: rec.tach.as_ref().map(|t| t.rev_times.clone()),
        ..Default::default()
    };
    let mut out = fit_samples(&mut model, y, rec.fs, &opts);
    check_finite_fit(rec, &req.spec, &out.result)?;
    out.result.record = rec
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.result.unit = rec.unit.label().to_string();
    out.result.model_spec = Some(crate::model::spec::absolute_spec(&req.spec));
    if let Some(t) = &model.train {
        let f_r = out.result.params["f_r"];
        // the synchronous averages' angle: the tachometer's where there is one (a
        // measurement), else the fit's (its warps included)
        let rev = rec
            .tach
            .as_ref()
            .and_then(|tc| crate::report::tsa::tach_revolutions(&tc.rev_times, rec.fs, y.len()))
            .or_else(|| {
                let t: Vec<f64> = (0..y.len()).map(|k| k as f64 / rec.fs).collect();
                model.revolutions(&out.x, &t)
            })
            .unwrap_or_else(|| (0..y.len()).map(|k| f_r * k as f64 / rec.fs).collect());
        out.result.shafts = crate::report::shaft_indices(y, rec.fs, f_r, &rev, t);
        out.result.train_budget = crate::report::train_budget(&model, &out.x, y, rec.fs);
    }
    out.result.warnings.extend(rec.warnings.iter().cloned());
    out.result.nameplate = rec.nameplate.clone();
    if let Some(w) = fallback_warning(&out.result.backend_detail) {
        out.result.warnings.push(w);
    }
    Ok((model, out))
}

/// A fit whose cost J (or a parameter) is not finite is no fit: an error, so that no JSON,
/// summary row or Python result reads as one. A refusal of the input (exit 2) when the model
/// has user formulas or families (what the user wrote made it non-finite), else a failure.
fn check_finite_fit(rec: &Record, spec: &str, r: &FitResult) -> Result<()> {
    let bad_param = r.params.iter().find(|(_, v)| !v.is_finite());
    if r.j.is_finite() && r.rel_error.is_finite() && bad_param.is_none() {
        return Ok(());
    }
    let what = match bad_param {
        Some((k, v)) if r.j.is_finite() => format!("parameter {k} = {v}"),
        _ => format!("its cost J = {}", r.j),
    };
    let user = crate::model::spec::spec_parts(spec)
        .is_ok_and(|p| !p.user_effects.is_empty() || !p.families.is_empty());
    let msg = format!(
        "{}: the fit is not finite ({what}): no result is reported{}",
        rec.path.display(),
        if user {
            "; the model's user effects are not finite over the fit: check their formulas, bounds and defaults"
        } else {
            ""
        }
    );
    Err(if user { bad_input(msg) } else { fail!("{msg}") })
}

/// The warning a batch backend's name carries after a GPU failure finished on the CPU (the
/// name then reads "…, fell back to cpu after: WHY"), for the JSON `warnings`.
pub fn fallback_warning(backend: &str) -> Option<String> {
    backend
        .split_once("fell back to cpu after: ")
        .map(|(_, why)| {
            format!("GPU path failed ({why}); the batch evaluation finished on the CPU")
        })
}

/// One row per record: the summary table of a multi-record fit. Records that failed get a

/// row with their name and the cause in the last column, `error` (empty for fitted ones).
pub fn write_summary_csv(
    path: &Path,
    fits: &[FitResult],
    failed: &[(String, String)],
) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for f in fits {
        for k in f.params.keys() {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head = vec![
        "record".to_string(),
        "model".into(),
        "n_samples".into(),
        "fs".into(),
        "j".into(),
        "rel_error".into(),
        "bic".into(),
        "converged".into(),
        "screened".into(),
        "backend".into(),
    ];
    head.extend(names.iter().cloned());
    head.push("error".into());
    let width = head.len();
    w.write_record(&head)?;
    for f in fits {
        let mut row = vec![
            f.record.clone(),
            f.model.join("+"),
            f.n_samples.to_string(),
            f.fs.to_string(),
            f.j.to_string(),
            f.rel_error.to_string(),
            f.bic.to_string(),
            f.converged.to_string(),
            f.screened.to_string(),
            f.backend.clone(),
        ];
        row.extend(
            names
                .iter()
                .map(|k| f.params.get(k).map(|v| v.to_string()).unwrap_or_default()),
        );
        row.push(String::new());
        w.write_record(&row)?;
    }
    for (record, err) in failed {
        let mut row = vec![String::new(); width];
        row[0] = record.clone();
        row[width - 1] = err.clone();
        w.write_record(&row)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| fail!("{}: {e}", path.display()))?;
    write_file(path, &bytes)
}

/// Expand directories into the record files they hold (sorted); files pass through.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| fail!("{}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    records::detect_format(f).is_ok() && !f.to_string_lossy().ends_with(".toml")
                })
                .collect();
            v.sort();
            if v.is_empty() {
                return Err(bad_input(format!(
                    "{}: no records in this directory",
                    p.display()
                )));
            }
            out.extend(v);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// A fit outcome from a fit JSON (public parameters onto the model's defaults).
pub fn outcome_from_result(model: &Model, res: &FitResult) -> crate::fit::driver::FitOutcome {
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &res.params);
    crate::fit::driver::FitOutcome {
        result: res.clone(),
        x,
    }
}

/// Fit now, or take `--from`; returns the model, the outcome and whether it was fitted now.
pub fn fit_or_from(
    rec: &Record,
    req: &FitRequest,
) -> Result<(Model, crate::fit::driver::FitOutcome, bool)> {
    match &req.from {
        Some(prev) => {
            validate_record(rec, req.orders)?;
            let spec = req.model_spec();
            let model = build_model(&spec, config_for_spec(rec, req.orders, &spec)?)?;
            let o = outcome_from_result(&model, prev);
            Ok((model, o, false))
        }
        None => {
            let (m, o) = fit_record(rec, req)?;
            Ok((m, o, true))
        }
    }
}

pub(crate) fn record_name(rec: &Record) -> String {
    rec.path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// One record's outcome in [`fit_many`].
pub type RecordFit = (PathBuf, Result<FitResult>);

/// Fit several records in parallel (rayon), each loaded with `opts`, checked and fitted with
/// `req`, then `finish` (e.g. the pump map's d_gap) applied; results in input order. A bad
/// record is its own `Err`, the others go on. Progress: one step per record on `req.obs`
/// (the per-window notes of each fit stay silent: they would interleave).
pub fn fit_many(
    files: &[PathBuf],
    opts: &LoadOptions,
    req: &FitRequest,
    finish: &(dyn Fn(&mut FitResult) + Sync),
) -> Vec<RecordFit> {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicU64, Ordering};
    let obs = req.obs.clone();
    let quiet = FitRequest {
        obs: Obs::default(),
        ..req.clone()
    };
    let done = AtomicU64::new(0);
    obs.begin("fit records", files.len() as u64);
    let out = files
        .par_iter()
        .map(|f| {
            let r = load_record(f, opts).and_then(|mut rec| {
                super::checks::fill_nameplate_for(
                    &mut rec,
                    req.nameplate.as_ref(),
                    Some(&req.spec),
                )?;
                check_record(&mut rec, req.orders)?;
                let (_, o) = fit_record(&rec, &quiet)?;
                let mut r = o.result;
                finish(&mut r);
                Ok(r)
            });
            obs.progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            (f.clone(), r)
        })
        .collect();
    obs.end();
    out
}
