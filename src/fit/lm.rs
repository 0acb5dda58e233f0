//! Levenberg–Marquardt on the reduced linear system.
//!
//! The solver never sees a Jacobian. A problem hands it, at a point `x`, the triangular factor
//! `R` (P×P) and `Qᵀr` of its Jacobian `J = QR`, plus the cost `Σ r²` ([`Linearization`]). That
//! is all LM needs: `‖r + Jδ‖² = ‖Qᵀr + Rδ‖² + const`. A problem too big to hold `J`
//! (600k × 40) builds the factor chunk by chunk and merges the pieces (TSQR,
//! [`Linearization::merge`], [`Linearization::par_from_chunks`]).
//!
//! # Sign convention
//! Residuals are `r = model − data` and the Jacobian is `J = ∂r/∂x = ∂model/∂x`. The cost is
//! `Σ r²` (no factor ½).
//!
//! # Algorithm
//! MINPACK-style LM with Marquardt column scaling `D = max-so-far column norms of J` (= of
//! `R`) and Nielsen's adaptive damping: on a successful step (gain ratio ρ > 1e-4)
//! `λ *= max(1/3, 1 − (2ρ − 1)³)`, `ν = 2`; on a failed one `λ *= ν, ν *= 2`. Each step solves
//! `[R; √λ D] δ = [−Qᵀr; 0]` by Householder QR (never the normal equations). Bounds: the trial
//! point is projected onto the box, and a parameter sitting on a bound with the gradient
//! pushing outward is held fixed for that step. A non-finite trial cost is a failed step.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// The reduced linear system of a least-squares problem at a point: `J = QR`.
#[derive(Clone, Debug)]
pub struct Linearization {
    /// Upper-triangular P×P factor of the Jacobian `J = ∂model/∂x` (zeros below the diagonal).
    pub r: DMatrix<f64>,
    /// `Qᵀ r`, the first P components of the rotated residual vector (`r = model − data`).
    pub qtr: DVector<f64>,
    /// `Σ r²` over all observations.
    pub cost: f64,
    /// Number of observations (rows of `J`).
    pub n_obs: usize,
}

impl Linearization {
    /// Number of parameters P.
    pub fn n_params(&self) -> usize {
        self.r.ncols()
    }

    /// From a dense Jacobian (n×p, `J = ∂model/∂x`) and residuals (`r = model − data`), by
    /// Householder QR of `[J | r]`. Works for n < p too (R is then padded with zero rows).
    pub fn from_dense(j: &DMatrix<f64>, resid: &DVector<f64>) -> Self {
        let n = j.nrows();
        let p = j.ncols();
        assert_eq!(resid.len(), n, "from_dense: residual length must equal J rows");
        let m = n.max(p);
        let mut a = DMatrix::<f64>::zeros(m, p + 1);
        a.view_mut((0, 0), (n, p)).copy_from(j);
        a.view_mut((0, p), (n, 1)).copy_from(resid);
        let cost = sum_sq(resid.as_slice());
        Self::from_augmented(a, p, cost, n)
    }

    /// From a row-major chunk of the Jacobian (`j_rows[i*p + k] = ∂model_i/∂x_k`, n×p) and its
    /// residuals (length n), by Householder QR.
    pub fn from_rows(j_rows: &[f64], resid: &[f64], p: usize) -> Self {
        let n = resid.len();
        assert_eq!(j_rows.len(), n * p, "from_rows: j_rows must hold n*p values");
        let m = n.max(p);
        let mut a = DMatrix::<f64>::zeros(m, p + 1);
        {
            let data = a.as_mut_slice();
            for (i, row) in j_rows.chunks_exact(p.max(1)).enumerate().take(n) {
                for (k, &v) in row.iter().enumerate().take(p) {
                    data[k * m + i] = v;
                }
            }
            data[p * m..p * m + n].copy_from_slice(resid);
        }
        let cost = sum_sq(resid);
        Self::from_augmented(a, p, cost, n)
    }

    /// TSQR merge: stack the parts' `[R | Qᵀr]` and triangularize again. Costs and observation
    /// counts add. Panics on an empty list or on parts with different P.
    pub fn merge(parts: Vec<Linearization>) -> Self {
        assert!(!parts.is_empty(), "merge: need at least one part");
        let p = parts[0].n_params();
        assert!(
            parts.iter().all(|l| l.n_params() == p && l.qtr.len() == p),
            "merge: all parts must have the same number of parameters"
        );
        if parts.len() == 1 {
            return parts.into_iter().next().unwrap();
        }
        let m = (parts.len() * p).max(p);
        let mut a = DMatrix::<f64>::zeros(m, p + 1);
        let mut cost = 0.0;
        let mut n_obs = 0;
        for (b, part) in parts.iter().enumerate() {
            a.view_mut((b * p, 0), (p, p)).copy_from(&part.r);
            a.view_mut((b * p, p), (p, 1)).copy_from(&part.qtr);
            cost += part.cost;
            n_obs += part.n_obs;
        }
        Self::from_augmented(a, p, cost, n_obs)
    }

    /// Build `n_chunks` parts in parallel (rayon) with `f(chunk_index)` and merge them.
    pub fn par_from_chunks<F>(n_chunks: usize, f: F) -> Self
    where
        F: Fn(usize) -> Linearization + Sync + Send,
    {
        let parts: Vec<Linearization> = (0..n_chunks).into_par_iter().map(&f).collect();
        Self::merge(parts)
    }

    /// `Jᵀr = Rᵀ(Qᵀr)`, half the gradient of the cost.
    pub fn gradient(&self) -> DVector<f64> {
        self.r.tr_mul(&self.qtr)
    }

    /// The damped Gauss–Newton step over all parameters: the least-squares solution of
    /// `[R; √λ diag(d)] δ = [−Qᵀr; 0]`, by QR.
    pub fn damped_step(&self, lambda: f64, d: &[f64]) -> DVector<f64> {
        let p = self.n_params();
        let all: Vec<usize> = (0..p).collect();
        let da = solve_damped(&self.r, &self.qtr, &all, d, lambda);
        DVector::from_vec(da)
    }

    fn from_augmented(mut a: DMatrix<f64>, p: usize, cost: f64, n_obs: usize) -> Self {
        householder_triangularize(&mut a, p);
        let mut r = DMatrix::<f64>::zeros(p, p);
        for j in 0..p {
            for i in 0..=j {
                r[(i, j)] = a[(i, j)];
            }
        }
        let qtr = DVector::from_iterator(p, (0..p).map(|i| a[(i, p)]));
        Linearization { r, qtr, cost, n_obs }
    }
}

/// A least-squares problem: residuals `r(x) = model(x) − data`, cost `Σ r²`.
pub trait LeastSquaresProblem: Sync {
    /// Number of parameters P.
    fn n_params(&self) -> usize;
    /// `Σ r²` only (cheap path for trial steps). May return NaN/∞ where the model is undefined.
    fn cost(&self, x: &[f64]) -> f64;
    /// Residuals and Jacobian `J = ∂r/∂x = ∂model/∂x`, reduced to `R`, `Qᵀr` (see
    /// [`Linearization::from_dense`], [`Linearization::from_rows`], [`Linearization::merge`]).
    /// Its `cost` must agree with [`LeastSquaresProblem::cost`].
    fn linearize(&self, x: &[f64]) -> Linearization;
}

/// Solver options.
#[derive(Clone, Debug)]
pub struct LmOptions {
    /// Maximum number of LM iterations; one iteration = one damped solve + one trial cost.
    pub max_iter: usize,
    /// Stop when both the actual and the predicted relative cost reduction are ≤ ftol.
    pub ftol: f64,
    /// Stop when the scaled step `‖Dδ‖ ≤ xtol·‖Dx‖`.
    pub xtol: f64,
    /// Stop when `max_j |(Jᵀr)_j| / (‖J_j‖ ‖r‖) ≤ gtol` (cosine of residual and columns).
    pub gtol: f64,
    /// Initial damping, relative to `D²` (dimensionless).
    pub lambda0: f64,
    /// Lower bounds (length P); `-∞` for none.
    pub lower: Option<Vec<f64>>,
    /// Upper bounds (length P); `+∞` for none.
    pub upper: Option<Vec<f64>>,
    /// `true` = parameter held at its start value.
    pub fixed: Option<Vec<bool>>,
}

impl Default for LmOptions {
    /// MINPACK-like: ftol = xtol = √ε ≈ 1.49e-8, gtol = 0, λ₀ = 1e-3, 1000 iterations.
    fn default() -> Self {
        LmOptions {
            max_iter: 1000,
            ftol: 1.490_116_119_384_765_6e-8,
            xtol: 1.490_116_119_384_765_6e-8,
            gtol: 0.0,
            lambda0: 1e-3,
            lower: None,
            upper: None,
            fixed: None,
        }
    }
}

/// Solver outcome.
#[derive(Clone, Debug)]
pub struct LmResult {
    /// Final parameters (the best point found).
    pub x: Vec<f64>,
    /// `Σ r²` at `x`.
    pub cost: f64,
    /// LM iterations (damped solves / trial points), accepted or not.
    pub iterations: usize,
    /// Problem evaluations: calls to `cost` plus calls to `linearize`.
    pub evaluations: usize,
    /// A convergence test was met (as opposed to an iteration limit or a failure).
    pub converged: bool,
    /// Why the solver stopped.
    pub reason: String,
    /// `s² (RᵀR)⁻¹` over the free parameters, `s² = cost/(n_obs − p_free)`, zero rows and
    /// columns for fixed ones. `None` if `n_obs ≤ p_free` or `R` is numerically singular.
    pub covariance: Option<DMatrix<f64>>,
    /// `√diag(covariance)`; 0 for fixed parameters, NaN for all when `covariance` is `None`.
    pub stderr: Vec<f64>,
}

const LAMBDA_MIN: f64 = 1e-30;
const LAMBDA_MAX: f64 = 1e32;

/// Minimize `Σ r(x)²` from `x0` with Levenberg–Marquardt. See the module docs.
///
/// Panics if `x0`, `lower`, `upper` or `fixed` do not have length `problem.n_params()`, or if
/// some `lower > upper`.
pub fn levenberg_marquardt<P: LeastSquaresProblem>(
    problem: &P,
    x0: &[f64],
    opts: &LmOptions,
) -> LmResult {
    let p = problem.n_params();
    assert_eq!(x0.len(), p, "x0 must have n_params entries");
    let fixed = opts.fixed.clone().unwrap_or_else(|| vec![false; p]);
    let lo = opts.lower.clone().unwrap_or_else(|| vec![f64::NEG_INFINITY; p]);
    let hi = opts.upper.clone().unwrap_or_else(|| vec![f64::INFINITY; p]);
    assert_eq!(fixed.len(), p, "fixed must have n_params entries");
    assert_eq!(lo.len(), p, "lower must have n_params entries");
    assert_eq!(hi.len(), p, "upper must have n_params entries");
    assert!(
        lo.iter().zip(&hi).all(|(l, h)| !(l > h)),
        "lower bound above upper bound"
    );
    let free: Vec<usize> = (0..p).filter(|&j| !fixed[j]).collect();

    let mut x: Vec<f64> = x0.to_vec();
    for &j in &free {
        x[j] = x[j].max(lo[j]).min(hi[j]);
    }

    let mut evals = 0usize;
    let mut lin = problem.linearize(&x);
    evals += 1;
    assert_eq!(lin.n_params(), p, "linearize returned a system of the wrong size");

    let finish = |x: Vec<f64>, lin: &Linearization, iters, evals, conv: bool, reason: &str| {
        let (covariance, stderr) = covariance(lin, &free);
        LmResult {
            x,
            cost: lin.cost,
            iterations: iters,
            evaluations: evals,
            converged: conv,
            reason: reason.to_string(),
            covariance,
            stderr,
        }
    };

    if free.is_empty() {
        return finish(x, &lin, 0, evals, true, "no free parameters");
    }
    if !lin.cost.is_finite() {
        return finish(x, &lin, 0, evals, false, "non-finite cost at the starting point");
    }

    let mut diag = vec![0.0; p];
    update_diag(&lin, &mut diag);
    let mut lambda = opts.lambda0.clamp(LAMBDA_MIN, LAMBDA_MAX);
    let mut nu = 2.0f64;
    let mut iter = 0usize;
    let ftol = opts.ftol.max(f64::EPSILON);
    let xtol = opts.xtol.max(f64::EPSILON);

    let (converged, reason): (bool, String) = loop {
        if lin.cost == 0.0 {
            break (true, "zero residual".into());
        }
        let g = lin.gradient();
        if g.iter().any(|v| !v.is_finite()) {
            break (false, "non-finite Jacobian".into());
        }
        let active: Vec<usize> = free
            .iter()
            .copied()
            .filter(|&j| !((x[j] <= lo[j] && g[j] > 0.0) || (x[j] >= hi[j] && g[j] < 0.0)))
            .collect();
        if active.is_empty() {
            break (
                true,
                "every free parameter is on a bound with the gradient pointing outward".into(),
            );
        }
        let rnorm = lin.cost.sqrt();
        let gnorm = active
            .iter()
            .map(|&j| {
                let cn = lin.r.column(j).norm();
                if cn > 0.0 {
                    g[j].abs() / (cn * rnorm)
                } else {
                    0.0
                }
            })
            .fold(0.0f64, f64::max);
        if gnorm <= opts.gtol {
            break (true, format!("gradient test: scaled gradient {gnorm:.3e} <= gtol"));
        }
        if iter >= opts.max_iter {
            break (false, "maximum number of iterations reached".into());
        }
        iter += 1;

        let da = solve_damped(&lin.r, &lin.qtr, &active, &diag, lambda);
        let mut xt = x.clone();
        let mut projected = false;
        for (k, &j) in active.iter().enumerate() {
            let v = x[j] + da[k];
            let c = v.max(lo[j]).min(hi[j]);
            if c != v {
                projected = true;
            }
            xt[j] = c;
        }
        let step: Vec<f64> = (0..p).map(|j| xt[j] - x[j]).collect();
        if step.iter().any(|v| !v.is_finite()) {
            break (false, "non-finite step (singular or non-finite system)".into());
        }
        let sv = DVector::from_column_slice(&step);
        let rd = &lin.r * &sv;
        let rd2 = rd.norm_squared();
        let ds2: f64 = (0..p).map(|j| (dsc(diag[j]) * step[j]).powi(2)).sum();
        let pred = if projected {
            -2.0 * g.dot(&sv) - rd2
        } else {
            rd2 + 2.0 * lambda * ds2
        };
        let dxnorm = ds2.sqrt();
        let xnorm = free
            .iter()
            .map(|&j| (dsc(diag[j]) * x[j]).powi(2))
            .sum::<f64>()
            .sqrt();

        let cost_old = lin.cost;
        let ct = problem.cost(&xt);
        evals += 1;
        let actred = if ct.is_finite() { cost_old - ct } else { f64::NEG_INFINITY };
        let rho = if pred > 0.0 { actred / pred } else { f64::NEG_INFINITY };

        if ct.is_finite() && rho > 1e-4 && actred > 0.0 {
            let new_lin = problem.linearize(&xt);
            evals += 1;
            if !new_lin.cost.is_finite() {
                break (false, "linearize returned a non-finite cost at an accepted point".into());
            }
            x = xt;
            lin = new_lin;
            update_diag(&lin, &mut diag);
            let f = 1.0 - (2.0 * rho - 1.0).powi(3);
            lambda = (lambda * f.max(1.0 / 3.0)).max(LAMBDA_MIN);
            nu = 2.0;
        } else {
            lambda *= nu;
            nu = (nu * 2.0).min(1e10);
        }

        if ct.is_finite() && actred.abs() <= ftol * cost_old && pred <= ftol * cost_old && rho <= 2.0
        {
            break (true, "ftol test: relative cost reduction below ftol".into());
        }
        if dxnorm <= xtol * xnorm {
            break (true, "xtol test: relative step below xtol".into());
        }
        if lambda > LAMBDA_MAX {
            break (false, "damping grew without bound: no reducing step found".into());
        }
    };
    finish(x, &lin, iter, evals, converged, &reason)
}

/// Damping scale: a zero column norm counts as 1 (MINPACK).
#[inline]
fn dsc(d: f64) -> f64 {
    if d > 0.0 {
        d
    } else {
        1.0
    }
}

fn update_diag(lin: &Linearization, diag: &mut [f64]) {
    for (j, d) in diag.iter_mut().enumerate() {
        let cn = lin.r.column(j).norm();
        if cn.is_finite() && cn > *d {
            *d = cn;
        }
    }
}

/// Least-squares solution over the `active` columns of `[R; √λ D] δ = [−qtr; 0]`.
fn solve_damped(r: &DMatrix<f64>, qtr: &DVector<f64>, active: &[usize], d: &[f64], lambda: f64) -> Vec<f64> {
    let p = r.nrows();
    let na = active.len();
    if na == 0 {
        return vec![];
    }
    let sl = lambda.sqrt();
    let m = p + na;
    let mut a = DMatrix::<f64>::zeros(m, na + 1);
    for (k, &j) in active.iter().enumerate() {
        for i in 0..p {
            a[(i, k)] = r[(i, j)];
        }
        a[(p + k, k)] = sl * dsc(d[j]);
    }
    for i in 0..p {
        a[(i, na)] = -qtr[i];
    }
    householder_triangularize(&mut a, na);
    back_substitute(&a, na)
}

/// Solve the upper-triangular na×na system stored at the top of `a` with right-hand side in
/// column `na`. A zero pivot gives a zero component.
fn back_substitute(a: &DMatrix<f64>, na: usize) -> Vec<f64> {
    let mut x = vec![0.0; na];
    for i in (0..na).rev() {
        let mut s = a[(i, na)];
        for k in i + 1..na {
            s -= a[(i, k)] * x[k];
        }
        let piv = a[(i, i)];
        x[i] = if piv != 0.0 { s / piv } else { 0.0 };
    }
    x
}

fn sum_sq(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}

fn col_norm(v: &[f64]) -> f64 {
    let s = sum_sq(v);
    if s.is_finite() && s > 1e-280 {
        return s.sqrt();
    }
    let amax = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if amax == 0.0 || !amax.is_finite() {
        return amax;
    }
    amax * v.iter().map(|x| (x / amax).powi(2)).sum::<f64>().sqrt()
}

/// In-place Householder triangularization of the first `ncols` columns of `a` (column-major);
/// the reflections are applied to every later column too. Below-diagonal entries of the
/// reduced columns are left as zeros.
fn householder_triangularize(a: &mut DMatrix<f64>, ncols: usize) {
    let m = a.nrows();
    let n = a.ncols();
    let data = a.as_mut_slice();
    for k in 0..ncols.min(m) {
        let (left, right) = data.split_at_mut((k + 1) * m);
        let v = &mut left[k * m + k..k * m + m];
        let norm = col_norm(v);
        if norm == 0.0 || !norm.is_finite() {
            continue;
        }
        let akk = v[0];
        let alpha = if akk >= 0.0 { -norm } else { norm };
        v[0] = akk - alpha;
        // vᵀv = 2‖x‖(‖x‖ + |akk|)
        let vtv = 2.0 * norm * (norm + akk.abs());
        let scale = 2.0 / vtv;
        for jj in 0..(n - k - 1) {
            let c = &mut right[jj * m + k..jj * m + m];
            let s: f64 = v.iter().zip(c.iter()).map(|(a, b)| a * b).sum();
            let f = s * scale;
            if f != 0.0 {
                for (ci, vi) in c.iter_mut().zip(v.iter()) {
                    *ci -= f * vi;
                }
            }
        }
        v[0] = alpha;
        for vi in v[1..].iter_mut() {
            *vi = 0.0;
        }
    }
}

/// `s² (R_FᵀR_F)⁻¹` over the free columns, embedded in P×P.
fn covariance(lin: &Linearization, free: &[usize]) -> (Option<DMatrix<f64>>, Vec<f64>) {
    let p = lin.n_params();
    let nf = free.len();
    let nan = vec![f64::NAN; p];
    if nf == 0 {
        return (Some(DMatrix::zeros(p, p)), vec![0.0; p]);
    }
    if lin.n_obs <= nf || !lin.cost.is_finite() {
        return (None, nan);
    }
    // Triangularize R[:, free].
    let mut a = DMatrix::<f64>::zeros(p.max(nf), nf);
    for (k, &j) in free.iter().enumerate() {
        for i in 0..p {
            a[(i, k)] = lin.r[(i, j)];
        }
    }
    householder_triangularize(&mut a, nf);
    let dmax = (0..nf).map(|i| a[(i, i)].abs()).fold(0.0f64, f64::max);
    if !(dmax > 0.0) || (0..nf).any(|i| a[(i, i)].abs() <= dmax * (nf as f64) * f64::EPSILON) {
        return (None, nan);
    }
    // T⁻¹ (upper triangular) column by column.
    let mut tinv = DMatrix::<f64>::zeros(nf, nf);
    for c in 0..nf {
        for i in (0..=c).rev() {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for k in i + 1..=c {
                s -= a[(i, k)] * tinv[(k, c)];
            }
            tinv[(i, c)] = s / a[(i, i)];
        }
    }
    let s2 = lin.cost / (lin.n_obs - nf) as f64;
    let cf = (&tinv * tinv.transpose()) * s2;
    let mut cov = DMatrix::<f64>::zeros(p, p);
    for (a_, &i) in free.iter().enumerate() {
        for (b_, &j) in free.iter().enumerate() {
            cov[(i, j)] = cf[(a_, b_)];
        }
    }
    let stderr = (0..p).map(|j| cov[(j, j)].max(0.0).sqrt()).collect();
    (Some(cov), stderr)
}
