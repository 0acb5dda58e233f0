//! Covariance and rank: `s² (R_FᵀR_F)⁻¹` over a set of free parameters, and the parameters
//! whose removal restores the rank of a singular R.

// `!(a > b)` is used on purpose: it is true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::DMatrix;

use super::linalg::householder_triangularize;
use super::Linearization;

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
