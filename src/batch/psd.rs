//! The symmetric positive semi-definite solve of the profiled evaluation: a Cholesky
//! factor of the diagonally scaled Gram matrix that drops collinear columns (coefficient 0),
//! kept for several right-hand sides. Shared by the relaxed solve
//! ([`crate::batch::profile`]) and the tied one ([`crate::batch::tied`]).

/// Relative pivot below which a column counts as collinear with earlier ones.
const PIVOT_TOL: f64 = 1e-10;

/// Solve G c = b (G symmetric positive semi-definite, row-major p×p) by a Cholesky
/// factorization of the diagonally scaled G; a column whose pivot falls below
/// `PIVOT_TOL` of its diagonal is collinear with earlier ones and gets coefficient 0.
pub fn solve_psd(g: &[f64], b: &[f64], p: usize) -> Vec<f64> {
    Psd::new(g, p).solve(b)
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
            // (a dropped column k has l[·][k] = 0: the sums need no test of keep[k])
            let lj = &l[j * p..j * p + j];
            let v = g[j * p + j] * d[j] * d[j] - dot(lj, lj);
            if v <= PIVOT_TOL {
                continue;
            }
            let ljj = v.sqrt();
            l[j * p + j] = ljj;
            keep[j] = true;
            let (upper, lower) = l.split_at_mut((j + 1) * p);
            let lj = &upper[j * p..j * p + j];
            for (r, li) in lower.chunks_exact_mut(p).enumerate() {
                let i = j + 1 + r;
                if d[i] == 0.0 {
                    continue;
                }
                li[j] = (g[i * p + j] * d[i] * d[j] - dot(&li[..j], lj)) / ljj;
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
            w[i] = (b[i] * d[i] - dot(&l[i * p..i * p + i], &w[..i])) / l[i * p + i];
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

/// Dot product in four independent sums (vectorized; the order of additions differs from
/// a plain loop's only in rounding).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..4 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}
