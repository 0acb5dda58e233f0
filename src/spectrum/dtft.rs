//! Exact DTFT at arbitrary frequencies and the closed-form sums of the least-squares
//! normal equations (cos/sin columns) — the numerical kernel of the spectrum module.
//!
//! X(f) = Σ_k x_k e^{−i 2π ν k}, ν = f/fs. The record is cut into blocks of `BLOCK`
//! samples; each frequency gets one exact table e^{−i 2π frac(ν j)}, j < BLOCK, and each block
//! sum is re-anchored exactly with e^{−i 2π frac(ν k0)} (phases as f64 cycles). The block dot
//! products are multi-accumulator loops that LLVM vectorises; blocks run in parallel (rayon).

use rayon::prelude::*;
use rustfft::num_complex::Complex64;

use super::frac;

pub(crate) const BLOCK: usize = 1024;
/// Blocks per rayon task.
const TASK_BLOCKS: usize = 16;
const TAU: f64 = std::f64::consts::TAU;

struct Table {
    nu: f64,
    c: Vec<f64>,
    s: Vec<f64>,
}

fn table(nu: f64) -> Table {
    let mut c = Vec::with_capacity(BLOCK);
    let mut s = Vec::with_capacity(BLOCK);
    for j in 0..BLOCK {
        let (sn, cs) = (TAU * frac(nu * j as f64)).sin_cos();
        c.push(cs);
        s.push(-sn);
    }
    Table { nu, c, s }
}

#[inline]
fn dot2(x: &[f64], c: &[f64], s: &[f64]) -> (f64, f64) {
    const L: usize = 8;
    let n = x.len();
    let (c, s) = (&c[..n], &s[..n]);
    let mut ar = [0.0f64; L];
    let mut ai = [0.0f64; L];
    let xe = x.chunks_exact(L);
    let ce = c.chunks_exact(L);
    let se = s.chunks_exact(L);
    let (xr, cr, sr) = (xe.remainder(), ce.remainder(), se.remainder());
    for ((xx, cc), ss) in xe.zip(ce).zip(se) {
        for l in 0..L {
            ar[l] += xx[l] * cc[l];
            ai[l] += xx[l] * ss[l];
        }
    }
    let mut re: f64 = ar.iter().sum();
    let mut im: f64 = ai.iter().sum();
    for i in 0..xr.len() {
        re += xr[i] * cr[i];
        im += xr[i] * sr[i];
    }
    (re, im)
}

/// X(f_q) = Σ_k x_k e^{−i 2π f_q k / fs} for every q, exact up to rounding.
pub(crate) fn dtft_many(x: &[f64], fs: f64, freqs: &[f64]) -> Vec<Complex64> {
    let p = freqs.len();
    if p == 0 || x.is_empty() {
        return vec![Complex64::new(0.0, 0.0); p];
    }
    let tables: Vec<Table> = if p >= 4 {
        freqs.par_iter().map(|&f| table(f / fs)).collect()
    } else {
        freqs.iter().map(|&f| table(f / fs)).collect()
    };
    let task = BLOCK * TASK_BLOCKS;
    let zero = || vec![Complex64::new(0.0, 0.0); p];
    x.par_chunks(task)
        .enumerate()
        .map(|(ti, chunk)| {
            let mut out = zero();
            for (bi, blk) in chunk.chunks(BLOCK).enumerate() {
                let k0 = (ti * task + bi * BLOCK) as f64;
                for (q, t) in tables.iter().enumerate() {
                    let (re, im) = dot2(blk, &t.c, &t.s);
                    let (sa, ca) = (TAU * frac(t.nu * k0)).sin_cos();
                    // (re + i im) · e^{−i a}
                    out[q] += Complex64::new(re * ca + im * sa, im * ca - re * sa);
                }
            }
            out
        })
        .reduce(zero, |mut a, b| {
            for (u, v) in a.iter_mut().zip(b) {
                *u += v;
            }
            a
        })
}

/// Number of Taylor moments per block of [`Zoom`].
const NP: usize = 6;
/// Largest |π δ T_block| for which [`Zoom`] is used (truncation ≈ 0.03⁶/720 ≈ 1e-12 relative).
const ZOOM_MAX_PHASE: f64 = 0.03;

/// Fast DTFT near a fixed set of base frequencies: per block b and base frequency f_q the
/// moments M_p = Σ_j x_{k0+j} e^{−i2πν_q(j−c)} u_jᵖ, u_j = (j−c)/BLOCK, c = BLOCK/2, so that
/// X(f_q + δ) = Σ_b e^{−i2π (f_q+δ)(k0+c)/fs} Σ_p (−i2πδ T_b)ᵖ/p! M_p(b), T_b = BLOCK/fs.
/// One pass over the data, then each evaluation costs O(blocks). Shifts beyond the validity
/// range fall back to the exact DTFT.
pub(crate) struct Zoom<'a> {
    x: &'a [f64],
    fs: f64,
    base: Vec<f64>,
    tb: f64,
    /// mom[b][q][p]
    mom: Vec<Vec<[Complex64; NP]>>,
}

impl<'a> Zoom<'a> {
    pub(crate) fn new(x: &'a [f64], fs: f64, base: &[f64]) -> Self {
        let c = (BLOCK / 2) as f64;
        let u: Vec<f64> = (0..BLOCK).map(|j| (j as f64 - c) / BLOCK as f64).collect();
        let tabs: Vec<(Vec<f64>, Vec<f64>)> = base
            .iter()
            .map(|&f| {
                let nu = f / fs;
                (0..BLOCK)
                    .map(|j| {
                        let (sn, cs) = (TAU * frac(nu * (j as f64 - c))).sin_cos();
                        (cs, -sn)
                    })
                    .unzip()
            })
            .collect();
        let mom = x
            .par_chunks(BLOCK)
            .map(|blk| {
                tabs.iter()
                    .map(|(er, ei)| block_moments(blk, er, ei, &u))
                    .collect::<Vec<_>>()
            })
            .collect();
        Zoom {
            x,
            fs,
            base: base.to_vec(),
            tb: BLOCK as f64 / fs,
            mom,
        }
    }

    /// X(f) for f near base frequency q.
    pub(crate) fn eval(&self, q: usize, f: f64) -> Complex64 {
        let d = f - self.base[q];
        let ph = TAU * d * self.tb;
        if (0.5 * ph).abs() > ZOOM_MAX_PHASE {
            return dtft_many(self.x, self.fs, &[f])[0];
        }
        let mut coef = [Complex64::new(0.0, 0.0); NP];
        let mut cp = Complex64::new(1.0, 0.0);
        let step = Complex64::new(0.0, -ph);
        for (p, slot) in coef.iter_mut().enumerate() {
            *slot = cp;
            cp = cp * step / (p + 1) as f64;
        }
        let nu = f / self.fs;
        let c = (BLOCK / 2) as f64;
        let mut acc = Complex64::new(0.0, 0.0);
        for (b, mb) in self.mom.iter().enumerate() {
            let m = &mb[q];
            let mut s = Complex64::new(0.0, 0.0);
            for p in 0..NP {
                s += coef[p] * m[p];
            }
            let (sa, ca) = (TAU * frac(nu * ((b * BLOCK) as f64 + c))).sin_cos();
            acc += s * Complex64::new(ca, -sa);
        }
        acc
    }

    pub(crate) fn eval_many(&self, freqs: &[f64]) -> Vec<Complex64> {
        freqs
            .iter()
            .enumerate()
            .map(|(q, &f)| self.eval(q, f))
            .collect()
    }
}

fn block_moments(x: &[f64], er: &[f64], ei: &[f64], u: &[f64]) -> [Complex64; NP] {
    const L: usize = 4;
    let n = x.len();
    let mut ar = [[0.0f64; L]; NP];
    let mut ai = [[0.0f64; L]; NP];
    let full = n / L * L;
    let mut j = 0;
    while j < full {
        for l in 0..L {
            let uu = u[j + l];
            let mut yr = x[j + l] * er[j + l];
            let mut yi = x[j + l] * ei[j + l];
            for p in 0..NP {
                ar[p][l] += yr;
                ai[p][l] += yi;
                yr *= uu;
                yi *= uu;
            }
        }
        j += L;
    }
    let mut out = [Complex64::new(0.0, 0.0); NP];
    for p in 0..NP {
        out[p] = Complex64::new(ar[p].iter().sum(), ai[p].iter().sum());
    }
    for j in full..n {
        let uu = u[j];
        let mut yr = x[j] * er[j];
        let mut yi = x[j] * ei[j];
        for o in out.iter_mut() {
            *o += Complex64::new(yr, yi);
            yr *= uu;
            yi *= uu;
        }
    }
    out
}

/// Weighting of the least-squares problem.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Weight {
    /// Ordinary least squares.
    None,
    /// Periodic Hann weights w_k = ½ − ½ cos(2πk/N): leakage of unmodelled lines ∝ 1/D³.
    Hann,
}

/// Σ_k w_k e^{+i2πνk} for the weighting.
pub(crate) fn geom_w(nu: f64, n: usize, w: Weight) -> Complex64 {
    match w {
        Weight::None => geom(nu, n),
        Weight::Hann => {
            let d = 1.0 / n as f64;
            geom(nu, n) * 0.5 - (geom(nu + d, n) + geom(nu - d, n)) * 0.25
        }
    }
}

/// Hann weights (periodic) applied to x.
pub(crate) fn hann_weighted(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(k, v)| v * super::fft::window_value(super::Window::Hann, k, n))
        .collect()
}

/// Complex amplitudes A e^{iψ} of lines A cos(2π f t + ψ) at `freqs` under the periodic Hann
/// window: 2 X(f) / Σw (Σw = n/2) of `xw` = [`hann_weighted`]`(x)`, whose sidelobes keep a
/// strong neighbour out of a weak line.
pub(crate) fn hann_amplitudes(xw: &[f64], fs: f64, freqs: &[f64]) -> Vec<Complex64> {
    let scale = 4.0 / xw.len().max(1) as f64;
    dtft_many(xw, fs, freqs)
        .into_iter()
        .map(|x| x * scale)
        .collect()
}

/// G(ν) = Σ_{k=0}^{n−1} e^{+i 2π ν k} in closed form (ν in cycles per sample, any value).
pub(crate) fn geom(nu: f64, n: usize) -> Complex64 {
    let r = nu - nu.round();
    let nf = n as f64;
    if r == 0.0 {
        return Complex64::new(nf, 0.0);
    }
    let u = r * nf;
    let um = u - 2.0 * (u / 2.0).floor(); // sin(π u) = sin(π (u mod 2))
    let ratio = (std::f64::consts::PI * um).sin() / (std::f64::consts::PI * r).sin();
    let (sa, ca) = (TAU * frac(r * (nf - 1.0) / 2.0)).sin_cos();
    Complex64::new(ca * ratio, sa * ratio)
}

/// Normal equations of x ≈ c + Σ_q (a_q cos 2πν_q k + b_q sin 2πν_q k), columns ordered
/// [1, cos_1, sin_1, …]. Returns the Gram matrix (row-major, (2p+1)²) and the right-hand side
/// computed from the DTFT values `xf` (X(ν_q) with the e^{−i} convention) and `sum_x`.
pub(crate) fn normal_equations(
    nus: &[f64],
    n: usize,
    xf: &[Complex64],
    sum_x: f64,
    wt: Weight,
) -> (Vec<f64>, Vec<f64>) {
    let geom = |nu: f64, n: usize| geom_w(nu, n, wt);
    let p = nus.len();
    let d = 2 * p + 1;
    let mut g = vec![0.0; d * d];
    let mut b = vec![0.0; d];
    g[0] = geom(0.0, n).re;
    b[0] = sum_x;
    for i in 0..p {
        let gi = geom(nus[i], n);
        g[1 + 2 * i] = gi.re;
        g[2 + 2 * i] = gi.im;
        g[(1 + 2 * i) * d] = gi.re;
        g[(2 + 2 * i) * d] = gi.im;
        b[1 + 2 * i] = xf[i].re;
        b[2 + 2 * i] = -xf[i].im;
        for j in i..p {
            let gm = geom(nus[i] - nus[j], n);
            let gp = geom(nus[i] + nus[j], n);
            let cc = 0.5 * (gm.re + gp.re);
            let ss = 0.5 * (gm.re - gp.re);
            let cs = 0.5 * (gp.im - gm.im); // Σ cos_i sin_j
            let sc = 0.5 * (gp.im + gm.im); // Σ sin_i cos_j
            let (ci, si, cj, sj) = (1 + 2 * i, 2 + 2 * i, 1 + 2 * j, 2 + 2 * j);
            g[ci * d + cj] = cc;
            g[cj * d + ci] = cc;
            g[si * d + sj] = ss;
            g[sj * d + si] = ss;
            g[ci * d + sj] = cs;
            g[sj * d + ci] = cs;
            g[si * d + cj] = sc;
            g[cj * d + si] = sc;
        }
    }
    (g, b)
}

/// Solve G θ = b (Cholesky, SVD pseudo-inverse fallback for rank-deficient columns).
pub(crate) fn solve_sym(g: Vec<f64>, b: Vec<f64>) -> Vec<f64> {
    let d = b.len();
    let gm = nalgebra::DMatrix::from_row_slice(d, d, &g);
    let bv = nalgebra::DVector::from_vec(b);
    if let Some(ch) = gm.clone().cholesky() {
        let th = ch.solve(&bv);
        if th.iter().all(|v| v.is_finite()) {
            return th.iter().copied().collect();
        }
    }
    let svd = gm.svd(true, true);
    let eps = svd.singular_values.max() * 1e-12;
    match svd.solve(&bv, eps) {
        Ok(th) => th.iter().copied().collect(),
        Err(_) => vec![0.0; d],
    }
}

/// Joint least-squares fit of lines at `freqs` (plus a constant) to x. Returns the
/// coefficient vector [c, a_1, b_1, …] and the explained energy bᵀθ.
pub(crate) fn ls_fit(x: &[f64], fs: f64, freqs: &[f64], sum_x: f64) -> (Vec<f64>, f64) {
    let xf = dtft_many(x, fs, freqs);
    ls_fit_from(x.len(), fs, freqs, &xf, sum_x, Weight::None)
}

pub(crate) fn ls_fit_from(
    n: usize,
    fs: f64,
    freqs: &[f64],
    xf: &[Complex64],
    sum_x: f64,
    wt: Weight,
) -> (Vec<f64>, f64) {
    let nus: Vec<f64> = freqs.iter().map(|f| f / fs).collect();
    let (g, b) = normal_equations(&nus, n, xf, sum_x, wt);
    let th = solve_sym(g, b.clone());
    let e = th.iter().zip(&b).map(|(t, v)| t * v).sum();
    (th, e)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64], fs: f64, f: f64) -> Complex64 {
        let mut s = Complex64::new(0.0, 0.0);
        for (k, v) in x.iter().enumerate() {
            let a = TAU * frac(f / fs * k as f64);
            s += Complex64::new(a.cos(), -a.sin()) * v;
        }
        s
    }

    #[test]
    fn dtft_matches_naive() {
        let fs = 20480.0;
        let x: Vec<f64> = (0..50_003)
            .map(|k| ((k as f64) * 0.37).sin() + 0.3 * ((k * k % 97) as f64))
            .collect();
        for &f in &[0.0, 17.51234, 1234.5678, 10239.9] {
            let a = dtft_many(&x, fs, &[f])[0];
            let b = naive(&x, fs, f);
            assert!((a - b).norm() < 1e-9 * b.norm().max(1.0), "{f}: {a} vs {b}");
        }
    }

    #[test]
    fn zoom_matches_exact() {
        let fs = 20480.0;
        let x: Vec<f64> = (0..100_001)
            .map(|k| ((k as f64) * 0.0537).sin() + 0.3 * ((k * k % 97) as f64))
            .collect();
        let base = [17.5, 210.0, 5000.3];
        let z = Zoom::new(&x, fs, &base);
        let scale: f64 = x.iter().map(|v| v.abs()).sum();
        for (q, &f0) in base.iter().enumerate() {
            for d in [0.0, 1e-4, -0.013, 0.05, 3.0] {
                let a = z.eval(q, f0 + d);
                let b = naive(&x, fs, f0 + d);
                assert!((a - b).norm() < 1e-13 * scale, "{f0}+{d}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn hann_gram_matches_naive() {
        let n = 3001;
        for &nu in &[0.0, 0.0123, 0.4999, 1e-5] {
            let mut s = Complex64::new(0.0, 0.0);
            for k in 0..n {
                let w = 0.5 - 0.5 * (TAU * k as f64 / n as f64).cos();
                let a = TAU * frac(nu * k as f64);
                s += Complex64::new(a.cos(), a.sin()) * w;
            }
            assert!(
                (geom_w(nu, n, Weight::Hann) - s).norm() < 1e-9 * n as f64,
                "{nu}"
            );
        }
    }

    #[test]
    fn geom_matches_naive() {
        for &(nu, n) in &[
            (0.0123, 1000usize),
            (0.5, 77),
            (1e-9, 5000),
            (0.9999, 333),
            (-0.25, 10),
        ] {
            let mut s = Complex64::new(0.0, 0.0);
            for k in 0..n {
                let a = TAU * frac(nu * k as f64);
                s += Complex64::new(a.cos(), a.sin());
            }
            assert!((geom(nu, n) - s).norm() < 1e-8 * (n as f64), "{nu} {n}");
        }
    }
}
