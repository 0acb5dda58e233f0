//! The batch screen of a fit: before Levenberg–Marquardt enters each window, the batch
//! evaluator ([`crate::batch`], GPU or CPU) scores candidates around the current point on
//! that window (on the first window: the other starts, a tachometer's or a previous fit's
//! against the spectrum's), and LM runs from the best candidate as well as from the current
//! point. LM only finds the minimum of the basin it starts in; the screen looks in the
//! directions where the error surface has many basins:
//! - the line frequencies: for a window of T seconds and a highest line order K (Eq. 12's
//!   phases 2π K f_r t) J in f_r has a main lobe ~1/(K T) wide and side lobes beside it, so
//!   the grid steps by 1/(2 K T) over the previous window's lobe; with `breakage_shift` on
//!   (f_r, f_z = z f_r + √K_m), the rotational lines fixing f_r, the mesh lines f_z;
//! - the angles whose basins do not narrow with T, once LM has fitted the amplitudes: the
//!   modulation phase φ, and the breakage pulse's angle θ_b and width κ_b (Eq. 8's
//!   b(θ − θ_b)), which no spectrum gives, with the pulse amplitudes k_km,m and their negatives.
//!
//! Which angles a model has is its effects' word (`Effect::screen_axes`), and which
//! parameter moves the mesh lines (`Effect::mesh_shift_param`); the grids are the screen's.
//!
//! Amplitudes and phases are the current point's (the previous window's fit): the screen
//! chooses a basin, LM then refits everything in it.

use std::f64::consts::TAU;

use crate::backend::SharedBatch;
use crate::model::effects::{mesh_shift_param, ScreenAxis};
use crate::model::Model;

/// What one screen did (summed over the windows of a fit).
#[derive(Debug, Clone, Default)]
pub struct ScreenStats {
    /// Candidates evaluated.
    pub candidates: usize,
    /// Windows where LM from the screen's candidate beat LM from the current point.
    pub moves: usize,
    /// Seconds the evaluations took (with a shared GPU, waits for the device included).
    pub seconds: f64,
    /// The backend of the last evaluation, as it named itself after it (a GPU that fell
    /// back says so).
    pub backend: Option<String>,
    /// Why a screen did not run (e.g. the backend does not support an effect).
    pub skipped: Option<String>,
}

/// Most points of the frequency grid on each side of the current value.
const FREQ_SIDE_MAX: usize = 8;
/// Pulse angles on the circle.
const PULSE_ANGLES: usize = 32;
/// Pulse widths κ_b tried besides the current one.
const PULSE_KAPPAS: [f64; 3] = [4.0, 16.0, 64.0];

/// Highest mesh order of the model (M, or the top of every effect's carriers:
/// `Effect::carrier_orders`, m_high with `mesh_high`).
fn top_mesh_order(model: &Model) -> usize {
    model
        .effects
        .iter()
        .filter_map(|e| e.carrier_orders())
        .fold(model.config.m, |top, (_, hi)| top.max(hi))
}

/// Highest line order K relative to f_r: the fastest phase of the model.
fn top_order(model: &Model) -> f64 {
    let c = &model.config;
    if model.has("mesh") {
        (top_mesh_order(model) as f64 * c.teeth as f64 + 1.0).max(c.nl as f64)
    } else {
        c.nl.max(1) as f64
    }
}

/// Which neighbourhood of an LM-fitted point to screen.
#[derive(Debug, Clone, Copy)]
pub struct Near {
    /// Length of the window the point was fitted on, s: the frequency grid steps by
    /// 1/(2 K T) (half the new window's main lobe 1/(K T)) and spans T/T_prev steps per side,
    /// ±1/(2 K T_prev): half the previous window's main lobe, where its fit left the point.
    pub t_prev: f64,
    /// Also the angles (φ; θ_b, κ_b and the pulse sign), whose basins do not narrow with
    /// the window: once, on the first windows after the start.
    pub angles: bool,
    /// Standard errors of f_r and f_z = z f_r + √K_m at the point, Hz (from its fit on the
    /// previous window; None: unknown). An axis is left out where FREQ_SE_MARGIN of them
    /// fit in half the new window's lobe: the truth is then inside the basin LM starts
    /// in, and the grid has nothing to find.
    pub se: Option<(f64, f64)>,
}

/// Standard errors of the previous window's f_r (or f_z) that half the new window's lobe
/// must hold for the screen to leave that axis out (the decimated windows' errors can
/// read ~1.2× low: 4 × 1.25).
pub const FREQ_SE_MARGIN: f64 = 5.0;

/// Candidates (C × n_params, internal values) around `x` for a window of `t_window`
/// seconds. The first candidate is `x` itself.
pub fn candidates(model: &Model, x: &[f64], t_window: f64, near: Near) -> Vec<Vec<f64>> {
    let mut out = vec![x.to_vec()];
    frequency_candidates(model, x, t_window, near, &mut out);
    // the angles' basins do not narrow with the window: screened once, after the start
    if near.angles {
        angle_candidates(model, x, &mut out);
    }
    out
}

/// The line frequencies' grid of [`candidates`]: f_r, and f_z = z f_r + s (s = √K_m)
/// where the mesh lines are shifted, each axis left out where the previous window pins it.
fn frequency_candidates(
    model: &Model,
    x: &[f64],
    t_window: f64,
    near: Near,
    out: &mut Vec<Vec<f64>>,
) {
    let p = &model.params;
    let k = top_order(model);
    let step = 1.0 / (2.0 * k * t_window);
    // Line frequencies: f_r, and f_z = z f_r + s (s = √K_m, the internal k_m) when shifted.
    let i_fr = Some(model.i_fr).filter(|&i| !p.specs[i].fixed);
    let i_s = mesh_shift_param(&model.effects).filter(|&i| !p.specs[i].fixed);
    let z = model.config.teeth as f64;
    let side = (t_window / near.t_prev.max(1e-9))
        .ceil()
        .clamp(1.0, FREQ_SIDE_MAX as f64) as i64;
    let inside = |i: usize, v: f64| v >= p.specs[i].lower && v <= p.specs[i].upper;
    // the mesh lines (orders ≤ M, or m_high with mesh_high) fix f_z = z f_r + s
    let step_z = 1.0 / (2.0 * top_mesh_order(model).max(1) as f64 * t_window);
    // an axis the previous fit already pins inside the new lobe is not gridded
    let step_r = 1.0 / (2.0 * model.config.nl.max(1) as f64 * t_window);
    let pinned = |se: f64, half_lobe: f64| se.is_finite() && FREQ_SE_MARGIN * se < half_lobe;
    let (i_fr, i_s) = match near.se {
        Some((se_r, se_z)) => match (i_fr, i_s) {
            (Some(_), Some(_)) if pinned(se_r, step_r) && pinned(se_z, step_z) => (None, None),
            (Some(_), None) if pinned(se_r, step) => (None, None),
            (None, Some(_)) if pinned(se_z, step_z) => (None, None),
            other => other,
        },
        None => (i_fr, i_s),
    };
    match (i_fr, i_s) {
        (Some(ifr), Some(is)) => {
            // On (f_r, f_z), f_z = z f_r + s: the rotational lines (orders ≤ nl) fix f_r,
            // the mesh lines (orders ≤ M) fix f_z, each with its own basin width.
            // Points outside the bounds are left out, not clamped (clamping s = √K_m at 0
            // would stack many points on one off-line frequency).
            let f_z = z * x[ifr] + x[is];
            for a in -side..=side {
                for b in -side..=side {
                    let (fr, s) = (
                        x[ifr] + a as f64 * step_r,
                        f_z + b as f64 * step_z - z * (x[ifr] + a as f64 * step_r),
                    );
                    if (a, b) == (0, 0) || !inside(ifr, fr) || !inside(is, s) {
                        continue;
                    }
                    let mut c = x.to_vec();
                    c[ifr] = fr;
                    c[is] = s;
                    out.push(c);
                }
            }
        }
        (Some(ifr), None) => {
            for a in (-side..=side).filter(|&a| a != 0) {
                let fr = x[ifr] + a as f64 * step;
                if inside(ifr, fr) {
                    let mut c = x.to_vec();
                    c[ifr] = fr;
                    out.push(c);
                }
            }
        }
        (None, Some(is)) => {
            for b in (-side..=side).filter(|&b| b != 0) {
                let s = x[is] + b as f64 * step_z;
                if inside(is, s) {
                    let mut c = x.to_vec();
                    c[is] = s;
                    out.push(c);
                }
            }
        }
        (None, None) => {}
    }
}

/// The angles of [`candidates`] the effects name ([`ScreenAxis`]): each circle (φ, Eq. 12's
/// θ-modulation of the mesh envelopes) at [`PULSE_ANGLES`] points, and each pulse's angle ×
/// width × the sign of its amplitudes.
fn angle_candidates(model: &Model, x: &[f64], out: &mut Vec<Vec<f64>>) {
    let p = &model.params;
    let free = |name: &str| p.index(name).filter(|&i| !p.specs[i].fixed);
    let clamp = |i: usize, v: f64| v.clamp(p.specs[i].lower, p.specs[i].upper);
    // The axes the effects name (Effect::screen_axes): the circles (φ) first, then the
    // pulses, each once.
    let mut circles: Vec<String> = Vec::new();
    let mut pulses: Vec<(String, String, Vec<String>)> = Vec::new();
    for a in model.effects.iter().flat_map(|e| e.screen_axes()) {
        match a {
            ScreenAxis::Circle(n) if !circles.contains(&n) => circles.push(n),
            ScreenAxis::Pulse { theta, kappa, amps } if !pulses.iter().any(|q| q.0 == theta) => {
                pulses.push((theta, kappa, amps))
            }
            _ => {}
        }
    }
    for ip in circles.iter().filter_map(|n| free(n)) {
        for j in 1..PULSE_ANGLES {
            let mut c = x.to_vec();
            c[ip] = crate::model::wrap_angle(x[ip] + TAU * j as f64 / PULSE_ANGLES as f64);
            out.push(c);
        }
    }
    // A pulse: angle × width × sign of the pulse amplitudes.
    for (theta, kappa, amps) in &pulses {
        let (Some(it), Some(ik)) = (free(theta), free(kappa)) else {
            continue;
        };
        let amps: Vec<usize> = amps.iter().filter_map(|n| free(n)).collect();
        let mut kappas = vec![x[ik]];
        kappas.extend(PULSE_KAPPAS.iter().filter(|&&kb| (kb - x[ik]).abs() > 1e-9));
        for j in 0..PULSE_ANGLES {
            let tb = x[it] + TAU * j as f64 / PULSE_ANGLES as f64;
            for &kb in &kappas {
                for sign in [1.0, -1.0] {
                    if j == 0 && kb == x[ik] && sign > 0.0 {
                        continue;
                    }
                    let mut c = x.to_vec();
                    c[it] = crate::model::wrap_angle(tb);
                    c[ik] = clamp(ik, kb);
                    for &i in &amps {
                        c[i] = sign * x[i];
                    }
                    out.push(c);
                }
            }
        }
    }
}

/// Screen the current point `x`, its neighbourhood ([`candidates`], when `near` is given)
/// and the `others` starts on the window `y`, and set `x` to the best when it beats the
/// current point. Returns which won when `x` moved: 0 the neighbourhood, i + 1 `others[i]`.
/// A backend error leaves `x` and says why in `stats`.
///
/// The neighbourhood is for a point LM has fitted on a shorter window; a spectral start
/// (first window) is only weighed against the other starts: its amplitudes come from the
/// spectrum, so J before LM ranks its neighbours poorly, and the first window's basin is
/// wide (1/(2 K · 0.1 s) ≈ 0.07 Hz in f_r for K = 73) against the start's accuracy.
pub fn screen(
    model: &Model,
    x: &mut Vec<f64>,
    near: Option<Near>,
    others: &[Vec<f64>],
    y: &[f64],
    fs: f64,
    batch: &SharedBatch,
    stats: &mut ScreenStats,
) -> Option<usize> {
    let t_window = y.len() as f64 / fs;
    let mut cands = if let Some(near) = near {
        candidates(model, x, t_window, near)
    } else {
        vec![x.clone()]
    };
    let mut owner = vec![0; cands.len()];
    for (i, s) in others.iter().enumerate() {
        owner.push(i + 1);
        cands.push(s.clone());
    }
    if cands.len() < 2 {
        return None;
    }
    let flat: Vec<f64> = cands.iter().flatten().copied().collect();
    let t0 = std::time::Instant::now();
    let js = match batch.evaluate(model, y, fs, &flat) {
        Ok(j) => j,
        Err(e) => {
            let e = e.to_string();
            let first = e.lines().next().unwrap_or_default();
            stats
                .skipped
                .get_or_insert_with(|| format!("batch screen skipped: {first}"));
            return None;
        }
    };
    stats.backend = Some(batch.name());
    stats.seconds += t0.elapsed().as_secs_f64();
    stats.candidates += cands.len();
    let (best, jb) = js
        .iter()
        .enumerate()
        .filter(|(_, j)| j.is_finite())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, &j)| (i, j))?;
    // a move needs a real gain over the current point (f32 sums agree to ~1e-6)
    if best != 0 && !(jb >= js[0] * (1.0 - 1e-5)) {
        *x = cands[best].clone();
        Some(owner[best])
    } else {
        None
    }
}

/// Standard errors of f_r and f_z = z f_r + √K_m (Hz) from a converged LM result's
/// covariance (None without one; f_z's is f_r's times z without a mesh shift).
pub fn frequency_errors(model: &Model, r: &crate::fit::lm::LmResult) -> Option<(f64, f64)> {
    // (an LM that stopped on its iteration limit has errors that bound nothing)
    if !r.converged {
        return None;
    }
    let c = r.covariance.as_ref()?;
    let i = model.i_fr;
    let z = model.config.teeth as f64;
    let v_r = c[(i, i)];
    let v_z = match mesh_shift_param(&model.effects) {
        Some(s) => z * z * v_r + 2.0 * z * c[(i, s)] + c[(s, s)],
        None => z * z * v_r,
    };
    (v_r >= 0.0 && v_z >= 0.0).then(|| (v_r.sqrt(), v_z.sqrt()))
}
