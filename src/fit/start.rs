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

#[path = "start_profile.rs"]
mod start_profile;
pub use start_profile::{hold_knots_past, new_params_at_uniform_revolutions, profile_start};
