//! Levenberg–Marquardt on the reduced linear system: one cohesive algorithm (MINPACK's
//! lmder/lmpar with its QR and Cholesky-QR reductions and the covariance they give), kept in one
//! file on purpose.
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
//! MINPACK `lmder`-style LM: Marquardt column scaling `D = max-so-far column norms of J`
//! (= of `R`), a trust region `‖Dδ‖ ≤ Δ` (initial `Δ = 10·‖Dx₀‖`) and, inside it, the damping
//! `λ` found by MINPACK's `lmpar` (Newton iteration on `‖Dδ(λ)‖ = Δ`; `λ = 0`, Gauss–Newton,
//! when that step fits). Each step solves `[R; √λ D] δ = [−Qᵀr; 0]` by Householder QR (never
//! the normal equations). Gain ratio ρ = actual / predicted reduction: ρ < 0.25 shrinks `Δ`
//! (down to ×0.1, cubic-interpolated), ρ > 0.75 sets `Δ = 2‖Dδ‖`; ρ ≥ 1e-4 accepts. A step whose
//! predicted and actual relative reductions are both below rounding (64ε) is also accepted, so
//! the last Gauss–Newton steps are not lost to cost noise. A non-finite trial cost is a failed
//! step (Δ ×0.1). Bounds: the trial point is projected onto the box, and a parameter sitting on
//! a bound with the gradient pushing outward is held fixed for that step.
//!
//! # Convergence (MINPACK)
//! - ftol: actual and predicted relative reductions of Σr² both ≤ ftol (ftol < ε counts as ε);
//! - xtol: `Δ ≤ xtol·‖Dx‖` (xtol < ε counts as ε);
//! - gtol: `max_j |(Jᵀr)_j| / (‖J_j‖‖r‖) ≤ gtol` (always stops at ≤ ε), or a zero residual.
//!
//! And one test on the noise's scale (off by default, [`LmOptions::chi2_tol`]): the
//! Gauss–Newton step over the parameters free to move promises less than `chi2_tol·σ̂²`
//! (σ̂² = Σr²/(n − p_free)), i.e. the point is within √chi2_tol standard errors of the
//! linearized minimum. MINPACK's relative ftol does not see the noise: on a 0.1-s window
//! (σ̂² ≈ J/2000) LM crawled to its limit of 200 iterations, the last 10 lowering J by
//! 8e-5 σ̂².
//!
//! A run can be resumed where it stopped ([`levenberg_marquardt_resume`]: the same point,
//! its linearization, trust radius, damping and scaling), so that a caller running several
//! starts in rounds (the fit driver's race) pays no cold restart between rounds.

// `!(a > b)` is used on purpose: it is true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Smallest scaled pivot² the Cholesky QR of a chunk accepts (see
/// [`Linearization::from_rows_gram`]).
pub const GRAM_PIVOT_MIN: f64 = 1e-8;

/// Accepted steps the flat-cost test looks back over at the iteration limit.
const FLAT_STEPS: usize = 10;
/// Bound, in σ̂² = J/(n − p), on both the Gauss–Newton predicted reduction and the drop of J
/// over those steps below which the cost is flat.
const FLAT_CHI2: f64 = 0.1;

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
        assert_eq!(
            resid.len(),
            n,
            "from_dense: residual length must equal J rows"
        );
        let m = n.max(p);
        let mut a = DMatrix::<f64>::zeros(m, p + 1);
        a.view_mut((0, 0), (n, p)).copy_from(j);
        a.view_mut((0, p), (n, 1)).copy_from(resid);
        let cost = sum_sq(resid.as_slice());
        Self::from_augmented(a, p, cost, n)
    }

    /// From a row-major chunk of the Jacobian (`j_rows[i*p + k] = ∂model_i/∂x_k`, n×p) and its
    /// residuals (length n), by the Cholesky QR of [`Linearization::from_rows_cholesky_qr`]
    /// (Householder where its guard refuses the chunk): 1.5–2× faster on whole records than
    /// Householder, the same steps and standard errors within 1e-7 (`tests/lm_factor.rs`).
    /// (Twice measured and left out before the global search and the decimated windows:
    /// its round-off then moved one diagnose refit of `tests/report_basic.rs` into a 200-
    /// iteration crawl; that test passes with it since, BENCHMARKS.md, eighth session.)
    pub fn from_rows(j_rows: &[f64], resid: &[f64], p: usize) -> Self {
        Self::from_rows_cholesky_qr(j_rows, resid, p)
    }

    /// Cholesky QR with the Householder fallback of its guard.
    pub fn from_rows_cholesky_qr(j_rows: &[f64], resid: &[f64], p: usize) -> Self {
        Self::from_rows_gram(j_rows, resid, p)
            .unwrap_or_else(|| Self::from_rows_householder(j_rows, resid, p))
    }

    /// Cholesky QR of one chunk: the Gram matrix of `[J | r]` by a dgemm (matrixmultiply, SIMD,
    /// ~20× the rate of the column-by-column Householder sweep), its Cholesky factor after
    /// scaling the columns to unit norm. The normal equations square the condition number, so
    /// the guard refuses the chunk (`None`, Householder then) when a scaled pivot² falls below
    /// [`GRAM_PIVOT_MIN`]: a column whose part outside the span of the earlier ones is below
    /// 10⁻⁴·‖column‖ (the f_r column late in a long record is the worst, ~4e-3 at 30 s). Above
    /// it the relative error of R's smallest direction is ≲ ε/pivot² ≈ 1e-7.
    pub fn from_rows_gram(j_rows: &[f64], resid: &[f64], p: usize) -> Option<Self> {
        let n = resid.len();
        assert_eq!(
            j_rows.len(),
            n * p,
            "from_rows: j_rows must hold n*p values"
        );
        if p == 0 || n < 2 * p {
            return None;
        }
        let q = p + 1;
        let mut a = vec![0.0; n * q];
        for (i, (row, &r)) in j_rows.chunks_exact(p).zip(resid).enumerate() {
            a[i * q..i * q + p].copy_from_slice(row);
            a[i * q + p] = r;
        }
        if !a.iter().all(|v| v.is_finite()) {
            return None;
        }
        // G = AᵀA (q×q row-major): A is n×q row-major, Aᵀ read with swapped strides.
        let mut g = vec![0.0; q * q];
        crate::batch::profile::gram_into(&a, n, q, 0.0, &mut g);
        // scale the J columns to unit norm (a zero column stays zero: its R column is zero)
        let d: Vec<f64> = (0..p)
            .map(|i| {
                let v = g[i * q + i];
                if v > 0.0 {
                    1.0 / v.sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        // upper Cholesky factor U of the scaled augmented Gram, row by row (U[i][j], j ≥ i)
        let mut u = vec![0.0; q * q];
        for i in 0..p {
            if d[i] == 0.0 {
                continue;
            }
            let mut piv = g[i * q + i] * d[i] * d[i];
            for k in 0..i {
                piv -= u[k * q + i] * u[k * q + i];
            }
            if !(piv >= GRAM_PIVOT_MIN) {
                return None;
            }
            let uii = piv.sqrt();
            u[i * q + i] = uii;
            for j in i + 1..q {
                let dj = if j < p { d[j] } else { 1.0 };
                let mut s = g[i * q + j] * d[i] * dj;
                for k in 0..i {
                    s -= u[k * q + i] * u[k * q + j];
                }
                u[i * q + j] = s / uii;
            }
        }
        // undo the scaling: R = U D⁻¹ (column j of U over d_j); Qᵀr is U's last column
        let mut r = DMatrix::<f64>::zeros(p, p);
        for i in 0..p {
            for j in i..p {
                if d[j] > 0.0 {
                    r[(i, j)] = u[i * q + j] / d[j];
                }
            }
        }
        let qtr = DVector::from_iterator(p, (0..p).map(|i| u[i * q + p]));
        Some(Linearization {
            r,
            qtr,
            cost: sum_sq(resid),
            n_obs: n,
        })
    }

    /// [`Linearization::from_rows`] by Householder QR, whatever the conditioning. The rows
    /// stream through in blocks of [`QR_ROWS`]: each block is stacked under the R so far and
    /// triangularized again, so the working matrix stays in the core's L2 cache (one
    /// triangularization of all rows at once streamed 48 columns' passes from L3: 28 % of a
    /// breakage fit's time). The flops grow by (P + QR_ROWS)/QR_ROWS; R is the same up to
    /// rounding and row signs.
    pub fn from_rows_householder(j_rows: &[f64], resid: &[f64], p: usize) -> Self {
        let n = resid.len();
        assert_eq!(
            j_rows.len(),
            n * p,
            "from_rows: j_rows must hold n*p values"
        );
        let cost = sum_sq(resid);
        if n <= QR_ROWS + p || p == 0 {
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
            return Self::from_augmented(a, p, cost, n);
        }
        // rows 0..p: [R | Qᵀr] so far (zero at first: zero rows leave R as it is); rows
        // p..p+QR_ROWS: the next block (zero-padded at the end)
        let m = p + QR_ROWS;
        let mut a = DMatrix::<f64>::zeros(m, p + 1);
        for s in (0..n).step_by(QR_ROWS) {
            let e = (s + QR_ROWS).min(n);
            let data = a.as_mut_slice();
            for k in 0..=p {
                data[k * m + p..(k + 1) * m].fill(0.0);
            }
            for (i, row) in j_rows[s * p..e * p].chunks_exact(p).enumerate() {
                for (k, &v) in row.iter().enumerate() {
                    data[k * m + p + i] = v;
                }
            }
            data[p * m + p..p * m + p + (e - s)].copy_from_slice(&resid[s..e]);
            householder_triangularize(&mut a, p);
        }
        Self::from_triangularized(&a, p, cost, n)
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
        Self::from_triangularized(&a, p, cost, n_obs)
    }

    /// `[R | Qᵀr]` from the top rows of a triangularized augmented matrix.
    fn from_triangularized(a: &DMatrix<f64>, p: usize, cost: f64, n_obs: usize) -> Self {
        let mut r = DMatrix::<f64>::zeros(p, p);
        for j in 0..p {
            for i in 0..=j {
                r[(i, j)] = a[(i, j)];
            }
        }
        let qtr = DVector::from_iterator(p, (0..p).map(|i| a[(i, p)]));
        Linearization {
            r,
            qtr,
            cost,
            n_obs,
        }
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
    /// Maximum number of LM iterations; one iteration = one damped solve + one trial cost
    /// (accepted or not).
    pub max_iter: usize,
    /// Stop when both the actual and the predicted relative cost reduction are ≤ ftol.
    pub ftol: f64,
    /// Stop when the trust radius (≥ the scaled step) `Δ ≤ xtol·‖Dx‖`.
    pub xtol: f64,
    /// Stop when `max_j |(Jᵀr)_j| / (‖J_j‖ ‖r‖) ≤ gtol` (cosine of residual and columns).
    pub gtol: f64,
    /// Initial guess for the damping `λ` (relative to `D²`) handed to the first trust-region
    /// solve; only used when the Gauss–Newton step does not fit the initial region.
    pub lambda0: f64,
    /// Lower bounds (length P); `-∞` for none.
    pub lower: Option<Vec<f64>>,
    /// Upper bounds (length P); `+∞` for none.
    pub upper: Option<Vec<f64>>,
    /// `true` = parameter held at its start value.
    pub fixed: Option<Vec<bool>>,
    /// Stop when the Gauss–Newton step over the parameters free to move promises at most
    /// `chi2_tol · σ̂²`, σ̂² = Σr²/(n_obs − p_free) (the noise variance of a fit that explains
    /// its record); 0 = off.
    pub chi2_tol: f64,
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
            chi2_tol: 0.0,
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
    /// The last linearization (for standard errors over another set of free parameters,
    /// e.g. without those that ended at a bound).
    pub linearization: Option<Linearization>,
    /// The solver's state at `x`, to resume from ([`levenberg_marquardt_resume`]).
    pub warm: Option<LmWarm>,
}

/// Where a run stopped, besides `x` and its linearization: the trust radius, the damping,
/// the column scaling and the costs the flat-cost test looks back over.
#[derive(Clone, Debug)]
pub struct LmWarm {
    delta: f64,
    par: f64,
    diag: Vec<f64>,
    accepted_costs: std::collections::VecDeque<f64>,
    /// No step accepted yet (the first one still sets the radius to its length).
    first: bool,
    /// The run stopped at its iteration limit (more iterations may go on).
    at_limit: bool,
}

impl LmResult {
    /// The run stopped at its iteration limit without converging: resuming it goes on.
    pub fn at_iteration_limit(&self) -> bool {
        !self.converged && self.warm.as_ref().is_some_and(|w| w.at_limit)
    }
}

/// Initial trust radius `Δ₀ = TR_FACTOR·‖D x₀‖`. MINPACK recommends 100; 10 keeps the first
/// step from jumping onto a flat plateau (BoxBOD start 1 at 100 lands on b2 ≈ 111, where
/// `∂r/∂b2 = 0` to machine precision, and never leaves) and cost nothing elsewhere on NIST StRD.
const TR_FACTOR: f64 = 10.0;
/// Relative cost change below which two costs cannot be ranked (rounding of Σr²).
const COST_NOISE: f64 = 64.0 * f64::EPSILON;

/// Minimize `Σ r(x)²` from `x0` with Levenberg–Marquardt. See the module docs.
///
/// Panics if `x0`, `lower`, `upper` or `fixed` do not have length `problem.n_params()`, or if
/// some `lower > upper`.
pub fn levenberg_marquardt<P: LeastSquaresProblem>(
    problem: &P,
    x0: &[f64],
    opts: &LmOptions,
) -> LmResult {
    lm_run(problem, x0, opts, None)
}

/// Go on from where `prev` stopped on the same `problem`: up to `opts.max_iter` more
/// iterations from its point, linearization, trust radius and damping (no new linearization,
/// no cold trust region). The result's iterations and evaluations include `prev`'s. A
/// `prev` without its state (none of this solver's) starts afresh from its point.
pub fn levenberg_marquardt_resume<P: LeastSquaresProblem>(
    problem: &P,
    prev: &LmResult,
    opts: &LmOptions,
) -> LmResult {
    let mut r = match (&prev.warm, &prev.linearization) {
        (Some(w), Some(l)) if l.n_params() == problem.n_params() => {
            lm_run(problem, &prev.x, opts, Some((w, l)))
        }
        _ => lm_run(problem, &prev.x, opts, None),
    };
    r.iterations += prev.iterations;
    r.evaluations += prev.evaluations;
    r
}

fn lm_run<P: LeastSquaresProblem>(
    problem: &P,
    x0: &[f64],
    opts: &LmOptions,
    warm: Option<(&LmWarm, &Linearization)>,
) -> LmResult {
    let p = problem.n_params();
    assert_eq!(x0.len(), p, "x0 must have n_params entries");
    let fixed = opts.fixed.clone().unwrap_or_else(|| vec![false; p]);
    let lo = opts
        .lower
        .clone()
        .unwrap_or_else(|| vec![f64::NEG_INFINITY; p]);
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
    let mut lin = match warm {
        Some((_, l)) => l.clone(),
        None => {
            evals += 1;
            problem.linearize(&x)
        }
    };
    assert_eq!(
        lin.n_params(),
        p,
        "linearize returned a system of the wrong size"
    );

    let finish = |x: Vec<f64>,
                  lin: &Linearization,
                  iters,
                  evals,
                  conv: bool,
                  reason: &str,
                  warm: Option<LmWarm>| {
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
            linearization: Some(lin.clone()),
            warm,
        }
    };

    if free.is_empty() {
        return finish(x, &lin, 0, evals, true, "no free parameters", None);
    }
    if !lin.cost.is_finite() {
        return finish(
            x,
            &lin,
            0,
            evals,
            false,
            "non-finite cost at the starting point",
            None,
        );
    }

    let mut diag = vec![0.0; p];
    update_diag(&lin, &mut diag);
    if let Some((w, _)) = warm {
        for (d, &v) in diag.iter_mut().zip(&w.diag) {
            *d = d.max(v);
        }
    }
    let ftol = opts.ftol.max(f64::EPSILON);
    let xtol = opts.xtol.max(f64::EPSILON);
    let scaled_norm = |v: &[f64], diag: &[f64]| -> f64 {
        free.iter()
            .map(|&j| (dsc(diag[j]) * v[j]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut xnorm = scaled_norm(&x, &diag);
    // Trust-region radius in the scaled norm ‖D·‖ (MINPACK: factor·‖Dx₀‖) and the matching
    // damping λ. `lambda0` seeds λ; the radius is the primary control.
    let mut delta = if xnorm > 0.0 {
        TR_FACTOR * xnorm
    } else {
        TR_FACTOR
    };
    let mut par = opts.lambda0.max(0.0);
    let mut first = true;
    let mut iter = 0usize;

    // costs at the last accepted points (for the flat-cost test at the iteration limit)
    let mut accepted_costs: std::collections::VecDeque<f64> = std::collections::VecDeque::new();
    let mut at_limit = false;
    if let Some((w, _)) = warm {
        delta = w.delta;
        par = w.par;
        first = w.first;
        accepted_costs = w.accepted_costs.clone();
    }
    let (converged, reason): (bool, String) = 'outer: loop {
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
            break (
                true,
                format!("gradient test: scaled gradient {gnorm:.3e} <= gtol"),
            );
        }
        if gnorm <= f64::EPSILON {
            break (
                true,
                "gradient orthogonal to the residual to machine precision".into(),
            );
        }
        if opts.chi2_tol > 0.0 {
            let dof = lin.n_obs.saturating_sub(free.len()).max(1) as f64;
            let s2 = lin.cost / dof;
            let gn = gauss_newton_decrease(&lin.r, &lin.qtr, &active);
            if gn <= opts.chi2_tol * s2 {
                break (
                    true,
                    format!(
                        "noise-scale test: Gauss–Newton promises {:.1e} σ̂² more",
                        gn / s2
                    ),
                );
            }
        }

        // Inner loop: shrink the trust region until a step reduces the cost.
        loop {
            if iter >= opts.max_iter {
                // A crawl along a curved, flat valley (e.g. k_km,m ∝ 1/K_m when K_m is
                // poorly determined) ends at the limit with J no longer moving on the
                // noise's scale: the Gauss–Newton model predicts a further reduction of at
                // most ‖Qᵀr‖² (fixed directions included: an upper bound), and the last
                // FLAT_STEPS accepted steps lowered J by less than that too. Both below
                // FLAT_CHI2 σ̂² (a likelihood ratio of e^(-FLAT_CHI2/2)): converged, and said.
                let dof = lin.n_obs.saturating_sub(free.len()).max(1) as f64;
                let s2 = lin.cost / dof;
                let gn = lin.qtr.norm_squared();
                if accepted_costs.len() == FLAT_STEPS {
                    let drop = accepted_costs.front().unwrap() - lin.cost;
                    if drop >= 0.0 && drop < FLAT_CHI2 * s2 && gn < FLAT_CHI2 * s2 {
                        break 'outer (
                            true,
                            format!(
                                "flat cost at the iteration limit: Gauss–Newton predicts {:.1e} σ̂² more, the last {FLAT_STEPS} steps gave {:.1e} σ̂²",
                                gn / s2,
                                drop / s2
                            ),
                        );
                    }
                }
                at_limit = true;
                break 'outer (false, "maximum number of iterations reached".into());
            }
            iter += 1;
            let (par_new, da) = lmpar(&lin.r, &lin.qtr, &active, &diag, delta, par);
            par = par_new;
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
                break 'outer (
                    false,
                    "non-finite step (singular or non-finite system)".into(),
                );
            }
            let pnorm = scaled_norm(&step, &diag);
            if first {
                delta = delta.min(pnorm);
            }
            let cost_old = lin.cost;
            let ct = problem.cost(&xt);
            evals += 1;
            // Relative reductions (of Σr²), as in MINPACK.
            let fnorm = cost_old.sqrt();
            let fnorm1 = if ct.is_finite() {
                ct.sqrt()
            } else {
                f64::INFINITY
            };
            let actred = if 0.1 * fnorm1 < fnorm {
                1.0 - (fnorm1 / fnorm).powi(2)
            } else {
                -1.0
            };
            let sv = DVector::from_column_slice(&step);
            let rp2 = (&lin.r * &sv).norm_squared();
            let (prered, dirder) = if projected {
                let gp = g.dot(&sv);
                ((-2.0 * gp - rp2) / cost_old, gp / cost_old)
            } else {
                let t1 = rp2 / cost_old;
                let t2 = par * pnorm * pnorm / cost_old;
                (t1 + 2.0 * t2, -(t1 + t2))
            };
            let ratio = if prered != 0.0 { actred / prered } else { 0.0 };

            // Update the trust region.
            if ratio <= 0.25 {
                let mut temp = if actred >= 0.0 {
                    0.5
                } else {
                    0.5 * dirder / (dirder + 0.5 * actred)
                };
                if 0.1 * fnorm1 >= fnorm || !(temp >= 0.1) {
                    temp = 0.1;
                }
                delta = temp * delta.min(pnorm / 0.1);
                par /= temp;
            } else if par == 0.0 || ratio >= 0.75 {
                delta = pnorm / 0.5;
                par *= 0.5;
            }

            // A step whose predicted and actual reductions are both at the rounding level of
            // the cost cannot be ranked by cost; near a minimum it is a Gauss–Newton polish step,
            // so take it (the cost cannot rise by more than rounding).
            let at_noise = ct.is_finite() && prered <= COST_NOISE && actred.abs() <= COST_NOISE;
            let accepted = ct.is_finite() && (ratio >= 1e-4 || at_noise);
            if accepted {
                let new_lin = problem.linearize(&xt);
                evals += 1;
                if !new_lin.cost.is_finite() {
                    break 'outer (
                        false,
                        "linearize gave a non-finite cost at an accepted point".into(),
                    );
                }
                x = xt;
                lin = new_lin;
                accepted_costs.push_back(lin.cost);
                if accepted_costs.len() > FLAT_STEPS {
                    accepted_costs.pop_front();
                }
                update_diag(&lin, &mut diag);
                xnorm = scaled_norm(&x, &diag);
                first = false;
            }

            if ct.is_finite() && actred.abs() <= ftol && prered <= ftol && 0.5 * ratio <= 1.0 {
                break 'outer (true, "ftol test: relative cost reduction below ftol".into());
            }
            if delta <= xtol * xnorm {
                break 'outer (
                    true,
                    "xtol test: trust region below xtol relative to x".into(),
                );
            }
            if !(delta > 0.0) || delta < f64::MIN_POSITIVE * 1e10 {
                break 'outer (
                    false,
                    "trust region collapsed: no reducing step found".into(),
                );
            }
            if accepted {
                break;
            }
        }
    };
    let state = LmWarm {
        delta,
        par,
        diag,
        accepted_costs,
        first,
        at_limit,
    };
    finish(x, &lin, iter, evals, converged, &reason, Some(state))
}

/// What the Gauss–Newton step over the `active` columns lowers Σr² by on the linear model:
/// ‖P_A Qᵀr‖², the part of Qᵀr in the span of R's active columns (by a Householder QR of
/// `[R_A | Qᵀr]`; all of ‖Qᵀr‖² when every column is active and R has full rank).
fn gauss_newton_decrease(r: &DMatrix<f64>, qtr: &DVector<f64>, active: &[usize]) -> f64 {
    let p = r.nrows();
    let na = active.len();
    if na == 0 {
        return 0.0;
    }
    let mut a = DMatrix::<f64>::zeros(p.max(na), na + 1);
    for (k, &j) in active.iter().enumerate() {
        for i in 0..p {
            a[(i, k)] = r[(i, j)];
        }
    }
    for i in 0..p {
        a[(i, na)] = qtr[i];
    }
    householder_triangularize(&mut a, na);
    (0..na.min(p)).map(|i| a[(i, na)] * a[(i, na)]).sum()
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
fn solve_damped(
    r: &DMatrix<f64>,
    qtr: &DVector<f64>,
    active: &[usize],
    d: &[f64],
    lambda: f64,
) -> Vec<f64> {
    solve_damped_s(r, qtr, active, d, lambda).0
}

/// As [`solve_damped`], also returning the triangularized stack (its top na×na block `S`
/// satisfies `SᵀS = R_AᵀR_A + λ D_A²`).
fn solve_damped_s(
    r: &DMatrix<f64>,
    qtr: &DVector<f64>,
    active: &[usize],
    d: &[f64],
    lambda: f64,
) -> (Vec<f64>, DMatrix<f64>) {
    let p = r.nrows();
    let na = active.len();
    let sl = lambda.sqrt();
    let m = p + na;
    let mut a = DMatrix::<f64>::zeros(m.max(1), na + 1);
    if na == 0 {
        return (vec![], a);
    }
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
    (back_substitute(&a, na), a)
}

/// Solve `Sᵀ y = b` with `S` the upper-triangular na×na block at the top of `a`.
fn forward_substitute_t(a: &DMatrix<f64>, b: &[f64]) -> Vec<f64> {
    let na = b.len();
    let mut y = vec![0.0; na];
    for i in 0..na {
        let mut s = b[i];
        for k in 0..i {
            s -= a[(k, i)] * y[k];
        }
        y[i] = s / a[(i, i)];
    }
    y
}

/// MINPACK `lmpar`: the damping `λ ≥ 0` for which the step `δ(λ)` of
/// `[R; √λ D] δ = [−qtr; 0]` has `‖Dδ‖ ≈ Δ` (within 10 %), or `λ = 0` if the Gauss–Newton step
/// already lies inside the region. Returns `(λ, δ over the active columns)`.
fn lmpar(
    r: &DMatrix<f64>,
    qtr: &DVector<f64>,
    active: &[usize],
    d: &[f64],
    delta: f64,
    par0: f64,
) -> (f64, Vec<f64>) {
    let dwarf = f64::MIN_POSITIVE;
    let dn = |v: &[f64]| -> f64 {
        v.iter()
            .zip(active)
            .map(|(x, &j)| (dsc(d[j]) * x).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let newton_denominator = |s: &DMatrix<f64>, v: &[f64], dxnorm: f64| -> f64 {
        let wa: Vec<f64> = v
            .iter()
            .zip(active)
            .map(|(x, &j)| dsc(d[j]) * dsc(d[j]) * x / dxnorm)
            .collect();
        let y = forward_substitute_t(s, &wa);
        y.iter().map(|v| v * v).sum::<f64>()
    };
    let (x0, s0) = solve_damped_s(r, qtr, active, d, 0.0);
    let mut dxnorm = dn(&x0);
    let mut fp = dxnorm - delta;
    if !(fp > 0.1 * delta) {
        return (0.0, x0);
    }
    let na = active.len();
    let full_rank = (0..na).all(|i| s0[(i, i)] != 0.0);
    let mut parl = 0.0;
    if full_rank {
        let den = newton_denominator(&s0, &x0, dxnorm);
        if den.is_finite() && den > 0.0 {
            parl = fp / delta / den;
        }
    }
    let gnorm = active
        .iter()
        .map(|&j| {
            let gj: f64 = (0..=j.min(r.nrows() - 1)).map(|i| r[(i, j)] * qtr[i]).sum();
            (gj / dsc(d[j])).powi(2)
        })
        .sum::<f64>()
        .sqrt();
    let mut paru = gnorm / delta;
    if paru == 0.0 {
        paru = dwarf / delta.min(0.1);
    }
    let mut par = par0.max(parl).min(paru);
    if par == 0.0 {
        par = gnorm / dxnorm;
    }
    let mut best = x0;
    for it in 1..=10 {
        if par == 0.0 {
            par = dwarf.max(0.001 * paru);
        }
        let (xs, s) = solve_damped_s(r, qtr, active, d, par);
        dxnorm = dn(&xs);
        let temp = fp;
        fp = dxnorm - delta;
        best = xs;
        if fp.abs() <= 0.1 * delta || (parl == 0.0 && fp <= temp && temp < 0.0) || it == 10 {
            break;
        }
        let parc = fp / delta / newton_denominator(&s, &best, dxnorm);
        if fp > 0.0 {
            parl = parl.max(par);
        }
        if fp < 0.0 {
            paru = paru.min(par);
        }
        par = parl.max(par + parc);
        if !par.is_finite() {
            par = paru;
        }
    }
    (par, best)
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
/// Rows per block of [`Linearization::from_rows_householder`]: (P + 512) × (P + 1) f64 is
/// 220 KB at P = 48, inside a 1–2 MB L2 with room for the next block's rows.
pub const QR_ROWS: usize = 512;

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
        if !scale.is_finite() {
            // a column already reduced to rounding below its earlier twins (many equal
            // columns, e.g. a speed profile's knots long past on a chunk: each twin's
            // remainder is ε times the previous one's) underflows vᵀv: it is zero there
            v[0] = akk;
            v[1..].fill(0.0);
            continue;
        }
        for jj in 0..(n - k - 1) {
            let c = &mut right[jj * m + k..jj * m + m];
            let s = dot(v, c);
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

/// Dot product with four independent accumulators, so that the compiler vectorises it
/// (a plain `.sum()` fixes the order of the additions and stays scalar).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f64 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// The first position k of the triangularized unit columns whose pivot is at rounding level:
/// column k lies in the span of columns 0..k (every one when no column is nonzero).
fn singular_at(a: &DMatrix<f64>, nf: usize) -> Option<usize> {
    let dmax = (0..nf).map(|i| a[(i, i)].abs()).fold(0.0f64, f64::max);
    if !(dmax > 0.0) {
        return Some(0);
    }
    (0..nf).find(|&i| !(a[(i, i)].abs() > dmax * (nf as f64) * f64::EPSILON))
}

/// R[:, cols] with each column scaled to unit norm, triangularized, and the scales. The rank
/// test on it is blind to the parameters' scales (k_km,m ∝ 1/K_m grows by 50× along the
/// breakage valley when K_m ends small: seed 100022, whose unscaled R failed the test with J
/// below J(truth)).
fn unit_triangular(lin: &Linearization, cols: &[usize]) -> (DMatrix<f64>, Vec<f64>) {
    let p = lin.n_params();
    let nf = cols.len();
    let mut a = DMatrix::<f64>::zeros(p.max(nf), nf);
    let mut scale = vec![1.0; nf];
    for (k, &j) in cols.iter().enumerate() {
        let norm = (0..p).map(|i| lin.r[(i, j)].powi(2)).sum::<f64>().sqrt();
        if norm > 0.0 && norm.is_finite() {
            scale[k] = 1.0 / norm;
        }
        for i in 0..p {
            a[(i, k)] = lin.r[(i, j)] * scale[k];
        }
    }
    householder_triangularize(&mut a, nf);
    (a, scale)
}

/// Where R over `free` is numerically singular: the members of `free` that, removed one at
/// a time in column order (each the first column in the span of those before it), leave a
/// full-rank set; empty when it already has full rank.
pub fn dependent_columns(lin: &Linearization, free: &[usize]) -> Vec<usize> {
    let mut keep = free.to_vec();
    let mut dropped = Vec::new();
    while !keep.is_empty() {
        let (a, _) = unit_triangular(lin, &keep);
        match singular_at(&a, keep.len()) {
            Some(k) => dropped.push(keep.remove(k)),
            None => break,
        }
    }
    dropped
}

/// `s² (R_FᵀR_F)⁻¹` over the free columns `free`, embedded in P×P, and the standard errors.
pub fn covariance(lin: &Linearization, free: &[usize]) -> (Option<DMatrix<f64>>, Vec<f64>) {
    let p = lin.n_params();
    let nf = free.len();
    let nan = vec![f64::NAN; p];
    if nf == 0 {
        return (Some(DMatrix::zeros(p, p)), vec![0.0; p]);
    }
    if lin.n_obs <= nf || !lin.cost.is_finite() {
        return (None, nan);
    }
    let (a, scale) = unit_triangular(lin, free);
    if singular_at(&a, nf).is_some() {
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
            cov[(i, j)] = cf[(a_, b_)] * scale[a_] * scale[b_];
        }
    }
    let stderr = (0..p).map(|j| cov[(j, j)].max(0.0).sqrt()).collect();
    (Some(cov), stderr)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Jacobian with a column that is another's multiple (and columns 1e9 apart in scale):
    /// the dependent one is named, the rest get finite errors equal to those of the
    /// problem without it.
    #[test]
    fn dependent_columns_are_named_and_the_rest_keep_errors() {
        let n = 50;
        let j = DMatrix::from_fn(n, 4, |i, k| {
            let t = i as f64 / n as f64;
            match k {
                0 => 1.0,
                1 => 1e9 * t,
                2 => 2.0 * t, // 2e-9 × column 1
                _ => (7.0 * t).sin(),
            }
        });
        let r = DVector::from_fn(n, |i, _| ((i as f64) * 1.7).sin() * 0.1);
        let lin = Linearization::from_dense(&j, &r);
        let all = [0, 1, 2, 3];
        assert!(covariance(&lin, &all).0.is_none());
        assert_eq!(dependent_columns(&lin, &all), vec![2]);
        let (cov, se) = covariance(&lin, &[0, 1, 3]);
        assert!(cov.is_some());
        // the same errors from the Jacobian without column 2 (both with 3 free parameters)
        let j3 = DMatrix::from_fn(n, 3, |i, k| j[(i, [0, 1, 3][k])]);
        let lin3 = Linearization::from_dense(&j3, &r);
        let (_, se3) = covariance(&lin3, &[0, 1, 2]);
        for (a, b) in [(0, 0), (1, 1), (3, 2)] {
            assert!(
                ((se[a] - se3[b]) / se3[b]).abs() < 1e-9,
                "{a}: {} vs {}",
                se[a],
                se3[b]
            );
        }
        assert_eq!(se[2], 0.0);
    }

    /// y = a·exp(−b t) + c·sin(ω t) with Gaussian-like noise of known σ.
    struct Decay {
        t: Vec<f64>,
        y: Vec<f64>,
    }

    impl Decay {
        fn new(n: usize, sigma: f64) -> Decay {
            let t: Vec<f64> = (0..n).map(|i| i as f64 / n as f64 * 4.0).collect();
            // a deterministic noise: sums of incommensurate sines, ~unit variance
            let y = t
                .iter()
                .enumerate()
                .map(|(i, &t)| {
                    let k = i as f64;
                    let e = (k * 12.9898).sin() * 43758.5453;
                    let u = e - e.floor() - 0.5;
                    3.0 * (-1.3 * t).exp() + 0.7 * (5.1 * t).sin() + sigma * u * 12f64.sqrt()
                })
                .collect();
            Decay { t, y }
        }
        fn resid(&self, x: &[f64]) -> Vec<f64> {
            self.t
                .iter()
                .zip(&self.y)
                .map(|(&t, &y)| x[0] * (-x[1] * t).exp() + x[2] * (x[3] * t).sin() - y)
                .collect()
        }
    }

    impl LeastSquaresProblem for Decay {
        fn n_params(&self) -> usize {
            4
        }
        fn cost(&self, x: &[f64]) -> f64 {
            sum_sq(&self.resid(x))
        }
        fn linearize(&self, x: &[f64]) -> Linearization {
            let r = DVector::from_vec(self.resid(x));
            let j = DMatrix::from_fn(self.t.len(), 4, |i, k| {
                let t = self.t[i];
                match k {
                    0 => (-x[1] * t).exp(),
                    1 => -x[0] * t * (-x[1] * t).exp(),
                    2 => (x[3] * t).sin(),
                    _ => x[2] * t * (x[3] * t).cos(),
                }
            });
            Linearization::from_dense(&j, &r)
        }
    }

    /// The noise-scale stop ends in fewer iterations than MINPACK's ftol of 1e-10 and within
    /// √chi2_tol standard errors of the tight minimum (every parameter), J within chi2_tol σ̂².
    #[test]
    fn noise_scale_stop_is_within_its_bound_of_the_minimum() {
        let prob = Decay::new(4000, 0.05);
        let x0 = [2.0, 0.8, 1.0, 5.0];
        let tight = LmOptions {
            ftol: 1e-15,
            xtol: 1e-15,
            ..LmOptions::default()
        };
        let r_tight = levenberg_marquardt(&prob, &x0, &tight);
        assert!(r_tight.converged, "{}", r_tight.reason);
        let tau = 1e-2;
        let noisy = LmOptions {
            ftol: 1e-15,
            xtol: 1e-15,
            chi2_tol: tau,
            ..LmOptions::default()
        };
        let r = levenberg_marquardt(&prob, &x0, &noisy);
        assert!(
            r.converged && r.reason.starts_with("noise-scale"),
            "{}",
            r.reason
        );
        assert!(
            r.iterations < r_tight.iterations,
            "{} vs {}",
            r.iterations,
            r_tight.iterations
        );
        let s2 = r_tight.cost / (4000.0 - 4.0);
        assert!(
            r.cost - r_tight.cost <= tau * s2,
            "ΔJ {} σ̂²",
            (r.cost - r_tight.cost) / s2
        );
        for k in 0..4 {
            let z = (r.x[k] - r_tight.x[k]).abs() / r_tight.stderr[k];
            assert!(
                z <= tau.sqrt(),
                "parameter {k}: {z} SE from the tight minimum"
            );
        }
    }

    /// A run resumed after k iterations follows the uninterrupted run step for step: the
    /// same point, cost and iteration count, bit for bit.
    #[test]
    fn resumed_run_is_the_uninterrupted_run() {
        let prob = Decay::new(2000, 0.05);
        let x0 = [1.0, 0.3, 2.0, 4.6];
        let all = LmOptions {
            ftol: 1e-15,
            xtol: 1e-15,
            max_iter: 60,
            ..LmOptions::default()
        };
        let whole = levenberg_marquardt(&prob, &x0, &all);
        assert!(whole.iterations > 6, "{} iterations", whole.iterations);
        for k in [1, 3, 6] {
            let part = levenberg_marquardt(
                &prob,
                &x0,
                &LmOptions {
                    max_iter: k,
                    ..all.clone()
                },
            );
            assert!(part.at_iteration_limit());
            let rest = levenberg_marquardt_resume(
                &prob,
                &part,
                &LmOptions {
                    max_iter: 60 - k,
                    ..all.clone()
                },
            );
            assert_eq!(rest.x, whole.x, "resumed after {k}");
            assert_eq!(rest.cost, whole.cost);
            assert_eq!(rest.iterations, whole.iterations);
            assert_eq!(rest.converged, whole.converged);
        }
    }
}
