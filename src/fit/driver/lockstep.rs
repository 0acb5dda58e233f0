//! LM over growing windows from each path's start, the paths in lockstep: at each window
//! length every path that has it builds its starts ([`PathRun::starts`]) and all of them
//! race together ([`super::race::race`]); the long windows on the decimated record
//! ([`crate::fit::decimate`]); a path that reached an earlier one's point stops.

use std::time::Instant;

use super::paths::{Path, PathOut, PathRun};
use super::race::race;
use super::{FitOptions, EARLY_ITER, RECORD_CHI2, SAME_CHI2, SAME_SE, WINDOW_CHI2};
use crate::fit::decimate::{self, Decimated};
use crate::fit::lm::{LmOptions, LmResult};
use crate::fit::problem::{lm_options, RecordProblem};
use crate::model::Model;
use crate::observe::{Obs, Trace};

/// The solver options of a window of the record's first `t_window` seconds: `lm` with the
/// parameters the effects cannot identify there held ([`crate::model::Effect::holds_on_window`]).
fn window_lm(model: &Model, lm: &LmOptions, x: &[f64], t_window: f64, whole: bool) -> LmOptions {
    let held: Vec<usize> = model
        .effects
        .iter()
        .flat_map(|e| e.holds_on_window(x, t_window))
        .collect();
    let mut o = lm.clone();
    o.chi2_tol = if whole { RECORD_CHI2 } else { WINDOW_CHI2 };
    if !held.is_empty() {
        let mut f = o.fixed.clone().unwrap_or_else(|| vec![false; x.len()]);
        for i in held {
            f[i] = true;
        }
        o.fixed = Some(f);
    }
    o
}

/// The decimated record of the long windows, once decided; `off`: decided against.
#[derive(Default)]
struct Decimation {
    dec: Option<Decimated>,
    off: bool,
}

impl Decimation {
    /// The long windows on the decimated record (crate::fit::decimate): the factor decided on
    /// the first of them from every path's point (the widest band among them), the record
    /// decimated anew for each window around the best path's point (the residual the filter
    /// sees is then near the noise, also where it runs off the record).
    fn decide(
        &mut self,
        model: &Model,
        y: &[f64],
        fs: f64,
        runs: &[PathRun],
        on: &[(usize, usize)],
        n: usize,
    ) {
        if self.off || (n as f64 / fs) < decimate::MIN_WINDOW_S {
            return;
        }
        let d = match &self.dec {
            Some(d) => d.factor,
            None => {
                let band = on
                    .iter()
                    .map(|&(i, _)| decimate::model_band(model, &runs[i].x, fs, n))
                    .fold(0.0, f64::max);
                decimate::factor_for(band, fs)
            }
        };
        if d >= 2 {
            let lead = on
                .iter()
                .map(|&(i, _)| i)
                .min_by(|&a, &b| {
                    let c = |i: usize| runs[i].last.as_ref().map_or(f64::INFINITY, |r| r.cost);
                    c(a).total_cmp(&c(b))
                })
                .unwrap_or(on[0].0);
            // the window and the filter's reach past it
            let n_in = (n + decimate::taps(d).len()).min(y.len());
            self.dec = Some(Decimated::new(model, &runs[lead].x, &y[..n_in], fs, d));
        } else {
            self.off = true;
        }
    }
}

/// LM over growing windows from each path's start (the batch screen before each window when
/// the options carry a backend), the paths in lockstep: at each window length, every path
/// that has it builds its starts, and all of them race together ([`race`]), so that a
/// path in a clearly worse basin stops after RACE_ITER iterations instead of running to
/// the limit on every window. A path whose starts all stopped ends there (its cost is
/// then infinite). Deterministic: each window's race sees every path's starts at once.
/// Windows shorter than `early` samples are capped at EARLY_ITER iterations.
pub(super) fn run_paths(
    model: &Model,
    y: &[f64],
    fs: f64,
    paths: Vec<Path>,
    opts: &FitOptions,
    early: usize,
) -> Vec<PathOut> {
    let lm = lm_options(model, opts.max_iter);
    let mut runs: Vec<PathRun> = paths.into_iter().map(PathRun::new).collect();
    let mut sizes: Vec<usize> = runs.iter().flat_map(|r| r.path.windows.clone()).collect();
    sizes.sort_unstable();
    sizes.dedup();
    opts.obs.begin("fit: LM windows", sizes.len() as u64);
    let mut dec = Decimation::default();
    for (si, &n) in sizes.iter().enumerate() {
        opts.obs.progress(si as u64);
        // (path, its window index) of the paths on this window
        let on: Vec<(usize, usize)> = runs
            .iter()
            .enumerate()
            .filter(|(_, r)| !r.dropped)
            .filter_map(|(i, r)| {
                r.path
                    .windows
                    .iter()
                    .position(|&w| w == n)
                    .map(|wi| (i, wi))
            })
            .collect();
        if on.is_empty() {
            continue;
        }
        if opts.decimate {
            dec.decide(model, y, fs, &runs, &on, n);
        }
        let mut lm_w = window_lm(model, &lm, &runs[on[0].0].x, n as f64 / fs, n == y.len());
        if n < early {
            lm_w.max_iter = lm_w.max_iter.min(EARLY_ITER);
        }
        run_window(model, y, fs, &mut runs, &on, n, &lm_w, opts, &mut dec);
        drop_same(model, &mut runs, &on, &opts.obs);
    }
    opts.obs.end();
    runs.into_iter().map(PathRun::out).collect()
}

/// One window of `n` samples: every path on it (`on`: path, its window index) builds its
/// starts, all of them race under `lm_w` (parameters this window cannot identify, a
/// profile's knots past its end, held), each path takes its best. A fit that left the
/// decimated band (a pulse grown narrower, lines moved up) runs this window again at the
/// full rate, and every later one.
#[allow(clippy::too_many_arguments)]
fn run_window(
    model: &Model,
    y: &[f64],
    fs: f64,
    runs: &mut [PathRun],
    on: &[(usize, usize)],
    n: usize,
    lm_w: &LmOptions,
    opts: &FitOptions,
    dec: &mut Decimation,
) {
    loop {
        let (yw, fsw) = match &dec.dec {
            Some(d) => (&d.y[..d.len_of(n)], d.fs),
            None => (&y[..n], fs),
        };
        let mut starts: Vec<Vec<(Vec<f64>, Option<usize>)>> = Vec::new();
        for &(i, wi) in on {
            starts.push(runs[i].starts(model, (yw, fsw), fs, wi, opts));
        }
        let owner: Vec<usize> = (0..on.len())
            .flat_map(|a| std::iter::repeat_n(a, starts[a].len()))
            .collect();
        let flat: Vec<(Vec<f64>, Option<usize>)> = starts.into_iter().flatten().collect();
        let prob = RecordProblem::new(model, yw, fsw);
        let tw = Instant::now();
        let mut results: Vec<Vec<(LmResult, Option<usize>, bool)>> =
            on.iter().map(|_| Vec::new()).collect();
        for (r, a) in race(&prob, &flat, lm_w, yw.len()).into_iter().zip(owner) {
            results[a].push(r);
        }
        let secs = tw.elapsed().as_secs_f64();
        if let Some(d) = &dec.dec {
            let left = results.iter().flatten().any(|(r, _, stopped)| {
                !stopped && !decimate::fits(decimate::model_band(model, &r.x, fs, n), fs, d.factor)
            });
            if left {
                opts.obs.trace_with(Trace::Fit, || {
                    format!(
                        "\n  window {:.1} s: a fit left the band of decimation by {}: again at the full rate",
                        n as f64 / fs,
                        d.factor
                    )
                });
                dec.dec = None;
                dec.off = true;
                continue;
            }
        }
        let factor = dec.dec.as_ref().map_or(1, |d| d.factor);
        for (&(i, _), res) in on.iter().zip(results) {
            runs[i].finish(res, n, fs, secs, factor, &opts.obs);
            runs[i].factor = factor;
        }
        return;
    }
}

/// A path that reached the point an earlier one reached on this window: one LM is enough
/// from here (the earlier one goes on).
fn drop_same(model: &Model, runs: &mut [PathRun], on: &[(usize, usize)], obs: &Obs) {
    for a in 0..on.len() {
        let ia = on[a].0;
        let (ca, fa) = (
            runs[ia].last.as_ref().map_or(f64::NAN, |r| r.cost),
            runs[ia].x[model.i_fr],
        );
        // within what the noise-scale stop leaves between two runs to one minimum: J
        // within SAME_CHI2 σ̂², f_r within SAME_SE of its standard error
        let last_a = runs[ia].last.as_ref();
        let n_obs = last_a
            .and_then(|r| r.linearization.as_ref())
            .map_or(1, |l| l.n_obs);
        let s2 = ca / n_obs.max(1) as f64;
        let se_fr = last_a
            .map(|r| r.stderr[model.i_fr])
            .filter(|v| v.is_finite())
            .unwrap_or(0.0);
        let same = (0..a).any(|b| {
            let ib = on[b].0;
            let cb = runs[ib].last.as_ref().map_or(f64::NAN, |r| r.cost);
            !runs[ib].dropped
                && (cb - ca).abs() <= (1e-6 * ca).max(SAME_CHI2 * s2)
                && (runs[ib].x[model.i_fr] - fa).abs() <= (1e-7 * fa).max(SAME_SE * se_fr)
        });
        if same && !runs[ia].dropped {
            runs[ia].dropped = true;
            obs.trace_with(Trace::Fit, || {
                format!(
                    "  [{}] the same point as an earlier path: stops",
                    runs[ia].start.chars().take(40).collect::<String>()
                )
            });
        }
    }
}
