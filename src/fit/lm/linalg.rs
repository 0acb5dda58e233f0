//! The linear algebra of LM's steps: Householder triangularization, the damped solve
//! `[R; √λ D] δ = [−Qᵀr; 0]` and MINPACK's `lmpar` (the damping for a trust radius), the
//! Gauss–Newton decrease of the noise-scale test.

// `!(a > b)` is used on purpose: it is true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{DMatrix, DVector};

/// What the Gauss–Newton step over the `active` columns lowers Σr² by on the linear model:
/// ‖P_A Qᵀr‖², the part of Qᵀr in the span of R's active columns (by a Householder QR of
/// `[R_A | Qᵀr]`; all of ‖Qᵀr‖² when every column is active and R has full rank).
pub(super) fn gauss_newton_decrease(r: &DMatrix<f64>, qtr: &DVector<f64>, active: &[usize]) -> f64 {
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
pub(super) fn dsc(d: f64) -> f64 {
    if d > 0.0 {
        d
    } else {
        1.0
    }
}

/// Least-squares solution over the `active` columns of `[R; √λ D] δ = [−qtr; 0]`.
pub(super) fn solve_damped(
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
pub(super) fn solve_damped_s(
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
pub(super) fn forward_substitute_t(a: &DMatrix<f64>, b: &[f64]) -> Vec<f64> {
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
pub(super) fn lmpar(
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
pub(super) fn back_substitute(a: &DMatrix<f64>, na: usize) -> Vec<f64> {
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

pub(super) fn sum_sq(v: &[f64]) -> f64 {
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
pub(super) fn householder_triangularize(a: &mut DMatrix<f64>, ncols: usize) {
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
