//! Levenberg–Marquardt on the reduced linear system: one cohesive algorithm (MINPACK's
//! lmder/lmpar with its QR and Cholesky-QR reductions and the covariance they give), split by
//! concern: the loop (`run.rs`), the reduced system (`linearization.rs`), the step's linear
//! algebra (`linalg.rs`: QR, lmpar), the covariance (`covariance.rs`).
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

use nalgebra::DMatrix;

mod covariance;
mod linalg;
mod linearization;
mod run;

pub use covariance::{covariance, dependent_columns};
pub use linearization::{Linearization, GRAM_PIVOT_MIN, QR_ROWS};
use run::lm_run;

/// Accepted steps the flat-cost test looks back over at the iteration limit.
const FLAT_STEPS: usize = 10;
/// Bound, in σ̂² = J/(n − p), on both the Gauss–Newton predicted reduction and the drop of J
/// over those steps below which the cost is flat.
const FLAT_CHI2: f64 = 0.1;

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

#[cfg(test)]
mod tests {
    use super::linalg::sum_sq;
    use super::*;
    use nalgebra::{DMatrix, DVector};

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
