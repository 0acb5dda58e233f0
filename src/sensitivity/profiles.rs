//! Profiles of a fitted record: J and each mesh harmonic's amplitude along each profiled
//! parameter (one batch of candidates on a backend), the correlation matrix and standard
//! errors from the Jacobian at the optimum.

use serde::Serialize;

use super::likelihood::LrProfile;
use super::params::free_indices;
use crate::batch::BatchEvaluator;
use crate::error::Result;
use crate::fail;
use crate::fit::lm::{covariance, LeastSquaresProblem};
use crate::fit::problem::RecordProblem;
use crate::model::effects::mesh_shift_param;
use crate::model::Model;
use crate::spectrum::lines_at;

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
    /// Profile likelihoods of the profiled parameters ([`profile_likelihood`]; empty when
    /// not asked for).
    pub likelihood: Vec<LrProfile>,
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
    let idx = free_indices(model, params)?;
    let (cands, vals) = profile_points(model, x, &idx, &se, span, points);
    let mut all = cands.clone();
    all.extend_from_slice(x);
    let js = backend
        .evaluate(model, y, fs, &all)
        .map_err(|e| fail!("batch evaluation: {e}"))?;
    let j0 = *js.last().unwrap();
    // mesh-line response: project a 4-s stretch of the model signal on its mesh lines
    let nseg = y.len().min((4.0 * fs) as usize);
    let orders: Vec<usize> = (1..=model.config.m_total())
        .filter(|m| model.params.index(&format!("a_h{m}")).is_some())
        .collect();
    let mut profiles = Vec::new();
    for (pi, &i) in idx.iter().enumerate() {
        let mut mesh_amp = Vec::new();
        for k in 0..points {
            let xc = &cands[(pi * points + k) * p..(pi * points + k + 1) * p];
            mesh_amp.push(mesh_amplitudes(model, fs, nseg, &orders, xc));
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
        likelihood: Vec::new(),
    })
}

/// The profile points of each parameter `idx[q]`: `points` public values over ±`span`·|value|
/// (±5 standard errors for a zero value), clamped to the bounds; (candidates, row-major
/// over parameters then points; their public values).
fn profile_points(
    model: &Model,
    x: &[f64],
    idx: &[usize],
    se: &[f64],
    span: f64,
    points: usize,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut cands = Vec::new();
    let mut vals = Vec::new();
    for &i in idx {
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
    (cands, vals)
}

/// Amplitudes of the model's mesh lines `orders` (m f_mesh below Nyquist) in its first
/// `nseg` samples at the candidate `xc`.
fn mesh_amplitudes(model: &Model, fs: f64, nseg: usize, orders: &[usize], xc: &[f64]) -> Vec<f64> {
    let mut sig = vec![0.0; nseg];
    model.eval_range(xc, fs, 0, &mut sig);
    let s = mesh_shift_param(&model.effects)
        .map(|j| xc[j])
        .unwrap_or(0.0);
    let z = model.config.teeth as f64;
    let fm = z * xc[model.i_fr] + s;
    let freqs: Vec<f64> = orders
        .iter()
        .map(|&m| m as f64 * fm)
        .filter(|f| *f < fs / 2.0)
        .collect();
    lines_at(&sig, fs, &freqs)
        .iter()
        .map(|l| l.amplitude)
        .collect()
}
