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
use crate::model::shared::pulse_value;
use crate::model::trig;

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
    /// Powers of E_F in the left table: 0..a1 (a1 − 1 twice the highest carrier order).
    a1: usize,
    /// Powers of E_F of the y-weighted rows: 0..m1 (m1 − 1 the highest carrier order).
    m1: usize,
    /// Powers of E_r in the right table, b_lo..=b_hi (nb of them).
    b_lo: i32,
    b_hi: i32,
    nb: usize,
    /// Widths of the left and right tables.
    lw: usize,
    rw: usize,
}

/// A complex moment.
type Cx = (f64, f64);

impl Lattice {
    /// The lattice of `basis`'s Gram moments (None with a line family's non-integer orders or a
    /// fitted clock's lines).
    pub fn new(basis: &Basis) -> Option<Lattice> {
        let (pulses, pulse_of) = basis.distinct_pulses();
        let col = |pulse, m, n, im| Col { pulse, m, n, im };
        let mut cols = vec![col(None, 0, 0, false); basis.n_cols];
        for (j, t) in basis.terms.iter().enumerate() {
            let o = basis.offset[j];
            let (pulse, m, n) = match t {
                Term::Const => continue,
                Term::Line { m, n } => (None, *m as i32, *n),
                Term::PulseLine { m, .. } => (Some(pulse_of[j]), *m as i32, 0),
                Term::Pulse { .. } => (Some(pulse_of[j]), 0, 0),
                Term::Order { .. } | Term::Clock(_) => return None,
            };
            cols[o] = col(pulse, m, n, false);
            if t.width() == 2 {
                cols[o + 1] = col(pulse, m, n, true);
            }
        }
        let m_max = cols.iter().map(|c| c.m).max().unwrap_or(0).max(0) as usize;
        let n_lo = cols.iter().map(|c| c.n).min().unwrap_or(0).min(0);
        let n_hi = cols.iter().map(|c| c.n).max().unwrap_or(0).max(0);
        // sums n₁ + n₂, and differences n₁ − n₂ of either sign (a negative difference of the
        // carrier orders is read as the conjugate of the opposite point)
        let (b_lo, b_hi) = ((2 * n_lo).min(n_lo - n_hi), (2 * n_hi).max(n_hi - n_lo));
        let (a1, m1, nb, q) = (
            2 * m_max + 1,
            m_max + 1,
            (b_hi - b_lo + 1) as usize,
            pulses.len(),
        );
        Some(Lattice {
            cols,
            pulses,
            a1,
            m1,
            b_lo,
            b_hi,
            nb,
            lw: 2 * a1 + 2 * m1 + 2 * q * a1,
            rw: 2 * nb + q + 1,
        })
    }

    /// First left row of the y-weighted powers (real parts; imaginary ones m1 further).
    fn y_rows(&self) -> usize {
        2 * self.a1
    }

    /// First left row of pulse q's weighted powers (real parts; imaginary ones a1 further).
    fn pulse_rows(&self, q: usize) -> usize {
        2 * self.a1 + 2 * self.m1 + 2 * q * self.a1
    }

    /// Right column of pulse q (the record y is the one after the last pulse).
    fn pulse_col(&self, q: usize) -> usize {
        2 * self.nb + q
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
    /// y·U_a (a < m1), b_q·U_a; right columns: V_b = E_r^b re/im, b_q, y). Both tables are
    /// held transposed (a row per moment, a column per sample of the chunk), so the powers'
    /// recurrences run across samples ([`trig::powers_across`]), where one sample's chain
    /// of 12 products would wait on each product in turn.
    fn moments(&self, basis: &Basis, x: &[f64], y: &[f64], fs: f64, ks: &[usize]) -> Vec<f64> {
        const CHUNK: usize = 256;
        let (lw, rw, a1, m1, nb) = (self.lw, self.rw, self.a1, self.m1, self.nb);
        let f_r = x[basis.i_fr];
        let s = basis.i_s.map(|i| x[i]).unwrap_or(0.0);
        let drift = basis.i_drift.map(|i| x[i]).unwrap_or(0.0);
        let phi = basis.i_phi.map(|i| x[i]).unwrap_or(0.0);
        let consts = pulse_constants(&self.pulses, x);
        let b_abs = self.b_lo.unsigned_abs().max(self.b_hi.unsigned_abs()) as usize;
        let mut left = vec![0.0; lw * CHUNK];
        let mut right = vec![0.0; rw * CHUNK];
        let mut prod = vec![0.0; lw * rw];
        // per sample: 2π rev's cycles, E_F and E_r
        let (mut rc, mut cf, mut sf, mut cr, mut sr) = (
            vec![0.0; CHUNK],
            vec![0.0; CHUNK],
            vec![0.0; CHUNK],
            vec![0.0; CHUNK],
            vec![0.0; CHUNK],
        );
        let mut s0 = 0;
        while s0 < ks.len() {
            let n = (ks.len() - s0).min(CHUNK);
            let ys = &y[s0..s0 + n];
            for i in 0..n {
                let (_, c, cyc1) = basis.sample_phase(f_r, s, drift, ks[s0 + i], fs);
                rc[i] = c;
                (sf[i], cf[i]) = trig::sin_cos_turns(cyc1);
                (sr[i], cr[i]) = trig::sin_cos_turns(c);
            }
            // U_a = E_F^a: left rows a (re) and a1 + a (im)
            left[..n].fill(1.0);
            left[a1 * n..(a1 + 1) * n].fill(0.0);
            trig::powers_across(&cf[..n], &sf[..n], a1 - 1, |a, re, im| {
                left[a * n..(a + 1) * n].copy_from_slice(re);
                left[(a1 + a) * n..(a1 + a + 1) * n].copy_from_slice(im);
            });
            // V_0 = 1
            let j0 = (-self.b_lo) as usize;
            right[j0 * n..(j0 + 1) * n].fill(1.0);
            right[(nb + j0) * n..(nb + j0 + 1) * n].fill(0.0);
            // V_b = E_r^b: right rows b − b_lo (re) and nb + b − b_lo (im), E_r^{−b} = conj(E_r^b)
            let mut put_v = |b: i32, re: &[f64], im: &[f64], sign: f64| {
                if (self.b_lo..=self.b_hi).contains(&b) {
                    let j = (b - self.b_lo) as usize;
                    right[j * n..(j + 1) * n].copy_from_slice(re);
                    for (v, &u) in right[(nb + j) * n..(nb + j + 1) * n].iter_mut().zip(im) {
                        *v = sign * u;
                    }
                }
            };
            trig::powers_across(&cr[..n], &sr[..n], b_abs, |b, re, im| {
                put_v(b as i32, re, im, 1.0);
                put_v(-(b as i32), re, im, -1.0);
            });
            // y·U_a
            let y_rows = self.y_rows();
            for a in 0..m1 {
                for part in 0..2 {
                    let (src, dst) = ((part * a1 + a) * n, (y_rows + part * m1 + a) * n);
                    scaled_row(&mut left, src, dst, n, ys);
                }
            }
            // the pulses b_q (right rows) and b_q·U_a
            for (q, &(kb, mean, tb)) in consts.iter().enumerate() {
                let br = self.pulse_col(q) * n;
                for i in 0..n {
                    let theta = std::f64::consts::TAU * rc[i] + phi;
                    right[br + i] = pulse_value(kb, mean, theta - tb);
                }
                let base = self.pulse_rows(q);
                for a in 0..a1 {
                    for part in 0..2 {
                        let (src, dst) = ((part * a1 + a) * n, (base + part * a1 + a) * n);
                        scaled_row(&mut left, src, dst, n, &right[br..br + n]);
                    }
                }
            }
            right[(rw - 1) * n..rw * n].copy_from_slice(ys);
            // prod (lw × rw) += left right^T (left lw × n, right rw × n, row-major)
            add_product(&mut prod, &left, &right, (lw, rw, n));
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
        let rw = self.rw;
        let (lr, li) = (l0 + a as usize, l0 + stride + a as usize);
        let j = (b - self.b_lo) as usize;
        let (rr, ri) = (j, self.nb + j);
        (
            prod[lr * rw + rr] - prod[li * rw + ri],
            prod[lr * rw + ri] + prod[li * rw + rr],
        )
    }

    /// Σ w E_F^a times the real right column `r` (a pulse or y), a < 0 conjugated.
    fn moment_col(&self, prod: &[f64], l0: usize, stride: usize, a: i32, r: usize) -> Cx {
        let rw = self.rw;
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
        match (p1, p2) {
            (None, None) => self.moment_v(prod, 0, self.a1, a, b),
            (Some(q), None) | (None, Some(q)) => {
                self.moment_v(prod, self.pulse_rows(q), self.a1, a, b)
            }
            // pulse columns have no rotational order: b = 0
            (Some(q1), Some(q2)) => {
                self.moment_col(prod, self.pulse_rows(q1), self.a1, a, self.pulse_col(q2))
            }
        }
    }

    fn assemble(&self, prod: &[f64]) -> (Vec<f64>, Vec<f64>, f64) {
        let p = self.cols.len();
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
        let y_rows = self.y_rows();
        let b: Vec<f64> = self
            .cols
            .iter()
            .map(|c| {
                let z = match c.pulse {
                    None => self.moment_v(prod, y_rows, self.m1, c.m, c.n),
                    Some(q) => self.moment_col(prod, y_rows, self.m1, c.m, self.pulse_col(q)),
                };
                if c.im {
                    z.1
                } else {
                    z.0
                }
            })
            .collect();
        let yy = prod[y_rows * self.rw + self.rw - 1];
        (g, b, yy)
    }
}

/// Row `dst` of a table (n values from offset `dst`) = row `src` times `w`, elementwise
/// (dst after src: the two rows as disjoint slices, so the loop has no bounds checks).
#[inline]
fn scaled_row(t: &mut [f64], src: usize, dst: usize, n: usize, w: &[f64]) {
    let (head, tail) = t.split_at_mut(dst);
    for ((d, &s), &wv) in tail[..n].iter_mut().zip(&head[src..src + n]).zip(&w[..n]) {
        *d = wv * s;
    }
}

/// prod (lw × rw) += left right^T over the first n columns of each row of `left` (lw rows)
/// and `right` (rw rows), all row-major.
#[inline]
fn add_product(prod: &mut [f64], left: &[f64], right: &[f64], (lw, rw, n): (usize, usize, usize)) {
    assert!(prod.len() >= lw * rw && left.len() >= lw * n && right.len() >= rw * n);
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
