//! `walk`: the loop the project exists for (fit, diagnose, add the missing effect, refit,
//! ledger), step by step: on the shipped data directory ([`walk`]: healthy, wear,
//! breakage), or on any record ([`walk_record`]: from a start model until nothing more pays).

use std::path::{Path, PathBuf};

use crate::error::{bad_input, Error, Result};
use crate::fail;
use crate::fit::driver::FitResult;
use crate::records::Record;

use crate::report::LedgerEntry;

use super::{
    checks::write_file,
    fitting::{fit_record, record_name, FitRequest},
    report::{diagnose_observed, report_fit},
};

mod data;
pub use data::walk;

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
    /// Every suggestion that paid was refitted and none lowered both the error and the
    /// BIC (their names).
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
                "no suggestion's refit lowered the error and the BIC (not kept: {})",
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
/// that does not lower the error and the BIC is not kept (the next suggestion is tried);
/// the ledger's ΔBIC is the kept refit's own against the step before. Under `out`:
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
    let (mut model, mut fit) = first_fit(rec, base, &spec, say)?;
    let mut ledger: Vec<LedgerEntry> = Vec::new();
    // what the current step added: (effect, evidence, ΔBIC)
    let mut added: Option<(String, String, f64)> = None;
    let mut floor = f64::NAN;
    let mut n_added = 0;
    let mut last_diag = None;
    let stop = loop {
        let step = ledger.len() + 1;
        let (json, mut entry) = step_entry(out, step, (&name, &spec), &fit, added.take())?;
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
        let d = second_look(rec, (&spec, &model, &fit), base, floor, d, say)?;
        let pays: Vec<&crate::diagnose::Suggestion> =
            d.suggestions.iter().filter(|s| s.delta_bic < 0.0).collect();
        if pays.is_empty() {
            last_diag = Some(d);
            break WalkStop::NothingPays;
        }
        let kept = try_suggestions(rec, out, base, (&spec, &fit), &d, &pays, step, say)?;
        match kept {
            Ok((next, m2, f2, s)) => {
                // the ledger's ΔBIC is what the kept refit realised
                let dbic = f2.result.bic - fit.result.bic;
                added = Some((s.effect.clone(), s.evidence.clone(), dbic));
                spec = next;
                model = m2;
                fit = f2;
                n_added += 1;
            }
            Err(not_kept) => {
                last_diag = Some(d);
                break WalkStop::NoRefitLowered(not_kept);
            }
        }
    };
    close_ledger(out, &mut ledger, &stop, say)?;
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
    say_ledger(&name, &ledger, say);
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

/// The walk's first fit: `spec` on the record (from `base.from` when given), said.
fn first_fit(
    rec: &Record,
    base: &FitRequest,
    spec: &str,
    say: &dyn Fn(&str),
) -> Result<(crate::model::Model, crate::fit::driver::FitOutcome)> {
    let from = if base.from.is_some() {
        " from the --from fit"
    } else {
        ""
    };
    say(&format!("1. fit {} with {spec}{from}", rec.path.display()));
    fit_record(
        rec,
        &FitRequest {
            spec: spec.to_string(),
            ..base.clone()
        },
    )
}

/// The stop reason on the last step, the ledger written again, the reason said.
fn close_ledger(
    out: &Path,
    ledger: &mut [LedgerEntry],
    stop: &WalkStop,
    say: &dyn Fn(&str),
) -> Result<()> {
    if let Some(last) = ledger.last_mut() {
        last.stop = Some(stop.to_string());
    }
    crate::report::write_ledger(out, ledger)?;
    say(&format!("stop: {stop}"));
    Ok(())
}

/// Step `step`'s fit written to `step-N.fit.json`, and its ledger entry (with what the
/// step added: effect, evidence, ΔBIC).
fn step_entry(
    out: &Path,
    step: usize,
    (name, spec): (&str, &str),
    fit: &crate::fit::driver::FitOutcome,
    added: Option<(String, String, f64)>,
) -> Result<(PathBuf, LedgerEntry)> {
    let json = walk_step_json(out, step);
    // the step's spec (its proposals' model files by absolute path): `--from` rebuilds it
    let mut result = fit.result.clone();
    result.model_spec = Some(crate::model::spec::absolute_spec(spec));
    write_file(&json, serde_json::to_string_pretty(&result)?.as_bytes())?;
    let mut entry = LedgerEntry::from_fit(name, spec, &fit.result);
    entry.step = step;
    if let Some((e, ev, db)) = added {
        entry.added = Some(e);
        entry.evidence = Some(ev);
        entry.delta_bic = Some(db);
    }
    Ok((json, entry))
}

/// A kept step: the next spec, its model and fit, the suggestion it adds.
type Kept<'d> = (
    String,
    crate::model::Model,
    crate::fit::driver::FitOutcome,
    &'d crate::diagnose::Suggestion,
);

/// Each suggestion that pays, in order, added to `spec` and refitted (from the diagnosis'
/// whole-record refit of it, else the current `fit`) until one lowers the error: that one,
/// or the names of those not kept.
#[allow(clippy::too_many_arguments)]
fn try_suggestions<'d>(
    rec: &Record,
    out: &Path,
    base: &FitRequest,
    (spec, fit): (&str, &crate::fit::driver::FitOutcome),
    d: &crate::diagnose::Diagnosis,
    pays: &[&'d crate::diagnose::Suggestion],
    step: usize,
    say: &dyn Fn(&str),
) -> Result<std::result::Result<Kept<'d>, Vec<String>>> {
    let mut not_kept: Vec<String> = Vec::new();
    for &s in pays {
        let next = if s.spec.trim().is_empty() {
            crate::model::spec::add_effect(spec, &s.effect)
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
        // from the diagnosis' whole-record refit of model + effect, else the current fit
        let start = d
            .full_refit(&s.effect)
            .cloned()
            .unwrap_or_else(|| fit.result.clone());
        let req = FitRequest {
            spec: next.clone(),
            from: Some(start),
            ..base.clone()
        };
        match fit_record(rec, &req) {
            Ok((m2, f2)) => match verdict(&s.effect, Score::of(&fit.result), Score::of(&f2.result))
            {
                Ok(()) => return Ok(Ok((next, m2, f2, s))),
                Err(why) => say(&format!("   {why}")),
            },
            Err(e) => say(&format!(
                "   refit with {} failed ({}): not kept",
                s.effect,
                flat(&e)
            )),
        }
        not_kept.push(s.effect.clone());
    }
    Ok(Err(not_kept))
}

/// What decides whether a refit is kept: its rel error, BIC and free parameters on the
/// whole record.
#[derive(Debug, Clone, Copy)]
struct Score {
    rel_error: f64,
    bic: f64,
    n_free: usize,
}

impl Score {
    fn of(r: &FitResult) -> Score {
        Score {
            rel_error: r.rel_error,
            bic: r.bic,
            n_free: r.n_free_params,
        }
    }
}

/// A refit with `effect` is kept when it lowers both the rel error and the BIC of the
/// current fit: it pays for its parameters on the whole record (the diagnosis' ΔBIC is its
/// estimate, the refit the fact). Else why not, for the walk's line.
fn verdict(effect: &str, cur: Score, new: Score) -> std::result::Result<(), String> {
    if new.rel_error >= cur.rel_error {
        return Err(format!(
            "refit with {effect}: rel error {:.3} %, not below {:.3} %: not kept",
            100.0 * new.rel_error,
            100.0 * cur.rel_error
        ));
    }
    if new.bic >= cur.bic {
        return Err(format!(
            "refit with {effect}: rel error {:.3} % (from {:.3} %) but ΔBIC {:+.1} for {} more \
             parameter(s): it does not pay, not kept",
            100.0 * new.rel_error,
            100.0 * cur.rel_error,
            new.bic - cur.bic,
            new.n_free.saturating_sub(cur.n_free)
        ));
    }
    Ok(())
}

/// The diagnosis `d`, or where nothing the evidence names pays, lines stay unexplained and
/// the error is above [`SECOND_LOOK_OVER_FLOOR`] × the noise floor, a second one with every
/// catalog effect refitted.
fn second_look(
    rec: &Record,
    (spec, model, fit): (&str, &crate::model::Model, &crate::fit::driver::FitOutcome),
    base: &FitRequest,
    floor: f64,
    d: crate::diagnose::Diagnosis,
    say: &dyn Fn(&str),
) -> Result<crate::diagnose::Diagnosis> {
    let stuck = d.suggestions.iter().all(|s| s.delta_bic >= 0.0)
        && !d.unexplained.is_empty()
        && fit.result.rel_error > SECOND_LOOK_OVER_FLOOR * floor;
    Ok(if stuck {
        // a second look: a residual line at one of the model's own lines matches no new
        // line family (mesh_fm's sidebands sit on mesh_am's), so the evidence can miss
        // an effect that pays; every eligible catalog effect is refitted
        say(&format!(
            "   {} residual line(s) unexplained, the error {:.2} × the noise floor, and \
             nothing the evidence names pays: every catalog effect is tried",
            d.unexplained.len(),
            fit.result.rel_error / floor
        ));
        let d = diagnose_all(rec, spec, model, fit, base)?;
        say(&format!("   diagnose (every effect): {}", d.summary));
        d
    } else {
        d
    })
}

/// The error ledger's table, a line per step.
fn say_ledger(name: &str, ledger: &[LedgerEntry], say: &dyn Fn(&str)) {
    say(&format!("error ledger ({name}):"));
    say(&format!(
        "   {:>4} {:<48} {:>7} {:>11} {:>11} {:>14}",
        "step", "model", "params", "rel error", "floor", "ΔBIC"
    ));
    for e in ledger {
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

#[cfg(test)]
mod tests {
    use super::{verdict, Score};

    #[test]
    fn a_refit_is_kept_only_when_it_lowers_the_error_and_the_bic() {
        let cur = Score {
            rel_error: 0.003788,
            bic: 566502.2,
            n_free: 51,
        };
        // speed_drift beside a profile: the error falls by a hair, the BIC rises by 2.6
        let drift = Score {
            rel_error: 0.003787,
            bic: 566504.8,
            n_free: 52,
        };
        let e = verdict("speed_drift", cur, drift).unwrap_err();
        assert!(e.contains("ΔBIC +2.6 for 1 more parameter"), "{e}");
        let worse = Score {
            rel_error: 0.0038,
            bic: 566400.0,
            n_free: 52,
        };
        assert!(verdict("x", cur, worse).unwrap_err().contains("not below"));
        let pays = Score {
            rel_error: 0.0037,
            bic: 566400.0,
            n_free: 52,
        };
        assert_eq!(verdict("mesh_fm", cur, pays), Ok(()));
    }
}
