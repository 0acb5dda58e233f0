//! The LM loop: a run's state ([`Run`]) and its steps: the convergence tests at a point, one
//! damped trial step inside the trust region, the region's update, the acceptance.

use nalgebra::DVector;

use super::covariance::covariance;
use super::linalg::{dsc, gauss_newton_decrease, lmpar};
use super::{
    LeastSquaresProblem, Linearization, LmOptions, LmResult, LmWarm, COST_NOISE, FLAT_CHI2,
    FLAT_STEPS, TR_FACTOR,
};

/// Why a run stopped: converged, and the reason.
type Stop = (bool, String);

/// A run's state between its steps.
struct Run<'a, P> {
    problem: &'a P,
    opts: &'a LmOptions,
    p: usize,
    free: Vec<usize>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    x: Vec<f64>,
    lin: Linearization,
    evals: usize,
    /// Column scaling D (max-so-far column norms of R).
    diag: Vec<f64>,
    xnorm: f64,
    /// Trust-region radius in the scaled norm ‖D·‖ and the matching damping λ.
    delta: f64,
    par: f64,
    /// No step accepted yet (the first one sets the radius to its length).
    first: bool,
    iter: usize,
    /// Costs at the last accepted points (for the flat-cost test at the iteration limit).
    accepted_costs: std::collections::VecDeque<f64>,
    at_limit: bool,
}

/// One trial step's outcome.
enum Trial {
    Accepted,
    Rejected,
    Stop(Stop),
}

/// Minimize from `x0`, or go on from a previous run's state `warm` at `x0`.
pub(super) fn lm_run<P: LeastSquaresProblem>(
    problem: &P,
    x0: &[f64],
    opts: &LmOptions,
    warm: Option<(&LmWarm, &Linearization)>,
) -> LmResult {
    let mut run = Run::new(problem, x0, opts, warm);
    if run.free.is_empty() {
        return run.result(0, true, "no free parameters", None);
    }
    if !run.lin.cost.is_finite() {
        return run.result(0, false, "non-finite cost at the starting point", None);
    }
    run.scale(warm.map(|(w, _)| w));
    let (converged, reason) = run.iterate();
    let state = LmWarm {
        delta: run.delta,
        par: run.par,
        diag: run.diag.clone(),
        accepted_costs: run.accepted_costs.clone(),
        first: run.first,
        at_limit: run.at_limit,
    };
    run.result(run.iter, converged, &reason, Some(state))
}

impl<'a, P: LeastSquaresProblem> Run<'a, P> {
    /// The start: bounds checked, `x0` projected onto them, its linearization (or the
    /// warm run's).
    fn new(
        problem: &'a P,
        x0: &[f64],
        opts: &'a LmOptions,
        warm: Option<(&LmWarm, &Linearization)>,
    ) -> Self {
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
        let lin = match warm {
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
        Run {
            problem,
            opts,
            p,
            free,
            lo,
            hi,
            x,
            lin,
            evals,
            diag: vec![0.0; p],
            xnorm: 0.0,
            delta: 0.0,
            par: 0.0,
            first: true,
            iter: 0,
            accepted_costs: std::collections::VecDeque::new(),
            at_limit: false,
        }
    }

    /// The column scaling, the trust radius (MINPACK: factor·‖Dx₀‖) and the damping
    /// (`lambda0` seeds λ; the radius is the primary control), or the warm run's.
    fn scale(&mut self, warm: Option<&LmWarm>) {
        update_diag(&self.lin, &mut self.diag);
        if let Some(w) = warm {
            for (d, &v) in self.diag.iter_mut().zip(&w.diag) {
                *d = d.max(v);
            }
        }
        self.xnorm = self.scaled_norm(&self.x);
        self.delta = if self.xnorm > 0.0 {
            TR_FACTOR * self.xnorm
        } else {
            TR_FACTOR
        };
        self.par = self.opts.lambda0.max(0.0);
        if let Some(w) = warm {
            self.delta = w.delta;
            self.par = w.par;
            self.first = w.first;
            self.accepted_costs = w.accepted_costs.clone();
        }
    }

    /// ‖D v‖ over the free parameters.
    fn scaled_norm(&self, v: &[f64]) -> f64 {
        self.free
            .iter()
            .map(|&j| (dsc(self.diag[j]) * v[j]).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    fn result(&self, iters: usize, conv: bool, reason: &str, warm: Option<LmWarm>) -> LmResult {
        let (covariance, stderr) = covariance(&self.lin, &self.free);
        LmResult {
            x: self.x.clone(),
            cost: self.lin.cost,
            iterations: iters,
            evaluations: self.evals,
            converged: conv,
            reason: reason.to_string(),
            covariance,
            stderr,
            linearization: Some(self.lin.clone()),
            warm,
        }
    }

    /// The outer loop: the tests at the current point, then trial steps with a shrinking
    /// trust region until one reduces the cost.
    fn iterate(&mut self) -> Stop {
        loop {
            let (g, active) = match self.tests() {
                Ok(v) => v,
                Err(stop) => return stop,
            };
            loop {
                if self.iter >= self.opts.max_iter {
                    return self.at_iteration_limit();
                }
                match self.trial(&g, &active) {
                    Trial::Accepted => break,
                    Trial::Rejected => continue,
                    Trial::Stop(stop) => return stop,
                }
            }
        }
    }

    /// The convergence tests at the current point (zero residual, gradient, noise scale);
    /// else the gradient and the free parameters that may move (not on a bound with the
    /// gradient pushing outward).
    fn tests(&self) -> Result<(DVector<f64>, Vec<usize>), Stop> {
        let (lin, x, opts) = (&self.lin, &self.x, self.opts);
        if lin.cost == 0.0 {
            return Err((true, "zero residual".into()));
        }
        let g = lin.gradient();
        if g.iter().any(|v| !v.is_finite()) {
            return Err((false, "non-finite Jacobian".into()));
        }
        let active: Vec<usize> = self
            .free
            .iter()
            .copied()
            .filter(|&j| {
                !((x[j] <= self.lo[j] && g[j] > 0.0) || (x[j] >= self.hi[j] && g[j] < 0.0))
            })
            .collect();
        if active.is_empty() {
            return Err((
                true,
                "every free parameter is on a bound with the gradient pointing outward".into(),
            ));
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
            return Err((
                true,
                format!("gradient test: scaled gradient {gnorm:.3e} <= gtol"),
            ));
        }
        if gnorm <= f64::EPSILON {
            return Err((
                true,
                "gradient orthogonal to the residual to machine precision".into(),
            ));
        }
        if opts.chi2_tol > 0.0 {
            let dof = lin.n_obs.saturating_sub(self.free.len()).max(1) as f64;
            let s2 = lin.cost / dof;
            let gn = gauss_newton_decrease(&lin.r, &lin.qtr, &active);
            if gn <= opts.chi2_tol * s2 {
                return Err((
                    true,
                    format!(
                        "noise-scale test: Gauss–Newton promises {:.1e} σ̂² more",
                        gn / s2
                    ),
                ));
            }
        }
        Ok((g, active))
    }

    /// The iteration limit. A crawl along a curved, flat valley (e.g. k_km,m ∝ 1/K_m when
    /// K_m is poorly determined) ends at the limit with J no longer moving on the noise's
    /// scale: the Gauss–Newton model predicts a further reduction of at most ‖Qᵀr‖² (fixed
    /// directions included: an upper bound), and the last FLAT_STEPS accepted steps lowered
    /// J by less than that too. Both below FLAT_CHI2 σ̂² (a likelihood ratio of
    /// e^(-FLAT_CHI2/2)): converged, and said.
    fn at_iteration_limit(&mut self) -> Stop {
        let lin = &self.lin;
        let dof = lin.n_obs.saturating_sub(self.free.len()).max(1) as f64;
        let s2 = lin.cost / dof;
        let gn = lin.qtr.norm_squared();
        if self.accepted_costs.len() == FLAT_STEPS {
            let drop = self.accepted_costs.front().unwrap() - lin.cost;
            if drop >= 0.0 && drop < FLAT_CHI2 * s2 && gn < FLAT_CHI2 * s2 {
                return (
                    true,
                    format!(
                        "flat cost at the iteration limit: Gauss–Newton predicts {:.1e} σ̂² more, the last {FLAT_STEPS} steps gave {:.1e} σ̂²",
                        gn / s2,
                        drop / s2
                    ),
                );
            }
        }
        self.at_limit = true;
        (false, "maximum number of iterations reached".into())
    }

    /// One iteration: the damped step inside the trust region (projected onto the box),
    /// its gain ratio, the region's update, the acceptance and the MINPACK tests.
    fn trial(&mut self, g: &DVector<f64>, active: &[usize]) -> Trial {
        self.iter += 1;
        let (par_new, da) = lmpar(
            &self.lin.r,
            &self.lin.qtr,
            active,
            &self.diag,
            self.delta,
            self.par,
        );
        self.par = par_new;
        let (x, p) = (&self.x, self.p);
        let mut xt = x.clone();
        let mut projected = false;
        for (k, &j) in active.iter().enumerate() {
            let v = x[j] + da[k];
            let c = v.max(self.lo[j]).min(self.hi[j]);
            if c != v {
                projected = true;
            }
            xt[j] = c;
        }
        let step: Vec<f64> = (0..p).map(|j| xt[j] - x[j]).collect();
        if step.iter().any(|v| !v.is_finite()) {
            return Trial::Stop((
                false,
                "non-finite step (singular or non-finite system)".into(),
            ));
        }
        let pnorm = self.scaled_norm(&step);
        if self.first {
            self.delta = self.delta.min(pnorm);
        }
        let cost_old = self.lin.cost;
        let ct = self.problem.cost(&xt);
        self.evals += 1;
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
        let rp2 = (&self.lin.r * &sv).norm_squared();
        let (prered, dirder) = if projected {
            let gp = g.dot(&sv);
            ((-2.0 * gp - rp2) / cost_old, gp / cost_old)
        } else {
            let t1 = rp2 / cost_old;
            let t2 = self.par * pnorm * pnorm / cost_old;
            (t1 + 2.0 * t2, -(t1 + t2))
        };
        // A projected step can be uphill in the model (prered ≤ 0): it has no gain ratio
        // (a rising cost over a rising prediction would read as a good one), so it counts
        // as a failed step: refused, the region shrunk.
        let ratio = if prered > 0.0 { actred / prered } else { 0.0 };
        self.update_region(ratio, actred, dirder, fnorm, fnorm1, pnorm);

        // A step whose predicted and actual reductions are both at the rounding level of
        // the cost cannot be ranked by cost; near a minimum it is a Gauss–Newton polish
        // step, so take it (the cost cannot rise by more than rounding).
        let at_noise = ct.is_finite() && prered <= COST_NOISE && actred.abs() <= COST_NOISE;
        let accepted = ct.is_finite() && (ratio >= 1e-4 || at_noise);
        if accepted {
            if let Err(stop) = self.accept(xt) {
                return Trial::Stop(stop);
            }
        }
        if let Some(stop) = self.minpack_tests(ct, actred, prered, ratio) {
            return Trial::Stop(stop);
        }
        if accepted {
            Trial::Accepted
        } else {
            Trial::Rejected
        }
    }

    /// The trust region after a step of gain `ratio`: shrunk below 0.25 (down to ×0.1,
    /// cubic-interpolated), twice the step above 0.75.
    fn update_region(
        &mut self,
        ratio: f64,
        actred: f64,
        dirder: f64,
        fnorm: f64,
        fnorm1: f64,
        pnorm: f64,
    ) {
        if ratio <= 0.25 {
            let mut temp = if actred >= 0.0 {
                0.5
            } else {
                0.5 * dirder / (dirder + 0.5 * actred)
            };
            if 0.1 * fnorm1 >= fnorm || !(temp >= 0.1) {
                temp = 0.1;
            }
            // MINPACK's rule assumes a descent step (dirder < 0); a projected step that is
            // not one would otherwise keep or grow the region it failed in
            temp = temp.min(0.5);
            self.delta = temp * self.delta.min(pnorm / 0.1);
            self.par /= temp;
        } else if self.par == 0.0 || ratio >= 0.75 {
            self.delta = pnorm / 0.5;
            self.par *= 0.5;
        }
    }

    /// Move to the accepted point `xt`: its linearization, the scaling.
    fn accept(&mut self, xt: Vec<f64>) -> Result<(), Stop> {
        let new_lin = self.problem.linearize(&xt);
        self.evals += 1;
        if !new_lin.cost.is_finite() {
            return Err((
                false,
                "linearize gave a non-finite cost at an accepted point".into(),
            ));
        }
        self.x = xt;
        self.lin = new_lin;
        self.accepted_costs.push_back(self.lin.cost);
        if self.accepted_costs.len() > FLAT_STEPS {
            self.accepted_costs.pop_front();
        }
        update_diag(&self.lin, &mut self.diag);
        self.xnorm = self.scaled_norm(&self.x);
        self.first = false;
        Ok(())
    }

    /// MINPACK's ftol and xtol tests and the collapsed trust region.
    fn minpack_tests(&self, ct: f64, actred: f64, prered: f64, ratio: f64) -> Option<Stop> {
        let ftol = self.opts.ftol.max(f64::EPSILON);
        let xtol = self.opts.xtol.max(f64::EPSILON);
        if ct.is_finite() && actred.abs() <= ftol && prered <= ftol && 0.5 * ratio <= 1.0 {
            return Some((true, "ftol test: relative cost reduction below ftol".into()));
        }
        if self.delta <= xtol * self.xnorm {
            return Some((
                true,
                "xtol test: trust region below xtol relative to x".into(),
            ));
        }
        if !(self.delta > 0.0) || self.delta < f64::MIN_POSITIVE * 1e10 {
            return Some((
                false,
                "trust region collapsed: no reducing step found".into(),
            ));
        }
        None
    }
}

/// Marquardt's column scaling: each D_j the largest norm of R's column j so far.
fn update_diag(lin: &Linearization, diag: &mut [f64]) {
    for (j, d) in diag.iter_mut().enumerate() {
        let cn = lin.r.column(j).norm();
        if cn.is_finite() && cn > *d {
            *d = cn;
        }
    }
}
