//! Stage 5 of the fit, the finish: the winner's J and covariance at the full rate (a
//! decimated last window), the look inside the bounds ([`super::bounds`]), standard errors
//! from the final linearization (at a bound, singular, nonlinear), the loud notes of a
//! record the model does not explain, the canonical form and the [`FitResult`].

use std::time::Instant;

use super::bounds::look_inside_bounds;
use super::pick::Pick;
use super::search::Search;
use super::spectral::SpectralStart;
use super::windows::Windows;
use super::{hint_range, FitOptions, Rec};
use crate::fit::decimate;
use crate::fit::lm::LeastSquaresProblem;
use crate::fit::lm::{covariance, dependent_columns, LmResult};
use crate::fit::problem::RecordProblem;
use crate::fit::result::{FitOutcome, FitResult, GlobalInfo};
use crate::model::Model;

/// The standard errors' output: per parameter (0 for held ones and those at a bound), the
/// parameters at a bound, those whose error the curvature makes approximate.
struct Errors {
    se: Vec<f64>,
    at_bound: Vec<usize>,
    nonlinear: Vec<(usize, f64)>,
}

/// The finish's input: every stage's output before it.
pub(super) struct Finish {
    pub start: SpectralStart,
    pub search: Search,
    pub windows: Windows,
    pub pick: Pick,
    pub t0: Instant,
}

impl Finish {
    pub(super) fn run(self, model: &Model, rec: Rec) -> FitOutcome {
        let Rec { y, fs, opts } = rec;
        let Finish {
            start,
            search,
            windows,
            mut pick,
            t0,
        } = self;
        let p = model.n_params();
        let factor = windows.outs[pick.best].factor;
        let mut notes: Vec<String> = start.notes;
        notes.append(&mut pick.notes);
        // A decimated last window: J over the whole record at the full rate, and the
        // covariance from the decimated R in full-rate terms (crate::fit::decimate).
        if factor > 1 {
            let last = &mut pick.last;
            if let Some(lin) = &last.linearization {
                let full = decimate::full_rate(lin, factor, pick.j_full, y.len());
                let free: Vec<usize> = (0..p).filter(|&i| !model.params.specs[i].fixed).collect();
                (last.covariance, last.stderr) = covariance(&full, &free);
                last.linearization = Some(full);
            }
            last.cost = pick.j_full;
        }
        // A parameter at a bound: restarts from inside before the fit says it is done.
        if let Some((note, its)) =
            look_inside_bounds(model, y, fs, &mut pick.x, &mut pick.last, opts.max_iter)
        {
            notes.push(note);
            pick.iterations += its;
        }
        let errors = standard_errors(model, y.len(), fs, &pick.x, &pick.last, &mut notes);
        // A record the model cannot explain is said loudly: rel error above 100 % or above
        // the start's.
        let (j, var) = (pick.last.cost, pick.var);
        let j_start = RecordProblem::new(model, y, fs).cost(&windows.starts[pick.best]);
        if j > var {
            notes.push(format!(
                "the model does not explain this record: rel error {:.1} % (above 100 %)",
                100.0 * j / var
            ));
        } else if j > j_start * (1.0 + 1e-9) {
            notes.push(format!(
                "the fit ended above its start: rel error {:.3} % vs {:.3} % at the start",
                100.0 * j / var,
                100.0 * j_start / var
            ));
        }
        model.canonicalize(&mut pick.x);
        opts.obs.end();
        opts.obs.message(&format!(
            "fit: done in {:.1} s, {} LM iterations",
            t0.elapsed().as_secs_f64(),
            pick.iterations
        ));
        let result = result(
            model, y, fs, opts, &search, factor, &pick, errors, notes, t0,
        );
        FitOutcome { result, x: pick.x }
    }
}

/// Standard errors: s² (R_Fᵀ R_F)⁻¹ over the free parameters, from the solver's last
/// linearization on the whole record (no extra Jacobian pass); what makes some of them
/// special goes to `notes`.
fn standard_errors(
    model: &Model,
    n: usize,
    fs: f64,
    x: &[f64],
    last: &LmResult,
    notes: &mut Vec<String>,
) -> Errors {
    let p = model.n_params();
    // A parameter that ended at a bound is not free there: its error is "at bound" and
    // the others' come from the covariance over the remaining free parameters.
    let at_bound: Vec<usize> = (0..p)
        .filter(|&i| {
            let s = &model.params.specs[i];
            let tol = 1e-9 * (s.upper - s.lower).abs().clamp(1e-9, 1e6);
            !s.fixed && (x[i] <= s.lower + tol || x[i] >= s.upper - tol)
        })
        .collect();
    let mut se_free = last.stderr.clone();
    let mut cov = last.covariance.clone();
    let free: Vec<usize> = (0..p)
        .filter(|i| !model.params.specs[*i].fixed && !at_bound.contains(i))
        .collect();
    if !at_bound.is_empty() {
        if let Some(lin) = &last.linearization {
            (cov, se_free) = covariance(lin, &free);
        }
    }
    // A Jacobian singular at the end (a parameter that no longer moves the record there, or
    // two that move it alike): the parameters whose removal restores the rank are named,
    // their standard errors stay undefined (NaN, null in JSON) and the others' come from the
    // rest, instead of every one NaN without a word.
    if cov.is_none() {
        if let Some(lin) = &last.linearization {
            if lin.n_obs > free.len() && lin.cost.is_finite() {
                let unidentified = dependent_columns(lin, &free);
                let rest: Vec<usize> = free
                    .iter()
                    .copied()
                    .filter(|i| !unidentified.contains(i))
                    .collect();
                (cov, se_free) = covariance(lin, &rest);
                for &i in &unidentified {
                    se_free[i] = f64::NAN;
                }
                notes.push(format!(
                    "the Jacobian is singular at the end: not identifiable there (standard error undefined, the others' without them): {}",
                    names(model, &unidentified)
                ));
            }
        }
    }
    // standard errors the model's curvature over ±2 SE makes unreliable
    let nonlinear = cov
        .as_ref()
        .map(|c| crate::fit::curvature::nonlinear_errors(model, x, fs, n, c))
        .unwrap_or_default();
    if !nonlinear.is_empty() {
        notes.push(format!(
            "standard error(s) only approximate, the model is not linear over ±2 SE of: {} (curvature ratio; the record's interval is wider or lopsided)",
            nonlinear
                .iter()
                .map(|&(i, r)| format!("{} ({r:.2})", model.params.specs[i].name))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let se: Vec<f64> = (0..p)
        .map(|i| {
            if model.params.specs[i].fixed || at_bound.contains(&i) {
                0.0
            } else {
                se_free[i]
            }
        })
        .collect();
    if !at_bound.is_empty() {
        notes.push(format!(
            "parameter(s) at a bound (standard error 'at bound', the others' from the free parameters): {}",
            names(model, &at_bound)
        ));
    }
    Errors {
        se,
        at_bound,
        nonlinear,
    }
}

/// The parameters' names, comma-separated.
fn names(model: &Model, idx: &[usize]) -> String {
    idx.iter()
        .map(|&i| model.params.specs[i].name.clone())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The fit's result: warnings (LM not converged, the screen's, the notes, the search's),
/// the search's summary, the backend that ran the screen.
#[allow(clippy::too_many_arguments)]
fn result(
    model: &Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    search: &Search,
    factor: usize,
    pick: &Pick,
    errors: Errors,
    notes: Vec<String>,
    t0: Instant,
) -> FitResult {
    let (last, stats, j) = (&pick.last, &pick.stats, pick.last.cost);
    let mut warnings = if last.converged {
        Vec::new()
    } else {
        vec![format!(
            "Levenberg–Marquardt did not converge on the whole record: {}",
            last.reason
        )]
    };
    warnings.extend(stats.skipped.clone());
    warnings.extend(notes);
    if let Some(r) = &search.report {
        warnings.extend(r.warnings.iter().cloned());
    }
    FitResult {
        iterations: pick.iterations,
        // converged: LM stopped on a convergence test and the global basin was searched for
        // (or the start came from a previous fit), and the fit explains the record
        converged: last.converged
            && (search.report.is_some() || opts.from.is_some() || !opts.global)
            && j <= pick.var,
        at_bound: errors
            .at_bound
            .iter()
            .map(|&i| model.params.specs[i].name.clone())
            .collect(),
        shafts: Vec::new(),
        nonlinear_se: errors
            .nonlinear
            .iter()
            .map(|&(i, r)| (model.params.specs[i].name.clone(), r))
            .collect(),
        global_search: search.report.as_ref().map(|r| GlobalInfo {
            candidates: r.candidates,
            stages: r.stages,
            window_s: r.window_s,
            seconds: r.seconds,
            basins: r.basins.len(),
            better_basin: pick.best > 0 || !search.plain_kept,
            f_r_range: search.range.unwrap_or_else(|| hint_range(opts.f_r_hint)),
            new_params: search.new_params.clone(),
        }),
        seconds: t0.elapsed().as_secs_f64(),
        start: pick.label.clone(),
        warnings,
        // what ran the screen (LM is always the CPU's)
        backend: match &stats.backend {
            Some(name) if name.starts_with("gpu") && !name.contains("fell back") => "gpu".into(),
            _ => "cpu".into(),
        },
        backend_detail: match (&opts.screen, &stats.backend) {
            (_, Some(name)) => name.clone(),
            (Some(_), None) => "cpu (batch screen did not run)".into(),
            (None, None) => "cpu (no batch screen)".into(),
        },
        screened: stats.candidates,
        screen_moves: stats.moves,
        screen_seconds: stats.seconds,
        decimation: factor,
        ..FitResult::from_model(model, &pick.x, &errors.se, y, fs, j)
    }
}
