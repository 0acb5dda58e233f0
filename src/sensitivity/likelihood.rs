//! Profile likelihoods ([`profile_likelihood`]): J with every other free parameter
//! re-fitted along one parameter, its likelihood-ratio intervals beside the Jacobian's
//! ±z·SE and where they disagree.

use serde::Serialize;

use super::params::free_indices;
use crate::error::Result;
use crate::fit::lm::{covariance, LeastSquaresProblem};
use crate::fit::problem::RecordProblem;
use crate::model::{Model, ParamSpec};

/// χ²₁ quantiles of the likelihood-ratio intervals: 68 % and 95 %.
pub const CHI2_68: f64 = 0.988_946;
pub const CHI2_95: f64 = 3.841_459;

/// Steps of a profile-likelihood walk, in Jacobian standard errors from the optimum.
const LR_STEPS: [f64; 11] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0, 12.0];

/// One parameter's profile likelihood: ΔJ(v) = min over every other free parameter of
/// J − J₀, in units of σ̂² = J₀/(N − p); its likelihood-ratio intervals (ΔJ = σ̂²·χ²₁
/// quantile) beside the Jacobian's ±z·SE. Public values throughout.
#[derive(Debug, Clone, Serialize)]
pub struct LrProfile {
    pub name: String,
    pub value: f64,
    /// The Jacobian's standard error (public, delta method).
    pub stderr: f64,
    /// Profile points, sorted by value (the optimum among them, ΔJ 0).
    pub values: Vec<f64>,
    pub dj_sigma2: Vec<f64>,
    /// Likelihood-ratio intervals, 68 % and 95 % (a bound where the profile stays below the
    /// level up to it).
    pub lr68: (f64, f64),
    pub lr95: (f64, f64),
    /// ±z·SE intervals (z = √χ²₁ quantile: 0.994, 1.960).
    pub se68: (f64, f64),
    pub se95: (f64, f64),
    /// The 95 % interval's lower / upper end is the parameter's bound.
    pub at_bound: (bool, bool),
    /// Where the two 95 % intervals disagree (an end more than 25 % of z·SE apart): "bound"
    /// (an end at or past a bound) or "nonlinear"; None where they agree.
    pub disagree: Option<String>,
}

/// Profile likelihood of each of `params` around the fit `x` (internal values): from the
/// optimum outwards in steps of its Jacobian standard error ([`LR_STEPS`]), each point an LM
/// fit of every other free parameter on the whole record with this one held (warm-started
/// from the previous point), until ΔJ passes the 95 % level with a margin or the bound is
/// reached; the interval ends interpolated in √ΔJ (linear in the value for a quadratic
/// profile). Parameters run in parallel.
pub fn profile_likelihood(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &[f64],
    params: &[String],
) -> Result<Vec<LrProfile>> {
    use rayon::prelude::*;
    let p = model.n_params();
    let prob = RecordProblem::new(model, y, fs);
    let lin = prob.linearize(x);
    let fixed = model.params.fixed();
    let free: Vec<usize> = (0..p).filter(|&i| !fixed[i]).collect();
    let (_, se) = covariance(&lin, &free);
    let j0 = prob.cost(x);
    let dof = y.len().saturating_sub(free.len()).max(1) as f64;
    let sigma2 = j0 / dof;
    let idx = free_indices(model, params)?;
    let out = idx
        .par_iter()
        .map(|&i| {
            let spec = &model.params.specs[i];
            let h = if se[i].is_finite() && se[i] > 0.0 {
                se[i]
            } else {
                1e-3 * (x[i].abs() + 1e-6)
            };
            let mut lm = crate::fit::problem::lm_options(model, 60);
            let mut fx = fixed.clone();
            fx[i] = true;
            lm.fixed = Some(fx);
            // (internal value, ΔJ/σ²) per side, from the optimum outwards
            let mut sides: Vec<(Vec<(f64, f64)>, bool)> = Vec::new();
            for dir in [-1.0, 1.0] {
                sides.push(walk(&prob, &lm, x, i, dir, h, j0, sigma2));
            }
            summarise(spec, x[i], se[i], &sides)
        })
        .collect();
    Ok(out)
}

/// One side of a profile (`dir` −1 or +1) from the optimum outwards in [`LR_STEPS`] of `h`:
/// each point an LM fit with parameter `i` held (warm-started from the previous point),
/// until ΔJ/σ̂² passes the 95 % level with a margin or the bound is reached; (internal
/// value, ΔJ/σ̂²) per point, and whether the bound was reached.
#[allow(clippy::too_many_arguments)]
fn walk(
    prob: &RecordProblem,
    lm: &crate::fit::lm::LmOptions,
    x: &[f64],
    i: usize,
    dir: f64,
    h: f64,
    j0: f64,
    sigma2: f64,
) -> (Vec<(f64, f64)>, bool) {
    let spec = &prob.model.params.specs[i];
    let range = spec.upper - spec.lower;
    let mut pts = vec![(x[i], 0.0)];
    let mut prev = x.to_vec();
    let mut hit = false;
    for t in LR_STEPS {
        let mut v = x[i] + dir * t * h;
        let bound = if dir < 0.0 { spec.lower } else { spec.upper };
        if (dir < 0.0 && v <= bound) || (dir > 0.0 && v >= bound) {
            if !bound.is_finite() || !range.is_finite() {
                break;
            }
            v = bound;
            hit = true;
        }
        let mut x0 = prev.clone();
        x0[i] = v;
        let r = crate::fit::lm::levenberg_marquardt(prob, &x0, lm);
        let dj = ((r.cost - j0) / sigma2).max(0.0);
        pts.push((v, dj));
        prev = r.x;
        if hit || dj > 1.5 * CHI2_95 {
            break;
        }
    }
    (pts, hit)
}

/// A parameter's [`LrProfile`] from its two sides: the interval ends interpolated in √ΔJ,
/// the ±z·SE intervals, and where they disagree.
fn summarise(
    spec: &ParamSpec,
    x_i: f64,
    se_i: f64,
    sides: &[(Vec<(f64, f64)>, bool)],
) -> LrProfile {
    // the end of a side at `level`: the first crossing, else its last point
    let end = |pts: &[(f64, f64)], hit: bool, level: f64| -> (f64, bool) {
        for w in pts.windows(2) {
            let ((va, da), (vb, db)) = (w[0], w[1]);
            if db >= level {
                let (ra, rb) = (da.sqrt(), db.sqrt());
                let f = if rb > ra {
                    (level.sqrt() - ra) / (rb - ra)
                } else {
                    1.0
                };
                return (va + f * (vb - va), false);
            }
        }
        (pts.last().map(|p| p.0).unwrap_or(x_i), hit)
    };
    let pubv = |v: f64| spec.to_public(v);
    let ends = |level: f64| {
        let (lo, blo) = end(&sides[0].0, sides[0].1, level);
        let (hi, bhi) = end(&sides[1].0, sides[1].1, level);
        // a square transform folds at 0: the public interval's ends are ordered
        let (a, b) = (pubv(lo), pubv(hi));
        ((a.min(b), a.max(b)), (blo, bhi))
    };
    let (lr68, _) = ends(CHI2_68);
    let (lr95, at_bound) = ends(CHI2_95);
    let v0 = spec.to_public(x_i);
    let se_pub = spec.stderr_public(x_i, se_i);
    let z = |c: f64| c.sqrt() * se_pub;
    let se68 = (v0 - z(CHI2_68), v0 + z(CHI2_68));
    let se95 = (v0 - z(CHI2_95), v0 + z(CHI2_95));
    let (pub_lo, pub_hi) = (spec.to_public(spec.lower), spec.to_public(spec.upper));
    let tol = 0.25 * z(CHI2_95);
    let lo_off = (lr95.0 - se95.0).abs() > tol;
    let hi_off = (lr95.1 - se95.1).abs() > tol;
    let disagree = if (lo_off && (at_bound.0 || se95.0 < pub_lo))
        || (hi_off && (at_bound.1 || se95.1 > pub_hi))
    {
        Some("bound".to_string())
    } else if lo_off || hi_off || !se_pub.is_finite() {
        Some("nonlinear".to_string())
    } else {
        None
    };
    let mut pts: Vec<(f64, f64)> = sides
        .iter()
        .flat_map(|(p, _)| p.iter().skip(1).map(|&(v, d)| (pubv(v), d)))
        .collect();
    pts.push((v0, 0.0));
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    LrProfile {
        name: spec.name.clone(),
        value: v0,
        stderr: se_pub,
        values: pts.iter().map(|p| p.0).collect(),
        dj_sigma2: pts.iter().map(|p| p.1).collect(),
        lr68,
        lr95,
        se68,
        se95,
        at_bound,
        disagree,
    }
}
