//! The error budget: where J = Σ r² sits in frequency (exact Parseval split of the residual's
//! unpadded periodogram) — each low rotational order, each mesh order and its sidebands,
//! and the broadband rest — and how far each band is above the noise floor.

use serde::{Deserialize, Serialize};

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
    let n_rot_show = 12i64;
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
        let mut band = bb;
        let m = (f / f_mesh).round() as i64;
        let k = if m >= 1 {
            ((f - m as f64 * f_mesh) / f_r).round() as i64
        } else {
            0
        };
        if i > 0
            && m >= 1
            && k.abs() <= half
            && (f - m as f64 * f_mesh - k as f64 * f_r).abs() <= hw
        {
            let name = if m as usize > m_show {
                format!("mesh > {m_show}")
            } else if k == 0 {
                format!("mesh {m}")
            } else {
                format!("mesh {m} sidebands")
            };
            band = idx(name, &mut names, &mut e, &mut bins);
        } else {
            let r = (f / f_r).round() as i64;
            if i > 0 && r >= 1 && (f - r as f64 * f_r).abs() <= hw {
                let name = if r <= n_rot_show {
                    format!("rotational {r}")
                } else {
                    format!("rotational > {n_rot_show}")
                };
                band = idx(name, &mut names, &mut e, &mut bins);
            }
        }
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
    let key = |s: &str| -> (i64, i64, i64) {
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
    };
    bands.sort_by_key(|b| key(&b.band));
    ErrorBudget {
        j: jtot,
        rel_error: jtot / var_y,
        noise_floor_rel: noise_var * n as f64 / var_y,
        over_noise: jtot / noise_j.max(1e-300),
        line_half_width_hz: hw,
        bands,
    }
}
