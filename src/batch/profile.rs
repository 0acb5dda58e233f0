//! Profiled evaluation (variable projection, Golub & Pereyra 1973; MODEL.md §5): for each
//! candidate of the nonlinear parameters, the coefficients of the model's relaxed linear
//! basis ([`crate::model::basis`]) are solved by least squares inside the evaluation and the
//! candidate is scored by that profiled J = min_c Σ (y − Φ c)².
//!
//! CPU path: f64 columns with exact phase reduction, the Gram matrix ΦᵀΦ and Φᵀy
//! accumulated over chunks of samples (matrixmultiply's dgemm), a pivoted Cholesky solve
//! that drops collinear columns (lines closer than the window resolves), J = yᵀy − bᵀc.

use rayon::prelude::*;

use super::lattice::Lattice;
pub use super::psd::{solve_psd, Psd};
use crate::model::basis::Basis;

/// Samples per chunk of the Gram accumulation.
const CHUNK: usize = 512;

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

/// [`gram`] over the samples `ks` (`y[i]` the sample at index `ks[i]`): from the basis's
/// lattice moments where it has them ([`super::lattice`], 2–3× fewer products), else from
/// its columns ([`gram_direct_at`]).
pub fn gram_at(
    basis: &Basis,
    x: &[f64],
    y: &[f64],
    fs: f64,
    ks: &[usize],
) -> (Vec<f64>, Vec<f64>, f64) {
    gram_with(Lattice::new(basis).as_ref(), basis, x, y, fs, ks)
}

/// [`gram_at`] with the basis's lattice already made (once for many candidates).
fn gram_with(
    lattice: Option<&Lattice>,
    basis: &Basis,
    x: &[f64],
    y: &[f64],
    fs: f64,
    ks: &[usize],
) -> (Vec<f64>, Vec<f64>, f64) {
    match lattice {
        Some(l) => l.gram(basis, x, y, fs, ks),
        None => gram_direct_at(basis, x, y, fs, ks),
    }
}

/// [`gram_at`] from the columns themselves: Φ by chunks of samples, ΦᵀΦ by a dgemm.
pub fn gram_direct_at(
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
        accumulate(&cols[..n * p], &y[s..s + n], p, &mut g, &mut b, &mut yy);
        s += n;
    }
    mirror(&mut g, p);
    (g, b, yy)
}

/// G (p × p, row-major) = β G + Aᵀ A for A (n × p, row-major): the Gram of every solve
/// (the fits' normal equations, the profiled searches' and grids' cell Grams).
pub fn gram_into(a: &[f64], n: usize, p: usize, beta: f64, g: &mut [f64]) {
    assert!(a.len() >= n * p && g.len() >= p * p);
    // SAFETY: the pointers and strides describe `a` (n × p) and `g` (p × p), checked above.
    unsafe {
        matrixmultiply::dgemm(
            p,
            n,
            p,
            1.0,
            a.as_ptr(),
            1,
            p as isize,
            a.as_ptr(),
            p as isize,
            1,
            beta,
            g.as_mut_ptr(),
            p as isize,
            1,
        );
    }
}

/// G += Φᵀ Φ, b += Φᵀ y, yy += yᵀy for the rows `cols` (n × p row-major, n = y.len()).
fn accumulate(cols: &[f64], y: &[f64], p: usize, g: &mut [f64], b: &mut [f64], yy: &mut f64) {
    let n = y.len();
    // (the whole product: the upper triangle alone by row blocks gained at most 4 %,
    // within the noise, its blocks' packing costing most of what they save)
    gram_into(cols, n, p, 1.0, g);
    for (row, &yv) in cols.chunks_exact(p).zip(y) {
        for (bj, &c) in b.iter_mut().zip(row) {
            *bj += c * yv;
        }
        *yy += yv * yv;
    }
}

/// The lower triangle of a row-major p × p matrix from its upper one (exactly symmetric for
/// the solves, whichever triangle they read).
fn mirror(g: &mut [f64], p: usize) {
    for i in 0..p {
        for j in 0..i {
            g[i * p + j] = g[j * p + i];
        }
    }
}

/// The solution of a Gram system of `basis` (its ties restored where it has them,
/// [`crate::batch::tied`]).
pub fn solve_basis(basis: &Basis, g: &[f64], b: &[f64]) -> Vec<f64> {
    match &basis.ties {
        Some(t) => super::tied::solve(basis, t, g, b),
        None => solve_psd(g, b, basis.n_cols),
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
/// candidates; candidates that differ only in their pulses take [`profile_pulses`].
pub fn profile_cpu_at(
    basis: &Basis,
    candidates: &[f64],
    n_params: usize,
    y: &[f64],
    fs: f64,
    ks: &[usize],
) -> Vec<Profiled> {
    let ys: Vec<f64> = ks.iter().map(|&k| y[k]).collect();
    if let Some(v) = profile_pulses(basis, candidates, n_params, &ys, fs, ks) {
        return v;
    }
    let lattice = Lattice::new(basis);
    candidates
        .par_chunks_exact(n_params)
        .map(|x| {
            let (g, b, yy) = gram_with(lattice.as_ref(), basis, x, &ys, fs, ks);
            solved(basis, &g, &b, yy)
        })
        .collect()
}

/// Candidates that differ only in their pulses (angle, width, φ: a pulse grid) share every
/// other column: their Gram matrix is the first candidate's with the pulse rows and columns
/// replaced, Pᵀ[Φ | y] per candidate (P its pulse columns, a few of P). The same J as
/// [`gram_at`] per candidate (to rounding) at a fraction of the work. None where the
/// candidates differ in f_r, √K_m or drift, where the basis has no pulse or pulses are
/// most of it, for fewer than 4 candidates, or where the first candidate's columns
/// (held whole) would pass 2²⁴ values.
fn profile_pulses(
    basis: &Basis,
    candidates: &[f64],
    n_params: usize,
    ys: &[f64],
    fs: f64,
    ks: &[usize],
) -> Option<Vec<Profiled>> {
    let c = candidates.len() / n_params.max(1);
    let (p, n) = (basis.n_cols, ks.len());
    // (Φ of the first candidate is held whole: n·p f64)
    if c < 4 || n * p > 1 << 24 {
        return None;
    }
    let x0 = &candidates[..n_params];
    let shared = [Some(basis.i_fr), basis.i_s, basis.i_drift];
    let same = candidates
        .chunks_exact(n_params)
        .all(|x| shared.iter().flatten().all(|&i| x[i] == x0[i]));
    if !same {
        return None;
    }
    let factors = basis.pulse_factors(x0, fs, ks);
    let (cols, w) = (&factors.cols, factors.cols.len());
    if w == 0 || 2 * w > p {
        return None;
    }
    let mut phi0 = vec![0.0; n * p];
    basis.columns_at(x0, fs, ks, &mut phi0);
    let (mut g0, mut b0, mut yy) = (vec![0.0; p * p], vec![0.0; p], 0.0);
    accumulate(&phi0, ys, p, &mut g0, &mut b0, &mut yy);
    mirror(&mut g0, p);
    Some(
        candidates
            .par_chunks_exact(n_params)
            .map(|x| {
                let mut pc = vec![0.0; n * w];
                factors.columns(x, &mut pc);
                // Pᵀ Φ0 (w × p): right in the other columns; Pᵀ P (w × w) for the pulse block
                let mut gp = vec![0.0; w * p];
                let mut gpp = vec![0.0; w * w];
                unsafe {
                    matrixmultiply::dgemm(
                        w,
                        n,
                        p,
                        1.0,
                        pc.as_ptr(),
                        1,
                        w as isize,
                        phi0.as_ptr(),
                        p as isize,
                        1,
                        0.0,
                        gp.as_mut_ptr(),
                        p as isize,
                        1,
                    );
                    matrixmultiply::dgemm(
                        w,
                        n,
                        w,
                        1.0,
                        pc.as_ptr(),
                        1,
                        w as isize,
                        pc.as_ptr(),
                        w as isize,
                        1,
                        0.0,
                        gpp.as_mut_ptr(),
                        w as isize,
                        1,
                    );
                }
                let mut g = g0.clone();
                let mut b = b0.clone();
                for (a, &ca) in cols.iter().enumerate() {
                    for j in 0..p {
                        g[ca * p + j] = gp[a * p + j];
                        g[j * p + ca] = gp[a * p + j];
                    }
                    b[ca] = pc
                        .iter()
                        .skip(a)
                        .step_by(w)
                        .zip(ys)
                        .map(|(u, v)| u * v)
                        .sum();
                }
                for (a, &ca) in cols.iter().enumerate() {
                    for (bb, &cb) in cols.iter().enumerate() {
                        g[ca * p + cb] = gpp[a * w + bb];
                    }
                }
                solved(basis, &g, &b, yy)
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::testkit::{every_term_model, record};
    use crate::model::ModelConfig;

    /// A pulse grid (candidates differing in θ_b, κ_b, φ and an additive pulse's angle and
    /// width, sharing f_r, √K_m and drift) takes the shared-column path, and its profiled J
    /// and coefficients equal the per-candidate Gram's, relaxed and tied, over a subset and
    /// a contiguous stretch.
    #[test]
    fn pulse_grid_shares_the_other_columns() {
        let (model, mut x) = every_term_model(ModelConfig::default());
        x[model.params.idx("drift")] = 0.003;
        let fs = 20480.0;
        let y = record(&model, &x, 8192, 5);
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
        let basis = Basis::new(&model, fs, 18.0);
        let np = model.n_params();
        let (it, ik) = (model.params.idx("theta_b"), model.params.idx("kappa_b"));
        let (ir, ikr) = (model.params.idx("theta_rp"), model.params.idx("kappa_rp"));
        let iphi = model.params.idx("phi");
        let mut cands = Vec::new();
        for i in 0..9 {
            let mut c = x.clone();
            c[it] = -3.0 + 0.7 * i as f64;
            c[ik] = [1.5, 8.0, 60.0][i % 3];
            c[ir] = 0.3 * i as f64;
            c[ikr] = [4.0, 30.0][i % 2];
            c[iphi] += 0.1 * i as f64;
            cands.extend(c);
        }
        let tied = basis.with_ties(None);
        for b in [&basis, &tied] {
            for ks in [subset(yc.len(), 3000, 3), (1000..5000).collect::<Vec<_>>()] {
                let ys: Vec<f64> = ks.iter().map(|&k| yc[k]).collect();
                let shared = profile_pulses(b, &cands, np, &ys, fs, &ks)
                    .expect("a pulse grid takes the shared path");
                for (i, (s, x)) in shared.iter().zip(cands.chunks_exact(np)).enumerate() {
                    let (g, bv, yy) = gram_at(b, x, &ys, fs, &ks);
                    let direct = solved(b, &g, &bv, yy);
                    let rel = (s.j - direct.j).abs() / direct.j;
                    assert!(
                        rel < 1e-9,
                        "candidate {i}: J {} vs {} ({rel:e})",
                        s.j,
                        direct.j
                    );
                    let scale = direct.coef.iter().fold(0.0f64, |m, c| m.max(c.abs()));
                    for (a, d) in s.coef.iter().zip(&direct.coef) {
                        assert!((a - d).abs() <= 1e-6 * scale, "candidate {i}: {a} vs {d}");
                    }
                }
            }
        }
        // a candidate at another speed: no shared path
        let mut other = cands.clone();
        other[np + model.i_fr] *= 1.001;
        let ks: Vec<usize> = (0..4000).collect();
        let ys: Vec<f64> = ks.iter().map(|&k| yc[k]).collect();
        assert!(profile_pulses(&basis, &other, np, &ys, fs, &ks).is_none());
    }
}
