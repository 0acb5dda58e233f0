//! The error budget: where J = Σ r² sits in frequency (exact Parseval split of the residual's
//! unpadded periodogram) — each low rotational order, each mesh order and its sidebands,
//! and the broadband rest — and how far each band is above the noise floor; and its report
//! section: `budget.svg` (each bar labelled by its band) and the table with the catalogue
//! effects whose lines fall in each band.

use serde::{Deserialize, Serialize};

use std::path::Path;

use super::context::Ctx;
use super::plot::{draw_bars, Bar};
use super::{Out, ReportError};
use crate::diagnose::pct;
use crate::model::effects::{effect_by_name, SignatureFamily, SignatureKind, CATALOG};
use crate::spectrum::fft_real;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BudgetBand {
    /// e.g. "rotational 3", "mesh 2", "mesh 2 sidebands", "mesh > 10", "broadband".
    pub band: String,
    /// Residual energy in the band (unit²·samples, part of J).
    pub j: f64,
    /// j / J.
    pub share: f64,
    /// j over the white-noise energy expected in the band's bins.
    pub over_noise: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorBudget {
    pub j: f64,
    pub rel_error: f64,
    /// Noise variance over signal variance.
    pub noise_floor_rel: f64,
    /// J over the noise energy n σ² (1 = at the noise floor).
    pub over_noise: f64,
    /// Half width of the line bands, Hz.
    pub line_half_width_hz: f64,
    pub bands: Vec<BudgetBand>,
}

/// Rotational orders listed one by one (the rest are "rotational > 12").
const N_ROT_SHOW: i64 = 12;

/// The line band of bin `i` at frequency f (None: broadband): mesh order m and its
/// sidebands m f_mesh + k f_r (|k| ≤ z/2) within ±hw, else rotational order r within ±hw.
#[allow(clippy::too_many_arguments)]
fn band_of(
    i: usize,
    f: f64,
    f_r: f64,
    f_mesh: f64,
    half: i64,
    hw: f64,
    m_show: usize,
) -> Option<String> {
    let m = (f / f_mesh).round() as i64;
    let k = if m >= 1 {
        ((f - m as f64 * f_mesh) / f_r).round() as i64
    } else {
        0
    };
    if i > 0 && m >= 1 && k.abs() <= half && (f - m as f64 * f_mesh - k as f64 * f_r).abs() <= hw {
        Some(if m as usize > m_show {
            format!("mesh > {m_show}")
        } else if k == 0 {
            format!("mesh {m}")
        } else {
            format!("mesh {m} sidebands")
        })
    } else {
        let r = (f / f_r).round() as i64;
        (i > 0 && r >= 1 && (f - r as f64 * f_r).abs() <= hw).then(|| {
            if r <= N_ROT_SHOW {
                format!("rotational {r}")
            } else {
                format!("rotational > {N_ROT_SHOW}")
            }
        })
    }
}

/// A band's place in frequency order, broadband last.
fn band_key(s: &str) -> (i64, i64, i64) {
    let num = |s: &str| {
        s.split_whitespace()
            .find_map(|w| w.parse::<i64>().ok())
            .unwrap_or(0)
    };
    if s.starts_with("rotational >") {
        (1, 0, 0)
    } else if s.starts_with("rotational") {
        (0, num(s), 0)
    } else if s.starts_with("mesh >") {
        (3, 0, 0)
    } else if s.starts_with("mesh") {
        (2, num(s), s.contains("sidebands") as i64)
    } else {
        (4, 0, 0)
    }
}

/// Split J of residual `res` into bands. f_mesh the mesh-line frequency, z teeth, orders
/// m ≤ `m_show` listed one by one, `noise_var` the noise variance (unit²), `var_y` the
/// record's Σ (y − ȳ)².
#[allow(clippy::too_many_arguments)]
pub fn error_budget(
    res: &[f64],
    fs: f64,
    f_r: f64,
    f_mesh: f64,
    z: u32,
    m_show: usize,
    noise_var: f64,
    var_y: f64,
) -> ErrorBudget {
    let n = res.len();
    let spec = fft_real(res);
    let df = fs / n as f64;
    let t = n as f64 / fs;
    let hw = (3.0 / t).max(df).min(0.25 * f_r);
    let half = (z as i64) / 2;
    let mut names: Vec<String> = Vec::new();
    let mut e: Vec<f64> = Vec::new();
    let mut bins: Vec<usize> = Vec::new();
    let idx =
        |name: String, names: &mut Vec<String>, e: &mut Vec<f64>, bins: &mut Vec<usize>| -> usize {
            match names.iter().position(|x| *x == name) {
                Some(i) => i,
                None => {
                    names.push(name);
                    e.push(0.0);
                    bins.push(0);
                    names.len() - 1
                }
            }
        };
    let bb = idx("broadband".into(), &mut names, &mut e, &mut bins);
    let jtot: f64 = res.iter().map(|v| v * v).sum();
    for (i, c) in spec.iter().enumerate().take(n / 2 + 1) {
        let w = if i == 0 || (n % 2 == 0 && i == n / 2) {
            1.0
        } else {
            2.0
        };
        let en = w * c.norm_sqr() / n as f64;
        let f = i as f64 * df;
        let band = match band_of(i, f, f_r, f_mesh, half, hw, m_show) {
            Some(name) => idx(name, &mut names, &mut e, &mut bins),
            None => bb,
        };
        e[band] += en;
        bins[band] += 1;
    }
    let nb_total = (n / 2 + 1) as f64;
    let noise_j = noise_var * n as f64;
    let mut bands: Vec<BudgetBand> = names
        .into_iter()
        .zip(e.iter().zip(&bins))
        .map(|(band, (&j, &b))| BudgetBand {
            band,
            j,
            share: j / jtot,
            over_noise: j / (noise_j * b as f64 / nb_total).max(1e-300),
        })
        .collect();
    // lines in frequency order, broadband last
    bands.sort_by_key(|b| band_key(&b.band));
    ErrorBudget {
        j: jtot,
        rel_error: jtot / var_y,
        noise_floor_rel: noise_var * n as f64 / var_y,
        over_noise: jtot / noise_j.max(1e-300),
        line_half_width_hz: hw,
        bands,
    }
}

/// The band's lines in the paper's symbols: "rotational 3" → "3 f_r", "mesh 2" → "2 f_z",
/// "mesh 2 sidebands" → "2 f_z ± k f_r", "mesh > 10" → "m f_z (m > 10)".
pub(crate) fn band_symbol(band: &str) -> String {
    let num = |s: &str| s.split_whitespace().find_map(|w| w.parse::<i64>().ok());
    if band == "broadband" {
        "between the lines".into()
    } else if let Some(r) = band.strip_prefix("rotational > ") {
        format!("n f_r (n > {r})")
    } else if band.starts_with("rotational") {
        format!("{} f_r", num(band).unwrap_or(0))
    } else if let Some(m) = band.strip_prefix("mesh > ") {
        format!("m f_z ± k f_r (m > {m})")
    } else if band.contains("sidebands") {
        format!("{} f_z ± k f_r", num(band).unwrap_or(0))
    } else {
        format!("{} f_z", num(band).unwrap_or(0))
    }
}

/// Catalogue effects whose signature (MODEL.md §3) puts lines or line changes in the
/// band; effects already in the model are left out.
fn explaining(c: &Ctx, band: &str) -> Vec<String> {
    let num = |s: &str| {
        s.split_whitespace()
            .find_map(|w| w.parse::<i32>().ok())
            .unwrap_or(0)
    };
    let cfg = &c.model.config;
    let mt = cfg.m_total() as i32;
    let hits = |f: &SignatureFamily| -> bool {
        let lines = f.kind == SignatureKind::Lines;
        if band == "broadband" {
            false
        } else if band.starts_with("rotational >") {
            lines && f.m_lo <= 0 && f.k_hi > 12
        } else if band.starts_with("rotational") {
            let r = num(band);
            lines && f.m_lo <= 0 && f.k_lo <= r && r <= f.k_hi
        } else if band.starts_with("mesh >") {
            f.m_hi > mt.min(num(band))
        } else if band.contains("sidebands") {
            let m = num(band);
            f.m_lo <= m
                && m <= f.m_hi
                && (f.kind == SignatureKind::Smear || (lines && (f.k_lo != 0 || f.k_hi != 0)))
        } else {
            let m = num(band);
            f.m_lo <= m && m <= f.m_hi && m >= 1 && (!lines || (f.k_lo <= 0 && 0 <= f.k_hi))
        }
    };
    CATALOG
        .iter()
        .filter(|e| !c.model.has(e))
        .filter_map(|e| effect_by_name(e, cfg).map(|x| (e, x)))
        .filter(|(_, x)| x.signature(cfg).iter().any(hits))
        .map(|(e, _)| e.to_string())
        .collect()
}

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let budget = &c.budget;
    let unit = c.inp.unit;
    let shown: Vec<&BudgetBand> = budget
        .bands
        .iter()
        .filter(|b| b.share > 1e-5 || b.band == "broadband")
        .collect();
    let expl: Vec<Vec<String>> = shown.iter().map(|b| explaining(c, &b.band)).collect();
    let bars: Vec<Bar> = shown
        .iter()
        .zip(&expl)
        .filter(|(b, _)| b.share > 0.0)
        .map(|(b, e)| Bar {
            label: format!("{}  ({})", band_symbol(&b.band), b.band),
            value: 100.0 * b.share,
            note: format!(
                "{} · {:.1}× noise{}",
                pct(b.share),
                b.over_noise,
                if e.is_empty() {
                    String::new()
                } else {
                    format!(" · {}", e.join(", "))
                }
            ),
        })
        .collect();
    let f = dir.join("budget.svg");
    draw_bars(
        &f,
        &format!(
            "error budget: share of J by band (total {} of the signal; noise floor {})",
            pct(budget.rel_error),
            pct(budget.noise_floor_rel)
        ),
        "share of J [%] (log)",
        &bars,
        None,
    )?;
    out.files.push(f);

    let mut h = format!(
        "<h2>Error budget</h2>\n<p class=note>Each band's share of J = Σ residual² (Parseval); line bands are ±{:.3} Hz around each order; “× noise” is the band's residual energy over the white-noise energy expected in its bins (≈ 1: nothing left to explain). “Would be explained by”: catalogue effects not in the model whose lines fall in the band (MODEL.md §3; `diagnose` refits such candidates).</p>\n<table id=budget-table><tr><th class=l>band</th><th class=l>lines</th><th>share of J [%]</th><th class=l>share (bar, linear)</th><th>J [{}²]</th><th>× noise [1]</th><th class=l>would be explained by</th></tr>\n",
        budget.line_half_width_hz,
        super::html::esc(unit)
    );
    let smax = shown.iter().map(|b| b.share).fold(1e-12, f64::max);
    for (b, e) in shown.iter().zip(&expl) {
        let w = (400.0 * b.share / smax).max(1.0);
        let cls = if b.over_noise < 1.5 {
            "bar noise"
        } else {
            "bar"
        };
        h.push_str(&format!(
            "<tr class=budget-bar><td class=\"l band\">{}</td><td class=l>{}</td><td>{}</td><td class=barcell><span class=\"{cls}\" style=\"width:{w:.0}px\"></span></td><td>{:.3e}</td><td>{:.2}</td><td class=l>{}</td></tr>\n",
            super::html::esc(&b.band),
            super::html::esc(&band_symbol(&b.band)),
            pct(b.share),
            b.j,
            b.over_noise,
            if e.is_empty() { "–".to_string() } else { e.join(", ") }
        ));
    }
    h.push_str(&format!(
        "</table>\n<p class=note>Grey bars: within 1.5× the noise. Static figure (log share, for papers):</p>\n<img src=\"budget.svg\" alt=\"error budget\" data-bars=\"{}\">\n",
        bars.len()
    ));
    Ok(h)
}
