//! Stage 3 of the diagnosis: the candidate effects by the residual power their signatures
//! match (the shift evidence of displaced mesh lines first), and the record's estimates an
//! added effect's trial start reads (`Effect::trial_start`: the effect names its values).

use std::collections::BTreeMap;

use crate::model::effects::{effect_by_name, mesh_shift_param, SignatureKind, TrialRecord};
use crate::model::Model;
use crate::spectrum::{amplitude_spectrum, Window};

use super::peaks::Lines;
use super::*;

/// A candidate: (effect, matched residual power, matched lines).
pub(crate) type Scored = Vec<(String, f64, usize)>;

/// The error above the noise floor, × it, at which a diagnosis whose candidates all failed
/// to pay looks again at the lines on the model's own lines ([`second_look`]).
pub const SECOND_LOOK_OVER_FLOOR: f64 = 1.10;

/// Stage 3c: when nothing the first candidates gave pays, the error is above
/// [`SECOND_LOOK_OVER_FLOOR`] × the floor and residual lines sit on the model's own lines,
/// the effects whose line families hold those lines (not tried yet) are the next candidates.
/// A residual line on a model line matches no family at first (a biased f_r leaves one at
/// every line, and every family would match it), so `mesh_fm`, whose sidebands m f_z ± k f_r
/// sit on `mesh_am`'s, was never tried once `mesh_am` was in the model.
pub(crate) fn second_look(b: &Base, l: &Lines, tried: &[String], pays: bool) -> Scored {
    if pays || b.rel0 <= SECOND_LOOK_OVER_FLOOR * l.noise_rel {
        return Vec::new();
    }
    let mut scored: Scored = l
        .cands
        .iter()
        .zip(&l.cand_sigs)
        .filter(|(e, _)| !tried.contains(e))
        .filter_map(|(e, sigs)| {
            let (pw, cnt) = matched(l, |r| {
                r.at_model_line
                    && sigs.iter().any(|s| {
                        s.kind == SignatureKind::Lines
                            && matches_lines(s, r.freq_hz, b.f_r, b.f_mesh, l.tol)
                    })
            });
            (cnt > 0).then(|| (e.clone(), pw, cnt))
        })
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    scored.truncate(b.opts.max_candidates);
    scored
}

/// The residual power (Pa²) and count of the residual lines `on` accepts.
fn matched(l: &Lines, on: impl Fn(&ResidualLine) -> bool) -> (f64, usize) {
    l.rlines
        .iter()
        .filter(|r| on(r))
        .fold((0.0, 0), |(pw, n), r| {
            (pw + r.amplitude_pa * r.amplitude_pa, n + 1)
        })
}

/// Stage 3: the candidates to refit, and the evidence of displaced mesh lines.
pub(crate) fn candidates(b: &Base, l: &Lines) -> (Scored, Option<ShiftEvidence>) {
    let y = b.y;
    let fs = b.fs;
    let cfg = b.cfg;
    let opts = b.opts;
    let model = &b.model;
    let f_r = b.f_r;
    let cands = &l.cands;
    // a speed that varies smears every line the model does not carry over more than the
    // match tolerance: the names say nothing then, every candidate is tried
    let try_all = opts.try_all || smeared_speed(b, l.tol);
    // 3. candidates by matched residual power; a gain adds no lines, so no residual line
    // can match it: it is tried on its own (its evidence is the refit)
    let mut scored: Vec<(String, f64, usize)> = cands
        .iter()
        .zip(&l.cand_sigs)
        .map(|(e, sigs)| {
            let (pw, cnt) = matched(l, |r| r.matches.contains(e));
            let gain = sigs.iter().any(|s| s.kind == SignatureKind::Gain);
            (e.clone(), pw, cnt, gain)
        })
        .filter(|(_, _, c, gain)| try_all || *c > 0 || *gain)
        .map(|(e, pw, cnt, _)| (e, pw, cnt))
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    scored.truncate(
        opts.max_candidates
            .max(if try_all { cands.len() } else { 0 }),
    );

    // 3a. displaced mesh lines: the mesh line against z × the speed of the rotational lines
    // (unless the model already moves its mesh lines); the candidate whose signature is
    // displaced mesh lines goes first
    let shift = if model.has("mesh")
        && mesh_shift_param(&model.effects).is_none()
        && model.params.index("f_z").is_none()
    {
        shift_evidence(&model, y, fs, f_r, cfg.teeth)
    } else {
        None
    };
    if let Some(sh) = &shift {
        if let Some(se) = shift_candidate(l) {
            match scored.iter().position(|s| &s.0 == se) {
                Some(i) => {
                    let e = scored.remove(i);
                    scored.insert(0, e);
                }
                None => scored.insert(0, (se.clone(), 0.0, 0)),
            }
            scored.truncate(
                opts.max_candidates
                    .max(1)
                    .max(if try_all { cands.len() } else { 0 }),
            );
        }
        dbg_log(b, || {
            format!(
                "diagnose: shift evidence s0 = {:.5} Hz (f_r {:.6} → {:.6}, mesh line {:.5} Hz, ±{:.1e})",
                sh.s0, f_r, sh.f_r, sh.f_mesh, sh.sigma
            )
        });
    }

    (scored, shift)
}

/// Does the model's shaft speed move over the record by more than the match tolerance at
/// its highest mesh carrier (a run-up, a slow-down, a strong fluctuation the model carries)?
/// The residual's lines are then smeared, named at no fixed frequency: a run-up's mesh AM
/// sidebands matched no signature, and only breakage_pulse and mesh_fm were tried.
fn smeared_speed(b: &Base, tol: f64) -> bool {
    let Some(span) = speed_span(b) else {
        return false;
    };
    let top_order = if b.has_mesh {
        (b.model.config.m_total().max(1) * b.z.max(1) as usize) as f64
    } else {
        b.model.config.nl.max(1) as f64
    };
    (span.hi - span.lo) * top_order > tol
}

/// The model's shaft speed over the record: its lowest and highest, Hz, and whether it only
/// rises or only falls (a sweep: a run-up, a slow-down, a drift).
pub(crate) struct SpeedSpan {
    pub lo: f64,
    pub hi: f64,
    pub monotonic: bool,
}

/// The model's [`SpeedSpan`] from its unreduced revolutions (mean speeds over 16
/// stretches); None when no effect warps the shaft angle.
pub(crate) fn speed_span(b: &Base) -> Option<SpeedSpan> {
    const CHUNKS: usize = 16;
    let t: Vec<f64> = (0..=CHUNKS)
        .map(|i| i as f64 * b.t_rec / CHUNKS as f64)
        .collect();
    let rev = b.model.revolutions(&b.x, &t)?;
    let dt = b.t_rec / CHUNKS as f64;
    let speeds: Vec<f64> = rev.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
    let lo = speeds.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = speeds.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // one way within 1e-3 of the sweep: a fitted run-up that wiggles by a hair at a knot
    // still sweeps (its skirts stay the model's); a fluctuation reverses by its whole swing
    let slack = 1e-3 * (hi - lo);
    let steps = || speeds.windows(2).map(|w| w[1] - w[0]);
    Some(SpeedSpan {
        lo,
        hi,
        monotonic: steps().all(|d| d >= -slack) || steps().all(|d| d <= slack),
    })
}

/// The candidate whose signature is displaced mesh lines (`breakage_shift`), if any.
pub(crate) fn shift_candidate(l: &Lines) -> Option<&String> {
    l.cands
        .iter()
        .zip(&l.cand_sigs)
        .find(|(_, sigs)| sigs.iter().any(|s| s.kind == SignatureKind::ShiftedMesh))
        .map(|(e, _)| e)
}

/// Start values for an added effect that the spectrum cannot give (written into `from`):
/// the effect's [`crate::model::Effect::trial_start`] from the record's estimates.
#[allow(clippy::too_many_arguments)]
pub(crate) fn start_hints(
    effect: &str,
    model: &Model,
    x: &[f64],
    res: &[f64],
    y: &[f64],
    fs: f64,
    f_mesh: f64,
    shift: Option<&ShiftEvidence>,
    from: &mut BTreeMap<String, f64>,
) {
    let Some(eff) = effect_by_name(effect, &model.config) else {
        return;
    };
    let rec = Trial {
        model,
        x,
        res,
        y,
        fs,
        f_mesh,
        shift,
    };
    eff.trial_start(&rec, &mut |k, v| {
        from.insert(k.to_string(), v);
    });
}

/// Bins of a fold over one revolution.
const NB: usize = 256;

/// The record and the current fit, as a trial start reads them.
struct Trial<'a> {
    model: &'a Model,
    x: &'a [f64],
    res: &'a [f64],
    y: &'a [f64],
    fs: f64,
    f_mesh: f64,
    shift: Option<&'a ShiftEvidence>,
}

impl TrialRecord for Trial<'_> {
    fn revolution_pulse(&self) -> Option<(f64, f64, f64)> {
        let sa = angle::shaft_angle(self.model, self.x, self.fs, self.res.len());
        let f = angle::fold(self.res, &sa.rot_cyc, NB);
        pulse_from_fold(&f)
    }

    fn carrier_pulse(&self) -> Option<(f64, f64, Vec<(usize, f64)>)> {
        let (model, x, res, fs, f_mesh) = (self.model, self.x, self.res, self.fs, self.f_mesh);
        let sa = angle::shaft_angle(model, x, fs, res.len());
        let spec = angle::fft_real(res);
        let f_r = x[model.i_fr];
        let mut folds = Vec::new();
        for m in 1..=model.config.m {
            let ph = &sa.carrier_phase[m - 1];
            if ph.is_empty() || m as f64 * f_mesh + 0.5 * model.f_z(x) > 0.5 * fs {
                continue;
            }
            let d = angle::demodulate(
                &spec,
                fs,
                m as f64 * f_mesh,
                0.45 * model.f_z(x).max(f_r),
                ph,
            );
            let re: Vec<f64> = d.iter().map(|c| c.re).collect();
            // fold on θ = 2π rot_cyc + φ (the angle θ_b is defined on)
            let cyc: Vec<f64> = sa.theta.iter().map(|t| (t / TAU).rem_euclid(1.0)).collect();
            folds.push((m, angle::fold(&re, &cyc, NB)));
        }
        // the order with the strongest folded envelope gives the pulse angle and width
        let (_, fb) = folds
            .iter()
            .max_by(|a, b| energy(&a.1).total_cmp(&energy(&b.1)))?;
        let (ang, _, kappa) = pulse_from_fold(fb)?;
        let (mean, _) = crate::model::effects::pulse_mean(kappa);
        let shape: Vec<f64> = (0..NB)
            .map(|i| {
                crate::model::shared::pulse_value(
                    kappa,
                    mean,
                    TAU * (i as f64 + 0.5) / NB as f64 - ang,
                )
            })
            .collect();
        let ss: f64 = shape.iter().map(|v| v * v).sum();
        let proj = folds
            .iter()
            .map(|(m, f)| {
                let p = f
                    .iter()
                    .zip(&shape)
                    .map(|(a, b)| if a.is_finite() { a * b } else { 0.0 })
                    .sum::<f64>()
                    / ss;
                (*m, p)
            })
            .collect();
        Some((crate::model::wrap_angle(ang), kappa, proj))
    }

    fn mesh_line_drift(&self) -> Option<(f64, f64)> {
        // drift from the strongest mesh line's frequency in the two halves of the record
        let (model, x, y, fs, f_mesh) = (self.model, self.x, self.y, self.fs, self.f_mesh);
        let n = self.res.len();
        let f_r = x[model.i_fr];
        let half = n / 2;
        if half <= 16 {
            return None;
        }
        let t_half = half as f64 / fs;
        let mut best: Option<(f64, f64)> = None;
        for m in 1..=model.config.m {
            let fc = m as f64 * f_mesh;
            if fc > 0.45 * fs {
                continue;
            }
            if let Some(i) = model.params.index(&format!("a_h{m}")) {
                let a = x[i].abs();
                if best.is_none_or(|b| a > b.1) {
                    best = Some((m as f64, a));
                }
            }
        }
        let (m, _) = best?;
        let fc = m * f_mesh;
        let w = (4.0 / t_half).max(0.02 * f_r).min(0.4 * f_r);
        let a = refine_line(&y[..half], fs, fc, w).freq;
        let b = refine_line(&y[half..2 * half], fs, fc, w).freq;
        let order = fc / f_r;
        let drift = (b - a) / t_half / order;
        // f_r at t = 0 for f_r(t) = f_r + drift t, matching the mean speed
        drift
            .is_finite()
            .then(|| (drift, f_r - drift * (n as f64 / fs) / 2.0))
    }

    fn mesh_shift(&self) -> Option<f64> {
        self.shift.map(|sh| sh.s0)
    }

    fn current(&self, name: &str) -> Option<f64> {
        let p = &self.model.params;
        p.index(name).map(|i| p.specs[i].to_public(self.x[i]))
    }
}

fn energy(v: &[f64]) -> f64 {
    let m = v.iter().filter(|x| x.is_finite()).sum::<f64>() / v.len().max(1) as f64;
    v.iter()
        .filter(|x| x.is_finite())
        .map(|x| (x - m) * (x - m))
        .sum()
}

/// From a folded curve (NB bins over one revolution): the angle of its largest deviation
/// (rad, bin centre), the signed deviation, and a von Mises width κ from its half width.
fn pulse_from_fold(f: &[f64]) -> Option<(f64, f64, f64)> {
    let nb = f.len();
    let vals: Vec<f64> = f
        .iter()
        .map(|v| if v.is_finite() { *v } else { 0.0 })
        .collect();
    let mean = vals.iter().sum::<f64>() / nb as f64;
    let d: Vec<f64> = vals.iter().map(|v| v - mean).collect();
    let (imax, &vmax) = d
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    if vmax == 0.0 {
        return None;
    }
    let base = d
        .iter()
        .map(|v| v * vmax.signum())
        .fold(f64::INFINITY, f64::min);
    let half = 0.5 * (vmax.abs() + base);
    let mut w = 0usize;
    while w < nb / 2 && d[(imax + w) % nb] * vmax.signum() > half {
        w += 1;
    }
    let mut wl = 0usize;
    while wl < nb / 2 && d[(imax + nb - wl) % nb] * vmax.signum() > half {
        wl += 1;
    }
    let hw = (0.5 * (w + wl) as f64).max(0.5) * TAU / nb as f64;
    // exp(κ(cos x − 1)) falls to half at 1 − cos x = ln 2 / κ
    let kappa = (std::f64::consts::LN_2 / (1.0 - hw.cos()).max(1e-9)).clamp(1.0, 400.0);
    Some((TAU * (imax as f64 + 0.5) / nb as f64, vmax, kappa))
}

/// A line of the diagnosis' trace, to its options' observer.
pub(crate) fn dbg_log(b: &Base, line: impl FnOnce() -> String) {
    b.opts
        .obs
        .trace_with(crate::observe::Trace::Diagnosis, line);
}

/// Parameters the spectral start gives (restarted for `breakage_shift`).
pub(crate) fn fresh_line_param(k: &str) -> bool {
    ["a_l", "psi", "a_h", "zeta", "am", "beta"].iter().any(|p| {
        k.strip_prefix(p)
            .is_some_and(|r| !r.is_empty() && r.bytes().all(|b| b.is_ascii_digit()))
    }) || k == "phi"
        || k == "c0"
}

/// Evidence of displaced mesh lines (MODEL.md §3 `breakage_shift`).
#[derive(Debug, Clone, Copy)]
pub struct ShiftEvidence {
    /// Shaft speed from the rotational lines, Hz.
    pub f_r: f64,
    /// Refined first mesh line, Hz.
    pub f_mesh: f64,
    /// s0 = f_mesh − z f_r, Hz (√K_m start).
    pub s0: f64,
    /// Its standard error (line-frequency Cramér–Rao bound), Hz.
    pub sigma: f64,
}

/// Speed from the rotational lines (refined one by one, weighted by n² A²) and the first
/// mesh line refined: the mesh line displaced from z f_r by more than the resolution and
/// the noise ⇒ `Some` (only a positive offset: s = √K_m ≥ 0).
pub fn shift_evidence(
    model: &Model,
    y: &[f64],
    fs: f64,
    f_r: f64,
    z: u32,
) -> Option<ShiftEvidence> {
    let n = y.len();
    let t = n as f64 / fs;
    let zf = z as f64;
    if n < 64 || zf <= 0.0 {
        return None;
    }
    // noise from the residual-free part is unknown here: σ² from a robust spectrum floor
    let sp = amplitude_spectrum(y, fs, Window::Hann);
    let mut a2: Vec<f64> = sp.amp.iter().map(|a| a * a).collect();
    a2.sort_by(|a, b| a.total_cmp(b));
    let med = a2[a2.len() / 2] / std::f64::consts::LN_2;
    let sigma2 = med * n as f64 / 6.0;
    let crb = |amp: f64| -> f64 {
        // σ_f of a sinusoid's frequency (Cramér–Rao), Hz
        fs / TAU * (24.0 * sigma2 / (amp * amp * (n as f64).powi(3))).sqrt()
    };
    let nl = if model.has("rotation") {
        model.config.nl
    } else {
        0
    };
    let hw = (0.45 * f_r / zf).max(2.0 / t).min(0.3 * f_r);
    let (mut wsum, mut fsum, mut vsum) = (0.0, 0.0, 0.0);
    let mut fr_est = f_r;
    for k in 1..=nl {
        let kf = k as f64;
        if kf * f_r > 0.45 * fs {
            break;
        }
        // search around k × the current estimate (tightening as orders accumulate)
        let l = refine_line(y, fs, kf * fr_est, hw);
        if !(l.amplitude > 0.0) {
            continue;
        }
        let sf = crb(l.amplitude) / kf;
        if !sf.is_finite() || sf <= 0.0 {
            continue;
        }
        let snr = l.amplitude * l.amplitude / (6.0 * sigma2 / n as f64);
        if snr < 30.0 {
            continue;
        }
        let w = 1.0 / (sf * sf);
        wsum += w;
        fsum += w * l.freq / kf;
        vsum += 1.0;
        fr_est = fsum / wsum;
    }
    if vsum < 1.0 {
        return None;
    }
    let f_rot = fsum / wsum;
    let s_fr = (1.0 / wsum).sqrt();
    let fm0 = zf * f_rot;
    let lm = refine_line(y, fs, fm0, (0.45 * f_r).min(2.0_f64.max(4.0 / t)));
    if !(lm.amplitude > 0.0) {
        return None;
    }
    let s0 = lm.freq - fm0;
    let sigma = (crb(lm.amplitude).powi(2) + (zf * s_fr).powi(2)).sqrt();
    (s0 > (0.5 / t).max(10.0 * sigma)).then_some(ShiftEvidence {
        f_r: f_rot,
        f_mesh: lm.freq,
        s0,
        sigma,
    })
}
