//! `walk`: the loop the project exists for (fit, diagnose, add the missing effect, refit,
//! ledger), step by step: on the shipped data directory ([`walk`]: healthy, wear,
//! breakage), or on any record ([`walk_record`]: from a start model until nothing more pays).

use std::path::{Path, PathBuf};

use crate::error::{bad_input, Error, Result};
use crate::fail;
use crate::fit::driver::FitResult;
use crate::records::{self, LoadOptions, Record};

use crate::report::LedgerEntry;

use super::{
    checks::{check_record, write_file, Orders},
    fitting::{fit_record, record_name, FitRequest},
    report::{diagnose_observed, report_fit},
};

/// Effects a record's walk adds at most by default (`walk --max-steps`).
pub const WALK_MAX_STEPS: usize = 8;

/// A record's walk looks again (every catalog effect refitted) when nothing the evidence
/// names pays, lines stay unexplained and the error is above this × the noise floor (the
/// diagnosis' own second look at the lines on the model's lines uses the same level).
pub use crate::diagnose::SECOND_LOOK_OVER_FLOOR;

/// Why a record's walk stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum WalkStop {
    /// The last diagnosis has no suggestion with ΔBIC < 0.
    NothingPays,
    /// Every suggestion that paid was refitted and none lowered the error (their names).
    NoRefitLowered(Vec<String>),
    /// The step cap: this many effects were added, the last fit was not diagnosed.
    StepCap(usize),
}

impl std::fmt::Display for WalkStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WalkStop::NothingPays => write!(
                f,
                "nothing more pays for its parameters (no suggestion with ΔBIC < 0)"
            ),
            WalkStop::NoRefitLowered(v) => write!(
                f,
                "no suggestion's refit lowered the error (not kept: {})",
                v.join(", ")
            ),
            WalkStop::StepCap(n) => write!(
                f,
                "step cap reached: {n} effect(s) added (--max-steps); the last fit was not \
                 diagnosed"
            ),
        }
    }
}

/// A record's walk: its ledger (one entry per kept fit, as written to `ledger.json`), why it
/// stopped, the last model and fit, the noise floor and the report.
#[derive(Debug, Clone)]
pub struct RecordWalk {
    pub ledger: Vec<LedgerEntry>,
    pub stop: WalkStop,
    /// The last kept model (model files named in it are copies under the walk's folder).
    pub spec: String,
    pub fit: FitResult,
    /// The last diagnosis' noise floor (noise variance over the record's variance; NaN
    /// when no step was diagnosed).
    pub noise_floor_rel: f64,
    /// The report's index.html.
    pub report: PathBuf,
}

/// The step JSON of a record's walk: `DIR/step-N.fit.json`.
pub fn walk_step_json(out: &Path, step: usize) -> PathBuf {
    out.join(format!("step-{step}.fit.json"))
}

/// The loop on one record: fit `base.spec` (from `base.from` when given), diagnose, add the
/// best suggestion (its `spec`, taken as it is: a catalog effect or a model file the
/// diagnosis wrote), refit from the diagnosis' whole-record refit of it (else from the
/// current fit), until no suggestion has ΔBIC < 0 or `max_steps` effects were added (when
/// nothing the evidence names pays but lines stay unexplained above the floor, every
/// catalog effect is refitted before it stops: [`SECOND_LOOK_OVER_FLOOR`]). A refit
/// that does not lower the error is not kept (the next suggestion is tried). Under `out`:
/// `step-N.fit.json` per kept fit, `ledger.json`/`ledger.csv` (rewritten as each step is
/// known; the last step holds the stop reason), copies of the model files the models name
/// (the ledger's models name the copies) and the last step's report. Each line goes to `say`
/// as it is known; the fits' progress to `base.obs`. An earlier walk's steps and ledger in
/// `out` are replaced (the CLI refuses them unless `--force`).
pub fn walk_record(
    rec: &Record,
    out: &Path,
    base: &FitRequest,
    max_steps: usize,
    say: &dyn Fn(&str),
) -> Result<RecordWalk> {
    std::fs::create_dir_all(out).map_err(|e| fail!("{}: {e}", out.display()))?;
    clear_earlier_walk(out)?;
    let name = record_name(rec);
    let mut spec = keep_model_files(&base.spec, out)?;
    say(&format!(
        "1. fit {} with {spec}{}",
        rec.path.display(),
        if base.from.is_some() {
            " from the --from fit"
        } else {
            ""
        }
    ));
    let (mut model, mut fit) = fit_record(
        rec,
        &FitRequest {
            spec: spec.clone(),
            ..base.clone()
        },
    )?;
    let mut ledger: Vec<LedgerEntry> = Vec::new();
    // what the current step added: (effect, evidence, ΔBIC)
    let mut added: Option<(String, String, f64)> = None;
    let mut floor = f64::NAN;
    let mut n_added = 0;
    let mut last_diag = None;
    let stop = loop {
        let step = ledger.len() + 1;
        let json = walk_step_json(out, step);
        write_file(&json, serde_json::to_string_pretty(&fit.result)?.as_bytes())?;
        let mut entry = LedgerEntry::from_fit(&name, &spec, &fit.result);
        entry.step = step;
        if let Some((e, ev, db)) = added.take() {
            entry.added = Some(e);
            entry.evidence = Some(ev);
            entry.delta_bic = Some(db);
        }
        if n_added >= max_steps {
            say(&format!(
                "   model {spec}: rel error {:.3} % -> {}",
                100.0 * fit.result.rel_error,
                json.display()
            ));
            entry.noise_floor_rel = floor.is_finite().then_some(floor);
            ledger.push(entry);
            break WalkStop::StepCap(n_added);
        }
        let d = diagnose_observed(rec, &spec, &model, &fit, base.reference.as_ref(), &base.obs)?;
        floor = d.noise_floor_rel;
        entry.noise_floor_rel = Some(floor);
        ledger.push(entry);
        crate::report::write_ledger(out, &mut ledger)?;
        say(&format!(
            "   model {spec}: rel error {:.3} %, noise floor {:.3} % -> {}",
            100.0 * fit.result.rel_error,
            100.0 * floor,
            json.display()
        ));
        say(&format!("   diagnose: {}", d.summary));
        let stuck = d.suggestions.iter().all(|s| s.delta_bic >= 0.0)
            && !d.unexplained.is_empty()
            && fit.result.rel_error > SECOND_LOOK_OVER_FLOOR * floor;
        let d = if stuck {
            // a second look: a residual line at one of the model's own lines matches no new
            // line family (mesh_fm's sidebands sit on mesh_am's), so the evidence can miss
            // an effect that pays; every eligible catalog effect is refitted
            say(&format!(
                "   {} residual line(s) unexplained, the error {:.2} × the noise floor, and \
                 nothing the evidence names pays: every catalog effect is tried",
                d.unexplained.len(),
                fit.result.rel_error / floor
            ));
            let d = diagnose_all(rec, &spec, &model, &fit, base)?;
            say(&format!("   diagnose (every effect): {}", d.summary));
            d
        } else {
            d
        };
        let pays: Vec<&crate::diagnose::Suggestion> =
            d.suggestions.iter().filter(|s| s.delta_bic < 0.0).collect();
        if pays.is_empty() {
            last_diag = Some(d);
            break WalkStop::NothingPays;
        }
        let mut kept = None;
        let mut not_kept: Vec<String> = Vec::new();
        for s in pays {
            let next = if s.spec.trim().is_empty() {
                crate::model::spec::add_effect(&spec, &s.effect)
            } else {
                s.spec.clone()
            };
            let next = keep_model_files(&next, out)?;
            if next == spec {
                say(&format!("   {}: already in the model, not added", s.effect));
                not_kept.push(s.effect.clone());
                continue;
            }
            say(&format!(
                "{}. add {} (ΔBIC {:.1}; {}) and refit from the current fit",
                step + 1,
                s.effect,
                s.delta_bic,
                s.evidence
            ));
            // start from the diagnosis' own whole-record refit of model + effect (its f_r
            // is the one that separates the speed from the effect), else the current fit
            let start = d
                .tried
                .iter()
                .position(|t| t.effect == s.effect && t.full_refit)
                .and_then(|i| d.refits.get(i).cloned())
                .unwrap_or_else(|| fit.result.clone());
            let req = FitRequest {
                spec: next.clone(),
                from: Some(start),
                ..base.clone()
            };
            match fit_record(rec, &req) {
                Ok((m2, f2)) if f2.result.rel_error < fit.result.rel_error => {
                    kept = Some((next, m2, f2, s));
                    break;
                }
                Ok((_, f2)) => say(&format!(
                    "   refit with {}: rel error {:.3} %, not below {:.3} %: not kept",
                    s.effect,
                    100.0 * f2.result.rel_error,
                    100.0 * fit.result.rel_error
                )),
                Err(e) => say(&format!(
                    "   refit with {} failed ({}): not kept",
                    s.effect,
                    flat(&e)
                )),
            }
            not_kept.push(s.effect.clone());
        }
        match kept {
            Some((next, m2, f2, s)) => {
                added = Some((s.effect.clone(), s.evidence.clone(), s.delta_bic));
                spec = next;
                model = m2;
                fit = f2;
                n_added += 1;
            }
            None => {
                last_diag = Some(d);
                break WalkStop::NoRefitLowered(not_kept);
            }
        }
    };
    if let Some(last) = ledger.last_mut() {
        last.stop = Some(stop.to_string());
    }
    crate::report::write_ledger(out, &mut ledger)?;
    say(&format!("stop: {stop}"));
    let rep = report_fit(
        rec,
        &spec,
        &model,
        &fit,
        out,
        false,
        last_diag.as_ref(),
        None,
    )?;
    say(&format!("error ledger ({name}):"));
    say(&format!(
        "   {:>4} {:<48} {:>7} {:>11} {:>11} {:>14}",
        "step", "model", "params", "rel error", "floor", "ΔBIC"
    ));
    for e in &ledger {
        let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or("-".into());
        say(&format!(
            "   {:>4} {:<48} {:>7} {:>10.4}% {:>11} {:>14}",
            e.step,
            e.model,
            e.n_params,
            100.0 * e.rel_error,
            opt(e.noise_floor_rel, &|v| format!("{:.4}%", 100.0 * v)),
            opt(e.delta_bic, &|v| format!("{v:.1}"))
        ));
    }
    say(&format!("report: {}", rep.index.display()));
    Ok(RecordWalk {
        ledger,
        stop,
        spec,
        fit: fit.result,
        noise_floor_rel: floor,
        report: rep.index,
    })
}

/// [`diagnose_observed`] with every eligible catalog effect refitted, whatever the evidence
/// (`DiagnoseOptions::try_all`).
fn diagnose_all(
    rec: &Record,
    spec: &str,
    model: &crate::model::Model,
    fit: &crate::fit::driver::FitOutcome,
    base: &FitRequest,
) -> Result<crate::diagnose::Diagnosis> {
    let mut opts = super::report::diagnose_options(rec, fit, base.reference.as_ref(), &base.obs);
    opts.try_all = true;
    super::report::diagnose_with(rec, spec, model, fit, &opts)
}

/// Remove an earlier record walk's step JSONs and ledger from `out` (a shorter walk would
/// otherwise leave stale steps beside its own).
fn clear_earlier_walk(out: &Path) -> Result<()> {
    let rd = std::fs::read_dir(out).map_err(|e| fail!("{}: {e}", out.display()))?;
    for e in rd.filter_map(|e| e.ok()) {
        let n = e.file_name().to_string_lossy().into_owned();
        let step = n
            .strip_prefix("step-")
            .and_then(|r| r.strip_suffix(".fit.json"))
            .is_some_and(|k| k.parse::<usize>().is_ok());
        if step || n == "ledger.json" || n == "ledger.csv" {
            std::fs::remove_file(e.path()).map_err(|e| fail!("{n}: {e}"))?;
        }
    }
    Ok(())
}

/// The spec with each model file it names copied into `dir` and named there (a file already
/// in `dir` stays; a name taken by another text gets a number): a diagnosis may write its
/// proposals anywhere, and the ledger's models must stay readable after the run.
fn keep_model_files(spec: &str, dir: &Path) -> Result<String> {
    let cdir = dir
        .canonicalize()
        .map_err(|e| fail!("{}: {e}", dir.display()))?;
    let mut items = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let p = Path::new(item);
        if !p.is_file() {
            items.push(item.to_string());
            continue;
        }
        let cp = p.canonicalize().map_err(|e| fail!("{item}: {e}"))?;
        if cp.parent() == Some(cdir.as_path()) {
            items.push(item.to_string());
            continue;
        }
        let text = std::fs::read(p).map_err(|e| bad_input(format!("{item}: {e}")))?;
        let stem = p.file_stem().unwrap_or_default().to_string_lossy();
        let ext = p
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        let mut k = 1;
        let dst = loop {
            let n = if k == 1 {
                format!("{stem}{ext}")
            } else {
                format!("{stem}-{k}{ext}")
            };
            let dst = dir.join(n);
            match std::fs::read(&dst) {
                Ok(t) if t == text => break dst,
                Ok(_) => k += 1,
                Err(_) => {
                    write_file(&dst, &text)?;
                    break dst;
                }
            }
        };
        items.push(dst.display().to_string());
    }
    Ok(items.join(","))
}

/// The main job on a data directory: fit the healthy record, fit the breakage record with
/// the nominal model, diagnose, add what it names, refit (until nothing more pays for its
/// parameters), and the wear record against the healthy reference. Each line goes to `say` as it is known (the CLI prints it);
/// progress goes to `obs`.
/// Each record's step goes on when another fails (the wear step needs the healthy fit);
/// other record files in the directory are named as not used; any failure makes the
/// walk an error at the end that lists the failed steps.
pub fn walk(data: &Path, out: &Path, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    if !data.is_dir() {
        return Err(bad_input(format!("{}: not a directory", data.display())));
    }
    const USED: [&str; 3] = ["healthy.npy", "wear.npy", "breakage.npy"];
    let mut others: Vec<String> = std::fs::read_dir(data)
        .map_err(|e| fail!("{}: {e}", data.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| f.is_file() && records::detect_format(f).is_ok())
        .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
        .filter(|n| !USED.contains(&n.as_str()))
        .collect();
    others.sort();
    if !others.is_empty() {
        say(&format!(
            "note: walk uses {} only; not used: {}",
            USED.join(", "),
            others.join(", ")
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| fail!("{}: {e}", out.display()))?;
    let mut failed: Vec<(String, Error)> = Vec::new();
    let healthy = walk_healthy(data, out, base, say);
    let healthy = match healthy {
        Ok(h) => Some(h),
        Err(e) => {
            say(&format!("   error: {}", flat(&e)));
            failed.push(("healthy.npy".into(), e));
            None
        }
    };
    match &healthy {
        Some(h) => {
            if let Err(e) = walk_wear(data, h, base, say) {
                say(&format!("   error: {}", flat(&e)));
                failed.push(("wear.npy".into(), e));
            }
        }
        None => say("2. the worn record: skipped (it needs the healthy fit as its reference)"),
    }
    if let Err(e) = walk_breakage(data, out, base, say) {
        say(&format!("   error: {}", flat(&e)));
        failed.push(("breakage.npy".into(), e));
    }
    if failed.is_empty() {
        return Ok(());
    }
    let names: Vec<&str> = failed.iter().map(|f| f.0.as_str()).collect();
    let msg = format!(
        "walk: {} of 3 steps failed ({})",
        failed.len(),
        names.join(", ")
    );
    if failed.iter().all(|f| f.1.is_input()) {
        Err(bad_input(msg))
    } else {
        Err(Error::Failed(msg))
    }
}

/// An error's message and first cause on one line.
pub fn flat(e: &Error) -> String {
    let mut s = e.to_string();
    if let Some(c) = std::error::Error::source(e) {
        let c = c.to_string();
        if !s.contains(&c) {
            s = format!("{s}: {c}");
        }
    }
    s.replace(['\n', '\r'], " ")
}

fn walk_load(path: &Path) -> Result<Record> {
    let mut r = records::load(path, &LoadOptions::default())?;
    check_record(&mut r, Orders::default())?;
    Ok(r)
}

fn walk_healthy(
    data: &Path,
    out: &Path,
    base: &FitRequest,
    say: &dyn Fn(&str),
) -> Result<FitResult> {
    let nominal = crate::model::NOMINAL;
    let healthy = walk_load(&data.join("healthy.npy"))?;
    let req = FitRequest {
        spec: nominal.into(),
        ..base.clone()
    };
    say(&format!(
        "1. fit the healthy record {} with the nominal model {nominal}",
        healthy.path.display()
    ));
    let (_, h) = fit_record(&healthy, &req)?;
    let hjson = out.join("healthy.fit.json");
    write_file(&hjson, serde_json::to_string_pretty(&h.result)?.as_bytes())?;
    say(&format!(
        "   rel error {:.3} %, f_r {:.6} Hz, a_h1 {:.3} kPa -> {}",
        100.0 * h.result.rel_error,
        h.result.params["f_r"],
        h.result.params["a_h1"] / 1e3,
        hjson.display()
    ));
    Ok(h.result)
}

fn walk_wear(data: &Path, h: &FitResult, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = crate::model::NOMINAL;
    let wear = walk_load(&data.join("wear.npy"))?;
    let wreq = FitRequest {
        spec: format!("{nominal},clearance_gain"),
        reference: Some(h.clone()),
        ..base.clone()
    };
    let (_, w) = fit_record(&wear, &wreq)?;
    say(&format!("2. the worn record against the healthy reference: g_d = {:.4} ± {:.1e} (rel error {:.3} %)", w.result.params["g_d"], w.result.stderr["g_d"], 100.0 * w.result.rel_error));
    Ok(())
}

fn walk_breakage(data: &Path, out: &Path, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = crate::model::NOMINAL;
    let brk = walk_load(&data.join("breakage.npy"))?;
    let rdir = out.join("breakage-report");
    let _ = std::fs::remove_file(rdir.join("ledger.json"));
    let _ = std::fs::remove_file(rdir.join("ledger.csv"));
    let mut spec = nominal.to_string();
    say(&format!(
        "3. fit the breakage record {} with the nominal model",
        brk.path.display()
    ));
    let (mut model, mut fit) = fit_record(
        &brk,
        &FitRequest {
            spec: spec.clone(),
            ..base.clone()
        },
    )?;
    for step in 0..4 {
        crate::report::append_ledger(
            &rdir,
            crate::report::LedgerEntry::from_fit(&record_name(&brk), &spec, &fit.result),
        )?;
        say(&format!(
            "   model {spec}: rel error {:.3} %",
            100.0 * fit.result.rel_error
        ));
        let d = diagnose_observed(&brk, &spec, &model, &fit, None, &base.obs)?;
        say(&format!("   diagnose: {}", d.summary));
        let Some(best) = d.suggestions.first() else {
            report_fit(&brk, &spec, &model, &fit, &rdir, false, Some(&d), None)?;
            break;
        };
        say(&format!(
            "{}. add {} and refit from the current fit",
            4 + step,
            best.effect
        ));
        spec = crate::model::spec::add_effect(&spec, &best.effect);
        // start from the diagnosis's own whole-record refit of model + effect (its f_r is
        // the one that separates speed from the shift), else from the current fit
        let start = d
            .tried
            .iter()
            .position(|t| t.effect == best.effect && t.full_refit)
            .and_then(|i| d.refits.get(i).cloned())
            .unwrap_or_else(|| fit.result.clone());
        let (m2, f2) = fit_record(
            &brk,
            &FitRequest {
                spec: spec.clone(),
                from: Some(start),
                ..base.clone()
            },
        )?;
        model = m2;
        fit = f2;
        if step == 3 {
            report_fit(&brk, &spec, &model, &fit, &rdir, true, None, None)?;
        }
    }
    write_file(
        &out.join("breakage.fit.json"),
        serde_json::to_string_pretty(&fit.result)?.as_bytes(),
    )?;
    let ledger = crate::report::read_ledger(&rdir)?;
    say("error ledger (breakage record):");
    say(&format!(
        "   {:>4} {:<64} {:>7} {:>11} {:>16}",
        "step", "model", "params", "rel error", "BIC"
    ));
    for e in &ledger {
        say(&format!(
            "   {:>4} {:<64} {:>7} {:>10.4}% {:>16.1}",
            e.step,
            e.model,
            e.n_params,
            100.0 * e.rel_error,
            e.bic
        ));
    }
    let p = &fit.result.params;
    let get = |k: &str| p.get(k).copied().unwrap_or(f64::NAN);
    say(&format!(
        "identified: k_m = {:.5} Hz², θ_b = {:.3} rad, κ_b = {:.2}, k_km1·K_m = {:.3} kPa",
        get("k_m"),
        get("theta_b"),
        get("kappa_b"),
        get("k_km1") * get("k_m") / 1e3
    ));
    say(&format!("report: {}", rdir.join("index.html").display()));
    Ok(())
}
