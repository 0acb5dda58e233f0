//! Start values of a speed profile on the whole record (`speed_profile`): the speed f_r(t)
//! from a tachometer's revolution times or the ridge of a strong order, then every line
//! projected in the angle domain ([`profile_start`]).

use super::*;

/// Start of a speed profile (`speed_profile`, [`Effect::is_speed_profile`]) on the whole
/// record: the knots' span is the record's length; the speed f_r(t) comes from a
/// tachometer's revolution start times when there are some (`tach_revs`: revolutions
/// r(t_i) = i fitted as r0 + f_r t + Σ a_j H_j(t), exact and far finer than any spectrum),
/// else from the ridge of the strongest high order in a short-time spectrum
/// ([`crate::spectrum::ridge::track_speed`]) fitted as f_r + Σ a_j h_j(t). The segment count
/// K is the one of [`PROFILE_KS`] with the least BIC on that track (segments at least three
/// frames or four revolutions long); the knots above K are held at 0. Then every line's
/// amplitude and phase is projected in the angle domain (the record resampled at uniform
/// revolutions of the start's profile, where each order is one line at q·f_r), as
/// [`start_values_from`] does for a constant speed. Returns what the start was made from,
/// for the fit's notes; None (x untouched) when the model has no profile or no track was
/// found.
///
/// Why the whole record: the fit's first windows (0.1 s, 0.4 s, …) see only the first knots;
/// the later ones are held at these values there ([`Effect::holds_on_window`]) and freed
/// as the windows reach them.
pub fn profile_start(
    model: &mut Model,
    y: &[f64],
    fs: f64,
    f_r_hint: f64,
    tach_revs: Option<&[f64]>,
    held: &[String],
    x: &mut [f64],
) -> Option<String> {
    model.effects.iter().find(|e| e.is_speed_profile())?;
    let p = &model.params;
    let (i_span, i_k) = (p.index("sp_span")?, p.index("sp_knots")?);
    let t_rec = y.len() as f64 / fs;
    let span = if x[i_span] > 0.0 { x[i_span] } else { t_rec };
    let z = model.config.teeth as f64;
    let Track {
        ts,
        vs,
        revs,
        what,
        min_h,
        q_best,
    } = speed_track(model, y, fs, f_r_hint, tach_revs)?;
    // the ridge (speeds) or the tachometer (revolutions) onto the basis
    let Some((mut kk, mut f_r, mut a)) = fit_track(&ts, &vs, revs, span, min_h, 1.0) else {
        return None;
    };
    let mut what = what;
    if !revs {
        // The ridge's speeds are a start; the phase of a strong order demodulated along the
        // start's revolutions (centred two-pass boxcar of one revolution: the ±f_r sidebands
        // nulled) gives the revolutions themselves, q times finer at order q: first the
        // guide (the mesh line z), whose error the ridge keeps well inside ±1/(2z)
        // revolutions, then the highest strong order the ridge found.
        let z_guide = if model.has("mesh") { z } else { 1.0 };
        for q in [z_guide, q_best] {
            let rev0 = profile_rev(f_r, &a, span, kk, y.len(), fs);
            let Some((tp, rp)) = demodulated_rev(y, fs, &rev0, q, f_r) else {
                break;
            };
            let min_h = 1.0 / f_r;
            // segments of a revolution or more (the phase readings average over about one);
            // the points sit half a revolution apart: two per independent phase reading
            if let Some((k2, f2, a2)) = fit_track(&tp, &rp, true, span, min_h, 0.5) {
                (kk, f_r, a) = (k2, f2, a2);
                what = format!("{what}, refined by the phase of order {q}");
            }
        }
    }
    let free = |name: &str| !held.iter().any(|h| h == name);
    x[i_span] = span;
    x[i_k] = kk as f64;
    for j in 1..=kk {
        let i = model.params.idx(&format!("sp{j}"));
        if free(&format!("sp{j}")) {
            x[i] = a[j - 1];
            model.params.specs[i].fixed = false;
        }
    }
    hold_knots_past(model, x);
    // every line projected in the angle domain of the start's profile
    let h = span / kk as f64;
    let rev = profile_rev(f_r, &a, span, kk, y.len(), fs);
    if !start_at_uniform_revolutions(model, y, fs, &rev, f_r, x) {
        return None;
    }
    Some(format!(
        "speed profile started from {what}: {kk} segment(s) of {:.3} s by BIC, f_r(0) {f_r:.5} Hz, speed {:.5}–{:.5} Hz; lines projected at uniform revolutions",
        h,
        (0..=kk).map(|j| f_r + if j == 0 { 0.0 } else { a[j - 1] }).fold(f64::INFINITY, f64::min),
        (0..=kk).map(|j| f_r + if j == 0 { 0.0 } else { a[j - 1] }).fold(f64::NEG_INFINITY, f64::max),
    ))
}

/// Start values of the parameters a previous profiled fit lacks (an effect just added
/// beside its profile), from the record at uniform revolutions of that fit's profile (each
/// order one line there): the spectrum of the record itself smears every line over the
/// speed's change, and a new effect's indices read from it are noise. (Adding `mesh_fm` to a
/// run-up's profiled fit at 0.49 % started β_m from the smeared sidebands and LM ended at
/// 66.8 %.) Parameters the previous fit has, and held ones, stay as they are.
pub fn new_params_at_uniform_revolutions(
    model: &Model,
    y: &[f64],
    fs: f64,
    prev: &std::collections::BTreeMap<String, f64>,
    x: &mut [f64],
) {
    let new = |s: &crate::model::ParamSpec| !s.fixed && !prev.contains_key(&s.name);
    if !model.params.specs.iter().any(new) {
        return; // a refit of the same model: nothing to start
    }
    let t: Vec<f64> = (0..y.len()).map(|k| k as f64 / fs).collect();
    let Some(rev) = model.revolutions(x, &t) else {
        return;
    };
    let mut xs = x.to_vec();
    if !start_at_uniform_revolutions(model, y, fs, &rev, x[model.i_fr], &mut xs) {
        return;
    }
    for (i, s) in model.params.specs.iter().enumerate() {
        if new(s) && xs[i].is_finite() {
            x[i] = xs[i];
        }
    }
}

/// Every line's start ([`start_values_from`]) projected in the angle domain: `y` at uniform
/// revolutions of `rev` (the revolutions at its samples, f_r at t = 0 `f_r`), where each
/// order q is one line at q·f_r. False (x untouched) where `rev` does not rise throughout.
fn start_at_uniform_revolutions(
    model: &Model,
    y: &[f64],
    fs: f64,
    rev: &[f64],
    f_r: f64,
    x: &mut [f64],
) -> bool {
    if f_r.is_nan() || f_r <= 0.0 || !rev.windows(2).all(|w| w[1] > w[0]) {
        return false;
    }
    let yr = crate::spectrum::signal::at_uniform_revolutions(y, rev, f_r / fs);
    let est = SpeedEstimate {
        f_r,
        f_r_stderr: 0.0,
        f_mesh: Some(model.config.teeth as f64 * f_r),
        method: String::new(),
    };
    start_values_from(model, &yr, fs, &est, f_r, false, x);
    true
}

/// A speed track: the ridge's speeds, or a tachometer's revolution times.
struct Track {
    /// Times, s.
    ts: Vec<f64>,
    /// Speeds (Hz) or revolutions (`revs`).
    vs: Vec<f64>,
    revs: bool,
    /// Where it came from, for the fit's notes.
    what: String,
    /// Shortest segment the track resolves, s.
    min_h: f64,
    /// The order the ridge followed (1 for a tachometer).
    q_best: f64,
}

/// The speed's track for [`profile_start`]: a tachometer's revolution times when there are
/// at least six, else the ridge of the strongest order in a short-time spectrum within
/// ±30 % of the hint (the mesh line guiding it where the model has one).
fn speed_track(
    model: &Model,
    y: &[f64],
    fs: f64,
    f_r_hint: f64,
    tach_revs: Option<&[f64]>,
) -> Option<Track> {
    let cfg = &model.config;
    let z = cfg.teeth as f64;
    if let Some(r) = tach_revs.filter(|r| r.len() >= 6) {
        let mean_rate = (r.len() - 1) as f64 / (r[r.len() - 1] - r[0]);
        return Some(Track {
            ts: r.to_vec(),
            vs: (0..r.len()).map(|i| i as f64).collect(),
            revs: true,
            what: format!("the tachometer's {} revolution times", r.len()),
            min_h: 1.0 / mean_rate,
            q_best: 1.0,
        });
    }
    let mut orders: Vec<f64> = Vec::new();
    if model.has("rotation") {
        orders.extend((1..=cfg.nl).map(|n| n as f64));
    }
    let mesh = model.has("mesh");
    if mesh {
        orders.extend((1..=cfg.m_total()).map(|m| m as f64 * z));
    }
    orders.sort_by(|a, b| a.total_cmp(b));
    orders.dedup();
    let guide = if mesh { z } else { 1.0 };
    let r =
        crate::spectrum::ridge::track_speed(y, fs, 0.7 * f_r_hint, 1.3 * f_r_hint, guide, &orders)?;
    let what = format!(
        "the ridge of order {} ({} frames of {:.3} s, scatter {:.1e} Hz)",
        r.order,
        r.t.len(),
        r.frame_s,
        r.scatter
    );
    Some(Track {
        min_h: 1.5 * r.frame_s,
        q_best: r.order,
        ts: r.t,
        vs: r.f_r,
        revs: false,
        what,
    })
}

/// Holds the knot parameters past the profile's K (`sp_knots` in `x`) at 0: they shape
/// nothing (BIC would count them, and their columns are zero). For a profile placed here
/// and for one a previous fit placed (whose JSON gives K, not which knots were held).
pub fn hold_knots_past(model: &mut Model, x: &mut [f64]) {
    use crate::model::effects::KNOTS_MAX;
    let Some(i_k) = model.params.index("sp_knots") else {
        return;
    };
    let kk = x[i_k].round().clamp(1.0, KNOTS_MAX as f64) as usize;
    for j in kk + 1..=KNOTS_MAX {
        if let Some(i) = model.params.index(&format!("sp{j}")) {
            x[i] = 0.0;
            model.params.specs[i].fixed = true;
        }
    }
}

/// Shaft revolutions of samples 0..n under a profile (f_r at t = 0, knot deviations `a`).
fn profile_rev(f_r: f64, a: &[f64], span: f64, kk: usize, n: usize, fs: f64) -> Vec<f64> {
    use crate::model::effects::speed_profile_fns::hat_integral;
    let h = span / kk as f64;
    (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            f_r * t
                + (1..=kk)
                    .map(|j| a[j - 1] * hat_integral(j, kk, h, t))
                    .sum::<f64>()
        })
        .collect()
}

/// The revolutions of order q's line: y demodulated along `rev0` at order q, low-passed by
/// a centred boxcar of one revolution applied twice, its phase unwrapped and divided by
/// 2π q, added to rev0. Points half a revolution apart, away from the record's ends by
/// one revolution: (times, revolutions up to a constant).
fn demodulated_rev(
    y: &[f64],
    fs: f64,
    rev0: &[f64],
    q: f64,
    f_r: f64,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let n = y.len();
    let l = ((fs / f_r).round() as usize).max(2);
    if n < 4 * l {
        return None;
    }
    let mean = y.iter().sum::<f64>() / n as f64;
    // z_k = y_k e^{−i 2π q rev0_k}, its prefix sums, then the boxcar twice
    let box_pass = |re: &[f64], im: &[f64]| -> (Vec<f64>, Vec<f64>) {
        let mut pr = vec![0.0; re.len() + 1];
        let mut pi = vec![0.0; im.len() + 1];
        for k in 0..re.len() {
            pr[k + 1] = pr[k] + re[k];
            pi[k + 1] = pi[k] + im[k];
        }
        let (h0, h1) = (l / 2, l - l / 2);
        let mut or = vec![0.0; re.len()];
        let mut oi = vec![0.0; re.len()];
        for k in 0..re.len() {
            let a = k.saturating_sub(h0);
            let b = (k + h1).min(re.len());
            let w = (b - a) as f64;
            or[k] = (pr[b] - pr[a]) / w;
            oi[k] = (pi[b] - pi[a]) / w;
        }
        (or, oi)
    };
    let mut re = Vec::with_capacity(n);
    let mut im = Vec::with_capacity(n);
    for k in 0..n {
        let c = (q * rev0[k]).rem_euclid(1.0);
        let (s, co) = (std::f64::consts::TAU * c).sin_cos();
        re.push((y[k] - mean) * co);
        im.push(-(y[k] - mean) * s);
    }
    let (r1, i1) = box_pass(&re, &im);
    let (r2, i2) = box_pass(&r1, &i1);
    let mut tp = Vec::new();
    let mut rp = Vec::new();
    let mut last: Option<f64> = None;
    let mut turns = 0.0;
    let mut k = l;
    while k + l < n {
        let ph = i2[k].atan2(r2[k]) / std::f64::consts::TAU;
        if let Some(p) = last {
            let d = ph - p;
            turns -= d.round();
        }
        last = Some(ph);
        tp.push(k as f64 / fs);
        rp.push(rev0[k] + (ph + turns) / q);
        k += l.div_ceil(2);
    }
    (tp.len() >= 8).then_some((tp, rp))
}

/// Weight of readings an end knot needs to be fitted (independent readings' worth, each
/// weighed by the knot's hat at its time); below it the knot is extrapolated.
const MIN_END_WEIGHT: f64 = 2.0;

/// The track fit's coefficients as combinations of the free ones (row per coefficient of
/// `cols` columns, `a_j` at `base + j − 1`): an end knot whose segment holds less than
/// [`MIN_END_WEIGHT`] of readings is tied to the straight line through its two neighbours
/// (knot 0 = 2 knot 1 − knot 2, knot K = 2 knot K−1 − knot K−2). The readings stop a
/// revolution from each end (the demodulation's boxcar), so a segment of about a
/// revolution holds one or none, and least squares put the last knot anywhere: a 2-s run-up
/// of 15 → 16.8 Hz started its last knot at 0.18 Hz above f_r(0), and LM ended at 6.3 %.
/// LM frees the knot again on the record, whose samples reach the end.
fn end_ties(
    ts: &[f64],
    kk: usize,
    h: f64,
    span: f64,
    n_eff: f64,
    base: usize,
    ncols: usize,
) -> Vec<Vec<f64>> {
    let weight =
        |hat: &dyn Fn(f64) -> f64| n_eff * ts.iter().map(|&t| hat(t).clamp(0.0, 1.0)).sum::<f64>();
    let tie_first = kk >= 3 && weight(&|t| 1.0 - t / h) < MIN_END_WEIGHT;
    let tie_last = kk >= 3 && weight(&|t| (t - (span - h)) / h) < MIN_END_WEIGHT;
    // rows over the full coefficients, in terms of the free ones (identity at first)
    let mut rows: Vec<Vec<f64>> = (0..ncols)
        .map(|i| (0..ncols).map(|j| f64::from(u8::from(i == j))).collect())
        .collect();
    let mut dropped = Vec::new();
    let a = |j: usize| base + j - 1;
    if tie_first {
        // knot 0 (f_r, no a_0) on the line of knots 1, 2: a_2 = 2 a_1
        rows[a(2)] = rows[a(1)].iter().map(|v| 2.0 * v).collect();
        dropped.push(a(2));
    }
    if tie_last {
        let (k1, k2) = (&rows[a(kk - 1)], &rows[a(kk - 2)]);
        rows[a(kk)] = k1.iter().zip(k2).map(|(x, y)| 2.0 * x - y).collect();
        dropped.push(a(kk));
    }
    // the free coefficients are the columns not dropped
    let keep: Vec<usize> = (0..ncols).filter(|j| !dropped.contains(j)).collect();
    rows.iter()
        .map(|r| keep.iter().map(|&j| r[j]).collect())
        .collect()
}

/// The profile fitted to a speed track (`revs` false: speeds f_r(t_i); true: revolutions
/// r(t_i) up to a constant) with the segment count of [`PROFILE_KS`] of least BIC among
/// those whose segments are at least `min_h` long; `n_eff` the share of the points that is
/// independent (BIC's count). (K, f_r at t = 0, the knots' deviations.)
fn fit_track(
    ts: &[f64],
    vs: &[f64],
    revs: bool,
    span: f64,
    min_h: f64,
    n_eff: f64,
) -> Option<(usize, f64, Vec<f64>)> {
    use crate::model::effects::speed_profile_fns::{hat, hat_integral};
    use crate::model::effects::KNOTS_MAX;
    let n = ts.len();
    let ne = (n as f64 * n_eff).max(1.0);
    let mut best: Option<(f64, usize, Vec<f64>)> = None;
    for &kk in PROFILE_KS.iter().filter(|&&k| k <= KNOTS_MAX) {
        let h = span / kk as f64;
        if kk > 1 && h < min_h {
            continue;
        }
        let mut cols: Vec<Vec<f64>> = vec![vec![1.0; n]];
        if revs {
            cols.push(ts.to_vec());
            for j in 1..=kk {
                cols.push(ts.iter().map(|&t| hat_integral(j, kk, h, t)).collect());
            }
        } else {
            for j in 1..=kk {
                cols.push(ts.iter().map(|&t| hat(j, kk, h, t)).collect());
            }
        }
        let tie = end_ties(ts, kk, h, span, n_eff, if revs { 2 } else { 1 }, cols.len());
        let red: Vec<Vec<f64>> = (0..tie[0].len())
            .map(|r| {
                (0..n)
                    .map(|i| cols.iter().zip(&tie).map(|(c, t)| c[i] * t[r]).sum())
                    .collect()
            })
            .collect();
        if (red.len() as f64) >= ne {
            continue;
        }
        let Some((cr, rss)) = lstsq(&red, vs) else {
            continue;
        };
        let c: Vec<f64> = tie
            .iter()
            .map(|t| t.iter().zip(&cr).map(|(a, b)| a * b).sum())
            .collect();
        let bic = ne * (rss.max(1e-300) / n as f64).ln() + red.len() as f64 * ne.ln();
        if best.as_ref().is_none_or(|b| bic < b.0) {
            best = Some((bic, kk, c));
        }
    }
    let (_, kk, c) = best?;
    let (f_r, a) = if revs {
        (c[1], c[2..].to_vec())
    } else {
        (c[0], c[1..].to_vec())
    };
    (f_r > 0.0 && f_r.is_finite()).then_some((kk, f_r, a))
}
