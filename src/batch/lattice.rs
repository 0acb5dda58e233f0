//! The Gram matrix of a relaxed basis from lattice moments. Every line column is the real or
//! imaginary part of E_F^m E_r^n (E_r = e^{i2π rev}, E_F = e^{i2π(z rev + √K_m t)}, the
//! phasors of [`Basis::columns_at`]), every pulse column b_q times that of E_F^m. A product
//! of two columns is half the sum or difference of the parts of E_F^{m₁±m₂} E_r^{n₁±n₂},
//! weighted by the pulses they carry; so ΦᵀΦ, Φᵀy and yᵀy follow from the moments
//! Σ_k w_k E_F^a E_r^b over a small lattice of (a, b), w ∈ {1, y, b_q}: per sample one
//! product of a (2(A+1) + 2(M+1) + 2Q(A+1))-wide and a (2B + Q + 1)-wide table (A = 2M, B
//! the rotational orders' span) instead of the P²-wide Gram. For the breakage model (P = 85,
//! M = 6, rotational orders −8..12, one pulse) that is 66 × 44 = 2,900 products a sample
//! against 7,200, and no columns to write. The same sums as the direct Gram (to rounding:
//! the moments' products differ from the columns' by ~1e-16 relative), over any samples
//! (the search's jittered subsets too) and with a drift (it is in rev). Bases with a line
//! family (non-integer orders) have no lattice: [`Lattice::new`] is None.

use crate::model::basis::{pulse_constants, Basis, Term};

/// One basis column: the real (`im` false) or imaginary part of E_F^m E_r^n, times pulse
/// `pulse` where it has one (n = 0 then).
#[derive(Debug, Clone, Copy)]
struct Col {
    pulse: Option<usize>,
    m: i32,
    n: i32,
    im: bool,
}

/// Where each moment sits in the product of the two tables.
pub struct Lattice {
    cols: Vec<Col>,
    /// The distinct pulses (θ, κ parameter indices).
    pulses: Vec<(usize, usize)>,
    /// Highest power of E_F (twice the highest carrier order).
    a_max: usize,
    /// Highest carrier order of a column (the y-weighted rows).
    m_max: usize,
    /// Powers of E_r, b_lo..=b_hi.
    b_lo: i32,
    b_hi: i32,
}

/// A complex moment.
type Cx = (f64, f64);

impl Lattice {
    /// The lattice of `basis`'s Gram moments (None with a line family's non-integer orders).
    pub fn new(basis: &Basis) -> Option<Lattice> {
        let (pulses, pulse_of) = basis.distinct_pulses();
        let mut cols = vec![
            Col {
                pulse: None,
                m: 0,
                n: 0,
                im: false
            };
            basis.n_cols
        ];
        for (j, t) in basis.terms.iter().enumerate() {
            let o = basis.offset[j];
            let pair = |cols: &mut Vec<Col>, pulse, m: i32, n: i32| {
                cols[o] = Col {
                    pulse,
                    m,
                    n,
                    im: false,
                };
                cols[o + 1] = Col {
                    pulse,
                    m,
                    n,
                    im: true,
                };
            };
            match t {
                Term::Const => {}
                Term::Line { m, n } => pair(&mut cols, None, *m as i32, *n),
                Term::PulseLine { m, .. } => pair(&mut cols, Some(pulse_of[j]), *m as i32, 0),
                Term::Pulse { .. } => {
                    cols[o] = Col {
                        pulse: Some(pulse_of[j]),
                        m: 0,
                        n: 0,
                        im: false,
                    }
                }
                Term::Order { .. } => return None,
            }
        }
        let m_max = cols.iter().map(|c| c.m).max().unwrap_or(0).max(0) as usize;
        let n_lo = cols.iter().map(|c| c.n).min().unwrap_or(0).min(0);
        let n_hi = cols.iter().map(|c| c.n).max().unwrap_or(0).max(0);
        // sums n₁ + n₂, and differences n₁ − n₂ of either sign (a negative difference of the
        // carrier orders is read as the conjugate of the opposite point)
        Some(Lattice {
            cols,
            pulses,
            a_max: 2 * m_max,
            m_max,
            b_lo: (2 * n_lo).min(n_lo - n_hi),
            b_hi: (2 * n_hi).max(n_hi - n_lo),
        })
    }

    /// Widths of the two tables: (left, right).
    fn widths(&self) -> (usize, usize) {
        let (a1, m1, q) = (self.a_max + 1, self.m_max + 1, self.pulses.len());
        let nb = (self.b_hi - self.b_lo + 1) as usize;
        (2 * a1 + 2 * m1 + 2 * q * a1, 2 * nb + q + 1)
    }

    /// ΦᵀΦ (row-major, both triangles), Φᵀy and yᵀy over the samples `ks` (`y[i]` at `ks[i]`),
    /// as [`crate::batch::profile::gram_at`] returns them.
    pub fn gram(
        &self,
        basis: &Basis,
        x: &[f64],
        y: &[f64],
        fs: f64,
        ks: &[usize],
    ) -> (Vec<f64>, Vec<f64>, f64) {
        let prod = self.moments(basis, x, y, fs, ks);
        self.assemble(&prod)
    }

    /// The product Lᵀ R of the two tables over the samples (left rows: U_a = E_F^a re/im,
    /// y·U_a (a ≤ m_max), b_q·U_a; right columns: V_b = E_r^b re/im, b_q, y). Both tables are
    /// held transposed (a row per moment, a column per sample of the chunk), so the powers'
    /// recurrences run across samples (independent: pipelined and vectorized, where one
    /// sample's chain of 12 products would wait on each product in turn).
    fn moments(&self, basis: &Basis, x: &[f64], y: &[f64], fs: f64, ks: &[usize]) -> Vec<f64> {
        const CHUNK: usize = 256;
        let (lw, rw) = self.widths();
        let (a1, m1) = (self.a_max + 1, self.m_max + 1);
        let nb = (self.b_hi - self.b_lo + 1) as usize;
        let q = self.pulses.len();
        let f_r = x[basis.i_fr];
        let s = basis.i_s.map(|i| x[i]).unwrap_or(0.0);
        let drift = basis.i_drift.map(|i| x[i]).unwrap_or(0.0);
        let phi = basis.i_phi.map(|i| x[i]).unwrap_or(0.0);
        let consts = pulse_constants(&self.pulses, x);
        let b_abs = self.b_lo.unsigned_abs().max(self.b_hi.unsigned_abs()) as usize;
        // E_r^b, b = 0..=b_abs (re rows, then im rows), a chunk's samples per row
        let mut er = vec![0.0; 2 * (b_abs + 1) * CHUNK];
        let mut left = vec![0.0; lw * CHUNK];
        let mut right = vec![0.0; rw * CHUNK];
        let mut prod = vec![0.0; lw * rw];
        let mut rc = vec![0.0; CHUNK];
        let mut s0 = 0;
        while s0 < ks.len() {
            let n = (ks.len() - s0).min(CHUNK);
            let ys = &y[s0..s0 + n];
            // E_F (left rows 0..a1 re, a1..2a1 im) and E_r
            for i in 0..n {
                let (_, c, cyc1) = basis.sample_phase(f_r, s, drift, ks[s0 + i], fs);
                rc[i] = c;
                let (sf, cf) = crate::model::trig::sin_cos_turns(cyc1);
                left[i] = 1.0;
                left[a1 * n + i] = 0.0;
                if a1 > 1 {
                    left[n + i] = cf;
                    left[(a1 + 1) * n + i] = sf;
                }
                let (sr, cr) = crate::model::trig::sin_cos_turns(c);
                er[i] = 1.0;
                er[(b_abs + 1) * n + i] = 0.0;
                if b_abs > 0 {
                    er[n + i] = cr;
                    er[(b_abs + 2) * n + i] = sr;
                }
            }
            powers_rows(&mut left, n, a1, 0, a1);
            powers_rows(&mut er, n, b_abs + 1, 0, b_abs + 1);
            // y·E_F^a
            for a in 0..m1 {
                for part in 0..2 {
                    let (src, dst) = ((part * a1 + a) * n, (2 * a1 + part * m1 + a) * n);
                    for i in 0..n {
                        left[dst + i] = ys[i] * left[src + i];
                    }
                }
            }
            // pulses b_q (right rows 2nb + q) and b_q·E_F^a
            for (p, &(kb, mean, tb)) in consts.iter().enumerate() {
                let br = (2 * nb + p) * n;
                for i in 0..n {
                    let theta = std::f64::consts::TAU * rc[i] + phi;
                    right[br + i] = (kb * (crate::model::trig::cos(theta - tb) - 1.0)).exp() - mean;
                }
                let base = 2 * a1 + 2 * m1 + 2 * p * a1;
                for a in 0..a1 {
                    for part in 0..2 {
                        let (src, dst) = ((part * a1 + a) * n, (base + part * a1 + a) * n);
                        for i in 0..n {
                            left[dst + i] = right[br + i] * left[src + i];
                        }
                    }
                }
            }
            // V_b = E_r^b, E_r^{−b} = conj(E_r^b)
            for (j, bb) in (self.b_lo..=self.b_hi).enumerate() {
                let ab = bb.unsigned_abs() as usize;
                let (sre, sim) = (ab * n, (b_abs + 1 + ab) * n);
                let (dre, dim) = (j * n, (nb + j) * n);
                right[dre..dre + n].copy_from_slice(&er[sre..sre + n]);
                if bb < 0 {
                    for i in 0..n {
                        right[dim + i] = -er[sim + i];
                    }
                } else {
                    right[dim..dim + n].copy_from_slice(&er[sim..sim + n]);
                }
            }
            right[(2 * nb + q) * n..(2 * nb + q + 1) * n].copy_from_slice(ys);
            // prod (lw × rw) += left right^T (left lw × n, right rw × n, row-major)
            // SAFETY: the pointers and strides describe `left`, `right` (their first n
            // columns per row) and `prod` exactly.
            unsafe {
                matrixmultiply::dgemm(
                    lw,
                    n,
                    rw,
                    1.0,
                    left.as_ptr(),
                    n as isize,
                    1,
                    right.as_ptr(),
                    1,
                    n as isize,
                    1.0,
                    prod.as_mut_ptr(),
                    rw as isize,
                    1,
                );
            }
            s0 += n;
        }
        prod
    }

    /// Σ w E_F^a E_r^b for a left block starting at row `l0` (its real parts at l0 + a, its
    /// imaginary ones at l0 + stride + a) against the V columns; a < 0 as the conjugate of
    /// (−a, −b) (the weights are real).
    fn moment_v(&self, prod: &[f64], l0: usize, stride: usize, a: i32, b: i32) -> Cx {
        if a < 0 {
            let (re, im) = self.moment_v(prod, l0, stride, -a, -b);
            return (re, -im);
        }
        let (_, rw) = self.widths();
        let nb = (self.b_hi - self.b_lo + 1) as usize;
        let (lr, li) = (l0 + a as usize, l0 + stride + a as usize);
        let j = (b - self.b_lo) as usize;
        let (rr, ri) = (j, nb + j);
        (
            prod[lr * rw + rr] - prod[li * rw + ri],
            prod[lr * rw + ri] + prod[li * rw + rr],
        )
    }

    /// Σ w E_F^a times the real right column `r` (a pulse or y), a < 0 conjugated.
    fn moment_col(&self, prod: &[f64], l0: usize, stride: usize, a: i32, r: usize) -> Cx {
        let (_, rw) = self.widths();
        let aa = a.unsigned_abs() as usize;
        let (re, im) = (prod[(l0 + aa) * rw + r], prod[(l0 + stride + aa) * rw + r]);
        if a < 0 {
            (re, -im)
        } else {
            (re, im)
        }
    }

    /// Σ of the weights of two columns times E_F^a E_r^b.
    fn pair_moment(
        &self,
        prod: &[f64],
        p1: Option<usize>,
        p2: Option<usize>,
        a: i32,
        b: i32,
    ) -> Cx {
        let a1 = self.a_max + 1;
        let m1 = self.m_max + 1;
        let nb = (self.b_hi - self.b_lo + 1) as usize;
        let pulse_rows = |q: usize| 2 * a1 + 2 * m1 + 2 * q * a1;
        match (p1, p2) {
            (None, None) => self.moment_v(prod, 0, a1, a, b),
            (Some(q), None) | (None, Some(q)) => self.moment_v(prod, pulse_rows(q), a1, a, b),
            // pulse columns have no rotational order: b = 0
            (Some(q1), Some(q2)) => self.moment_col(prod, pulse_rows(q1), a1, a, 2 * nb + q2),
        }
    }

    fn assemble(&self, prod: &[f64]) -> (Vec<f64>, Vec<f64>, f64) {
        let p = self.cols.len();
        let (a1, m1) = (self.a_max + 1, self.m_max + 1);
        let nb = (self.b_hi - self.b_lo + 1) as usize;
        let q = self.pulses.len();
        let mut g = vec![0.0; p * p];
        for i in 0..p {
            let c1 = self.cols[i];
            for j in i..p {
                let c2 = self.cols[j];
                let sum = self.pair_moment(prod, c1.pulse, c2.pulse, c1.m + c2.m, c1.n + c2.n);
                let dif = self.pair_moment(prod, c1.pulse, c2.pulse, c1.m - c2.m, c1.n - c2.n);
                // Re z₁ Re z₂ = ½ Re(z₁z₂ + z₁z̄₂), Im z₁ Im z₂ = ½ Re(z₁z̄₂ − z₁z₂),
                // Re z₁ Im z₂ = ½ Im(z₁z₂ − z₁z̄₂), Im z₁ Re z₂ = ½ Im(z₁z₂ + z₁z̄₂)
                let v = 0.5
                    * match (c1.im, c2.im) {
                        (false, false) => sum.0 + dif.0,
                        (true, true) => dif.0 - sum.0,
                        (false, true) => sum.1 - dif.1,
                        (true, false) => sum.1 + dif.1,
                    };
                g[i * p + j] = v;
                g[j * p + i] = v;
            }
        }
        // Φᵀy: the y-weighted rows against V (lines) or the pulse columns
        let y_rows = 2 * a1;
        let b: Vec<f64> = self
            .cols
            .iter()
            .map(|c| {
                let z = match c.pulse {
                    None => self.moment_v(prod, y_rows, m1, c.m, c.n),
                    Some(qi) => self.moment_col(prod, y_rows, m1, c.m, 2 * nb + qi),
                };
                if c.im {
                    z.1
                } else {
                    z.0
                }
            })
            .collect();
        let (_, rw) = self.widths();
        let yy = prod[y_rows * rw + 2 * nb + q];
        (g, b, yy)
    }
}

/// Powers 2..len of a transposed complex table (rows r0..r0+len the real parts, then len
/// rows of imaginary parts; n samples per row) from rows 0 and 1, the recurrence across
/// samples: z^k = z^{k−1} z (rounding ~k·1e-16, as the basis's phasor powers).
fn powers_rows(t: &mut [f64], n: usize, len: usize, r0: usize, stride: usize) {
    for k in 2..len {
        let (re_prev, im_prev) = ((r0 + k - 1) * n, (r0 + stride + k - 1) * n);
        let (re1, im1) = ((r0 + 1) * n, (r0 + stride + 1) * n);
        let (re_k, im_k) = ((r0 + k) * n, (r0 + stride + k) * n);
        for i in 0..n {
            let (a, b) = (t[re_prev + i], t[im_prev + i]);
            let (c, d) = (t[re1 + i], t[im1 + i]);
            t[re_k + i] = a * c - b * d;
            t[im_k + i] = a * d + b * c;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::profile::gram_direct_at;
    use crate::model::basis::Basis;
    use crate::model::ModelConfig;

    /// The lattice moments give the direct Gram, Φᵀy and yᵀy for every term kind: lines of
    /// both sideband signs, shifted carriers, a drift warp, pulse lines and a second pulse
    /// (rev_pulse's additive one), over jittered samples far into a record.
    #[test]
    fn lattice_gram_equals_the_direct_one() {
        let cfg = ModelConfig {
            teeth: 13,
            ..Default::default()
        };
        // every parameter active (each effect's test values): a drift, φ, two pulses
        let (model, mut x) = crate::batch::testkit::every_term_model(cfg);
        let fs = 25_000.0;
        let basis = Basis::new(&model, fs, 40.0);
        let lat = Lattice::new(&basis).expect("lines and pulses only");
        assert_eq!(lat.pulses.len(), 2);
        assert!(lat.b_lo < 0 && basis.i_drift.is_some_and(|i| x[i] != 0.0));
        x[model.i_fr] = 23.456789;
        let ks: Vec<usize> = (0..700).map(|i| 90_000 + i * 301 + (i * 37) % 29).collect();
        let y: Vec<f64> = ks
            .iter()
            .map(|&k| ((k as f64 * 0.37).sin() * 3.0 + (k as f64 * 1e-3).cos()) * 1e4)
            .collect();
        let (g0, b0, yy0) = gram_direct_at(&basis, &x, &y, fs, &ks);
        let (g1, b1, yy1) = lat.gram(&basis, &x, &y, fs, &ks);
        let p = basis.n_cols;
        // relative to the diagonal scale of each entry (Cauchy–Schwarz bound)
        let mut worst = 0.0f64;
        for i in 0..p {
            for j in 0..p {
                let scale = (g0[i * p + i] * g0[j * p + j]).sqrt().max(1e-300);
                worst = worst.max((g1[i * p + j] - g0[i * p + j]).abs() / scale);
            }
            let sb = (g0[i * p + i] * yy0).sqrt();
            worst = worst.max((b1[i] - b0[i]).abs() / sb);
        }
        assert!((yy1 - yy0).abs() <= 1e-14 * yy0);
        // each a sum of 700 products of O(1) phasors: rounding ~1e-16 each, the moments' and
        // the columns' differing by ~1e-13 (carrier powers of 12)
        assert!(worst < 1e-11, "worst relative difference {worst:e}");
        // and the solve sees the same J
        let j = |g: &[f64], b: &[f64], yy: f64| {
            let c = crate::batch::profile::solve_psd(g, b, p);
            yy - c.iter().zip(b).map(|(c, b)| c * b).sum::<f64>()
        };
        let (j0, j1) = (j(&g0, &b0, yy0), j(&g1, &b1, yy1));
        assert!((j1 - j0).abs() <= 1e-9 * j0, "J {j1:e} against {j0:e}");
    }
}
