//! Stage 4 of the fit, the pick: the best of the paths' ends (lowest cost on the whole
//! record; a tachometer's band kept where the lines beyond it leave the record
//! unexplained), the paths' iterations and screen statistics summed, and what the search
//! changed said in notes.

use super::search::Search;
use super::windows::Windows;
use super::{FitOptions, Rec, HINT_NOTE, TACH_AGREE, TACH_EXPLAINED};
use crate::fit::lm::LeastSquaresProblem;
use crate::fit::lm::LmResult;
use crate::fit::problem::RecordProblem;
use crate::fit::screen::ScreenStats;
use crate::model::Model;

/// The pick's output (its input: the windows' path ends).
pub(super) struct Pick {
    /// Index of the winning path.
    pub best: usize,
    pub x: Vec<f64>,
    /// The winner's last LM result.
    pub last: LmResult,
    /// The winner's start (its label).
    pub label: String,
    /// LM iterations of every path.
    pub iterations: usize,
    pub stats: ScreenStats,
    /// The winner's J over the whole record at the full rate.
    pub j_full: f64,
    /// The record's energy about its mean (rel error = J / var).
    pub var: f64,
    pub notes: Vec<String>,
}

/// A path's J over the whole record at the full rate (its last window ran decimated).
fn full_j(model: &Model, y: &[f64], fs: f64, o: &super::paths::PathOut) -> f64 {
    if o.factor > 1 {
        RecordProblem::new(model, y, fs).cost(&o.x)
    } else {
        o.last.cost
    }
}

impl Pick {
    pub(super) fn run(model: &Model, rec: Rec, search: &Search, win: &Windows) -> Pick {
        let Rec { y, fs, opts } = rec;
        let outs = &win.outs;
        let var: f64 = {
            let mean = y.iter().sum::<f64>() / y.len() as f64;
            y.iter().map(|v| (v - mean) * (v - mean)).sum()
        };
        let (best, tach_kept) = choose(model, y, fs, opts, win, var);
        let j_full = full_j(model, y, fs, &outs[best]);
        let mut stats = ScreenStats::default();
        let mut iterations = 0;
        for o in outs {
            stats.candidates += o.stats.candidates;
            stats.seconds += o.stats.seconds;
            iterations += o.iterations;
            if stats.backend.is_none() {
                stats.backend = o.stats.backend.clone();
            }
            if stats.skipped.is_none() {
                stats.skipped = o.stats.skipped.clone();
            }
        }
        stats.moves = outs[best].stats.moves;
        let mut pick = Pick {
            best,
            x: outs[best].x.clone(),
            last: outs[best].last.clone(),
            label: outs[best].label.clone(),
            iterations,
            stats,
            j_full,
            var,
            notes: Vec::new(),
        };
        pick.search_notes(model, y, fs, opts, search, win, tach_kept);
        pick
    }

    /// What the search changed (a better basin than the start), and how the speed relates
    /// to a tachometer or the hint.
    #[allow(clippy::too_many_arguments)]
    fn search_notes(
        &mut self,
        model: &Model,
        y: &[f64],
        fs: f64,
        opts: &FitOptions,
        search: &Search,
        win: &Windows,
        tach_kept: Option<(usize, f64)>,
    ) {
        let (outs, best, x) = (&win.outs, self.best, &self.x);
        let plain_kept = search.plain_kept;
        let notes = &mut self.notes;
        if search.report.is_none() {
            return;
        }
        if opts.from.is_some() {
            if best > 0 || !plain_kept {
                notes.push(format!(
                    "the global search over the new parameters ({}) found a better basin than LM from the previous fit ({})",
                    search.new_params.join(", "),
                    if plain_kept {
                        format!(
                            "J on the first {:.2} s: {:.4e} vs {:.4e}",
                            win.cut_s,
                            win.at_cut[best],
                            win.at_cut[0]
                        )
                    } else {
                        format!("profiled J at the start {:.1}x the best basin's", search.j_plain_ratio)
                    }
                ));
            }
            return;
        }
        if plain_kept && best > 0 {
            notes.push(format!(
                "the global search found a better basin than LM from the spectral start (J {:.4e} vs {:.4e}, f_r {:.6} vs {:.6} Hz)",
                self.j_full,
                full_j(model, y, fs, &outs[0]),
                outs[best].x[model.i_fr],
                outs[0].x[model.i_fr]
            ));
        } else if !plain_kept {
            notes.push(format!(
                "the global search found a better basin than the spectral start (f_r {:.6} Hz there, {:.6} Hz here; profiled J {:.1}x the best)",
                search.x_plain_fr,
                outs[best].x[model.i_fr],
                search.j_plain_ratio
            ));
        }
        if let Some((lines, rel)) = tach_kept {
            let f = outs[lines].x[model.i_fr];
            notes.push(format!(
                "tachometer kept: the record's lines fit best at f_r = {f:.5} Hz ({:+.2} % off its {:.5} Hz), but the model explains only {:.1} % of the record there: lines of a shaft or clock the model lacks (another shaft of a gear train, a second pump) are the usual cause; the tachometer is a measurement, so f_r stays in its ±{:.1} % band",
                100.0 * (f / opts.f_r_hint - 1.0),
                opts.f_r_hint,
                100.0 * (1.0 - rel).max(0.0),
                100.0 * TACH_AGREE
            ));
        } else if opts.tach && (x[model.i_fr] - opts.f_r_hint).abs() > TACH_AGREE * opts.f_r_hint {
            notes.push(format!(
                "tachometer overruled: it says f_r = {:.5} Hz, the record's lines say {:.5} Hz ({:+.2} %) and the model explains the record there (no path within ±{:.1} % of the tachometer comes close): a miscounted pulse train is the usual cause",
                opts.f_r_hint,
                x[model.i_fr],
                100.0 * (x[model.i_fr] / opts.f_r_hint - 1.0),
                100.0 * TACH_AGREE
            ));
        } else if !opts.tach && (x[model.i_fr] - opts.f_r_hint).abs() > HINT_NOTE * opts.f_r_hint {
            notes.push(format!(
                "the speed hint {:.4} Hz is {:+.1} % off the record's f_r = {:.5} Hz",
                opts.f_r_hint,
                100.0 * (opts.f_r_hint / x[model.i_fr] - 1.0),
                x[model.i_fr]
            ));
        }
    }
}

/// The lowest cost wins. A tachometer is a measurement: lines that pull f_r beyond its band
/// win only where the model explains the record there; otherwise they belong to what the
/// model lacks (another shaft's or clock's lines) and the speed stays the tachometer's.
/// Returns the winner and, where the tachometer was kept, the lines' path and its rel error.
fn choose(
    model: &Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    win: &Windows,
    var: f64,
) -> (usize, Option<(usize, f64)>) {
    let outs = &win.outs;
    let by_cost = |a: &usize, b: &usize| outs[*a].last.cost.total_cmp(&outs[*b].last.cost);
    let best = (0..outs.len()).min_by(by_cost).unwrap();
    let in_band =
        |i: usize| (outs[i].x[model.i_fr] - opts.f_r_hint).abs() <= TACH_AGREE * opts.f_r_hint;
    if opts.tach && !in_band(best) {
        let rel = RecordProblem::new(model, y, fs).cost(&outs[best].x) / var;
        let kept = (0..outs.len())
            .filter(|&i| in_band(i) && outs[i].last.cost.is_finite())
            .min_by(by_cost);
        if let (Some(k), true) = (kept, rel > TACH_EXPLAINED) {
            return (k, Some((best, rel)));
        }
    }
    (best, None)
}
