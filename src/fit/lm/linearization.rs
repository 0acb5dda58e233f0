//! The reduced linear system of a least-squares problem at a point, `J = QR` ([`Linearization`]):
//! built from a dense Jacobian, from row chunks (Cholesky QR with the Householder fallback,
//! row blocks of [`QR_ROWS`]) or merged from parts (TSQR).

// `!(a > b)` is used on purpose: it is true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::linalg::{householder_triangularize, solve_damped, sum_sq};

/// Smallest scaled pivot² the Cholesky QR of a chunk accepts (see
/// [`Linearization::from_rows_gram`]).
pub const GRAM_PIVOT_MIN: f64 = 1e-8;

/// Rows per block of [`Linearization::from_rows_householder`]: (P + 512) × (P + 1) f64 is
/// 220 KB at P = 48, inside a 1–2 MB L2 with room for the next block's rows.
pub const QR_ROWS: usize = 512;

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
