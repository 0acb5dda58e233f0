//! Sensitivity of a fitted record: how J and each mesh harmonic respond to each fault
//! parameter around the optimum (profile curves evaluated on a batch backend), and the
//! parameter correlation matrix from the Jacobian at the optimum.

use std::path::Path;

use crate::error::{Error, Result};
use crate::{bail, fail};
use plotters::prelude::*;
use serde::Serialize;

use crate::batch::BatchEvaluator;
use crate::fit::lm::{covariance, LeastSquaresProblem};
use crate::fit::problem::RecordProblem;
use crate::model::effects::mesh_shift_param;
use crate::model::{Model, CATALOG};
use crate::spectrum::lines_at;

/// Fault parameters profiled by default: each effect's (`Effect::fault_params`), its
/// effects in catalog order (then any not in the catalog), each once, where the model has
/// them free.
pub fn fault_params(model: &Model) -> Vec<String> {
    let rank = |e: &&Box<dyn crate::model::Effect>| {
        CATALOG
            .iter()
            .position(|c| *c == e.name())
            .unwrap_or(CATALOG.len())
    };
    let mut effects: Vec<_> = model.effects.iter().collect();
    effects.sort_by_key(rank);
    let mut out: Vec<String> = Vec::new();
    for name in effects.iter().flat_map(|e| e.fault_params()) {
        let free = model
            .params
            .index(&name)
            .is_some_and(|i| !model.params.specs[i].fixed);
        if free && !out.contains(&name) {
            out.push(name);
        }
    }
    out
}

#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    pub name: String,
    /// Public values along the profile (the optimum is the middle point).
    pub values: Vec<f64>,
    /// J(value) / J(optimum) − 1.
    pub rel_dj: Vec<f64>,
    /// Amplitude of the model's mesh line m (index m−1) at each value, unit of the record.
    pub mesh_amp: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Sensitivity {
    pub j0: f64,
    pub profiles: Vec<Profile>,
    /// Free parameters, in the order of `correlation`.
    pub names: Vec<String>,
    pub correlation: Vec<Vec<f64>>,
    pub stderr: Vec<f64>,
}

/// Profiles of `params` over ±`span`·|value| (±5 standard errors for a zero value), with
/// `points` points each (odd: the optimum is one of them).
pub fn sensitivity(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &[f64],
    params: &[String],
    span: f64,
    points: usize,
    backend: &mut dyn BatchEvaluator,
) -> Result<Sensitivity> {
    let p = model.n_params();
    let prob = RecordProblem::new(model, y, fs);
    let lin = prob.linearize(x);
    let free: Vec<usize> = (0..p).filter(|&i| !model.params.specs[i].fixed).collect();
    let (cov, se) = covariance(&lin, &free);
    let cov =
        cov.ok_or_else(|| fail!("the Jacobian at the optimum is singular: no correlation matrix"))?;
    let names: Vec<String> = free
        .iter()
        .map(|&i| model.params.specs[i].name.clone())
        .collect();
    let correlation: Vec<Vec<f64>> = free
        .iter()
        .map(|&i| {
            free.iter()
                .map(|&j| cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt().max(1e-300))
                .collect()
        })
        .collect();
    let points = points.max(3) | 1;
    let mut idx = Vec::new();
    for name in params {
        let i = model
            .params
            .index(name)
            .ok_or_else(|| fail!("sensitivity: the model has no parameter '{name}'"))?;
        if model.params.specs[i].fixed {
            bail!("sensitivity: '{name}' is held in this fit");
        }
        idx.push(i);
    }
    // all profile points as one batch of candidates
    let mut cands = Vec::new();
    let mut vals = Vec::new();
    for &i in &idx {
        let spec = &model.params.specs[i];
        let v0 = spec.to_public(x[i]);
        let half = if v0 != 0.0 {
            span * v0.abs()
        } else {
            5.0 * spec.stderr_public(x[i], se[i]).max(1e-12)
        };
        let mut vs = Vec::new();
        for k in 0..points {
            let v = v0 - half + 2.0 * half * k as f64 / (points - 1) as f64;
            let v = v.clamp(
                spec.to_public(spec.lower.max(-1e300)),
                spec.to_public(spec.upper.min(1e300)).max(v0),
            );
            let mut xc = x.to_vec();
            xc[i] = spec.to_internal(v);
            cands.extend_from_slice(&xc);
            vs.push(v);
        }
        vals.push(vs);
    }
    let mut all = cands.clone();
    all.extend_from_slice(x);
    let js = backend
        .evaluate(model, y, fs, &all)
        .map_err(|e| fail!("batch evaluation: {e}"))?;
    let j0 = *js.last().unwrap();
    // mesh-line response: project a 4-s stretch of the model signal on its mesh lines
    let nseg = y.len().min((4.0 * fs) as usize);
    let z = model.config.teeth as f64;
    let orders: Vec<usize> = (1..=model.config.m_total())
        .filter(|m| model.params.index(&format!("a_h{m}")).is_some())
        .collect();
    let mut profiles = Vec::new();
    for (pi, &i) in idx.iter().enumerate() {
        let mut mesh_amp = Vec::new();
        for k in 0..points {
            let xc = &cands[(pi * points + k) * p..(pi * points + k + 1) * p];
            let mut sig = vec![0.0; nseg];
            model.eval_range(xc, fs, 0, &mut sig);
            let s = mesh_shift_param(&model.effects)
                .map(|j| xc[j])
                .unwrap_or(0.0);
            let fm = z * xc[model.i_fr] + s;
            let freqs: Vec<f64> = orders
                .iter()
                .map(|&m| m as f64 * fm)
                .filter(|f| *f < fs / 2.0)
                .collect();
            mesh_amp.push(
                lines_at(&sig, fs, &freqs)
                    .iter()
                    .map(|l| l.amplitude)
                    .collect(),
            );
        }
        let rel_dj = (0..points)
            .map(|k| js[pi * points + k] / j0 - 1.0)
            .collect();
        profiles.push(Profile {
            name: model.params.specs[i].name.clone(),
            values: vals[pi].clone(),
            rel_dj,
            mesh_amp,
        });
    }
    let stderr = free
        .iter()
        .map(|&i| model.params.specs[i].stderr_public(x[i], se[i]))
        .collect();
    Ok(Sensitivity {
        j0,
        profiles,
        names,
        correlation,
        stderr,
    })
}

/// Profiles (ΔJ/J and mesh amplitudes relative to the optimum) as one SVG/PNG, one row per
/// parameter; the correlation matrix as a heatmap in `corr_path`.
pub fn plot(s: &Sensitivity, path: &Path, corr_path: &Path) -> Result<()> {
    let rows = s.profiles.len().max(1) as u32;
    crate::plotting::draw_by_extension!(path, (1000, 260 * rows), |root| draw_profiles(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))?;
    crate::plotting::draw_by_extension!(corr_path, (900, 900), |root| draw_corr(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", corr_path.display()))?;
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> Error {
    fail!("plot: {e}")
}

fn draw_profiles<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((s.profiles.len().max(1), 2));
    for (r, pr) in s.profiles.iter().enumerate() {
        let (lo, hi) = (pr.values[0], *pr.values.last().unwrap());
        let xr = if hi > lo { lo..hi } else { lo - 1.0..lo + 1.0 };
        let ymax = pr.rel_dj.iter().cloned().fold(1e-12, f64::max);
        let mut ch = ChartBuilder::on(&panels[2 * r])
            .caption(format!("ΔJ/J₀ vs {}", pr.name), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr.clone(), -0.05 * ymax..ymax * 1.05)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        ch.draw_series(LineSeries::new(
            pr.values.iter().cloned().zip(pr.rel_dj.iter().cloned()),
            BLUE.stroke_width(2),
        ))
        .map_err(perr)?;
        let mid = pr.values.len() / 2;
        let norm: Vec<f64> = pr.mesh_amp[mid].clone();
        let (mut amin, mut amax) = (f64::MAX, f64::MIN);
        for row in &pr.mesh_amp {
            for (a, n) in row.iter().zip(&norm) {
                let v = if *n > 0.0 { a / n } else { 1.0 };
                amin = amin.min(v);
                amax = amax.max(v);
            }
        }
        if !(amax > amin) {
            amin -= 0.01;
            amax += 0.01;
        }
        let mut ch2 = ChartBuilder::on(&panels[2 * r + 1])
            .caption(
                format!("mesh line amplitudes A_m / A_m(opt) vs {}", pr.name),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr, amin..amax)
            .map_err(perr)?;
        ch2.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        for m in 0..norm.len() {
            let col = Palette99::pick(m);
            ch2.draw_series(LineSeries::new(
                pr.values
                    .iter()
                    .zip(&pr.mesh_amp)
                    .map(|(v, row)| (*v, if norm[m] > 0.0 { row[m] / norm[m] } else { 1.0 })),
                col.stroke_width(2),
            ))
            .map_err(perr)?
            .label(format!("m = {}", m + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
        }
        ch2.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

fn draw_corr<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let n = s.names.len();
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "parameter correlation (blue −1 … white 0 … red +1)",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(70)
        .y_label_area_size(70)
        .build_cartesian_2d(0..n, 0..n)
        .map_err(perr)?;
    let names = s.names.clone();
    let names2 = s.names.clone();
    ch.configure_mesh()
        .disable_mesh()
        .x_labels(n)
        .y_labels(n)
        .x_label_formatter(&move |i| names.get(*i).cloned().unwrap_or_default())
        .y_label_formatter(&move |i| names2.get(*i).cloned().unwrap_or_default())
        .x_label_style(("sans-serif", 10))
        .y_label_style(("sans-serif", 10))
        .draw()
        .map_err(perr)?;
    ch.draw_series(
        (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| {
                let c = s.correlation[i][j].clamp(-1.0, 1.0);
                let col = if c >= 0.0 {
                    RGBColor(255, (255.0 * (1.0 - c)) as u8, (255.0 * (1.0 - c)) as u8)
                } else {
                    RGBColor((255.0 * (1.0 + c)) as u8, (255.0 * (1.0 + c)) as u8, 255)
                };
                Rectangle::new([(i, n - 1 - j), (i + 1, n - j)], col.filled())
            }),
    )
    .map_err(perr)?;
    root.present().map_err(perr)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::model::{Model, ModelConfig};

    /// The default profiles are the effects' fault parameters in catalog order, free ones
    /// only: the spec's order does not change them.
    #[test]
    fn fault_params_come_from_the_effects() {
        let names =
            |e: &[&str]| super::fault_params(&Model::new(e, ModelConfig::default()).unwrap());
        let breakage = [
            "rotation",
            "mesh",
            "breakage_pulse",
            "breakage_shift",
            "mesh_fm",
            "mesh_am",
        ];
        assert_eq!(
            names(&breakage),
            ["am1", "beta1", "k_m", "k_km1", "theta_b", "kappa_b"]
        );
        // the whole catalog: every effect's, in catalog order
        assert_eq!(
            names(crate::model::CATALOG),
            ["am1", "beta1", "g_d", "k_m", "k_km1", "theta_b", "kappa_b", "drift", "a_rp"]
        );
        assert!(names(&["rotation", "mesh"]).is_empty());
    }
}
