//! Stage 3 of the fit, the windows: every path's LM over its growing windows
//! ([`super::lockstep::run_paths`]) in two parts. Every path runs up to a common window,
//! the search's last one (LM from the spectral start runs on it too); only those whose cost
//! there is within PRUNE_CHI2 σ̂² of the best go on to the longer windows (a wrong basin
//! costs far more and LM in it is slow on long windows: with the plain path's next window,
//! 1.6 s, as the common one, a wrong pulse basin of the 30-s breakage record ran 21 more
//! iterations there).

use super::lockstep::run_paths;
use super::paths::{Path, PathOut};
use super::search::Search;
use super::{FitOptions, Rec, PRUNE_CHI2, TACH_AGREE};
use crate::fit::lm::LmResult;
use crate::fit::screen::frequency_errors;
use crate::model::Model;

/// The windows' output (their input: the search's paths).
pub(super) struct Windows {
    /// One per path of the search, in its order; the cost infinite where the path stopped
    /// before the whole record.
    pub outs: Vec<PathOut>,
    /// Each path's start (the search's paths' points).
    pub starts: Vec<Vec<f64>>,
    /// Each path's LM cost on the common window.
    pub at_cut: Vec<f64>,
    /// Length of the common window, s.
    pub cut_s: f64,
}

/// A path's part up to the common window `cut` (`lo`) or after it.
fn split(p: &Path, cut: usize, lo: bool) -> Path {
    Path {
        windows: p
            .windows
            .iter()
            .copied()
            .filter(|&n| if lo { n <= cut } else { n > cut })
            .collect(),
        x: p.x.clone(),
        multi_start: if lo { p.multi_start } else { None },
        pulse_starts: p.pulse_starts.clone(),
        windows_before: if lo {
            0
        } else {
            p.windows.iter().filter(|&&n| n <= cut).count()
        },
        prev: None,
        alt: if lo { p.alt.clone() } else { None },
        label: p.label.clone(),
    }
}

impl Windows {
    pub(super) fn run(model: &Model, rec: Rec, search: &Search) -> Windows {
        let Rec { y, fs, opts } = rec;
        let mut paths = search.paths.clone();
        let cut = search
            .report
            .as_ref()
            .map(|r| ((r.window_s * fs) as usize).min(y.len()))
            .unwrap_or(y.len());
        if let Some(plain) = paths
            .first_mut()
            .filter(|_| search.plain_kept && search.report.is_some())
        {
            if !plain.windows.contains(&cut) {
                let at = plain.windows.partition_point(|&n| n < cut);
                plain.windows.insert(at, cut);
            }
        }
        // the plain path's windows shorter than the search's are capped at EARLY_ITER: they
        // only carry its start into the common window's basin
        let early = if search.report.is_some() { cut } else { 0 };
        let first: Vec<PathOut> = run_paths(
            model,
            y,
            fs,
            paths.iter().map(|p| split(p, cut, true)).collect(),
            opts,
            early,
        );
        // every path's first part ends on the cut window: its LM cost is the cost there
        let at_cut: Vec<f64> = first.iter().map(|o| o.last.cost).collect();
        let go_on = go_on(model, opts, &paths, &first, &at_cut, cut, y.len());
        let rest: Vec<Path> = go_on
            .iter()
            .map(|&i| Path {
                x: first[i].x.clone(),
                label: first[i].label.clone(),
                prev: Some((cut, frequency_errors(model, &first[i].last))),
                ..split(&paths[i], cut, false)
            })
            .collect();
        let later = run_paths(model, y, fs, rest, opts, 0);
        let outs = merge(&paths, cut, first, &go_on, later);
        Windows {
            outs,
            starts: paths.into_iter().map(|p| p.x).collect(),
            at_cut,
            cut_s: cut.min(y.len()) as f64 / fs,
        }
    }
}

/// The paths that go on past the cut: within PRUNE_CHI2 σ̂² of the best there (a path
/// that reached an earlier one's point there already stopped in run_paths: infinite cost).
fn go_on(
    model: &Model,
    opts: &FitOptions,
    paths: &[Path],
    first: &[PathOut],
    at_cut: &[f64],
    cut: usize,
    n_rec: usize,
) -> Vec<usize> {
    let j_cut = at_cut.iter().copied().fold(f64::INFINITY, f64::min);
    // samples of the cut window as LM saw them (fewer when it ran decimated)
    let cut_n = first
        .iter()
        .find_map(|o| o.last.linearization.as_ref().map(|l| l.n_obs))
        .unwrap_or(cut.min(n_rec))
        .max(1) as f64;
    let mut go_on: Vec<usize> = (0..first.len())
        .filter(|&i| {
            !split(&paths[i], cut, false).windows.is_empty()
                && at_cut[i] <= j_cut + PRUNE_CHI2 * j_cut / cut_n
        })
        .collect();
    // with a tachometer the best path inside its band goes on too: the choice between the
    // measurement and lines beyond it is made on the whole record (super::pick), not here
    if opts.tach {
        let in_band =
            |i: usize| (first[i].x[model.i_fr] - opts.f_r_hint).abs() <= TACH_AGREE * opts.f_r_hint;
        if !go_on.iter().any(|&i| in_band(i)) {
            let keep = (0..first.len())
                .filter(|&i| {
                    in_band(i)
                        && at_cut[i].is_finite()
                        && !split(&paths[i], cut, false).windows.is_empty()
                })
                .min_by(|&a, &b| at_cut[a].total_cmp(&at_cut[b]));
            if let Some(k) = keep {
                go_on.push(k);
                go_on.sort_unstable();
            }
        }
    }
    go_on
}

/// Each path's end: its second part's where it went on (iterations and screen statistics
/// of both parts), its first part's where it had no more windows, an infinite cost where
/// it was left behind at the common window.
fn merge(
    paths: &[Path],
    cut: usize,
    first: Vec<PathOut>,
    go_on: &[usize],
    later: Vec<PathOut>,
) -> Vec<PathOut> {
    let mut later = later.into_iter();
    first
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            if split(&paths[i], cut, false).windows.is_empty() {
                return o;
            }
            if !go_on.contains(&i) {
                // left behind at the common window: kept as it is (its cost is on a
                // shorter window, so it cannot win below)
                return PathOut {
                    last: LmResult {
                        cost: f64::INFINITY,
                        ..o.last
                    },
                    ..o
                };
            }
            let mut r = later.next().expect("one result per path that went on");
            r.iterations += o.iterations;
            r.stats.candidates += o.stats.candidates;
            r.stats.seconds += o.stats.seconds;
            r.stats.moves += o.stats.moves;
            if r.stats.backend.is_none() {
                r.stats.backend = o.stats.backend;
            }
            if r.stats.skipped.is_none() {
                r.stats.skipped = o.stats.skipped;
            }
            r
        })
        .collect()
}
