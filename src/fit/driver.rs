//! The fit of one record: start from the spectrum, Levenberg–Marquardt over growing windows
//! (0.1 s → 0.4 → 1.6 → 6.4 → all: the error surface in f_r narrows as 1/T, so each window's
//! optimum is inside the next one's basin), multi-start over the breakage-pulse angle,
//! standard errors from the final Jacobian, canonical form.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::time::Instant;

use rayon::prelude::*;

use super::decimate::{self, Decimated};
use super::global::{global_search, SearchOptions, SearchReport};
use super::lm::levenberg_marquardt;
use super::lm::LeastSquaresProblem;
use super::problem::RecordProblem;
use super::screen::{frequency_errors, screen, Near, ScreenStats};
use super::start::{measure_drift, profile_start, speed_estimate, start_values, start_values_from};
use crate::model::Model;

/// Options of a fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Nominal shaft speed, Hz (a hint refined from the data).
    pub f_r_hint: f64,
    /// The hint is a tachometer measurement.
    pub tach: bool,
    /// Healthy reference: its mesh amplitudes a_h{m} are held (identifies g_d).
    pub reference: Option<BTreeMap<String, f64>>,
    /// Parameters held at given public values.
    pub hold: BTreeMap<String, f64>,
    /// Start from these public values instead of the spectrum (a previous fit).
    pub from: Option<BTreeMap<String, f64>>,
    /// Window lengths in seconds before the full record.
    pub windows: Vec<f64>,
    pub max_iter: usize,
    /// Where the fit reports its windows and its end (default: nowhere).
    pub obs: crate::observe::Obs,
    /// Batch screen before each window ([`super::screen`]) on this backend; None: no screen.
    pub screen: Option<crate::backend::SharedBatch>,
    /// Global search over the nonlinear parameters before LM ([`super::global`]).
    pub global: bool,
    /// Shaft-speed range the global search covers, Hz; default the hint ± 10 %.
    pub f_r_range: Option<(f64, f64)>,
    /// Run the long LM windows on the decimated record ([`super::decimate`]); false: every
    /// window at the full rate.
    pub decimate: bool,
    /// A tachometer's revolution start times (s, records' `TachSpeed::rev_times`): a
    /// speed profile starts from them ([`super::start::profile_start`]).
    pub tach_revs: Option<Vec<f64>>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            f_r_hint: 17.5,
            tach: false,
            reference: None,
            hold: BTreeMap::new(),
            from: None,
            windows: vec![0.1, 0.4, 1.6, 6.4],
            max_iter: 200,
            obs: Default::default(),
            screen: None,
            global: true,
            f_r_range: None,
            decimate: true,
            tach_revs: None,
        }
    }
}

pub use super::result::{bic, FitOutcome, FitResult, GlobalInfo, FIT_SCHEMA_VERSION};

/// Fit `model` to the samples `y` (f_s `fs`).
pub fn fit_samples(model: &mut Model, y: &[f64], fs: f64, opts: &FitOptions) -> FitOutcome {
    let t0 = Instant::now();
    let p = model.n_params();
    let mut x = model.defaults();
    // Hold what the user or the reference fixes.
    let mut hold = opts.hold.clone();
    if let Some(r) = &opts.reference {
        for (k, v) in r {
            if k.starts_with("a_h") && model.params.index(k).is_some() {
                hold.insert(k.clone(), *v);
            }
        }
    }
    for (k, v) in &hold {
        if let Some(i) = model.params.index(k) {
            model.params.specs[i].fixed = true;
            x[i] = model.params.specs[i].to_internal(*v);
        }
    }
    // the spectrum's speed estimate at the caller's hint (made once: the screen's
    // alternative start below uses it too)
    let mut est_at_hint = None;
    let (start, info) = match &opts.from {
        Some(prev) => {
            // Previous fit: its values where the model has them, the spectrum for the rest.
            let hint = prev.get("f_r").copied().unwrap_or(opts.f_r_hint);
            let info = start_values(model, y, fs, hint, true, &mut x);
            let mut from = prev.clone();
            from.retain(|k, _| !hold.contains_key(k));
            model.params.set_from_public(&mut x, &from);
            (
                format!("previous fit (new parameters: {})", info.method),
                info,
            )
        }
        None => {
            let est = speed_estimate(model, y, fs, opts.f_r_hint);
            let info = start_values_from(model, y, fs, &est, opts.f_r_hint, opts.tach, &mut x);
            est_at_hint = Some(est);
            (info.method.clone(), info)
        }
    };
    // A speed profile starts from the whole record's speed track (a tachometer's revolutions
    // or a strong order's ridge); the global search's relaxed basis holds no profile, so LM
    // runs from that start alone (its windows hold the knots they do not reach yet).
    let profiled = model.effects.iter().any(|e| e.is_speed_profile());
    let mut profile_note = None;
    // A previous profile placed on another span (a diagnose refit on a short stretch, now on
    // the whole record) holds its last knot's speed past that span: placed again here.
    let t_rec = y.len() as f64 / fs;
    let placed_here = |p: &BTreeMap<String, f64>| {
        p.get("sp_span")
            .is_some_and(|&s| hold.contains_key("sp_span") || (s - t_rec).abs() <= 1e-6 * t_rec)
    };
    if profiled && opts.from.as_ref().is_none_or(|p| !placed_here(p)) {
        if let Some(i) = model
            .params
            .index("sp_span")
            .filter(|_| !hold.contains_key("sp_span"))
        {
            x[i] = 0.0;
        }
        let held: Vec<String> = hold.keys().cloned().collect();
        let hint = if opts.from.is_some() {
            x[model.i_fr]
        } else {
            opts.f_r_hint
        };
        profile_note = profile_start(model, y, fs, hint, opts.tach_revs.as_deref(), &held, &mut x);
        if profile_note.is_none() {
            profile_note = Some("speed profile: no speed track found (no strong line, or the record is shorter than four frames): the profile starts flat".into());
        }
    }
    // g_d start: the measured mesh lines (g_d·A_mH) against the reference A_mH, least squares.
    let g_d_start = |info: &super::start::StartInfo, x: &mut [f64]| {
        let (Some(r), Some(ig)) = (&opts.reference, model.params.index("g_d")) else {
            return;
        };
        if model.params.specs[ig].fixed {
            return;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for &(m, a) in &info.mesh_amplitudes {
            if let Some(v) = r.get(&format!("a_h{m}")) {
                num += a * v;
                den += v * v;
            }
        }
        if den > 0.0 {
            x[ig] = num / den;
        }
    };
    g_d_start(&info, &mut x);
    // Speed drift measured before the fit (segment speeds): the start of `speed_drift`, or a
    // warning that a model without it sees smeared lines.
    let mut drift_note = None;
    // (also when a previous fit gives the start but has no drift: the effect was just added)
    if !profiled && opts.from.as_ref().is_none_or(|p| !p.contains_key("drift")) {
        if let Some((drift, se, f0, segments)) = measure_drift(model, y, fs, x[model.i_fr]) {
            let t_rec = y.len() as f64 / fs;
            let h = (model.config.m_total() as f64 * model.config.teeth as f64).max(1.0);
            // phase error of the highest line over the record without the drift term, cycles
            let smear = 0.125 * h * drift.abs() * t_rec * t_rec;
            let significant = drift.abs() > 4.0 * se;
            match model.params.index("drift") {
                Some(i) if !model.params.specs[i].fixed && significant => {
                    x[i] = drift;
                    if opts.from.is_none() {
                        x[model.i_fr] = f0;
                    }
                }
                None if significant && smear > 0.25 => {
                    drift_note = Some(format!(
                        "the record's lines are smeared: the shaft speed drifts by {drift:+.3e} Hz/s ({:+.3} % over {t_rec:.1} s, ±{se:.1e} Hz/s from {segments} segments); add speed_drift",
                        100.0 * drift * t_rec / f0
                    ));
                }
                _ => {}
            }
        }
    }
    // Other starts the batch screen weighs against the first on the first window: the
    // spectrum's own speed when a tachometer or a previous fit gave it.
    // (Held parameters are already in x, and start_values leaves fixed ones alone.)
    let mut alt: Option<(Vec<f64>, String)> = None;
    if opts.screen.is_some() && (opts.tach || opts.from.is_some()) {
        let mut xs = x.clone();
        let est = est_at_hint.unwrap_or_else(|| speed_estimate(model, y, fs, opts.f_r_hint));
        let info = start_values_from(model, y, fs, &est, opts.f_r_hint, false, &mut xs);
        g_d_start(&info, &mut xs);
        if (xs[model.i_fr] - x[model.i_fr]).abs() > 1e-9 * x[model.i_fr] {
            alt = Some((xs, format!("spectrum: {}", info.method)));
        }
    }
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
        alt: alt.clone(),
        label: start.clone(),
    };
    // Global search (profiled J over the nonlinear parameters); LM from its best basins and
    // from the spectral start (or the previous fit), best cost wins.
    let mut search: Option<SearchReport> = None;
    let x_plain_fr = x[model.i_fr];
    let mut j_plain_ratio = 1.0;
    let mut paths = vec![plain];
    // whether paths[0] is LM from the spectral start
    let mut plain_kept = true;
    // From a previous fit the search runs when the model has free parameters that fit does
    // not give (an effect just added: diagnose's trial refits, `--add`): their basins are
    // searched, over a narrow speed range around the previous f_r (the lines already fix
    // it; an added effect only moves it by its correlations, e.g. f_r with √K_m).
    let new_params: Vec<String> = match &opts.from {
        Some(prev) => model
            .params
            .specs
            .iter()
            .filter(|s| !s.fixed && !prev.contains_key(&s.name))
            .map(|s| s.name.clone())
            .collect(),
        None => Vec::new(),
    };
    let search_range = match &opts.from {
        None if !model.params.specs[model.i_fr].fixed => {
            Some(opts.f_r_range.unwrap_or_else(|| hint_range(opts.f_r_hint)))
        }
        Some(_) if !new_params.is_empty() => Some(opts.f_r_range.unwrap_or((
            x[model.i_fr] * (1.0 - FROM_RANGE),
            x[model.i_fr] * (1.0 + FROM_RANGE),
        ))),
        _ => None,
    };
    if let (true, false, Some((lo, hi))) = (opts.global, profiled, search_range) {
        let mut so = SearchOptions {
            f_r_lo: lo,
            f_r_hi: hi,
            backend: opts.screen.clone(),
            ..SearchOptions::around(opts.f_r_hint, HINT_RANGE)
        };
        if opts.from.is_some() {
            // around a previous fit the range holds one speed basin (the alternatives are
            // the pulse's angles); an even grid has the previous f_r on it
            so.keep = 1;
            so.min_steps = FROM_STEPS;
        }
        let rep = global_search(model, y, fs, &x, &so);
        // what the clock axes searched (a fitted ratio or a clock's frequency)
        for l in &rep.clock_notes {
            opts.obs.message(l);
        }
        let n_s = (rep.window_s * fs) as usize;
        let w_after: Vec<usize> = windows.iter().copied().filter(|&n| n > n_s).collect();
        let mut w_global = vec![n_s.min(y.len())];
        w_global.extend(w_after.iter().filter(|&&n| n > n_s));
        w_global.dedup();
        // basins (and the spectral start) whose profiled J is far above the best's are
        // not worth an LM: the relaxed J is a lower bound of the tied model's
        let j_best = rep.basins.first().map_or(f64::INFINITY, |b| b.j);
        let j_plain = rep.start_j;
        j_plain_ratio = j_plain / j_best;
        if j_plain > j_best * PRUNE {
            paths.clear();
            plain_kept = false;
        }
        // LM from the spectral start takes the search's pulses (the basins' distinct angles
        // and widths) instead of a fixed grid of 16: the search has gridded the pulse on
        // every basin already, and the grid's 16 starts cost more than the search's pulse
        // stages (0.74 s of the 30-s breakage fit's 4.8 s)
        // (the pulse sits at the shaft angle θ_b − φ, and the sidebands fix φ only modulo π,
        // the signs of a_m and β_m taking the rest: where the plain start's φ lies on the
        // other branch than a basin's, that basin's angle moves by the π between them; a
        // smaller difference LM settles in φ, the sidebands being the stronger lines)
        if let (Some(it), Some(plain)) = (pulse, paths.first_mut().filter(|_| plain_kept)) {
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
        for (i, b) in rep.basins.iter().enumerate() {
            if b.j > j_best * PRUNE {
                continue;
            }
            paths.push(Path {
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
        search = Some(rep);
    }
    // Every path up to a common window, the search's last one (LM from the spectral start
    // runs on it too); only those whose cost there is within PRUNE_CHI2 σ̂² of the best go on
    // to the longer windows (a wrong basin costs far more and LM in it is slow on long
    // windows: with the plain path's next window, 1.6 s, as the common one, a wrong pulse
    // basin of the 30-s breakage record ran 21 more iterations there).
    let cut = search
        .as_ref()
        .map(|r| ((r.window_s * fs) as usize).min(y.len()))
        .unwrap_or(y.len());
    if let Some(plain) = paths.first_mut().filter(|_| plain_kept && search.is_some()) {
        if !plain.windows.contains(&cut) {
            let at = plain.windows.partition_point(|&n| n < cut);
            plain.windows.insert(at, cut);
        }
    }
    let split = |p: &Path, lo: bool| Path {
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
    };
    // the plain path's windows shorter than the search's are capped at EARLY_ITER: they
    // only carry its start into the common window's basin
    let early = if search.is_some() { cut } else { 0 };
    let first: Vec<PathOut> = run_paths(
        model,
        y,
        fs,
        paths.iter().map(|p| split(p, true)).collect(),
        opts,
        early,
    );
    // every path's first part ends on the cut window: its LM cost is the cost there
    let at_cut: Vec<f64> = first.iter().map(|o| o.last.cost).collect();
    let j_cut = at_cut.iter().copied().fold(f64::INFINITY, f64::min);
    // samples of the cut window as LM saw them (fewer when it ran decimated)
    let cut_s = cut.min(y.len()) as f64 / fs;
    let cut_n = first
        .iter()
        .find_map(|o| o.last.linearization.as_ref().map(|l| l.n_obs))
        .unwrap_or(cut.min(y.len()))
        .max(1) as f64;
    // the paths that go on past the cut: within PRUNE_CHI2 σ̂² of the best there (a path
    // that reached an earlier one's point there already stopped in run_paths: infinite cost)
    let mut go_on: Vec<usize> = (0..first.len())
        .filter(|&i| {
            !split(&paths[i], false).windows.is_empty()
                && at_cut[i] <= j_cut + PRUNE_CHI2 * j_cut / cut_n
        })
        .collect();
    // with a tachometer the best path inside its band goes on too: the choice between the
    // measurement and lines beyond it is made on the whole record (below), not here
    if opts.tach {
        let in_band =
            |i: usize| (first[i].x[model.i_fr] - opts.f_r_hint).abs() <= TACH_AGREE * opts.f_r_hint;
        if !go_on.iter().any(|&i| in_band(i)) {
            let keep = (0..first.len())
                .filter(|&i| {
                    in_band(i)
                        && at_cut[i].is_finite()
                        && !split(&paths[i], false).windows.is_empty()
                })
                .min_by(|&a, &b| at_cut[a].total_cmp(&at_cut[b]));
            if let Some(k) = keep {
                go_on.push(k);
                go_on.sort_unstable();
            }
        }
    }
    let rest: Vec<Path> = go_on
        .iter()
        .map(|&i| Path {
            x: first[i].x.clone(),
            label: first[i].label.clone(),
            prev: Some((cut, frequency_errors(model, &first[i].last))),
            ..split(&paths[i], false)
        })
        .collect();
    let mut later = run_paths(model, y, fs, rest, opts, 0).into_iter();
    let outs: Vec<PathOut> = first
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            if split(&paths[i], false).windows.is_empty() {
                return o;
            }
            if !go_on.contains(&i) {
                // left behind at the common window: kept as it is (its cost is on a
                // shorter window, so it cannot win below)
                return PathOut {
                    last: super::lm::LmResult {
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
        .collect();
    // the record's energy about its mean: rel error = J / var
    let var: f64 = {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        y.iter().map(|v| (v - mean) * (v - mean)).sum()
    };
    let by_cost = |a: &usize, b: &usize| outs[*a].last.cost.total_cmp(&outs[*b].last.cost);
    let mut best = (0..outs.len()).min_by(by_cost).unwrap();
    // A tachometer is a measurement: lines that pull f_r beyond its band win only where
    // the model explains the record there; otherwise they belong to what the model lacks
    // (another shaft's or clock's lines) and the speed stays the tachometer's.
    let mut tach_kept: Option<(usize, f64)> = None;
    let in_band =
        |i: usize| (outs[i].x[model.i_fr] - opts.f_r_hint).abs() <= TACH_AGREE * opts.f_r_hint;
    if opts.tach && !in_band(best) {
        let rel = RecordProblem::new(model, y, fs).cost(&outs[best].x) / var;
        let kept = (0..outs.len())
            .filter(|&i| in_band(i) && outs[i].last.cost.is_finite())
            .min_by(by_cost);
        if let (Some(k), true) = (kept, rel > TACH_EXPLAINED) {
            tach_kept = Some((best, rel));
            best = k;
        }
    }
    // a path's J over the whole record at the full rate (its last window ran decimated)
    let full_j = |o: &PathOut| {
        if o.factor > 1 {
            RecordProblem::new(model, y, fs).cost(&o.x)
        } else {
            o.last.cost
        }
    };
    let j_best_full = full_j(&outs[best]);
    let mut stats = ScreenStats::default();
    let mut iterations = 0;
    for o in &outs {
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
    let mut x = outs[best].x.clone();
    let start = outs[best].label.clone();
    let mut iterations = iterations;
    let mut notes: Vec<String> = drift_note.into_iter().chain(profile_note).collect();
    if search.is_some() && opts.from.is_some() {
        if best > 0 || !plain_kept {
            notes.push(format!(
                "the global search over the new parameters ({}) found a better basin than LM from the previous fit ({})",
                new_params.join(", "),
                if plain_kept {
                    format!(
                        "J on the first {:.2} s: {:.4e} vs {:.4e}",
                        cut_s,
                        at_cut[best],
                        at_cut[0]
                    )
                } else {
                    format!("profiled J at the start {j_plain_ratio:.1}x the best basin's")
                }
            ));
        }
    } else if search.is_some() {
        if plain_kept && best > 0 {
            notes.push(format!(
                "the global search found a better basin than LM from the spectral start (J {:.4e} vs {:.4e}, f_r {:.6} vs {:.6} Hz)",
                j_best_full,
                full_j(&outs[0]),
                outs[best].x[model.i_fr],
                outs[0].x[model.i_fr]
            ));
        } else if !plain_kept {
            notes.push(format!(
                "the global search found a better basin than the spectral start (f_r {:.6} Hz there, {:.6} Hz here; profiled J {:.1}x the best)",
                x_plain_fr,
                outs[best].x[model.i_fr],
                j_plain_ratio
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
    let mut last = outs[best].last.clone();
    // A decimated last window: J over the whole record at the full rate, and the covariance
    // from the decimated R in full-rate terms (super::decimate).
    if outs[best].factor > 1 {
        if let Some(lin) = &last.linearization {
            let full = decimate::full_rate(lin, outs[best].factor, j_best_full, y.len());
            let free: Vec<usize> = (0..p).filter(|&i| !model.params.specs[i].fixed).collect();
            (last.covariance, last.stderr) = super::lm::covariance(&full, &free);
            last.linearization = Some(full);
        }
        last.cost = j_best_full;
    }
    // A parameter at a bound: restarts from inside before the fit says it is done.
    if let Some((note, its)) = look_inside_bounds(model, y, fs, &mut x, &mut last, opts.max_iter) {
        notes.push(note);
        iterations += its;
    }
    // Standard errors: s² (R_Fᵀ R_F)⁻¹ over the free parameters, from the solver's last
    // linearization on the whole record (no extra Jacobian pass).
    let j = last.cost;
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
    if !at_bound.is_empty() {
        if let Some(lin) = &last.linearization {
            let free: Vec<usize> = (0..p)
                .filter(|i| !model.params.specs[*i].fixed && !at_bound.contains(i))
                .collect();
            (cov, se_free) = super::lm::covariance(lin, &free);
        }
    }
    // A Jacobian singular at the end (a parameter that no longer moves the record there, or
    // two that move it alike): the parameters whose removal restores the rank are named,
    // their standard errors stay undefined (NaN, null in JSON) and the others' come from the
    // rest, instead of every one NaN without a word.
    if cov.is_none() {
        if let Some(lin) = &last.linearization {
            let free: Vec<usize> = (0..p)
                .filter(|i| !model.params.specs[*i].fixed && !at_bound.contains(i))
                .collect();
            if lin.n_obs > free.len() && lin.cost.is_finite() {
                let unidentified = super::lm::dependent_columns(lin, &free);
                let rest: Vec<usize> = free
                    .iter()
                    .copied()
                    .filter(|i| !unidentified.contains(i))
                    .collect();
                (cov, se_free) = super::lm::covariance(lin, &rest);
                for &i in &unidentified {
                    se_free[i] = f64::NAN;
                }
                notes.push(format!(
                    "the Jacobian is singular at the end: not identifiable there (standard error undefined, the others' without them): {}",
                    unidentified
                        .iter()
                        .map(|&i| model.params.specs[i].name.clone())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
    }
    // standard errors the model's curvature over ±2 SE makes unreliable
    let nonlinear = cov
        .as_ref()
        .map(|c| super::curvature::nonlinear_errors(model, &x, fs, y.len(), c))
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
            at_bound
                .iter()
                .map(|&i| model.params.specs[i].name.clone())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    // A record the model cannot explain is said loudly: rel error above 100 % or above the
    // start's.
    let j_start = super::problem::RecordProblem::new(model, y, fs).cost(&paths[best].x);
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
    model.canonicalize(&mut x);
    opts.obs.end();
    opts.obs.message(&format!(
        "fit: done in {:.1} s, {} LM iterations",
        t0.elapsed().as_secs_f64(),
        iterations
    ));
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
    if let Some(r) = &search {
        warnings.extend(r.warnings.iter().cloned());
    }
    let result = FitResult {
        iterations,
        // converged: LM stopped on a convergence test and the global basin was searched for
        // (or the start came from a previous fit), and the fit explains the record
        converged: last.converged
            && (search.is_some() || opts.from.is_some() || !opts.global)
            && j <= var,
        at_bound: at_bound
            .iter()
            .map(|&i| model.params.specs[i].name.clone())
            .collect(),
        shafts: Vec::new(),
        nonlinear_se: nonlinear
            .iter()
            .map(|&(i, r)| (model.params.specs[i].name.clone(), r))
            .collect(),
        global_search: search.as_ref().map(|r| GlobalInfo {
            candidates: r.candidates,
            stages: r.stages,
            window_s: r.window_s,
            seconds: r.seconds,
            basins: r.basins.len(),
            better_basin: best > 0 || !plain_kept,
            f_r_range: search_range.unwrap_or_else(|| hint_range(opts.f_r_hint)),
            new_params: new_params.clone(),
        }),
        seconds: t0.elapsed().as_secs_f64(),
        start,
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
        decimation: outs[best].factor,
        ..FitResult::from_model(model, &x, &se, y, fs, j)
    };
    FitOutcome { result, x }
}

/// Relative half-width of the speed range searched around a hint.
pub const HINT_RANGE: f64 = 0.10;
/// The speed range searched around a hint: every f_r of which the hint is within
/// ±HINT_RANGE (plus 1 % margin), i.e. hint/(1 + r) … hint/(1 − r).
pub fn hint_range(hint: f64) -> (f64, f64) {
    (
        hint / (1.0 + HINT_RANGE + 0.01),
        hint / (1.0 - HINT_RANGE - 0.01),
    )
}

/// Relative half-width of the speed range searched around a previous fit's f_r when an
/// effect was added (its lines fix f_r far better; the margin covers what the new effect's
/// correlations move).
const FROM_RANGE: f64 = 0.005;
/// First-stage steps across that range (even: the previous f_r itself is a grid point).
const FROM_STEPS: usize = 8;
/// Basins whose profiled J is above the best's times this get no LM (the relaxed J is a lower
/// bound of the tied model's, so a basin this far up cannot win).
const PRUNE: f64 = 1.5;
/// Paths whose cost at the common window exceeds the best's by more than this many σ̂²
/// (σ̂² = best cost / samples there) stop there. Both paths are converged LM minima of the
/// same model on the same samples, so the excess is a log-likelihood ratio: 100 σ̂² is
/// e^-50 against the worse one, far outside what noise moves, while a ratio of costs (the
/// earlier rule, 1.5×) let a basin 30 % worse — 10⁴ σ̂² on a 1.6-s window — run LM on the
/// whole record. On a record the model does not explain, σ̂² holds the misfit too, so the
/// rule widens with it.
const PRUNE_CHI2: f64 = 100.0;
/// LM iterations of each round of a multi-start window's race ([`race`]): after each, the
/// clearly worse unconverged starts stop. (40 in one look before the noise-scale stop and
/// the resumed rounds: the two wrong pulse basins of a 2-s breakage fit's common window ran
/// 25–37 iterations each to converge 10³ σ̂² above the right one; stopped after 10 now.)
const RACE_ITER: usize = 10;
/// Iteration limit of the plain path's windows shorter than the global search's (0.1 and
/// 0.4 s): they only carry the spectral start into the common window's basin, where LM
/// goes on. On the 0.1-s window (1.75 revolutions) a start could crawl 200 iterations along
/// a curved valley that the longer windows leave in 2–5.
const EARLY_ITER: usize = 40;
/// The LM noise-scale stop ([`super::lm::LmOptions::chi2_tol`]) on the windows before the
/// whole record: within 0.1 σ of that window's minimum, which the next window moves anyway.
const WINDOW_CHI2: f64 = 1e-2;
/// The same on the whole record (and the bound look's restarts): within 0.01 σ, so that
/// the reported values and J are the converged fit's to far below their standard errors.
const RECORD_CHI2: f64 = 1e-4;
/// Two paths on one window are at the same point when their J differ by at most this many
/// σ̂² and their f_r by at most this many of its standard errors (or the old relative
/// tolerances 1e-6 and 1e-7, whichever is wider): the noise-scale stop leaves two runs to
/// one minimum up to √WINDOW_CHI2 = 0.1 SE apart each.
const SAME_CHI2: f64 = 0.1;
const SAME_SE: f64 = 0.3;
/// A tachometer within this fraction of the fitted f_r agrees with it.
const TACH_AGREE: f64 = 0.005;
/// Lines beyond the tachometer's band overrule it only where the model leaves less than
/// this share of the record's energy unexplained (rel error on the path's last window).
const TACH_EXPLAINED: f64 = 0.5;
/// A hint further off than this is mentioned.
const HINT_NOTE: f64 = 0.02;

/// One LM path: a start, the windows (sample counts) it runs on, the θ_b multi-start on its
/// first window, and the screen's alternative start.
struct Path {
    x: Vec<f64>,
    windows: Vec<usize>,
    multi_start: Option<usize>,
    /// The multi-start's (θ_b, κ_b) pairs (internal values).
    pulse_starts: Vec<(f64, f64)>,
    /// Windows of the path run before these (its part up to the common window): the
    /// screen's angles belong to the path's second and third windows, not each part's.
    windows_before: usize,
    /// The window before the first of these (samples) and the frequency errors its fit
    /// left ([`super::screen::frequency_errors`]): the screen of the first one.
    prev: Option<(usize, Option<(f64, f64)>)>,
    alt: Option<(Vec<f64>, String)>,
    label: String,
}

struct PathOut {
    x: Vec<f64>,
    last: super::lm::LmResult,
    iterations: usize,
    stats: ScreenStats,
    label: String,
    /// Decimation factor of the last window (1: full rate).
    factor: usize,
}

/// Fractions of a parameter's range where [`look_inside_bounds`] restarts.
const INSIDE: [f64; 4] = [1e-3, 4e-3, 1.6e-2, 6.4e-2];

/// A fit that ends with a free parameter at a bound (a squared one, √K_m, also within 1e-3
/// of its range of it) looks
/// into the interior before it is done (issue 27): s = √K_m = 0 is a stationary point of the
/// parameterisation (K_m = s²: the pulse k_km,m s² has no gradient there), so LM stops at the
/// bound with f_r absorbing a small carrier shift (z Δf_r = s). From a few interior values of
/// the parameter ([`INSIDE`] of its range; for the mesh shift with f_r moved back along the
/// valley, z f_r + s held), the linear parameters re-solved on the profiled basis as the
/// global search reads its basins back, LM runs on the whole record; the lowest J wins.
/// Returns a note and the LM iterations spent, None where nothing was at a bound.
fn look_inside_bounds(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &mut Vec<f64>,
    last: &mut super::lm::LmResult,
    max_iter: usize,
) -> Option<(String, usize)> {
    use crate::batch::profile::profile_one;
    use crate::model::basis::{Basis, Relaxed};
    let specs = &model.params.specs;
    let ends: Vec<(usize, bool)> = (0..x.len())
        .filter(|&i| !specs[i].fixed && (specs[i].upper - specs[i].lower).is_finite())
        .filter_map(|i| {
            let s = &specs[i];
            // at the bound as the fit reports it; a squared parameter (s = √K_m, whose
            // stationary point is its bound 0) also within 1e-3 of its range of it
            let tol = match s.transform {
                crate::model::params::Transform::Square => 1e-3 * (s.upper - s.lower),
                _ => 1e-9 * (s.upper - s.lower).abs().clamp(1e-9, 1e6),
            };
            if x[i] <= s.lower + tol {
                Some((i, true))
            } else if x[i] >= s.upper - tol {
                Some((i, false))
            } else {
                None
            }
        })
        .collect();
    if ends.is_empty() {
        return None;
    }
    let shift = model.effects.iter().find_map(|e| e.mesh_shift_param());
    let z = model.config.teeth as f64;
    let basis = Basis::new(model, fs, x[model.i_fr] * 1.01);
    let phi_held = basis.i_phi.filter(|&i| specs[i].fixed).map(|i| x[i]);
    let tied = basis.with_ties(phi_held);
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let mut starts = Vec::new();
    for &(i, low) in &ends {
        for f in INSIDE {
            let s = &specs[i];
            let v = if low {
                s.lower + f * (s.upper - s.lower)
            } else {
                s.upper - f * (s.upper - s.lower)
            };
            let mut x0 = x.clone();
            if Some(i) == shift && !specs[model.i_fr].fixed {
                x0[model.i_fr] -= (v - x[i]) / z;
            }
            x0[i] = v;
            let pr = profile_one(&tied, &x0, &yc, fs, 0);
            model.apply_relaxed(
                &Relaxed {
                    basis: &tied,
                    coef: pr.coef,
                },
                &mut x0,
            );
            x0[model.i_c0] += mean;
            x0[i] = v;
            starts.push(x0);
        }
    }
    let prob = RecordProblem::new(model, y, fs);
    let lm = super::lm::LmOptions {
        chi2_tol: RECORD_CHI2,
        ..super::problem::lm_options(model, max_iter)
    };
    let res: Vec<super::lm::LmResult> = starts
        .par_iter()
        .map(|x0| levenberg_marquardt(&prob, x0, &lm))
        .collect();
    let its = res.iter().map(|r| r.iterations).sum();
    let names: Vec<String> = ends.iter().map(|&(i, _)| specs[i].name.clone()).collect();
    let best = res.into_iter().min_by(|a, b| a.cost.total_cmp(&b.cost))?;
    let j0 = last.cost;
    // a gain below one noise variance σ̂² = J/N is no evidence against the bound
    let sigma2 = j0 / y.len().max(1) as f64;
    if best.cost < j0 - sigma2 {
        let note = format!(
            "{} ended at or next to a bound; a restart from inside found a lower J ({:.6e} against {:.6e}, {:.1} σ² lower) and wins",
            names.join(", "),
            best.cost,
            j0,
            (j0 - best.cost) / sigma2
        );
        *x = best.x.clone();
        *last = best;
        Some((note, its))
    } else {
        Some((
            format!(
                "{} ended at or next to a bound; restarts from inside found no J lower by a noise variance (best {:.6e} against {:.6e}): the bound stands",
                names.join(", "),
                best.cost,
                j0
            ),
            its,
        ))
    }
}

/// LM from each start, in parallel. With several starts, the race runs in rounds of
/// RACE_ITER iterations; after each, a start that has not converged and whose cost, less the
/// reduction its Gauss–Newton model still promises, is PRUNE_CHI2 σ̂² above the lowest cost
/// any start reached (σ̂² = that cost / samples) stops there: LM never raises a cost, so the
/// start that reached it ends at or below it, while the worse one is in a worse basin or far
/// from any and would run to its iteration limit (a screen's candidate that won in 7
/// iterations waited on 200 of the other start's; a wrong basin of the global search ran 200
/// iterations on each of two windows). The others resume where they stopped (their trust
/// region and damping kept: a cold restart re-shrinks the region and takes another path),
/// up to the full limit. Returns each start's result and whether it was stopped.
// `!(a <= b)` on purpose: a NaN cost is stopped too.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn race(
    prob: &RecordProblem,
    starts: &[(Vec<f64>, Option<usize>)],
    lm: &super::lm::LmOptions,
    n: usize,
) -> Vec<(super::lm::LmResult, Option<usize>, bool)> {
    use super::lm::levenberg_marquardt_resume;
    if starts.len() < 2 || lm.max_iter <= RACE_ITER {
        return starts
            .par_iter()
            .map(|(xs, k)| (levenberg_marquardt(prob, xs, lm), *k, false))
            .collect();
    }
    let upto = |it: usize| super::lm::LmOptions {
        max_iter: it,
        ..lm.clone()
    };
    let mut cur: Vec<(super::lm::LmResult, Option<usize>, bool)> = starts
        .par_iter()
        .map(|(xs, k)| (levenberg_marquardt(prob, xs, &upto(RACE_ITER)), *k, false))
        .collect();
    loop {
        let c_best = cur
            .iter()
            .map(|(r, _, _)| r.cost)
            .fold(f64::INFINITY, f64::min);
        let margin = PRUNE_CHI2 * c_best / n.max(1) as f64;
        for (r, _, stopped) in cur.iter_mut() {
            if *stopped || !r.at_iteration_limit() || r.iterations >= lm.max_iter {
                continue;
            }
            // what the Gauss–Newton model at its last point still promises, ‖Qᵀr‖²: a start
            // descending fast toward a better basin is not stopped for being behind (seed
            // 100214: the pulse's own basin 1.8e10 after 40 iterations and falling, a wrong
            // one converged at 1.6e10 stopped it)
            let promise = r
                .linearization
                .as_ref()
                .map_or(0.0, |l| l.qtr.norm_squared());
            if !(r.cost - promise <= c_best + margin) {
                *stopped = true;
            }
        }
        let going = |(r, _, stopped): &(super::lm::LmResult, Option<usize>, bool)| {
            !*stopped && r.at_iteration_limit() && r.iterations < lm.max_iter
        };
        if !cur.iter().any(going) {
            break;
        }
        // the others go on from where they stopped (trust region and damping kept)
        cur.par_iter_mut()
            .filter(|c| going(c))
            .for_each(|(r, _, _)| {
                let more = RACE_ITER.min(lm.max_iter - r.iterations);
                *r = levenberg_marquardt_resume(prob, r, &upto(more));
            });
    }
    // a start NaN from the beginning is stopped too
    for (r, _, stopped) in cur.iter_mut() {
        if !(r.cost.is_finite()) {
            *stopped = true;
        }
    }
    cur
}

/// Where one path stands while the paths run window by window ([`run_paths`]).
struct PathRun {
    path: Path,
    x: Vec<f64>,
    start: String,
    iterations: usize,
    last: Option<super::lm::LmResult>,
    stats: ScreenStats,
    /// Every start of a window stopped in the race: a worse basin than another path's on
    /// the same samples. The path ends there.
    dropped: bool,
    /// Decimation factor of the last window run (1: full rate).
    factor: usize,
}

impl PathRun {
    /// This window's LM starts: the current point, the screen's pick when it found a lower
    /// J (LM runs from both and the lower cost after LM wins: J before LM ranks basins only
    /// roughly), and on a pulse path's first window the θ_b, κ_b multi-start.
    fn starts(
        &mut self,
        model: &Model,
        win: (&[f64], f64),
        fs: f64,
        wi: usize,
        opts: &FitOptions,
    ) -> Vec<(Vec<f64>, Option<usize>)> {
        let windows = &self.path.windows;
        let n = windows[wi];
        let mut starts = vec![(self.x.clone(), None)];
        if let Some(b) = &opts.screen {
            let others = match &self.path.alt {
                Some((xs, _)) if wi == 0 => std::slice::from_ref(xs),
                _ => &[],
            };
            let mut xs = self.x.clone();
            // the angles on the path's second and third windows, the frequencies on every one
            // where the previous window's fit does not pin them
            // (on a part's first window, the window before it and its fit's errors)
            let prev = match wi {
                0 => self.path.prev,
                _ => Some((
                    windows[wi - 1],
                    self.last.as_ref().and_then(|r| frequency_errors(model, r)),
                )),
            };
            let near = prev.map(|(n_prev, se)| Near {
                t_prev: n_prev as f64 / fs,
                angles: self.path.windows_before + wi <= 2,
                se,
            });
            if let Some(k) = screen(
                model,
                &mut xs,
                near,
                others,
                win.0,
                win.1,
                b,
                &mut self.stats,
            ) {
                starts.push((xs, Some(k)));
            }
            if log::log_enabled!(log::Level::Trace) {
                log::trace!(
                    "\n  window {:.1} s screen: {} candidates so far ({:.2} s), {}",
                    n as f64 / fs,
                    self.stats.candidates,
                    self.stats.seconds,
                    if starts.len() > 1 {
                        "a candidate beat the current point"
                    } else {
                        "kept the current point"
                    }
                );
            }
        }
        // The path's own start again where it beats the point the shorter windows left: a
        // short window sets the parameters it barely determines by its noise, and LM from a
        // good start (a previous fit) can leave the basin there (a pulse's angle on the
        // 0.1-s window ended 1.4 rad off and stayed there); the longer window decides.
        if wi > 0 && self.path.x != self.x {
            let prob = RecordProblem::new(model, win.0, win.1);
            if prob.cost(&self.path.x) < prob.cost(&self.x) {
                if log::log_enabled!(log::Level::Trace) {
                    log::trace!(
                        "\n  window {:.1} s: the path's start beats the shorter windows' point: LM from both",
                        n as f64 / fs
                    );
                }
                starts.push((self.path.x.clone(), None));
            }
        }
        if let (0, Some(it)) = (wi, self.path.multi_start) {
            // The pulse angle is not in the spectrum's start: multi-start over θ_b, κ_b.
            let ik = model.params.idx("kappa_b");
            let kb_free = !model.params.specs[ik].fixed;
            let angles = &self.path.pulse_starts;
            starts = starts
                .iter()
                .flat_map(|(xs, k)| {
                    angles.iter().map(move |&(tb, kb)| {
                        let mut xs = xs.clone();
                        xs[it] = tb;
                        if kb_free {
                            xs[ik] = kb;
                        }
                        (xs, *k)
                    })
                })
                .collect();
        }
        starts
    }

    /// Take the best of this window's LM results.
    fn finish(
        &mut self,
        results: Vec<(super::lm::LmResult, Option<usize>, bool)>,
        n: usize,
        fs: f64,
        seconds: f64,
        factor: usize,
    ) {
        let count = results.len();
        let each: Vec<usize> = results.iter().map(|(r, _, _)| r.iterations).collect();
        self.dropped = results.iter().all(|(_, _, stopped)| *stopped);
        let (r, k, _) = results
            .into_iter()
            .min_by(|a, b| a.0.cost.total_cmp(&b.0.cost))
            .unwrap();
        if let Some(k) = k {
            self.stats.moves += 1;
            if k > 0 {
                let label = self.path.alt.as_ref().map_or("", |a| a.1.as_str());
                self.start = format!("{label} (the batch screen preferred it to: {})", self.start);
            }
        }
        self.iterations += r.iterations;
        self.x = r.x.clone();
        if log::log_enabled!(log::Level::Trace) {
            log::trace!(
                "\n  [{}] window {:.1} s{}: {} start(s), best {} iterations (each: {:?}), {:.2} s, rel cost {:.4e} ({}){}{}",
                self.start.chars().take(40).collect::<String>(),
                n as f64 / fs,
                if factor > 1 { format!(" (decimated by {factor})") } else { String::new() },
                count,
                r.iterations,
                each,
                seconds,
                r.cost,
                r.reason,
                if k.is_some() { ", from the screen's candidate" } else { "" },
                if self.dropped { "; stopped: another path's basin is better here" } else { "" }
            );
        }
        self.last = Some(r);
    }
}

/// The solver options of a window of the record's first `t_window` seconds: `lm` with the
/// parameters the effects cannot identify there held ([`crate::model::Effect::holds_on_window`]).
fn window_lm(
    model: &Model,
    lm: &super::lm::LmOptions,
    x: &[f64],
    t_window: f64,
    whole: bool,
) -> super::lm::LmOptions {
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

/// LM over growing windows from each path's start (the batch screen before each window when
/// the options carry a backend), the paths in lockstep: at each window length, every path
/// that has it builds its starts, and all of them race together ([`race`]), so that a
/// path in a clearly worse basin stops after RACE_ITER iterations instead of running to
/// the limit on every window. A path whose starts all stopped ends there (its cost is
/// then infinite). Deterministic: each window's race sees every path's starts at once.
fn run_paths(
    model: &Model,
    y: &[f64],
    fs: f64,
    paths: Vec<Path>,
    opts: &FitOptions,
    early: usize,
) -> Vec<PathOut> {
    let lm = super::problem::lm_options(model, opts.max_iter);
    let mut runs: Vec<PathRun> = paths
        .into_iter()
        .map(|p| PathRun {
            x: p.x.clone(),
            start: p.label.clone(),
            path: p,
            iterations: 0,
            last: None,
            stats: ScreenStats::default(),
            dropped: false,
            factor: 1,
        })
        .collect();
    let mut sizes: Vec<usize> = runs.iter().flat_map(|r| r.path.windows.clone()).collect();
    sizes.sort_unstable();
    sizes.dedup();
    opts.obs.begin("fit: LM windows", sizes.len() as u64);
    // the decimated record of the long windows, once decided; dec_off: decided against
    let mut dec: Option<Decimated> = None;
    let mut dec_off = false;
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
        // the long windows on the decimated record (super::decimate): the factor decided on
        // the first of them from every path's point (the widest band among them), the
        // record decimated anew for each window around the best path's point (the residual
        // the filter sees is then near the noise, also where it runs off the record)
        if opts.decimate && !dec_off && n as f64 / fs >= decimate::MIN_WINDOW_S {
            let d = match &dec {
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
                dec = Some(Decimated::new(model, &runs[lead].x, &y[..n_in], fs, d));
            } else {
                dec_off = true;
            }
        }
        loop {
            let (yw, fsw) = match &dec {
                Some(d) => (&d.y[..d.len_of(n)], d.fs),
                None => (&y[..n], fs),
            };
            let mut starts: Vec<Vec<(Vec<f64>, Option<usize>)>> = Vec::new();
            for &(i, wi) in &on {
                starts.push(runs[i].starts(model, (yw, fsw), fs, wi, opts));
            }
            let owner: Vec<usize> = (0..on.len())
                .flat_map(|a| std::iter::repeat_n(a, starts[a].len()))
                .collect();
            let flat: Vec<(Vec<f64>, Option<usize>)> = starts.into_iter().flatten().collect();
            let prob = RecordProblem::new(model, yw, fsw);
            let tw = Instant::now();
            let mut results: Vec<Vec<_>> = on.iter().map(|_| Vec::new()).collect();
            // parameters this window cannot identify (a profile's knots past its end) held
            let mut lm_w = window_lm(model, &lm, &runs[on[0].0].x, n as f64 / fs, n == y.len());
            if n < early {
                lm_w.max_iter = lm_w.max_iter.min(EARLY_ITER);
            }
            for (r, a) in race(&prob, &flat, &lm_w, yw.len()).into_iter().zip(owner) {
                results[a].push(r);
            }
            let secs = tw.elapsed().as_secs_f64();
            // a fit that left the decimated band (a pulse grown narrower, lines moved up):
            // this window again at the full rate, and every later one
            if let Some(d) = &dec {
                let left = results.iter().flatten().any(|(r, _, stopped)| {
                    !stopped
                        && !decimate::fits(decimate::model_band(model, &r.x, fs, n), fs, d.factor)
                });
                if left {
                    if log::log_enabled!(log::Level::Trace) {
                        log::trace!(
                            "\n  window {:.1} s: a fit left the band of decimation by {}: again at the full rate",
                            n as f64 / fs,
                            d.factor
                        );
                    }
                    dec = None;
                    dec_off = true;
                    continue;
                }
            }
            let factor = dec.as_ref().map_or(1, |d| d.factor);
            for (&(i, _), res) in on.iter().zip(results) {
                runs[i].finish(res, n, fs, secs, factor);
                runs[i].factor = factor;
            }
            break;
        }
        // a path that reached the point an earlier one reached on this window: one LM is
        // enough from here (the earlier one goes on)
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
                if log::log_enabled!(log::Level::Trace) {
                    log::trace!(
                        "  [{}] the same point as an earlier path: stops",
                        runs[ia].start.chars().take(40).collect::<String>()
                    );
                }
            }
        }
    }
    opts.obs.end();
    runs.into_iter()
        .map(|r| {
            let mut last = r.last.expect("every path runs at least one window");
            if r.dropped {
                last.cost = f64::INFINITY;
            }
            PathOut {
                x: r.x,
                last,
                iterations: r.iterations,
                stats: r.stats,
                label: r.start,
                factor: r.factor,
            }
        })
        .collect()
}
