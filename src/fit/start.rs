//! Start values from the spectrum. The error surface in frequency is ~1/T wide, so a fit
//! works only from a start this close: shaft speed refined from the data (or the
//! tachometer), then every line's amplitude and phase by a joint least-squares projection,
//! and the AM/FM indices from the first sidebands. What an effect starts from the
//! spectrum is its own (`Effect::start_mesh`, `Effect::start_sidebands`).

use rayon::prelude::*;

use crate::model::effects::{Sideband, SidebandStart};
use crate::model::Model;
use crate::spectrum::{estimate_speed, lines_at, Line, SpeedEstimate};

/// What the start was made from (reported in the fit output).
#[derive(Debug, Clone)]
pub struct StartInfo {
    pub f_r: f64,
    pub f_mesh: Option<f64>,
    pub method: String,
    /// Measured amplitude of the mesh line of each order m (g_d·A_mH), as (m, amplitude).
    pub mesh_amplitudes: Vec<(usize, f64)>,
}

#[derive(Clone, Copy)]
struct C {
    re: f64,
    im: f64,
}
impl C {
    fn polar(a: f64, p: f64) -> C {
        C {
            re: a * p.cos(),
            im: a * p.sin(),
        }
    }
    fn mul(self, o: C) -> C {
        C {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }
    fn conj(self) -> C {
        C {
            re: self.re,
            im: -self.im,
        }
    }
    fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }
}

/// Fill `x` (internal values; already holding defaults) with start values for `y`.
/// `f_r_hint`: nominal speed (Hz) or the tachometer's; `tach` says the hint is a measurement.
pub fn start_values(
    model: &Model,
    y: &[f64],
    fs: f64,
    f_r_hint: f64,
    tach: bool,
    x: &mut [f64],
) -> StartInfo {
    let est = speed_estimate(model, y, fs, f_r_hint);
    start_values_from(model, y, fs, &est, f_r_hint, tach, x)
}

/// The spectrum's speed estimate a start is made from (near `f_r_hint`).
pub fn speed_estimate(model: &Model, y: &[f64], fs: f64, f_r_hint: f64) -> SpeedEstimate {
    estimate_speed(y, fs, f_r_hint, Some(model.config.teeth), model.config.nl)
}

/// [`start_values`] from a speed estimate already made with the same hint.
pub fn start_values_from(
    model: &Model,
    y: &[f64],
    fs: f64,
    est: &SpeedEstimate,
    f_r_hint: f64,
    tach: bool,
    x: &mut [f64],
) -> StartInfo {
    let cfg = &model.config;
    let z = cfg.teeth as f64;
    let p = &model.params;
    let set = |x: &mut [f64], name: &str, v: f64| {
        if let Some(i) = p.index(name) {
            if !p.specs[i].fixed {
                x[i] = p.specs[i].to_internal(v);
            }
        }
    };
    let (f_r, method) = chosen_speed(est, f_r_hint, tach);
    let f_r = if p.specs[model.i_fr].fixed {
        x[model.i_fr]
    } else {
        f_r
    };
    x[model.i_fr] = f_r;
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    set(x, "c0", mean);
    // an effect that moves the mesh lines (breakage_shift's √K_m) starts from the
    // spectrum's mesh line; the lines are projected at the moved frequencies
    let mut s = 0.0;
    for e in &model.effects {
        if let Some(v) = e.start_mesh(f_r, cfg.teeth, est.f_mesh, &mut |k, v| set(x, k, v)) {
            s = v;
        }
    }
    let f_mesh = z * f_r + s;
    // Joint projection on every line the model has (close lines do not leak into each other).
    let mut freqs = Vec::new();
    let nl = if model.has("rotation") { cfg.nl } else { 0 };
    for n in 1..=nl {
        freqs.push(n as f64 * f_r);
    }
    let orders: Vec<usize> = (1..=cfg.m_total())
        .filter(|m| p.index(&format!("a_h{m}")).is_some())
        .collect();
    let nyq = 0.5 * fs * 0.98;
    let orders: Vec<usize> = orders
        .into_iter()
        .filter(|&m| m as f64 * f_mesh + f_r < nyq)
        .collect();
    for &m in &orders {
        let fm = m as f64 * f_mesh;
        freqs.extend([fm, fm + f_r, fm - f_r]);
    }
    let lines = lines_at(y, fs, &freqs);
    for n in 1..=nl {
        let l = lines[n - 1];
        set(x, &format!("a_l{n}"), l.amplitude);
        set(x, &format!("psi{n}"), l.phase);
    }
    let gain = p.index("g_d").map(|i| x[i]).unwrap_or(1.0);
    let (sb, mesh_amplitudes) =
        carriers_and_sidebands(&orders, &lines[nl..], gain, &mut |k, v| set(x, k, v));
    for e in &model.effects {
        e.start_sidebands(&sb, &mut |k, v| set(x, k, v));
    }
    StartInfo {
        f_r,
        f_mesh: est.f_mesh,
        method,
        mesh_amplitudes,
    }
}

/// The start's shaft speed and how it was found: the spectrum's estimate, or a
/// tachometer's mean speed, refined by the spectrum only close to the measurement
/// (tachometer speeds spread 0.01–0.1 Hz per revolution; a wrong spectral peak is further
/// off; the fit needs ~1e-4 Hz).
fn chosen_speed(est: &SpeedEstimate, f_r_hint: f64, tach: bool) -> (f64, String) {
    if !tach {
        return (est.f_r, est.method.clone());
    }
    if (est.f_r - f_r_hint).abs() < 1e-3 * f_r_hint {
        (
            est.f_r,
            format!(
                "tachometer {f_r_hint:.5} Hz refined by spectrum: {}",
                est.method
            ),
        )
    } else {
        (f_r_hint, "tachometer".to_string())
    }
}

/// Carriers a_h, ζ from the projected lines (carrier, upper, lower sideband per order of
/// `orders`, in `lines`), set through `set`, and the sidebands the modulation effects read
/// their indices from (Eq. 12: u_m = e^{iφ} (a_m − i A_m β_m)/2, l_m = e^{−iφ}(…), so
/// φ = arg Σ u conj(l) / 2). Returns the sidebands and each order's carrier amplitude.
fn carriers_and_sidebands(
    orders: &[usize],
    lines: &[Line],
    gain: f64,
    set: &mut dyn FnMut(&str, f64),
) -> (SidebandStart, Vec<(usize, f64)>) {
    let mut us = Vec::new();
    let mut mesh_amplitudes = Vec::new();
    let mut acc = C { re: 0.0, im: 0.0 };
    for (j, &m) in orders.iter().enumerate() {
        let (c, up, lo) = (lines[3 * j], lines[3 * j + 1], lines[3 * j + 2]);
        set(&format!("a_h{m}"), c.amplitude / gain);
        set(&format!("zeta{m}"), c.phase);
        let rot = C::polar(1.0, -c.phase);
        let u = C::polar(up.amplitude, up.phase).mul(rot);
        let l = C::polar(lo.amplitude, lo.phase).mul(rot);
        acc = C {
            re: acc.re + u.mul(l.conj()).re,
            im: acc.im + u.mul(l.conj()).im,
        };
        us.push((m, c.amplitude, u));
        mesh_amplitudes.push((m, c.amplitude));
    }
    let phi = 0.5 * acc.arg();
    let sb = SidebandStart {
        phi,
        orders: us
            .into_iter()
            .map(|(m, a, u)| {
                let w = u.mul(C::polar(1.0, -phi));
                Sideband {
                    m,
                    carrier: a,
                    re: w.re,
                    im: w.im,
                }
            })
            .collect(),
    };
    (sb, mesh_amplitudes)
}

/// A linear speed drift measured from the record before any fit: the shaft speed estimated
/// on consecutive segments (each refined near `f_r`), fitted by weighted least squares as
/// f_r(t) = f_0 + drift·t. Four segments where the record allows (each ≥ 0.5 s and ≥ 8
/// revolutions: the shaft lines then lie 8 bins apart, and the mesh orders set the
/// precision), down to two on short records: a 2-s record with a 1 % drift already smears
/// its high mesh orders by several cycles, so LM from drift = 0 cannot reach it. Returns
/// (drift Hz/s, its standard error, f_0 Hz, segments), or None when not even two segments
/// are long enough to estimate the speed.
pub fn measure_drift(
    model: &Model,
    y: &[f64],
    fs: f64,
    f_r: f64,
) -> Option<(f64, f64, f64, usize)> {
    const MAX_SEGMENTS: usize = 4;
    const MIN_SECONDS: f64 = 0.5;
    const MIN_REVOLUTIONS: f64 = 8.0;
    let t_rec = y.len() as f64 / fs;
    let fit_in = (t_rec / MIN_SECONDS)
        .min(t_rec * f_r / MIN_REVOLUTIONS)
        .floor();
    if !(fit_in >= 2.0) {
        return None;
    }
    let segments = (fit_in as usize).min(MAX_SEGMENTS);
    let n = y.len() / segments;
    let t_seg = n as f64 / fs;
    // the segments' estimates in parallel (each one FFT-bound and single-threaded)
    let ests: Vec<_> = (0..segments)
        .into_par_iter()
        .map(|s| {
            let seg = &y[s * n..(s + 1) * n];
            estimate_speed(seg, fs, f_r, Some(model.config.teeth), model.config.nl)
        })
        .collect();
    let mut pts = Vec::with_capacity(segments);
    for (s, e) in ests.iter().enumerate() {
        if !(e.f_r_stderr.is_finite() && e.f_r_stderr > 0.0) || (e.f_r - f_r).abs() > 0.02 * f_r {
            return None;
        }
        // a segment's speed is the mean over it: at its centre time
        pts.push(((s as f64 + 0.5) * t_seg, e.f_r, e.f_r_stderr));
    }
    let (mut sw, mut st, mut sf, mut stt, mut stf) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(t, f, se) in &pts {
        let w = 1.0 / (se * se);
        sw += w;
        st += w * t;
        sf += w * f;
        stt += w * t * t;
        stf += w * t * f;
    }
    let det = sw * stt - st * st;
    if !(det > 0.0) {
        return None;
    }
    let drift = (sw * stf - st * sf) / det;
    let f0 = (sf - drift * st) / sw;
    Some((drift, (sw / det).sqrt(), f0, segments))
}

/// Segment counts a speed profile's start chooses among (by BIC on the speed track).
const PROFILE_KS: &[usize] = &[1, 2, 3, 4, 6, 8, 12, 16, 20, 24];

/// Least squares of `v` on the columns `cols` (each as long as `v`): coefficients and RSS.
fn lstsq(cols: &[Vec<f64>], v: &[f64]) -> Option<(Vec<f64>, f64)> {
    let p = cols.len();
    let n = v.len();
    if n <= p {
        return None;
    }
    let a = nalgebra::DMatrix::from_fn(n, p, |i, j| cols[j][i]);
    let b = nalgebra::DVector::from_column_slice(v);
    let svd = a.clone().svd(true, true);
    let c = svd.solve(&b, 1e-12).ok()?;
    let r = &a * &c - &b;
    Some((c.iter().copied().collect(), r.norm_squared()))
}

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
    use crate::model::effects::KNOTS_MAX;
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
    for j in 1..=KNOTS_MAX {
        let i = model.params.idx(&format!("sp{j}"));
        if j <= kk {
            if free(&format!("sp{j}")) {
                x[i] = a[j - 1];
                model.params.specs[i].fixed = false;
            }
        } else {
            x[i] = 0.0;
            model.params.specs[i].fixed = true;
        }
    }
    // every line projected in the angle domain of the start's profile
    let h = span / kk as f64;
    let rev = profile_rev(f_r, &a, span, kk, y.len(), fs);
    if rev.windows(2).any(|w| !(w[1] > w[0])) {
        return None;
    }
    let yr = at_uniform_revolutions(y, &rev, f_r / fs);
    let est = SpeedEstimate {
        f_r,
        f_r_stderr: 0.0,
        f_mesh: Some(z * f_r),
        method: String::new(),
    };
    start_values_from(model, &yr, fs, &est, f_r, false, x);
    Some(format!(
        "speed profile started from {what}: {kk} segment(s) of {:.3} s by BIC, f_r(0) {f_r:.5} Hz, speed {:.5}–{:.5} Hz; lines projected at uniform revolutions",
        h,
        (0..=kk).map(|j| f_r + if j == 0 { 0.0 } else { a[j - 1] }).fold(f64::INFINITY, f64::min),
        (0..=kk).map(|j| f_r + if j == 0 { 0.0 } else { a[j - 1] }).fold(f64::NEG_INFINITY, f64::max),
    ))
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

/// The record `y` at uniform revolutions (steps of `d_rev`) of the revolutions `rev` at its
/// samples (Catmull-Rom cubic between samples): each order q is then one line at q·f_r of
/// the virtual time rev / f_r.
fn at_uniform_revolutions(y: &[f64], rev: &[f64], d_rev: f64) -> Vec<f64> {
    let mut yr = Vec::with_capacity(y.len());
    let mut k = 0usize;
    let mut i = 0usize;
    loop {
        let target = i as f64 * d_rev;
        while k + 1 < rev.len() && rev[k + 1] <= target {
            k += 1;
        }
        if k + 2 >= rev.len() {
            break;
        }
        let u = (target - rev[k]) / (rev[k + 1] - rev[k]);
        let s = |j: isize| y[(k as isize + j).clamp(0, y.len() as isize - 1) as usize];
        let (ym, y0, y1, y2) = (s(-1), s(0), s(1), s(2));
        let v = y0
            + u * (0.5 * (y1 - ym)
                + u * ((ym - 2.5 * y0 + 2.0 * y1 - 0.5 * y2)
                    + u * 0.5 * (3.0 * (y0 - y1) + y2 - ym)));
        yr.push(v);
        i += 1;
    }
    yr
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
        if (cols.len() as f64) >= ne {
            continue;
        }
        let Some((c, rss)) = lstsq(&cols, vs) else {
            continue;
        };
        let bic = ne * (rss.max(1e-300) / n as f64).ln() + cols.len() as f64 * ne.ln();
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
