//! Stage 1 of the fit, the spectral start: the held parameters fixed, the start values from
//! the spectrum (or a previous fit), a speed profile's start from the speed track, g_d from
//! a healthy reference's mesh lines, the speed drift measured before the fit, and the
//! screen's alternative start.

use std::collections::BTreeMap;

use super::{FitOptions, Rec};
use crate::fit::start::{
    measure_drift, profile_start, speed_estimate, start_values, start_values_from, StartInfo,
};
use crate::model::Model;
use crate::spectrum::SpeedEstimate;

/// The spectral start's output (its input: the model, the record, the options; it fixes
/// the held parameters in the model).
pub(super) struct SpectralStart {
    /// Internal start values, held parameters at their values.
    pub x: Vec<f64>,
    /// What the start was made from (the plain path's label).
    pub label: String,
    /// The model carries a speed profile (the global search then does not run).
    pub profiled: bool,
    /// The batch screen's other start on the first window (the spectrum's own speed where
    /// a tachometer or a previous fit gave the start).
    pub alt: Option<(Vec<f64>, String)>,
    /// Notes for the fit's warnings (the drift's, the profile's).
    pub notes: Vec<String>,
}

impl SpectralStart {
    pub(super) fn run(model: &mut Model, rec: Rec) -> SpectralStart {
        let Rec { y, fs, opts } = rec;
        let mut x = model.defaults();
        let hold = hold(model, opts, &mut x);
        let (label, info, est_at_hint) = first_start(model, y, fs, opts, &hold, &mut x);
        // A speed profile starts from the whole record's speed track (a tachometer's
        // revolutions or a strong order's ridge); the global search's relaxed basis holds no
        // profile, so LM runs from that start alone (its windows hold the knots they do not
        // reach yet).
        let profiled = model.effects.iter().any(|e| e.is_speed_profile());
        let profile_note = if profiled {
            profile(model, y, fs, opts, &hold, &mut x)
        } else {
            None
        };
        g_d_start(model, opts, &info, &mut x);
        let drift_note = if profiled {
            None
        } else {
            drift(model, y, fs, opts, &mut x)
        };
        let alt = alt_start(model, y, fs, opts, est_at_hint, &x);
        SpectralStart {
            x,
            label,
            profiled,
            alt,
            notes: drift_note.into_iter().chain(profile_note).collect(),
        }
    }
}

/// Hold what the user or the reference fixes (the reference's mesh amplitudes a_h{m}):
/// fixed in the model, their values in `x`.
fn hold(model: &mut Model, opts: &FitOptions, x: &mut [f64]) -> BTreeMap<String, f64> {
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
    hold
}

/// The start from the spectrum, or a previous fit's values where the model has them (the
/// spectrum for the rest); its label, what the spectrum gave, and the spectrum's speed
/// estimate at the caller's hint (made once: the screen's alternative start uses it too).
fn first_start(
    model: &Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    hold: &BTreeMap<String, f64>,
    x: &mut [f64],
) -> (String, StartInfo, Option<SpeedEstimate>) {
    match &opts.from {
        Some(prev) => {
            let hint = prev.get("f_r").copied().unwrap_or(opts.f_r_hint);
            let info = start_values(model, y, fs, hint, true, x);
            let mut from = prev.clone();
            from.retain(|k, _| !hold.contains_key(k));
            model.params.set_from_public(x, &from);
            (
                format!("previous fit (new parameters: {})", info.method),
                info,
                None,
            )
        }
        None => {
            let est = speed_estimate(model, y, fs, opts.f_r_hint);
            let info = start_values_from(model, y, fs, &est, opts.f_r_hint, opts.tach, x);
            (info.method.clone(), info, Some(est))
        }
    }
}

/// A speed profile's start from the speed track, unless a previous fit placed it on this
/// record; the note of a track not found.
fn profile(
    model: &mut Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    hold: &BTreeMap<String, f64>,
    x: &mut [f64],
) -> Option<String> {
    // A previous profile placed on another span (a diagnose refit on a short stretch, now on
    // the whole record) holds its last knot's speed past that span: placed again here.
    let t_rec = y.len() as f64 / fs;
    let placed_here = |p: &BTreeMap<String, f64>| {
        p.get("sp_span")
            .is_some_and(|&s| hold.contains_key("sp_span") || (s - t_rec).abs() <= 1e-6 * t_rec)
    };
    if let Some(prev) = opts.from.as_ref().filter(|p| placed_here(p)) {
        crate::fit::start::hold_knots_past(model, x);
        crate::fit::start::new_params_at_uniform_revolutions(model, y, fs, prev, x);
        return None;
    }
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
    profile_start(model, y, fs, hint, opts.tach_revs.as_deref(), &held, x).or_else(|| {
        Some("speed profile: no speed track found (no strong line, or the record is shorter than four frames): the profile starts flat".into())
    })
}

/// g_d start: the measured mesh lines (g_d·A_mH) against the reference A_mH, least squares.
fn g_d_start(model: &Model, opts: &FitOptions, info: &StartInfo, x: &mut [f64]) {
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
}

/// Speed drift measured before the fit (segment speeds): the start of `speed_drift`, or a
/// warning that a model without it sees smeared lines (returned). Also when a previous fit
/// gives the start but has no drift: the effect was just added.
fn drift(model: &Model, y: &[f64], fs: f64, opts: &FitOptions, x: &mut [f64]) -> Option<String> {
    if opts.from.as_ref().is_some_and(|p| p.contains_key("drift")) {
        return None;
    }
    let (drift, se, f0, segments) = measure_drift(model, y, fs, x[model.i_fr])?;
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
            None
        }
        None if significant && smear > 0.25 => Some(format!(
            "the record's lines are smeared: the shaft speed drifts by {drift:+.3e} Hz/s ({:+.3} % over {t_rec:.1} s, ±{se:.1e} Hz/s from {segments} segments); add speed_drift",
            100.0 * drift * t_rec / f0
        )),
        _ => None,
    }
}

/// Other starts the batch screen weighs against the first on the first window: the
/// spectrum's own speed when a tachometer or a previous fit gave it.
/// (Held parameters are already in x, and start_values leaves fixed ones alone.)
fn alt_start(
    model: &Model,
    y: &[f64],
    fs: f64,
    opts: &FitOptions,
    est_at_hint: Option<SpeedEstimate>,
    x: &[f64],
) -> Option<(Vec<f64>, String)> {
    if opts.screen.is_none() || !(opts.tach || opts.from.is_some()) {
        return None;
    }
    let mut xs = x.to_vec();
    let est = est_at_hint.unwrap_or_else(|| speed_estimate(model, y, fs, opts.f_r_hint));
    let info = start_values_from(model, y, fs, &est, opts.f_r_hint, false, &mut xs);
    g_d_start(model, opts, &info, &mut xs);
    if (xs[model.i_fr] - x[model.i_fr]).abs() > 1e-9 * x[model.i_fr] {
        Some((xs, format!("spectrum: {}", info.method)))
    } else {
        None
    }
}
