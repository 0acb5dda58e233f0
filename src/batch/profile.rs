//! Profiled evaluation (variable projection, Golub & Pereyra 1973; MODEL.md §5): for each
//! candidate of the nonlinear parameters, the coefficients of the model's relaxed linear
//! basis ([`crate::model::basis`]) are solved by least squares inside the evaluation and the
//! candidate is scored by that profiled J = min_c Σ (y − Φ c)².
//!
//! CPU path: f64 columns with exact phase reduction, the Gram matrix ΦᵀΦ and Φᵀy
//! accumulated over chunks of samples (matrixmultiply's dgemm), a pivoted Cholesky solve
//! that drops collinear columns (lines closer than the window resolves), J = yᵀy − bᵀc.

use rayon::prelude::*;

use crate::model::basis::Basis;

/// Samples per chunk of the Gram accumulation.
const CHUNK: usize = 512;
/// Relative pivot below which a column counts as collinear with earlier ones.
const PIVOT_TOL: f64 = 1e-10;

/// A candidate's profiled J and its solved basis coefficients.
#[derive(Debug, Clone)]
pub struct Profiled {
    pub j: f64,
    pub coef: Vec<f64>,
}

/// Gram matrix (row-major P×P, upper and lower), Φᵀy and yᵀy of one candidate over
/// samples k0..k0+y.len().
pub fn gram(basis: &Basis, x: &[f64], y: &[f64], fs: f64, k0: usize) -> (Vec<f64>, Vec<f64>, f64) {
    let ks: Vec<usize> = (k0..k0 + y.len()).collect();
    gram_at(basis, x, y, fs, &ks)
}

/// [`gram`] over the samples `ks` (`y[i]` the sample at index `ks[i]`).
pub fn gram_at(
    basis: &Basis,
    x: &[f64],
    y: &[f64],
    fs: f64,
    ks: &[usize],
) -> (Vec<f64>, Vec<f64>, f64) {
    let p = basis.n_cols;
    let mut g = vec![0.0; p * p];
    let mut b = vec![0.0; p];
    let mut yy = 0.0;
    let mut cols = vec![0.0; CHUNK * p];
    let mut s = 0;
    while s < y.len() {
        let n = (y.len() - s).min(CHUNK);
        basis.columns_at(x, fs, &ks[s..s + n], &mut cols[..n * p]);
        // G += Φᵀ Φ with Φ (n × p) row-major in `cols`
        unsafe {
            matrixmultiply::dgemm(
                p,
                n,
                p,
                1.0,
                cols.as_ptr(),
                1,
                p as isize,
                cols.as_ptr(),
                p as isize,
                1,
                1.0,
                g.as_mut_ptr(),
                p as isize,
                1,
            );
        }
        for (i, &yv) in y[s..s + n].iter().enumerate() {
            let row = &cols[i * p..(i + 1) * p];
            for (bj, &c) in b.iter_mut().zip(row) {
                *bj += c * yv;
            }
            yy += yv * yv;
        }
        s += n;
    }
    (g, b, yy)
}

/// Solve G c = b (G symmetric positive semi-definite, row-major p×p) by a Cholesky
/// factorization of the diagonally scaled G; a column whose pivot falls below
/// `PIVOT_TOL` of its diagonal is collinear with earlier ones and gets coefficient 0.
pub fn solve_psd(g: &[f64], b: &[f64], p: usize) -> Vec<f64> {
    Psd::new(g, p).solve(b)
}

/// The solution of a Gram system of `basis` (its ties restored where it has them,
/// [`crate::batch::tied`]).
pub fn solve_basis(basis: &Basis, g: &[f64], b: &[f64]) -> Vec<f64> {
    match &basis.ties {
        Some(t) => super::tied::solve(basis, t, g, b),
        None => solve_psd(g, b, basis.n_cols),
    }
}

/// The factor of [`solve_psd`], kept for several right-hand sides.
pub struct Psd {
    p: usize,
    d: Vec<f64>,
    l: Vec<f64>,
    keep: Vec<bool>,
}

impl Psd {
    pub fn new(g: &[f64], p: usize) -> Psd {
        let d: Vec<f64> = (0..p)
            .map(|i| {
                let v = g[i * p + i];
                if v > 0.0 {
                    1.0 / v.sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let mut l = vec![0.0; p * p];
        let mut keep = vec![false; p];
        for j in 0..p {
            if d[j] == 0.0 {
                continue;
            }
            let mut v = g[j * p + j] * d[j] * d[j];
            for k in 0..j {
                if keep[k] {
                    v -= l[j * p + k] * l[j * p + k];
                }
            }
            if v <= PIVOT_TOL {
                continue;
            }
            let ljj = v.sqrt();
            l[j * p + j] = ljj;
            keep[j] = true;
            for i in j + 1..p {
                if d[i] == 0.0 {
                    continue;
                }
                let mut v = g[i * p + j] * d[i] * d[j];
                for k in 0..j {
                    if keep[k] {
                        v -= l[i * p + k] * l[j * p + k];
                    }
                }
                l[i * p + j] = v / ljj;
            }
        }
        Psd { p, d, l, keep }
    }

    /// c with G c = b on the kept columns (0 on the collinear ones).
    pub fn solve(&self, b: &[f64]) -> Vec<f64> {
        let (p, d, l, keep) = (self.p, &self.d, &self.l, &self.keep);
        // L L^T (D c) = D b
        let mut w = vec![0.0; p];
        for i in 0..p {
            if !keep[i] {
                continue;
            }
            let mut v = b[i] * d[i];
            for k in 0..i {
                if keep[k] {
                    v -= l[i * p + k] * w[k];
                }
            }
            w[i] = v / l[i * p + i];
        }
        let mut c = vec![0.0; p];
        for i in (0..p).rev() {
            if !keep[i] {
                continue;
            }
            let mut v = w[i];
            for k in i + 1..p {
                if keep[k] {
                    v -= l[k * p + i] * c[k];
                }
            }
            c[i] = v / l[i * p + i];
        }
        for i in 0..p {
            c[i] *= d[i];
        }
        c
    }
}

/// The least-squares solution of a Gram system and its J = yᵀy − bᵀc (f64).
fn solved(basis: &Basis, g: &[f64], b: &[f64], yy: f64) -> Profiled {
    let coef = solve_basis(basis, g, b);
    let explained: f64 = coef.iter().zip(b).map(|(c, b)| c * b).sum();
    Profiled {
        j: (yy - explained).max(0.0),
        coef,
    }
}

/// Profiled J of one candidate (f64).
pub fn profile_one(basis: &Basis, x: &[f64], y: &[f64], fs: f64, k0: usize) -> Profiled {
    let (g, b, yy) = gram(basis, x, y, fs, k0);
    solved(basis, &g, &b, yy)
}

/// Profiled J of C candidates (row-major C × n_params, internal values) on the CPU, rayon
/// over candidates.
pub fn profile_cpu(
    basis: &Basis,
    candidates: &[f64],
    n_params: usize,
    y: &[f64],
    fs: f64,
    k0: usize,
) -> Vec<Profiled> {
    candidates
        .par_chunks_exact(n_params)
        .map(|x| profile_one(basis, x, y, fs, k0))
        .collect()
}

/// A subset of about `max` of the samples 0..n: one per stride d at a hashed offset inside
/// its stride, d = ⌈n/max⌉ but at most `d_max` (so that the subset's mean rate stays above
/// twice the highest line: below it, lines fold onto each other and the Gram matrix
/// becomes ill-conditioned). All of 0..n when d = 1.
pub fn subset(n: usize, max: usize, d_max: usize) -> Vec<usize> {
    let d = n.div_ceil(max.max(1)).min(d_max.max(1));
    if d <= 1 {
        return (0..n).collect();
    }
    (0..n / d)
        .map(|i| {
            let h = (i as u64 ^ 0x9e37_79b9_7f4a_7c15).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            i * d + ((h >> 33) as usize % d)
        })
        .collect()
}

/// Profiled J of C candidates over the samples `ks` of `y` (the whole record), rayon over
/// candidates.
pub fn profile_cpu_at(
    basis: &Basis,
    candidates: &[f64],
    n_params: usize,
    y: &[f64],
    fs: f64,
    ks: &[usize],
) -> Vec<Profiled> {
    let ys: Vec<f64> = ks.iter().map(|&k| y[k]).collect();
    candidates
        .par_chunks_exact(n_params)
        .map(|x| {
            let (g, b, yy) = gram_at(basis, x, &ys, fs, ks);
            solved(basis, &g, &b, yy)
        })
        .collect()
}
