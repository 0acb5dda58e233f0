//! Stages 1–2 of the diagnosis: the residual's significant lines over its noise floor,
//! each named by its orders and matched against the signatures of the catalog effects the
//! model lacks (those the effects say may be tried: `needs_mesh`, `needs_reference`,
//! `diagnose_eligible`).

use crate::model::effects::{DiagnoseContext, SignatureKind};
use crate::model::{effect_by_name, SignatureFamily, CATALOG};
use crate::spectrum::{amplitude_spectrum, NoiseFloor, Window};

use super::*;

/// The residual lines of stage 2 and what later stages need of stage 1.
pub(crate) struct Lines {
    pub floor: NoiseFloor,
    /// Significance level of a line's power (the peaks' threshold).
    pub thr: f64,
    pub noise_rel: f64,
    /// Frequency tolerance of a match, Hz.
    pub tol: f64,
    /// Catalog effects the model lacks, and their signatures.
    pub cands: Vec<String>,
    pub cand_sigs: Vec<Vec<SignatureFamily>>,
    pub rlines: Vec<ResidualLine>,
    /// Where the speed varies: the residual at uniform revolutions, and its level.
    pub angle: Option<AngleLines>,
}

/// The angle domain of [`Lines`]: the view and the significance level there.
pub(crate) struct AngleLines {
    pub view: super::angle::AngleView,
    pub thr: f64,
}

impl Lines {
    /// The lines read in the record's spectrum (what the proposals, written in Hz, read).
    pub fn in_time(&self) -> Lines {
        Lines {
            floor: self.floor,
            thr: self.thr,
            noise_rel: self.noise_rel,
            tol: self.tol,
            cands: self.cands.clone(),
            cand_sigs: self.cand_sigs.clone(),
            rlines: self
                .rlines
                .iter()
                .filter(|l| l.domain == LineDomain::Time)
                .cloned()
                .collect(),
            angle: None,
        }
    }
}

/// Keep each component once, in the domain where it is sharper: a Hz peak inside the sweep
/// of an angle peak it does not outweigh by 25 % is that order's smear (and is dropped), an
/// angle peak inside the sweep of a Hz peak 25 % stronger is that clock's smear.
fn merge_domains(
    time: Vec<Peak>,
    angle: Vec<Peak>,
    view: &super::angle::AngleView,
    f_r: f64,
    tol: f64,
) -> Vec<(Peak, LineDomain)> {
    const SHARPER: f64 = 1.25;
    let smear_of = |h: &Peak, a: &Peak| view.overlaps(a.freq / f_r, h.freq, tol);
    let mut out: Vec<(Peak, LineDomain)> = Vec::new();
    for a in &angle {
        if !time
            .iter()
            .any(|h| smear_of(h, a) && h.amplitude > SHARPER * a.amplitude)
        {
            out.push((*a, LineDomain::Angle));
        }
    }
    for h in &time {
        if !angle
            .iter()
            .any(|a| smear_of(h, a) && SHARPER * a.amplitude >= h.amplitude)
        {
            out.push((*h, LineDomain::Time));
        }
    }
    out.sort_by(|a, b| b.0.power_ratio.total_cmp(&a.0.power_ratio));
    out
}

/// The catalog effects the model lacks that the diagnosis may try (their mesh and
/// reference needs met).
fn candidate_effects(b: &Base) -> Vec<String> {
    let (cfg, opts, model, has_mesh) = (b.cfg, b.opts, &b.model, b.has_mesh);
    CATALOG
        .iter()
        .filter(|e| !model.has(e))
        .filter(|e| {
            let Some(eff) = effect_by_name(e, cfg) else {
                return false;
            };
            if eff.needs_mesh() && !has_mesh {
                return false;
            }
            let has_reference = opts.fit.reference.is_some();
            (eff.needs_reference().is_none() || has_reference)
                && eff.diagnose_eligible(&DiagnoseContext {
                    has_mesh,
                    has_reference,
                })
        })
        .map(|e| e.to_string())
        .collect()
}

/// Stages 1 (residual lines) and 2 (names and signature matches).
pub(crate) fn residual_lines(b: &Base) -> Lines {
    let fs = b.fs;
    let cfg = b.cfg;
    let opts = b.opts;
    let model = &b.model;
    let res = &b.res[..];
    let n = b.n;
    let t_rec = b.t_rec;
    let f_r = b.f_r;
    let f_mesh = b.f_mesh;
    let z = b.z;
    let fmax = b.fmax;
    let var_y = b.var_y;
    // 1. residual lines
    let model_sigs: Vec<SignatureFamily> = model.signatures().into_iter().map(|s| s.1).collect();
    let model_lines = signature_freqs(&model_sigs, f_r, f_mesh, fmax);
    let tol = (2.0 / t_rec).max(1e-6 * f_r);
    let excl_hw = (4.0 / t_rec).min(0.25 * f_r);
    let (_spec, floor, thr, peaks) = find_peaks(
        amplitude_spectrum(res, fs, Window::Hann),
        opts.threshold,
        &model_lines,
        excl_hw,
        fmax,
        opts.max_lines,
    );
    let noise_rel = floor.variance * n as f64 / var_y;
    // 1b. a speed that sweeps the lines: the residual at uniform revolutions too
    let q_top = model_lines.iter().fold(0.0f64, |a, &f| a.max(f)) / f_r;
    let view = super::angle::angle_view(model, &b.x, fs, n, q_top);
    let (peaks, angle, tol) = match view {
        None => {
            let p = peaks.into_iter().map(|p| (p, LineDomain::Time)).collect();
            (p, None, tol)
        }
        Some(view) => {
            let sp = view.spectrum(res, fs);
            let t_v = sp.n as f64 / fs;
            let (_s, _f, thr_a, peaks_a) = find_peaks(
                sp,
                opts.threshold,
                &model_lines,
                (4.0 / t_v).min(0.25 * f_r),
                fmax,
                opts.max_lines,
            );
            let tol = tol.max((2.0 / t_v).max(1e-6 * f_r));
            let mut p = merge_domains(peaks, peaks_a, &view, f_r, tol);
            p.truncate(opts.max_lines);
            (p, Some(AngleLines { view, thr: thr_a }), tol)
        }
    };

    // 2. names and signature matches
    let cands = candidate_effects(b);
    let cand_sigs: Vec<Vec<SignatureFamily>> = cands
        .iter()
        .map(|e| {
            effect_by_name(e, cfg)
                .map(|x| x.signature(cfg))
                .unwrap_or_default()
        })
        .collect();
    let mut rlines = Vec::new();
    for (p, domain) in &peaks {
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
            domain: *domain,
        });
    }

    Lines {
        floor,
        thr,
        noise_rel,
        tol,
        cands,
        cand_sigs,
        rlines,
        angle,
    }
}
