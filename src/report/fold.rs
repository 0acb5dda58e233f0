//! `fold.svg`: the residual folded on shaft angle, and the mesh-demodulated residual envelope
//! (in-phase part, per mesh order) folded on angle: a once-per-turn event is a bump at its
//! angle. The axis is the angle in rad (the unit of θ_b and φ), θ_rot = 2π·(shaft
//! revolutions since the record's start). The model's angle is θ = θ_rot + φ (Eq. 12), so an
//! effect at θ_b shows at θ_rot = θ_b − φ: that is marked, with the fitted model's own
//! envelope (the pulse the fit found) drawn over the residual's.

use std::f64::consts::TAU;
use std::path::Path;

use plotters::style::RGBColor;

use super::context::Ctx;
use super::plot::{draw_panels, Panel, Series, BLUE, GREEN, RED};
use super::units::signal_scale;
use super::{Out, ReportError};
use crate::diagnose::angle;

const NB: usize = 360;

/// The θ_b to mark: the fit's, else the best refit's among the diagnosis's candidates.
fn theta_b(c: &Ctx) -> Option<(f64, String)> {
    if let Some(t) = c.param("theta_b") {
        return Some((t, "fit".into()));
    }
    let d = c.inp.diagnosis?;
    d.tried.iter().zip(&d.refits).find_map(|(s, r)| {
        r.params
            .get("theta_b")
            .map(|t| (*t, format!("{} refit", s.effect)))
    })
}

/// A fold's largest deviation from its mean: (its angle in deg, the energy of the
/// deviations, its bin).
fn fold_peak(v: &[f64]) -> Option<(f64, f64, usize)> {
    let deg = |i: usize| (i as f64 + 0.5) * 360.0 / NB as f64;
    let m = v.iter().filter(|x| x.is_finite()).sum::<f64>() / v.len().max(1) as f64;
    let e: f64 = v
        .iter()
        .filter(|x| x.is_finite())
        .map(|x| (x - m) * (x - m))
        .sum();
    v.iter()
        .enumerate()
        .filter(|p| p.1.is_finite())
        .max_by(|a, b| (a.1 - m).abs().total_cmp(&(b.1 - m).abs()))
        .map(|(i, _)| (deg(i), e, i))
}

/// The envelope folds: per mesh order m (at most `max` of them, below Nyquist) the
/// residual's in-phase envelope folded on shaft angle; the model's own envelope of most
/// energy (mean removed: the fitted pulse); the residual envelopes' largest bump.
#[allow(clippy::type_complexity)]
fn envelope_folds(
    c: &Ctx,
    sa: &angle::ShaftAngle,
    max: usize,
) -> (
    Vec<(usize, Vec<f64>)>,
    Option<(usize, Vec<f64>, f64)>,
    Option<(f64, f64, usize)>,
) {
    let fs = c.inp.fs;
    let (model, x) = (&c.model, &c.x);
    let spec_r = angle::fft_real(&c.res);
    let spec_m = angle::fft_real(&c.yhat);
    let mut env_peak: Option<(f64, f64, usize)> = None;
    let fz = model.f_z(x);
    let mut folds: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut model_env: Option<(usize, Vec<f64>, f64)> = None;
    for mo in 1..=model.config.m_total() {
        let ph = &sa.carrier_phase[mo - 1];
        if ph.is_empty() || mo as f64 * c.f_mesh + 0.5 * fz > 0.5 * fs || folds.len() >= max {
            continue;
        }
        let (fc, bw) = (mo as f64 * c.f_mesh, 0.45 * fz.max(c.f_r));
        let re: Vec<f64> = angle::demodulate(&spec_r, fs, fc, bw, ph)
            .iter()
            .map(|c| c.re)
            .collect();
        let fo = angle::fold(&re, &sa.rot_cyc, NB);
        if let Some(p) = fold_peak(&fo) {
            if env_peak.is_none_or(|b| p.1 > b.1) {
                env_peak = Some(p);
            }
        }
        folds.push((mo, fo));
        // the model's own envelope on this carrier, mean removed: the fitted pulse
        let rm: Vec<f64> = angle::demodulate(&spec_m, fs, fc, bw, ph)
            .iter()
            .map(|c| c.re)
            .collect();
        let mut fm = angle::fold(&rm, &sa.rot_cyc, NB);
        let mean = fm.iter().filter(|v| v.is_finite()).sum::<f64>() / NB as f64;
        fm.iter_mut().for_each(|v| *v -= mean);
        let e: f64 = fm.iter().filter(|v| v.is_finite()).map(|v| v * v).sum();
        if model_env.as_ref().is_none_or(|b| e > b.2) {
            model_env = Some((mo, fm, e));
        }
    }
    (folds, model_env, env_peak)
}

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let inp = c.inp;
    let (fs, n) = (inp.fs, inp.y.len());
    let (model, x) = (&c.model, &c.x);
    let sa = angle::shaft_angle(model, x, fs, n);
    let fr_fold = angle::fold(&c.res, &sa.rot_cyc, NB);
    let ang = |i: usize| (i as f64 + 0.5) * TAU / NB as f64;
    let amax = fr_fold.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let sc = signal_scale(inp.unit, amax);
    let mut pf = Panel::new(
        "residual folded on shaft angle θ_rot = 2π·(shaft revolutions)",
        "shaft angle θ_rot [rad]",
        &format!("mean residual [{}]", sc.unit),
    );
    pf.series.push(Series {
        width: 2,
        ..Series::line(
            "residual",
            GREEN,
            fr_fold
                .iter()
                .enumerate()
                .map(|(i, v)| (ang(i), sc.show(*v)))
                .collect(),
        )
    });
    out.residual_peak_deg = fold_peak(&fr_fold).map(|p| p.0);
    let palette = [
        RED,
        BLUE,
        GREEN,
        RGBColor(160, 90, 0),
        RGBColor(130, 0, 160),
        RGBColor(0, 140, 160),
    ];
    let (folds, model_env, env_peak) = envelope_folds(c, &sa, palette.len());
    out.envelope_peak_deg = env_peak.map(|p| p.0);
    let emax = folds
        .iter()
        .flat_map(|f| f.1.iter())
        .chain(model_env.iter().flat_map(|m| m.1.iter()))
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let se = signal_scale(inp.unit, emax);
    let mut pe = Panel::new(
        "mesh-demodulated envelope (in phase with carrier m) folded on shaft angle",
        "shaft angle θ_rot [rad]",
        &format!("envelope [{}]", se.unit),
    );
    for (i, (mo, fo)) in folds.iter().enumerate() {
        pe.series.push(Series::line(
            &format!("residual, m = {mo}"),
            palette[i],
            fo.iter()
                .enumerate()
                .map(|(i, v)| (ang(i), se.show(*v)))
                .collect(),
        ));
    }
    // only a once-per-turn effect's envelope is "the pulse the fit found" (mesh_am's is a
    // slow modulation that would set the scale)
    let model_e = model_env.filter(|m| m.2 > 0.0 && c.param("theta_b").is_some());
    if let Some((mo, fm, _)) = &model_e {
        pe.series.push(Series {
            width: 3,
            ..Series::line(
                &format!("fitted model, m = {mo} (mean removed)"),
                RGBColor(0, 0, 0),
                fm.iter()
                    .enumerate()
                    .map(|(i, v)| (ang(i), se.show(*v)))
                    .collect(),
            )
        });
    }
    let note = mark_theta_b(c, env_peak, &mut pf, &mut pe);
    let f = dir.join("fold.svg");
    let mut panels = vec![pf];
    if !pe.series.is_empty() {
        panels.push(pe);
    }
    draw_panels(&f, (1200, 800), &panels)?;
    out.files.push(f);
    Ok(format!(
        "<h2>Residual on shaft angle</h2>\n<p class=note>{}</p>\n<img src=\"fold.svg\" alt=\"folded residual\">\n",
        super::html::esc(&note)
    ))
}

/// θ_b − φ marked on both panels (the fit's or a refit's θ_b, else the envelope's largest
/// bump), and the section's note saying how the angles relate.
fn mark_theta_b(
    c: &Ctx,
    env_peak: Option<(f64, f64, usize)>,
    pf: &mut Panel,
    pe: &mut Panel,
) -> String {
    let model = &c.model;
    let ang = |i: usize| (i as f64 + 0.5) * TAU / NB as f64;
    let phi = c.param("phi").unwrap_or(0.0);
    let tb = theta_b(c);
    let mut note = format!(
        "Angles in rad. θ_rot = 2π·(shaft revolutions since the record's start); the model's angle is θ = θ_rot + φ (Eq. 12, φ = {phi:.3} rad), so an effect at angle θ_b appears at θ_rot = θ_b − φ."
    );
    if let Some((t, from)) = &tb {
        let at = (t - phi).rem_euclid(TAU);
        let l = format!("θ_b − φ = {at:.3} rad: θ_b = {t:.3} rad ({from}), φ = {phi:.3} rad");
        pf.marks.push((at, RGBColor(200, 0, 120), l.clone()));
        pe.marks.push((at, RGBColor(200, 0, 120), l));
        note.push_str(&format!(
            " Marked: θ_b − φ = {at:.3} rad (θ_b = {t:.3} rad, {from})."
        ));
    } else if let Some((d, _, i)) = env_peak {
        let at = ang(i);
        let l = format!(
            "θ_b ≈ bump + φ = {:.3} rad: envelope bump at θ_rot = {at:.3} rad",
            (at + phi).rem_euclid(TAU)
        );
        pe.marks.push((at, RGBColor(200, 0, 120), l));
        note.push_str(&format!(
            " No θ_b in the fit: marked is the envelope's largest deviation ({d:.0}° = {at:.3} rad); a once-per-turn effect there would have θ_b ≈ {:.3} rad.",
            (at + phi).rem_euclid(TAU)
        ));
    }
    if model.has("breakage_shift") && !model.has("breakage_pulse") {
        note.push_str(" Only breakage_shift is fitted: the tooth is modelled as a shift of the mesh frequency; the residual's envelope bump (what the shift leaves) is read on θ_rot, so it sits near θ_b − φ, not at θ_b.");
    }
    note
}
