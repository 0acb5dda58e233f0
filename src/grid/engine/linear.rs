//! The linear axes of a basis grid (module doc of [`super`]): an axis that is one of the
//! basis's linear coefficients is held at its grid value by moving its term's column(s) to
//! the right-hand side, y − v·u, the term left out of the basis.

use rayon::prelude::*;

use super::{Plan, Window};
use crate::backend::SharedBatch;
use crate::batch::profile::{gram_at, solve_basis, Profiled};
use crate::grid::Axis;
use crate::model::basis::{Basis, Term};
use crate::model::Model;

/// How a linear axis's fixed coefficient is laid along its term's columns.
#[derive(Debug, Clone, Copy)]
pub(super) enum Along {
    /// A one-column term (c0, an additive pulse): the value itself.
    Single,
    /// A line pair at its own solved phase (a_l{n}, a_h{m}; times g_d for a carrier).
    Own,
    /// A pulse pair at carrier m's solved phase ζ_m, times K_m (k_km{m}).
    Carrier(u32),
}

/// A linear axis: its term in the full basis and how its value enters.
#[derive(Debug, Clone)]
pub(super) struct LinAxis {
    pub(super) axis: usize,
    pub(super) term: usize,
    along: Along,
}

/// The basis term a linear model parameter is the coefficient of (None: not one term).
fn linear_term(model: &Model, basis: &Basis, name: &str) -> Option<(Term, Along)> {
    let num = |p: &str| name.strip_prefix(p).and_then(|r| r.parse::<u32>().ok());
    if name == "c0" {
        return Some((Term::Const, Along::Single));
    }
    if let Some(n) = num("a_l") {
        return Some((Term::Line { m: 0, n: n as i32 }, Along::Own));
    }
    if let Some(m) = num("a_h") {
        return Some((Term::Line { m, n: 0 }, Along::Own));
    }
    if let Some(m) = num("k_km") {
        let t = basis
            .terms
            .iter()
            .find(|t| matches!(t, Term::PulseLine { m: q, .. } if *q == m))?;
        return Some((t.clone(), Along::Carrier(m)));
    }
    if name == "a_rp" {
        let it = model.params.index("theta_rp")?;
        let t = basis
            .terms
            .iter()
            .find(|t| matches!(t, Term::Pulse { i_theta, .. } if *i_theta == it))?;
        return Some((t.clone(), Along::Single));
    }
    None
}

/// The basis without the terms `drop` (relaxed, column offsets recomputed) and, per kept
/// column, its column in `full`.
pub(super) fn reduced(full: &Basis, drop: &[usize]) -> (Basis, Vec<usize>) {
    let mut terms = Vec::new();
    let mut offset = Vec::new();
    let mut keep = Vec::new();
    let mut n_cols = 0;
    for (j, t) in full.terms.iter().enumerate() {
        if drop.contains(&j) {
            continue;
        }
        offset.push(n_cols);
        n_cols += t.width();
        keep.extend(full.offset[j]..full.offset[j] + t.width());
        terms.push(t.clone());
    }
    (
        Basis {
            terms,
            offset,
            n_cols,
            ties: None,
            ..full.clone()
        },
        keep,
    )
}

/// The fixed coefficients h (one per column of the linear axes' terms, in `cols` order) of a
/// cell: each axis value along its term, the phases from the group's free solve `coef`.
fn fixed_coefficients(
    full: &Basis,
    lin: &[LinAxis],
    v: &[f64],
    x: &[f64],
    coef: &[f64],
    mean: f64,
) -> Vec<f64> {
    let pair_phase = |t: &Term| -> f64 {
        full.find(t)
            .map(|j| {
                let o = full.offset[j];
                (-coef[o + 1]).atan2(coef[o])
            })
            .unwrap_or(0.0)
    };
    let gain = full.i_gain.map(|i| x[i]).unwrap_or(1.0);
    let k_m = full.i_s.map(|i| x[i] * x[i]).unwrap_or(0.0);
    let mut h = Vec::new();
    for l in lin {
        let val = v[l.axis];
        let t = &full.terms[l.term];
        match l.along {
            // y is centred: c0 holds the mean's remainder
            Along::Single if matches!(t, Term::Const) => h.push(val - mean),
            Along::Single => h.push(val),
            Along::Own => {
                let g = if matches!(t, Term::Line { m, .. } if *m > 0) {
                    gain
                } else {
                    1.0
                };
                let psi = pair_phase(t);
                // A cos(x + ψ) = c cos x + d sin x: (c, d) = A (cos ψ, −sin ψ)
                h.extend([g * val * psi.cos(), -g * val * psi.sin()]);
            }
            Along::Carrier(m) => {
                let zeta = pair_phase(&Term::Line { m, n: 0 });
                let u = val * k_m;
                h.extend([u * zeta.cos(), -u * zeta.sin()]);
            }
        }
    }
    h
}

/// The linear axes (those not in `nonlinear`), each with its term; None where an axis is
/// neither (not a basis quantity).
pub(super) fn linear_axes(
    model: &Model,
    relaxed: &Basis,
    axes: &[Axis],
    idx: &[usize],
    nonlinear: &[usize],
) -> Option<Vec<LinAxis>> {
    let mut lin = Vec::new();
    for (d, a) in axes.iter().enumerate() {
        if nonlinear.contains(&idx[d]) {
            continue;
        }
        let (t, along) = linear_term(model, relaxed, &a.name)?;
        let term = relaxed.find(&t)?;
        lin.push(LinAxis {
            axis: d,
            term,
            along,
        });
    }
    Some(lin)
}

impl Plan<'_> {
    /// (cell, J, reduced coefficients) of each cell of each group with linear axes on the
    /// CPU: the group's one Gram matrix, the right-hand side and yᵀy moved by the fixed
    /// coefficients, the terms' rows dropped.
    pub(super) fn solve_linear_cpu(
        &self,
        w: &Window,
        tick: &(dyn Fn(usize) + Sync),
    ) -> Vec<Vec<(usize, f64, Vec<f64>)>> {
        let (keep_cols, h_cols) = (&self.keep_cols, &self.h_cols);
        self.groups
            .par_iter()
            .zip(&self.xg)
            .map(|(cells, x)| {
                let full = self.tied_for(&self.relaxed, x);
                let red = self.tied_for(&self.red_relaxed, x);
                let (g, b, yy) = gram_at(&full, x, &w.ys, self.fs, &w.ks);
                let free = solve_basis(&full, &g, &b);
                let p = self.relaxed.n_cols;
                let q = keep_cols.len();
                let mut gr = vec![0.0; q * q];
                for (r, &i) in keep_cols.iter().enumerate() {
                    for (s, &k) in keep_cols.iter().enumerate() {
                        gr[r * q + s] = g[i * p + k];
                    }
                }
                let out = cells
                    .iter()
                    .map(|&c| {
                        let h = fixed_coefficients(
                            &self.relaxed,
                            &self.lin,
                            &self.values[c],
                            x,
                            &free,
                            w.mean,
                        );
                        // y' = y − Φ_H h: Φᵀy' and y'ᵀy' from the same Gram
                        let br: Vec<f64> = keep_cols
                            .iter()
                            .map(|&i| {
                                b[i] - h_cols
                                    .iter()
                                    .zip(&h)
                                    .map(|(&k, hv)| g[i * p + k] * hv)
                                    .sum::<f64>()
                            })
                            .collect();
                        let mut yy2 = yy;
                        for (&ka, ha) in h_cols.iter().zip(&h) {
                            yy2 -= 2.0 * ha * b[ka];
                            for (&kb, hb) in h_cols.iter().zip(&h) {
                                yy2 += ha * hb * g[ka * p + kb];
                            }
                        }
                        let cr = solve_basis(&red, &gr, &br);
                        let explained: f64 = cr.iter().zip(&br).map(|(u, v)| u * v).sum();
                        (c, (yy2 - explained).max(0.0), cr)
                    })
                    .collect();
                tick(cells.len());
                out
            })
            .collect()
    }

    /// As [`Plan::solve_linear_cpu`] on the GPU: the free solves of every group, then one
    /// evaluation of y − Φ_H h per cell on the reduced basis.
    pub(super) fn solve_linear_gpu(
        &self,
        backend: &SharedBatch,
        w: &Window,
        tick: &(dyn Fn(usize) + Sync),
        warnings: &mut Vec<String>,
    ) -> Vec<Vec<(usize, f64, Vec<f64>)>> {
        let r = &self.relaxed;
        let np = self.model.n_params();
        let mut all = Vec::new();
        // the free solves of every group in one call (per φ basis)
        let mut free: Vec<Profiled> = Vec::with_capacity(self.xg.len());
        for x in &self.xg {
            let b = self.tied_for(r, x);
            let (mut pr, warn) = backend.profile(&b, x, np, &w.yc, self.fs, &w.ks);
            warnings.extend(warn);
            free.push(pr.remove(0));
        }
        let one_basis = |t: usize| Basis {
            terms: vec![r.terms[t].clone()],
            offset: vec![0],
            n_cols: r.terms[t].width(),
            ties: None,
            ..r.clone()
        };
        let n = w.yc.len();
        for ((cells, x), fr) in self.groups.iter().zip(&self.xg).zip(&free) {
            let red = self.tied_for(&self.red_relaxed, x);
            // the linear axes' columns at the samples, in h order
            let mut cols_h: Vec<Vec<f64>> = Vec::new();
            for l in &self.lin {
                let ob = one_basis(l.term);
                let wd = ob.n_cols;
                let mut buf = vec![0.0; w.ks.len() * wd];
                ob.columns_at(x, self.fs, &w.ks, &mut buf);
                for c in 0..wd {
                    cols_h.push(buf.iter().skip(c).step_by(wd).copied().collect());
                }
            }
            for &c in cells {
                let h = fixed_coefficients(r, &self.lin, &self.values[c], x, &fr.coef, w.mean);
                let mut y2 = vec![0.0; n];
                for (i, &k) in w.ks.iter().enumerate() {
                    y2[k] = w.yc[k]
                        - cols_h
                            .iter()
                            .zip(&h)
                            .map(|(col, hv)| col[i] * hv)
                            .sum::<f64>();
                }
                let (mut pr, warn) = backend.profile(&red, x, np, &y2, self.fs, &w.ks);
                warnings.extend(warn);
                let p = pr.remove(0);
                all.push(vec![(c, p.j, p.coef)]);
                tick(1);
            }
        }
        all
    }
}
