//! Where a standard error cannot be trusted: the linearization behind s²(JᵀJ)⁻¹ holds only
//! while the model is nearly linear over the interval it reports (Bates & Watts 1980,
//! curvature measures of nonlinearity; the profile-t view of Bates & Watts 1988 §6).
//!
//! For each free parameter i the direction in which it moves by ±2 standard errors while
//! the others follow their correlation (v = 2·C e_i/√C_ii, the linear approximation's
//! profile direction) is stepped both ways on a sample of the record. The model's
//! second-order change a = ½(p(x+v) + p(x−v)) − p(x) is split: what the other parameters'
//! columns can absorb (re-optimising them, as the profile of parameter i does) is removed,
//! and the rest is compared with the first-order change ½(p(x+v) − p(x−v)). Above
//! [`NONLINEAR_TOL`], ±SE is not the interval the record gives: e.g. k_km,m when K_m itself is
//! poorly determined (the record fixes the product k_km,m K_m of Eq. 8, and k_km,m ∝ 1/K_m
//! along it), while f_r, whose direction bends only through parameters that absorb it, keeps
//! its interval.

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::batch::profile::solve_psd;
use crate::model::Model;

/// Standard errors along which the profile direction is stepped.
const C_STEP: f64 = 2.0;
/// Ratio of the unabsorbed second-order to the first-order model change at ±2 SE above
/// which an error is flagged: the quadratic term grows with the step, so at ±4 SE (where a
/// truth can still lie) it would reach 20 % of the linear one and the interval be lopsided.
/// Well-determined parameters sit at 1e-7–3e-2 (amplitudes, phases, f_r, θ_b, κ_b on the
/// random truths of tests/global_search.rs); k_km,m with a poorly determined K_m at 0.18–0.26.
pub const NONLINEAR_TOL: f64 = 0.1;
/// Samples per block and blocks of the test (spread over the record).
const BLOCK: usize = 1024;
const BLOCKS: usize = 8;

/// Free parameters (model index, curvature ratio) whose standard error the model's
/// curvature over ±2 SE makes unreliable; `cov` is the covariance over the free parameters
/// (P×P, zero rows for the others), `n` the record's length.
pub fn nonlinear_errors(
    model: &Model,
    x: &[f64],
    fs: f64,
    n: usize,
    cov: &DMatrix<f64>,
) -> Vec<(usize, f64)> {
    let p = model.n_params();
    let len = BLOCK.min(n.max(1));
    let starts = Model::spread_blocks(n, len, BLOCKS);
    let eval = |xv: &[f64]| -> Vec<f64> {
        let mut out = vec![0.0; starts.len() * len];
        for (o, &k0) in out.chunks_mut(len).zip(&starts) {
            model.eval_range(xv, fs, k0, o);
        }
        out
    };
    let (p0, cols) = model.jacobian_at(x, fs, &starts, len);
    let free: Vec<usize> = (0..p).filter(|&i| cov[(i, i)] > 0.0).collect();
    // Gram matrix of the free columns (solve_psd scales it and drops collinear ones)
    let nf = free.len();
    let mut g = vec![0.0; nf * nf];
    for (a, &i) in free.iter().enumerate() {
        for (b, &k) in free.iter().enumerate().skip(a) {
            let v: f64 = cols[i].iter().zip(&cols[k]).map(|(u, w)| u * w).sum();
            g[a * nf + b] = v;
            g[b * nf + a] = v;
        }
    }
    let (lower, upper) = (model.params.lower(), model.params.upper());
    let ratio_of = |fi: usize, i: usize| -> Option<f64> {
        let cii = cov[(i, i)];
        if !cii.is_finite() {
            return None;
        }
        let mut v: Vec<f64> = (0..p).map(|k| C_STEP * cov[(k, i)] / cii.sqrt()).collect();
        // both steps inside the bounds (√K_m ≥ 0, κ_b ≥ 1): the step shrinks symmetrically
        // by t and the ratio, ∝ t for small t, is scaled back to ±2 SE
        let mut t: f64 = 1.0;
        for k in 0..p {
            if v[k] != 0.0 {
                let room = (upper[k] - x[k]).min(x[k] - lower[k]).max(0.0);
                t = t.min(room / v[k].abs());
            }
        }
        if !(t > 1e-6) {
            return None;
        }
        v.iter_mut().for_each(|a| *a *= t);
        let step = |sign: f64| -> Vec<f64> { (0..p).map(|k| x[k] + sign * v[k]).collect() };
        let (pp, pm) = (eval(&step(1.0)), eval(&step(-1.0)));
        let first: Vec<f64> = pp.iter().zip(&pm).map(|(a, b)| 0.5 * (a - b)).collect();
        let mut second: Vec<f64> = (0..p0.len())
            .map(|k| 0.5 * (pp[k] + pm[k]) - p0[k])
            .collect();
        // remove what the other free columns absorb: least squares of `second` on them
        let others: Vec<usize> = (0..nf).filter(|&a| a != fi).collect();
        let no = others.len();
        let mut go = vec![0.0; no * no];
        for (a, &ia) in others.iter().enumerate() {
            for (b, &ib) in others.iter().enumerate() {
                go[a * no + b] = g[ia * nf + ib];
            }
        }
        let rhs: Vec<f64> = others
            .iter()
            .map(|&a| cols[free[a]].iter().zip(&second).map(|(u, w)| u * w).sum())
            .collect();
        let coef = solve_psd(&go, &rhs, no);
        for (&a, c) in others.iter().zip(&coef) {
            for (s, u) in second.iter_mut().zip(&cols[free[a]]) {
                *s -= c * u;
            }
        }
        let f2: f64 = first.iter().map(|a| a * a).sum();
        let s2: f64 = second.iter().map(|a| a * a).sum();
        (f2 > 0.0).then(|| (s2 / f2).sqrt() / t)
    };
    free.par_iter()
        .enumerate()
        .filter_map(|(fi, &i)| ratio_of(fi, i).map(|r| (i, r)))
        .filter(|&(_, r)| r > NONLINEAR_TOL)
        .collect()
}
