//! Diagnosis of a fitted record ("close the loop", INTERFACE.md `diagnose`): where the
//! residual still has structure, which catalog effect the model lacks, and by how much
//! adding it lowers the error.
//!
//! 1. Residual r = data − model; its Hann spectrum; a robust noise floor (median of the bins
//!    away from the model's lines); local peaks above `threshold` × the mean noise bin power
//!    (raised where needed so that noise alone gives ~0.1 false peak over the band).
//! 2. Every peak is named by its orders (n f_r, m f_z ± k f_r, shifted mesh lines m f_z + δ,
//!    fractional orders of f_r) and matched against the signatures (MODEL.md §3) of the
//!    catalog effects the model lacks: line families m f_z + k f_r, or lines beside the
//!    model's own lines (smear: `speed_drift`; displaced mesh lines: `breakage_shift`).
//! 3. Each plausible effect (at most `max_candidates`, by matched residual power) is fitted:
//!    model + effect, started from the current fit (new parameters from the spectrum, the
//!    pulse angles from the residual folded on shaft angle). Ranked by ΔBIC; suggested only
//!    when ΔBIC < 0 (the effect pays for its parameters). A line counts as explained by an
//!    effect when its refit residual there is below the significance level (or ≤ 10 % of the
//!    power it had).
//! 4. Lines no suggested effect removes are `unexplained`; groups of them at one fractional
//!    order ± whole orders give a custom-family hint for a model file.

pub mod angle;
pub mod lines;

use std::collections::BTreeMap;
use std::f64::consts::TAU;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::fit::driver::{fit_samples, FitOptions, FitOutcome, FitResult};
use crate::fit::problem::RecordProblem;
use crate::model::effects::SignatureKind;
use crate::model::spec::{add_effect, parse_spec};
use crate::model::{effect_by_name, Model, ModelConfig, ModelError, SignatureFamily, CATALOG};
use crate::spectrum::{amplitude_spectrum, refine_line, Window};

pub use lines::{find_peaks, name_line, LineName, Peak};

/// Options of [`diagnose`].
#[derive(Debug, Clone)]
pub struct DiagnoseOptions {
    /// Significance: peak power over the mean noise bin power (raised for false alarms).
    pub threshold: f64,
    /// Most candidate effects fitted.
    pub max_candidates: usize,
    /// Base options of the candidate refits (`from` is set to the current fit).
    pub fit: FitOptions,
    /// Highest frequency searched for lines, Hz (default: Nyquist · 0.98).
    pub fmax: Option<f64>,
    /// Most residual lines analysed.
    pub max_lines: usize,
    /// Most unexplained lines reported.
    pub max_unexplained: usize,
    /// Fit every compatible catalog effect, whatever the evidence.
    pub try_all: bool,
    /// Record name for the JSON.
    pub record: String,
    /// Candidates are ranked on the first this many seconds (the winner is refitted on all).
    pub rank_seconds: f64,
    /// Where the candidate refits report their progress (default: nowhere).
    pub obs: crate::observe::Obs,
}

impl Default for DiagnoseOptions {
    fn default() -> Self {
        DiagnoseOptions {
            threshold: 6.0,
            max_candidates: 4,
            // refits start at the current fit: short windows, fewer iterations
            fit: FitOptions {
                windows: vec![],
                max_iter: 60,
                ..FitOptions::default()
            },
            fmax: None,
            max_lines: 1500,
            max_unexplained: 50,
            try_all: false,
            record: String::new(),
            rank_seconds: 6.4,
            obs: Default::default(),
        }
    }
}

/// One candidate effect, fitted.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Suggestion {
    pub effect: String,
    pub rel_error_after: f64,
    /// BIC(model + effect) − BIC(model); < 0: the effect pays for its parameters.
    pub delta_bic: f64,
    pub evidence: String,
    /// The spec with the effect added (for `--model`).
    #[serde(default)]
    pub spec: String,
    /// Residual lines matching the effect's signature / removed by its refit.
    #[serde(default)]
    pub lines_matched: usize,
    #[serde(default)]
    pub lines_explained: usize,
    #[serde(default)]
    pub params_added: usize,
    #[serde(default)]
    pub j_after: f64,
    #[serde(default)]
    pub seconds: f64,
    #[serde(default)]
    pub iterations: usize,
    /// ΔBIC on the ranking stretch (the first `rank_samples` samples; every candidate and
    /// the current model refitted there).
    #[serde(default)]
    pub delta_bic_rank: f64,
    #[serde(default)]
    pub rank_samples: usize,
    /// Refitted on the whole record (the winner; `delta_bic`, `rel_error_after` are then
    /// whole-record values; otherwise `delta_bic` is the ranking ΔBIC and the error is the
    /// short fit's residual over the whole record).
    #[serde(default)]
    pub full_refit: bool,
}

/// A residual line no suggested effect explains (INTERFACE.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Unexplained {
    pub freq_hz: f64,
    pub order_fr: f64,
    pub order_fz: f64,
    pub amplitude_pa: f64,
    #[serde(default)]
    pub name: String,
}

/// A significant residual line with its name and attribution.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResidualLine {
    pub freq_hz: f64,
    pub order_fr: f64,
    pub order_fz: f64,
    pub amplitude_pa: f64,
    /// Peak power over the mean noise bin power.
    pub snr: f64,
    pub name: String,
    pub kind: String,
    /// At one of the model's own lines (the model's line is not stationary or not fitted).
    pub at_model_line: bool,
    /// Catalog effects whose signature it matches.
    pub matches: Vec<String>,
    /// Suggested effect whose refit removes it.
    pub explained_by: Option<String>,
}

/// The diagnosis (INTERFACE.md `diagnose` JSON, extended).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Diagnosis {
    pub record: String,
    pub model: Vec<String>,
    pub rel_error: f64,
    /// Noise variance (spectral floor) over the record's variance: the best reachable error.
    pub noise_floor_rel: f64,
    /// Effects with ΔBIC < 0, best (most negative ΔBIC) first.
    pub suggestions: Vec<Suggestion>,
    pub unexplained: Vec<Unexplained>,
    /// One line for people.
    #[serde(default)]
    pub summary: String,
    /// Every candidate fitted (including ΔBIC ≥ 0), best first.
    #[serde(default)]
    pub tried: Vec<Suggestion>,
    /// Significant residual lines, strongest first.
    #[serde(default)]
    pub lines: Vec<ResidualLine>,
    /// Model-file `[[family]]` tables for groups of unexplained lines.
    #[serde(default)]
    pub family_hints: Vec<String>,
    #[serde(default)]
    pub bic: f64,
    /// The refits of the tried candidates (same order as `tried`).
    #[serde(skip)]
    pub refits: Vec<FitResult>,
}

/// Residual data − model of a fitted model (internal parameter vector x).
pub fn residual(model: &Model, x: &[f64], y: &[f64], fs: f64) -> Vec<f64> {
    let mut r = RecordProblem::new(model, y, fs).residuals(x);
    r.iter_mut().for_each(|v| *v = -*v);
    r
}

/// The model's parameter vector from a fit's public parameters.
pub fn x_from_fit(model: &Model, fit: &FitOutcome) -> Vec<f64> {
    if fit.x.len() == model.n_params() && fit.result.model == model.effect_names() {
        return fit.x.clone();
    }
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &fit.result.params);
    x
}

/// Mesh-line frequency of a fitted model: z f_r (+ √K_m with `breakage_shift`).
pub fn mesh_freq(model: &Model, x: &[f64]) -> f64 {
    let mut f = model.f_z(x);
    if model.has("breakage_shift") {
        if let Some(i) = model.params.index("k_m") {
            f += x[i].abs();
        }
    }
    f
}

/// Frequencies of every line of a model's line signatures (below `fmax`).
pub fn signature_freqs(sigs: &[SignatureFamily], f_r: f64, f_mesh: f64, fmax: f64) -> Vec<f64> {
    let mut v = Vec::new();
    for s in sigs {
        if s.kind != SignatureKind::Lines {
            continue;
        }
        for m in s.m_lo.max(0)..=s.m_hi {
            for k in s.k_lo..=s.k_hi {
                let f = m as f64 * f_mesh + k as f64 * f_r;
                if f > 0.0 && f < fmax {
                    v.push(f);
                }
            }
        }
    }
    v
}

/// Does frequency f fall on a line of the signature (within tol Hz)?
fn matches_lines(s: &SignatureFamily, f: f64, f_r: f64, f_mesh: f64, tol: f64) -> bool {
    for m in s.m_lo.max(0)..=s.m_hi {
        let k = ((f - m as f64 * f_mesh) / f_r).round();
        if k >= s.k_lo as f64
            && k <= s.k_hi as f64
            && (f - m as f64 * f_mesh - k * f_r).abs() <= tol
        {
            return true;
        }
    }
    false
}

fn sig_phrase(s: &[SignatureFamily]) -> String {
    let Some(s) = s.first() else {
        return "lines".into();
    };
    match s.kind {
        SignatureKind::Lines if s.m_hi == 0 => "n f_r".into(),
        SignatureKind::Lines if s.k_lo == 0 && s.k_hi == 0 => "m f_z".into(),
        SignatureKind::Lines => "m f_z ± k f_r".into(),
        SignatureKind::Smear => "the skirts of the model's lines".into(),
        SignatureKind::ShiftedMesh => "displaced mesh lines".into(),
        SignatureKind::Gain => "the mesh amplitudes".into(),
    }
}

/// Percent with 2 significant digits.
pub fn pct(v: f64) -> String {
    let p = v * 100.0;
    if p >= 10.0 {
        format!("{p:.0} %")
    } else if p >= 1.0 {
        format!("{p:.1} %")
    } else if p >= 0.1 {
        format!("{p:.2} %")
    } else {
        format!("{p:.3} %")
    }
}

/// Diagnose the fit `fit` of model `spec` (config `cfg`) to the record `y` (f_s `fs`).
pub fn diagnose(
    y: &[f64],
    fs: f64,
    spec: &str,
    cfg: &ModelConfig,
    fit: &FitOutcome,
    opts: &DiagnoseOptions,
) -> Result<Diagnosis, ModelError> {
    let model = parse_spec(spec, cfg)?;
    let x = x_from_fit(&model, fit);
    let n = y.len();
    let t_rec = n as f64 / fs;
    let f_r = x[model.i_fr];
    let has_mesh = model.has("mesh");
    let f_mesh = mesh_freq(&model, &x);
    let z = cfg.teeth;
    let fmax = opts.fmax.unwrap_or(0.49 * fs).min(0.49 * fs);
    let res = residual(&model, &x, y, fs);
    let mean = y.iter().sum::<f64>() / n.max(1) as f64;
    let var_y: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let j0: f64 = res.iter().map(|v| v * v).sum();
    let rel0 = j0 / var_y;
    let k0 = model.params.n_free();
    let bic0 = crate::fit::driver::bic(j0, n, k0);

    // 1. residual lines
    let model_sigs: Vec<SignatureFamily> = model.signatures().into_iter().map(|s| s.1).collect();
    let model_lines = signature_freqs(&model_sigs, f_r, f_mesh, fmax);
    let tol = (2.0 / t_rec).max(1e-6 * f_r);
    let excl_hw = (4.0 / t_rec).min(0.25 * f_r);
    let (_spec, floor, thr, peaks) = find_peaks(
        &res,
        fs,
        opts.threshold,
        &model_lines,
        excl_hw,
        fmax,
        opts.max_lines,
    );
    let noise_rel = floor.variance * n as f64 / var_y;

    // 2. names and signature matches
    let cands: Vec<String> = CATALOG
        .iter()
        .filter(|e| !model.has(e))
        .filter(|e| {
            let Some(eff) = effect_by_name(e, cfg) else {
                return false;
            };
            if eff.needs_mesh() && !has_mesh {
                return false;
            }
            match **e {
                "clearance_gain" => opts.fit.reference.is_some(),
                "mesh_high" => has_mesh && cfg.m_high > cfg.m,
                _ => true,
            }
        })
        .map(|e| e.to_string())
        .collect();
    let cand_sigs: Vec<Vec<SignatureFamily>> = cands
        .iter()
        .map(|e| {
            effect_by_name(e, cfg)
                .map(|x| x.signature(cfg))
                .unwrap_or_default()
        })
        .collect();
    let mut rlines = Vec::new();
    for p in &peaks {
        let nm = name_line(p.freq, f_r, f_mesh, z, tol);
        let at_model = model_lines.iter().any(|&f| (f - p.freq).abs() <= tol);
        let near_model = !at_model
            && model_lines
                .iter()
                .any(|&f| (f - p.freq).abs() < 0.3 * f_r && (f - p.freq).abs() > tol);
        let mut matches = Vec::new();
        for (e, sigs) in cands.iter().zip(&cand_sigs) {
            let hit = sigs.iter().any(|s| match s.kind {
                SignatureKind::Lines => !at_model && matches_lines(s, p.freq, f_r, f_mesh, tol),
                SignatureKind::Smear | SignatureKind::ShiftedMesh => at_model || near_model,
                SignatureKind::Gain => false,
            });
            if hit {
                matches.push(e.clone());
            }
        }
        rlines.push(ResidualLine {
            freq_hz: p.freq,
            order_fr: p.freq / f_r,
            order_fz: p.freq / f_mesh,
            amplitude_pa: p.amplitude,
            snr: p.power_ratio,
            name: nm.name,
            kind: nm.kind,
            at_model_line: at_model,
            matches,
            explained_by: None,
        });
    }

    // 3. candidates by matched residual power
    let mut scored: Vec<(String, f64, usize)> = cands
        .iter()
        .map(|e| {
            let (mut pw, mut cnt) = (0.0, 0);
            for l in rlines.iter().filter(|l| l.matches.contains(e)) {
                pw += l.amplitude_pa * l.amplitude_pa;
                cnt += 1;
            }
            (e.clone(), pw, cnt)
        })
        .filter(|(e, _, c)| opts.try_all || *c > 0 || (e == "clearance_gain"))
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    scored.truncate(
        opts.max_candidates
            .max(if opts.try_all { cands.len() } else { 0 }),
    );

    // 3a. displaced mesh lines: the mesh line against z × the speed of the rotational lines
    let shift =
        if model.has("mesh") && !model.has("breakage_shift") && model.params.index("f_z").is_none()
        {
            shift_evidence(&model, y, fs, f_r, cfg.teeth)
        } else {
            None
        };
    if let Some(sh) = &shift {
        if cands.iter().any(|c| c == "breakage_shift") {
            match scored.iter().position(|s| s.0 == "breakage_shift") {
                Some(i) => {
                    let e = scored.remove(i);
                    scored.insert(0, e);
                }
                None => scored.insert(0, ("breakage_shift".into(), 0.0, 0)),
            }
            scored.truncate(opts.max_candidates.max(1).max(if opts.try_all {
                cands.len()
            } else {
                0
            }));
        }
        dbg_log(&format!(
            "diagnose: shift evidence s0 = {:.5} Hz (f_r {:.6} → {:.6}, ±{:.1e})",
            sh.s0, f_r, sh.f_r, sh.sigma
        ));
    }

    // 3b. rank the candidates on the first `rank_seconds` (every BIC on the same samples:
    // the current model is refitted there too), then refit the winner on the whole record.
    let n_rank = ((opts.rank_seconds * fs) as usize).clamp(1, n);
    let short = n_rank < n;
    let yr = &y[..n_rank];
    let base_rank_bic = if short {
        let mut m0 = parse_spec(spec, cfg)?;
        let o0 = FitOptions {
            from: Some(fit.result.params.clone()),
            obs: Default::default(),
            windows: vec![],
            ..opts.fit.clone()
        };
        fit_samples(&mut m0, yr, fs, &o0).result.bic
    } else {
        bic0
    };
    let refits_done = std::sync::atomic::AtomicU64::new(0);
    opts.obs.begin("diagnose: candidate refits", scored.len() as u64);
    let ranked: Vec<Result<(String, usize, FitOutcome, Model), ModelError>> = scored
        .par_iter()
        .map(|(e, _, cnt)| {
            let spec2 = add_effect(spec, e);
            let mut m2 = parse_spec(&spec2, cfg)?;
            let mut from = fit.result.params.clone();
            let mut windows = vec![];
            if e == "breakage_shift" {
                // f_r and √K_m correlate at −0.9998: restart the lines from the spectrum
                // at the speed of the rotational lines, K_m from the mesh-line offset
                if let Some(sh) = &shift {
                    let mut xs = m2.defaults();
                    let _ = crate::fit::start::start_values(&m2, y, fs, sh.f_r, true, &mut xs);
                    for (k, v) in m2.params.to_public_map(&xs) {
                        if fresh_line_param(&k) {
                            from.insert(k, v);
                        }
                    }
                    from.insert("f_r".into(), sh.f_r);
                    from.insert("k_m".into(), sh.s0 * sh.s0);
                    windows = vec![0.1, 0.4, 1.6];
                }
            }
            start_hints(e, &model, &x, &res, y, fs, f_mesh, &mut from);
            let mut o2 = FitOptions {
                from: Some(from),
                obs: Default::default(),
                windows,
                ..opts.fit.clone()
            };
            if m2.params.index("phi").is_some()
                && model.params.index("phi").is_none()
                && !m2.has("mesh_am")
                && !m2.has("mesh_fm")
            {
                // φ only enters through θ − θ_b: exactly degenerate with θ_b, held at 0
                o2.hold.insert("phi".into(), 0.0);
            }
            let out = fit_samples(&mut m2, yr, fs, &o2);
            dbg_log(&format!(
                "diagnose: {e} on {:.1} s: rel {:.4e}, ΔBIC {:.1}, {} it, {:.1} s",
                n_rank as f64 / fs,
                out.result.rel_error,
                out.result.bic - base_rank_bic,
                out.result.iterations,
                out.result.seconds
            ));
            let done = refits_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            opts.obs.progress(done + 1);
            Ok((e.clone(), *cnt, out, m2))
        })
        .collect();
    opts.obs.end();
    let mut ranked = ranked.into_iter().collect::<Result<Vec<_>, _>>()?;
    ranked.sort_by(|a, b| a.2.result.bic.total_cmp(&b.2.result.bic));

    let noise = lines::hann_noise_amp2(floor.variance, n);
    let mut tried: Vec<(Suggestion, FitResult, Vec<f64>)> = Vec::new();
    let mut have_winner = false;
    for (e, cnt, out_r, mut m2) in ranked {
        let dbic_rank = out_r.result.bic - base_rank_bic;
        let (out, full) = if !short {
            (out_r, true)
        } else if !have_winner && dbic_rank < 0.0 {
            // the winner: refit on the whole record from its short-stretch fit
            let o2 = FitOptions {
                from: Some(out_r.result.params.clone()),
                obs: Default::default(),
                windows: vec![],
                hold: m2
                    .params
                    .specs
                    .iter()
                    .zip(&out_r.x)
                    .filter(|(s, _)| s.fixed)
                    .map(|(s, &v)| (s.name.clone(), s.to_public(v)))
                    .collect(),
                ..opts.fit.clone()
            };
            let mut o = fit_samples(&mut m2, y, fs, &o2);
            o.result.seconds += out_r.result.seconds;
            o.result.iterations += out_r.result.iterations;
            (o, true)
        } else {
            (out_r, false)
        };
        // residual of this fit over the whole record (the short fits extrapolated)
        let r2 = residual(&m2, &out.x, y, fs);
        let j_full: f64 = r2.iter().map(|v| v * v).sum();
        let sp2 = amplitude_spectrum(&r2, fs, Window::Hann);
        let mut expl = Vec::with_capacity(rlines.len());
        for l in &rlines {
            let before = (l.amplitude_pa * l.amplitude_pa).max(l.snr * noise);
            let after = sp2.amp_at(l.freq_hz).powi(2);
            expl.push(if after < thr || after <= 0.1 * before {
                1.0
            } else {
                0.0
            });
        }
        let n_expl = expl.iter().filter(|v| **v > 0.0).count();
        let dbic = if full {
            out.result.bic - bic0
        } else {
            dbic_rank
        };
        if full && dbic < 0.0 {
            have_winner = true;
        }
        let phrase = sig_phrase(&cand_sigs[cands.iter().position(|c| c == &e).unwrap()]);
        let mut evidence = format!("{cnt} residual lines at {phrase}; refit removes {n_expl}");
        if e == "breakage_shift" {
            if let Some(sh) = &shift {
                evidence += &format!(
                    "; mesh line {:.4} Hz vs z·f_r {:.4} Hz (rotational lines): offset {:.4} Hz",
                    sh.f_mesh,
                    sh.f_mesh - sh.s0,
                    sh.s0
                );
            }
        }
        let s = Suggestion {
            effect: e.clone(),
            rel_error_after: if full {
                out.result.rel_error
            } else {
                j_full / var_y
            },
            delta_bic: dbic,
            evidence,
            spec: add_effect(spec, &e),
            lines_matched: cnt,
            lines_explained: n_expl,
            params_added: out.result.n_free_params.saturating_sub(k0),
            j_after: if full { out.result.j } else { j_full },
            seconds: out.result.seconds,
            iterations: out.result.iterations,
            delta_bic_rank: dbic_rank,
            rank_samples: n_rank,
            full_refit: full,
        };
        tried.push((s, out.result, expl));
    }
    // the full-record refits first (their ΔBIC is on the whole record), then by ranking ΔBIC
    tried.sort_by(|a, b| {
        b.0.full_refit
            .cmp(&a.0.full_refit)
            .then(a.0.delta_bic_rank.total_cmp(&b.0.delta_bic_rank))
    });

    // 4. attribution and unexplained lines
    for (s, _, expl) in tried.iter().filter(|t| t.0.delta_bic < 0.0) {
        for (l, &e) in rlines.iter_mut().zip(expl) {
            if e > 0.0 && l.explained_by.is_none() {
                l.explained_by = Some(s.effect.clone());
            }
        }
    }
    let mut unexplained: Vec<Unexplained> = rlines
        .iter()
        .filter(|l| l.explained_by.is_none())
        .map(|l| Unexplained {
            freq_hz: l.freq_hz,
            order_fr: l.order_fr,
            order_fz: l.order_fz,
            amplitude_pa: l.amplitude_pa,
            name: l.name.clone(),
        })
        .collect();
    unexplained.sort_by(|a, b| b.amplitude_pa.total_cmp(&a.amplitude_pa));
    let family_hints = family_hints(&rlines, tol / f_r);
    unexplained.truncate(opts.max_unexplained);

    let suggestions: Vec<Suggestion> = tried
        .iter()
        .filter(|t| t.0.delta_bic < 0.0)
        .map(|t| t.0.clone())
        .collect();
    let summary = if let Some(b) = suggestions.first() {
        format!(
            "missing: {} — explains {} lines at {}; error {} → {}",
            b.effect,
            b.lines_explained,
            sig_phrase(
                &effect_by_name(&b.effect, cfg)
                    .map(|e| e.signature(cfg))
                    .unwrap_or_default()
            ),
            pct(rel0),
            pct(b.rel_error_after)
        )
    } else if !unexplained.is_empty() {
        let names: Vec<String> = unexplained.iter().take(5).map(|u| u.name.clone()).collect();
        format!(
            "no catalog effect pays for itself; {} unexplained residual lines ({}{}); error {} (noise floor {})",
            rlines.iter().filter(|l| l.explained_by.is_none()).count(),
            names.join(", "),
            if unexplained.len() > 5 { ", …" } else { "" },
            pct(rel0),
            pct(noise_rel)
        )
    } else {
        format!(
            "no missing effect: no residual line above the noise floor; error {} (noise floor {})",
            pct(rel0),
            pct(noise_rel)
        )
    };
    let (tried_s, refits): (Vec<Suggestion>, Vec<FitResult>) =
        tried.into_iter().map(|t| (t.0, t.1)).unzip();
    Ok(Diagnosis {
        record: opts.record.clone(),
        model: model.effect_names(),
        rel_error: rel0,
        noise_floor_rel: noise_rel,
        suggestions,
        unexplained,
        summary,
        tried: tried_s,
        lines: rlines,
        family_hints,
        bic: bic0,
        refits,
    })
}

/// Start values for an added effect that the spectrum cannot give (written into `from`).
#[allow(clippy::too_many_arguments)]
fn start_hints(
    effect: &str,
    model: &Model,
    x: &[f64],
    res: &[f64],
    y: &[f64],
    fs: f64,
    f_mesh: f64,
    from: &mut BTreeMap<String, f64>,
) {
    let n = res.len();
    const NB: usize = 256;
    match effect {
        "rev_pulse" => {
            let sa = angle::shaft_angle(model, x, fs, n);
            let f = angle::fold(res, &sa.rot_cyc, NB);
            if let Some((ang, peak, kappa)) = pulse_from_fold(&f) {
                let (mean, _) = crate::model::effects::pulse_mean(kappa);
                from.insert("theta_rp".into(), ang);
                from.insert("kappa_rp".into(), kappa);
                from.insert("a_rp".into(), peak / (1.0 - mean).max(0.05));
            }
        }
        "breakage_pulse" => {
            let sa = angle::shaft_angle(model, x, fs, n);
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
            let best = folds
                .iter()
                .max_by(|a, b| energy(&a.1).total_cmp(&energy(&b.1)));
            if let Some((_, fb)) = best {
                if let Some((ang, _, kappa)) = pulse_from_fold(fb) {
                    from.insert("theta_b".into(), crate::model::wrap_angle(ang));
                    from.insert("kappa_b".into(), kappa);
                    let (mean, _) = crate::model::effects::pulse_mean(kappa);
                    let shape: Vec<f64> = (0..NB)
                        .map(|i| {
                            (kappa * ((TAU * (i as f64 + 0.5) / NB as f64 - ang).cos() - 1.0)).exp()
                                - mean
                        })
                        .collect();
                    let ss: f64 = shape.iter().map(|v| v * v).sum();
                    let k_m = model
                        .params
                        .index("k_m")
                        .map(|i| model.params.specs[i].to_public(x[i]))
                        .filter(|v| *v > 0.0)
                        .unwrap_or(1.0);
                    for (m, f) in &folds {
                        let proj: f64 = f
                            .iter()
                            .zip(&shape)
                            .map(|(a, b)| if a.is_finite() { a * b } else { 0.0 })
                            .sum::<f64>()
                            / ss;
                        from.insert(format!("k_km{m}"), proj / k_m);
                    }
                }
            }
        }
        "speed_drift" => {
            // drift from the strongest mesh line's frequency in the two halves of the record
            let f_r = x[model.i_fr];
            let half = n / 2;
            if half > 16 {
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
                if let Some((m, _)) = best {
                    let fc = m * f_mesh;
                    let w = (4.0 / t_half).max(0.02 * f_r).min(0.4 * f_r);
                    let a = refine_line(&y[..half], fs, fc, w).freq;
                    let b = refine_line(&y[half..2 * half], fs, fc, w).freq;
                    let order = fc / f_r;
                    let drift = (b - a) / t_half / order;
                    if drift.is_finite() {
                        from.insert("drift".into(), drift);
                        // f_r at t = 0 for f_r(t) = f_r + drift t, matching the mean speed
                        from.insert("f_r".into(), f_r - drift * (n as f64 / fs) / 2.0);
                    }
                }
            }
        }
        _ => {}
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

/// `[[family]]` hints for groups (≥ 2) of unexplained fractional-order lines spaced by whole
/// orders of f_r.
fn family_hints(lines: &[ResidualLine], tol_order: f64) -> Vec<String> {
    let mut groups: Vec<(f64, Vec<f64>)> = Vec::new();
    for l in lines
        .iter()
        .filter(|l| l.explained_by.is_none() && l.kind == "fractional")
    {
        let fr = l.order_fr - l.order_fr.floor();
        match groups
            .iter_mut()
            .find(|g| ((g.0 - fr + 0.5).rem_euclid(1.0) - 0.5).abs() < 0.02_f64.max(tol_order))
        {
            Some(g) => g.1.push(l.order_fr),
            None => groups.push((fr, vec![l.order_fr])),
        }
    }
    let mut out = Vec::new();
    for (i, (fr, mut os)) in groups.into_iter().filter(|g| g.1.len() >= 2).enumerate() {
        os.sort_by(|a, b| a.total_cmp(b));
        let centre_n = os[os.len() / 2].floor();
        let centre = centre_n + fr;
        let ks: Vec<i64> = os.iter().map(|o| (o - centre).round() as i64).collect();
        let (klo, khi) = (*ks.iter().min().unwrap(), *ks.iter().max().unwrap());
        out.push(format!(
            "[[family]]\nname = \"family{}\"\nfreq = \"{}*f_r + k*f_r\"\nk = [{klo}, {khi}]\n",
            i + 1,
            lines::fmt_order(centre, tol_order.max(1e-3)),
        ));
    }
    out
}

fn dbg_log(s: &str) {
    if std::env::var_os("PULSEFIT_DEBUG").is_some() {
        eprintln!("{s}");
    }
}

/// Parameters the spectral start gives (restarted for `breakage_shift`).
fn fresh_line_param(k: &str) -> bool {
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
    dbg_log(&format!(
        "diagnose: rotational lines f_r {f_rot:.6} ± {s_fr:.1e} Hz, mesh line {:.5} Hz, offset {s0:.5} ± {sigma:.1e}",
        lm.freq
    ));
    (s0 > (0.5 / t).max(10.0 * sigma)).then_some(ShiftEvidence {
        f_r: f_rot,
        f_mesh: lm.freq,
        s0,
        sigma,
    })
}
