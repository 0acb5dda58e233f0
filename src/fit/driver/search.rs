//! Stage 2 of the fit, the search: the LM paths to run. The plain path is LM from the
//! spectral start (or the previous fit) over the growing windows; the global search
//! ([`crate::fit::global`], profiled J over the nonlinear parameters) adds a path from each
//! of its best basins, prunes the spectral start where its profiled J is far above the best
//! basin's, and hands the plain path its pulse angles.

use std::f64::consts::PI;

use super::paths::Path;
use super::spectral::SpectralStart;
use super::{hint_range, FitOptions, Rec, FROM_RANGE, FROM_STEPS, HINT_RANGE, PRUNE};
use crate::fit::global::{global_search, SearchOptions, SearchReport};
use crate::model::Model;

/// The search's output (its input: the spectral start).
pub(super) struct Search {
    /// The paths LM runs, the plain one first where it is kept.
    pub paths: Vec<Path>,
    /// paths[0] is LM from the spectral start (not pruned by the search).
    pub plain_kept: bool,
    /// The global search's report, where it ran.
    pub report: Option<SearchReport>,
    /// The spectral start's profiled J over the best basin's (1 without a search).
    pub j_plain_ratio: f64,
    /// The spectral start's f_r.
    pub x_plain_fr: f64,
    /// Free parameters a previous fit does not give (an effect just added).
    pub new_params: Vec<String>,
    /// The speed range searched (None: no search was due).
    pub range: Option<(f64, f64)>,
}

impl Search {
    pub(super) fn run(model: &Model, rec: Rec, start: &SpectralStart) -> Search {
        let Rec { y, fs, opts } = rec;
        let x = &start.x;
        let mut windows: Vec<usize> = opts
            .windows
            .iter()
            .map(|w| (w * fs) as usize)
            .filter(|&n| n < y.len())
            .collect();
        windows.push(y.len());
        let pulse = model
            .params
            .index("theta_b")
            .filter(|&i| opts.from.is_none() && !model.params.specs[i].fixed);
        let plain = Path {
            x: x.clone(),
            windows: windows.clone(),
            multi_start: pulse,
            // without a search, a fixed grid of 16 (8 angles × κ_b 4, 16)
            pulse_starts: (0..8)
                .flat_map(|j| [(j as f64 * PI / 4.0, 4.0), (j as f64 * PI / 4.0, 16.0)])
                .collect(),
            windows_before: 0,
            prev: None,
            alt: start.alt.clone(),
            label: start.label.clone(),
        };
        let new_params = new_params(model, opts);
        let range = search_range(model, opts, x, &new_params);
        let mut out = Search {
            paths: vec![plain],
            plain_kept: true,
            report: None,
            j_plain_ratio: 1.0,
            x_plain_fr: x[model.i_fr],
            new_params,
            range,
        };
        // Global search (profiled J over the nonlinear parameters); LM from its best basins
        // and from the spectral start (or the previous fit), best cost wins.
        if let (true, false, Some(r)) = (opts.global, start.profiled, range) {
            let rep = run_search(model, y, fs, opts, x, r);
            out.add_basins(model, y.len(), fs, &windows, pulse, rep);
        }
        out
    }

    /// The search's basins as paths (on the windows from the search's last one on), the
    /// spectral start pruned where it is far above them, the plain path's pulse starts from
    /// the basins.
    fn add_basins(
        &mut self,
        model: &Model,
        n_rec: usize,
        fs: f64,
        windows: &[usize],
        pulse: Option<usize>,
        rep: SearchReport,
    ) {
        let n_s = (rep.window_s * fs) as usize;
        let w_after: Vec<usize> = windows.iter().copied().filter(|&n| n > n_s).collect();
        let mut w_global = vec![n_s.min(n_rec)];
        w_global.extend(w_after.iter().filter(|&&n| n > n_s));
        w_global.dedup();
        // basins (and the spectral start) whose profiled J is far above the best's are
        // not worth an LM: the relaxed J is a lower bound of the tied model's
        let j_best = rep.basins.first().map_or(f64::INFINITY, |b| b.j);
        let j_plain = rep.start_j;
        self.j_plain_ratio = j_plain / j_best;
        if j_plain > j_best * PRUNE {
            self.paths.clear();
            self.plain_kept = false;
        }
        if let (Some(it), Some(plain)) = (pulse, self.paths.first_mut()) {
            search_pulses(model, it, plain, &rep, j_best);
        }
        let (lo, hi) = self.range.expect("a search ran on its range");
        for (i, b) in rep.basins.iter().enumerate() {
            if b.j > j_best * PRUNE {
                continue;
            }
            self.paths.push(Path {
                x: b.x.clone(),
                windows: w_global.clone(),
                multi_start: None,
                pulse_starts: Vec::new(),
                windows_before: 0,
                prev: None,
                alt: None,
                label: format!(
                    "global search: basin {} of {} (profiled J over f_r {:.4}–{:.4} Hz, {} candidates)",
                    i + 1,
                    rep.basins.len(),
                    lo,
                    hi,
                    rep.candidates
                ),
            });
        }
        self.report = Some(rep);
    }
}

/// From a previous fit the search runs when the model has free parameters that fit does
/// not give (an effect just added: diagnose's trial refits, `--add`): their basins are
/// searched, over a narrow speed range around the previous f_r (the lines already fix
/// it; an added effect only moves it by its correlations, e.g. f_r with √K_m).
fn new_params(model: &Model, opts: &FitOptions) -> Vec<String> {
    match &opts.from {
        Some(prev) => model
            .params
            .specs
            .iter()
            .filter(|s| !s.fixed && !prev.contains_key(&s.name))
            .map(|s| s.name.clone())
            .collect(),
        None => Vec::new(),
    }
}

/// The speed range the global search covers; None where no search is due (f_r held, or a
/// previous fit with nothing new).
fn search_range(
    model: &Model,
    opts: &FitOptions,
    x: &[f64],
    new_params: &[String],
) -> Option<(f64, f64)> {
    match &opts.from {
        None if !model.params.specs[model.i_fr].fixed => {
            Some(opts.f_r_range.unwrap_or_else(|| hint_range(opts.f_r_hint)))
        }
        Some(_) if !new_params.is_empty() => Some(opts.f_r_range.unwrap_or((
            x[model.i_fr] * (1.0 - FROM_RANGE),
            x[model.i_fr] * (1.0 + FROM_RANGE),
        ))),
        _ => None,
    }
}

/// The global search over `(lo, hi)` from the start `x`; what its clock axes searched goes
/// to the observer.
fn run_search(
    model: &Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    x: &[f64],
    (lo, hi): (f64, f64),
) -> SearchReport {
    let mut so = SearchOptions {
        f_r_lo: lo,
        f_r_hi: hi,
        backend: opts.screen.clone(),
        obs: opts.obs.clone(),
        ..SearchOptions::around(opts.f_r_hint, HINT_RANGE)
    };
    if opts.from.is_some() {
        // around a previous fit the range holds one speed basin (the alternatives are
        // the pulse's angles); an even grid has the previous f_r on it
        so.keep = 1;
        so.min_steps = FROM_STEPS;
    }
    let rep = global_search(model, y, fs, x, &so);
    // what the clock axes searched (a fitted ratio or a clock's frequency)
    for l in &rep.clock_notes {
        opts.obs.message(l);
    }
    rep
}

/// LM from the spectral start takes the search's pulses (the basins' distinct angles
/// and widths) instead of a fixed grid of 16: the search has gridded the pulse on
/// every basin already, and the grid's 16 starts cost more than the search's pulse
/// stages (0.74 s of the 30-s breakage fit's 4.8 s)
/// (the pulse sits at the shaft angle θ_b − φ, and the sidebands fix φ only modulo π,
/// the signs of a_m and β_m taking the rest: where the plain start's φ lies on the
/// other branch than a basin's, that basin's angle moves by the π between them; a
/// smaller difference LM settles in φ, the sidebands being the stronger lines)
fn search_pulses(model: &Model, it: usize, plain: &mut Path, rep: &SearchReport, j_best: f64) {
    let ik = model.params.idx("kappa_b");
    let i_phi = model.params.index("phi");
    let mut from_search: Vec<(f64, f64)> = Vec::new();
    for b in rep.basins.iter().filter(|b| b.j <= j_best * PRUNE) {
        let dphi = i_phi.map_or(0.0, |i| PI * ((plain.x[i] - b.x[i]) / PI).round());
        let (tb, kb) = (crate::model::wrap_angle(b.x[it] + dphi), b.x[ik]);
        let seen = from_search.iter().any(|&(t, k)| {
            crate::model::wrap_angle(t - tb).abs() < 0.1 && (k / kb - 1.0).abs() < 0.5
        });
        if !seen {
            from_search.push((tb, kb));
        }
    }
    if !from_search.is_empty() {
        plain.pulse_starts = from_search;
    }
}
