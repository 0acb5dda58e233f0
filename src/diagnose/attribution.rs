//! Stage 4 of the diagnosis: which suggested effect explains each residual line, the lines
//! nothing explains (and custom-family hints for them), and the summary.

use crate::fit::driver::FitResult;
use crate::model::effect_by_name;

use super::peaks::Lines;
use super::ranking::Tried;
use super::*;

/// Stage 4: attribution, unexplained lines and the diagnosis.
pub(crate) fn attribute(b: &Base, l: Lines, tried: Tried) -> Diagnosis {
    let cfg = b.cfg;
    let opts = b.opts;
    let model = &b.model;
    let f_r = b.f_r;
    let rel0 = b.rel0;
    let bic0 = b.bic0;
    let (tol, noise_rel, mut rlines) = (l.tol, l.noise_rel, l.rlines);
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
            domain: l.domain,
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
    let summary = if let Some(b) = suggestions.first().filter(|s| s.proposal.is_some()) {
        let p = b.proposal.as_ref().unwrap();
        format!(
            "missing, not in the catalog: {} — {}; explains {} lines; error {} → {}; model file {}",
            b.effect,
            p.belief,
            b.lines_explained,
            pct(rel0),
            pct(b.rel_error_after),
            p.file
        )
    } else if let Some(b) = suggestions.first() {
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
    Diagnosis {
        schema_version: SCHEMA_VERSION,
        record: opts.record.clone(),
        unit: opts.unit.clone(),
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
        nameplate: None,
    }
}

/// `[[family]]` hints for groups (≥ 2) of unexplained fractional-order lines spaced by whole
/// orders of f_r.
pub(crate) fn family_hints(lines: &[ResidualLine], tol_order: f64) -> Vec<String> {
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
