//! Profiled error surfaces (issue 9 §3): at every grid cell the parameters that enter the
//! model linearly are re-solved by least squares, so the surface shows J minimised over the
//! amplitudes rather than J with the amplitudes frozen at the start (a slice).
//!
//! Which parameters enter linearly is read off the model's own Jacobian (no table to keep
//! in step with the effects): a parameter is linear when its column does not change as it
//! moves, and a set is jointly linear (the model affine in all of them at once, MODEL.md §5)
//! when no member's column changes as another moves; of a product such as g_d·A_m (Eq. 12's
//! gain on the carriers) the member with more partners is held. Phases, frequencies, pulse
//! shapes and every held or axis parameter keep their base values.
//!
//! For an affine set L, J over L is an exact quadratic: with r the residual and J_L the
//! columns at a cell, min_δ ‖r + J_L δ‖² = ‖r‖² − bᵀ G⁻¹ b (G = J_Lᵀ J_L, b = J_Lᵀ r). Axes
//! that enter linearly too move r affinely, so the cells that share the values of the
//! nonlinear axes share one Gram matrix of [J_L, J_axes, r] over the whole record (f64, every
//! sample, no subset): one model Jacobian per group of cells.

use rayon::prelude::*;

use crate::batch::profile::{gram_into, solve_psd};
use crate::model::{Block, BlockState, JacBlock, Model};

/// A column counts as changed when it moves by more than this, relative to its norm
/// (f64 round-off of the phases is ~1e-13; a genuine nonlinearity under the test step is
/// of order one).
const CHANGE_TOL: f64 = 1e-7;
/// Samples per block of the linearity test (four blocks spread over the record).
const TEST_BLOCK: usize = 1024;

/// The parameters re-solved per cell and why others were held.
#[derive(Debug, Clone, Default)]
pub struct LinearSet {
    /// Model indices of the jointly linear parameters re-solved per cell.
    pub idx: Vec<usize>,
    /// Linear on their own but held because they multiply a member of `idx` (index, partner).
    pub products: Vec<(usize, usize)>,
    /// Axis parameters that enter linearly (their cells share a Gram matrix).
    pub linear_axes: Vec<bool>,
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// The test step of parameter i: a sizeable move inside its bounds.
fn test_step(model: &Model, x: &[f64], i: usize) -> f64 {
    let s = &model.params.specs[i];
    let h = 0.25 * x[i].abs() + 0.25;
    if x[i] + h <= s.upper {
        h
    } else {
        -h.min((x[i] - s.lower).max(0.0))
    }
}

/// Find the jointly linear free parameters at `x` (excluding `axes`, which are classified
/// separately); `n` is the record's length in samples.
pub fn linear_set(model: &Model, x: &[f64], fs: f64, n: usize, axes: &[usize]) -> LinearSet {
    let p = model.n_params();
    let len = TEST_BLOCK.min(n.max(1));
    let starts = Model::spread_blocks(n, len, 4);
    let fixed = model.params.fixed();
    let cand: Vec<usize> = (0..p).filter(|&i| !fixed[i]).collect();
    let c0 = model.jacobian_at(x, fs, &starts, len).1;
    let norms: Vec<f64> = c0.iter().map(|c| norm(c)).collect();
    // change[i][k]: relative change of column k when parameter i takes its test step
    let change: Vec<Vec<f64>> = cand
        .par_iter()
        .map(|&i| {
            let mut xi = x.to_vec();
            xi[i] += test_step(model, x, i);
            let ci = model.jacobian_at(&xi, fs, &starts, len).1;
            (0..p)
                .map(|k| {
                    let d: f64 = ci[k]
                        .iter()
                        .zip(&c0[k])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>()
                        .sqrt();
                    if norms[k] > 0.0 {
                        d / norms[k]
                    } else if d > 0.0 {
                        f64::INFINITY
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let row = |i: usize| cand.iter().position(|&c| c == i).expect("free parameter");
    let changes = |i: usize, k: usize| change[row(i)][k] > CHANGE_TOL;
    // linear on its own, with a column that is not zero here (a zero column cannot be solved)
    let mut set: Vec<usize> = cand
        .iter()
        .copied()
        .filter(|&i| !axes.contains(&i) && norms[i] > 0.0 && !changes(i, i))
        .collect();
    let mut products = Vec::new();
    loop {
        let partners = |i: usize, s: &[usize]| -> Vec<usize> {
            s.iter()
                .copied()
                .filter(|&k| k != i && (changes(i, k) || changes(k, i)))
                .collect()
        };
        // hold the member with the most partners (g_d before the carriers it scales)
        let worst = set
            .iter()
            .map(|&i| (partners(i, &set).len(), i))
            .filter(|&(c, _)| c > 0)
            .max();
        match worst {
            Some((_, i)) => {
                let partner = partners(i, &set)[0];
                products.push((i, partner));
                set.retain(|&k| k != i);
            }
            None => break,
        }
    }
    let linear_axes = axes
        .iter()
        .map(|&a| {
            !fixed[a]
                && !changes(a, a)
                && set.iter().all(|&k| !changes(a, k) && !changes(k, a))
                && axes.iter().all(|&b| b == a || fixed[b] || !changes(b, a))
        })
        .collect();
    LinearSet {
        idx: set,
        products,
        linear_axes,
    }
}

/// Gram matrix (row-major q×q) of the columns `cols` and the residual r = p − y over the
/// whole record at `x`: the last row/column is r.
fn gram(model: &Model, x: &[f64], y: &[f64], fs: f64, cols: &[usize]) -> Vec<f64> {
    const CHUNK: usize = 8192;
    let q = cols.len() + 1;
    let p = model.n_params();
    let m_total = model.config.m_total();
    y.par_chunks(CHUNK)
        .enumerate()
        .map(|(c, yc)| {
            let mut g = vec![0.0; q * q];
            let mut st = BlockState::new(m_total, crate::model::block::BLOCK);
            let mut jac = JacBlock::new(p, crate::model::block::BLOCK);
            let mut rows = vec![0.0; crate::model::block::BLOCK * q];
            let mut i0 = 0;
            while i0 < yc.len() {
                let len = (yc.len() - i0).min(crate::model::block::BLOCK);
                let b = Block::new(model, x, fs, c * CHUNK + i0, len);
                model.eval_block(x, &b, &mut st);
                model.jacobian_block(x, &b, &st, &mut jac);
                for i in 0..len {
                    let r = &mut rows[i * q..(i + 1) * q];
                    for (o, &k) in cols.iter().enumerate() {
                        r[o] = jac.cols[k][i];
                    }
                    r[q - 1] = st.y[i] - yc[i0 + i];
                }
                // G += Rᵀ R (R: len × q, row-major)
                gram_into(&rows, len, q, 1.0, &mut g);
                i0 += len;
            }
            g
        })
        .reduce(
            || vec![0.0; q * q],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(u, v)| *u += v);
                a
            },
        )
}

/// One group of cells: the values of the linear axes' moves Δ (one row per cell, in the
/// order of `lin_axes`), at the group's point `x` (linear axes at their base values).
/// Returns per cell the profiled J and the solved δ of the set (in `set` order).
pub fn profile_group(
    model: &Model,
    x: &[f64],
    y: &[f64],
    fs: f64,
    set: &[usize],
    lin_axes: &[usize],
    moves: &[Vec<f64>],
) -> Vec<(f64, Vec<f64>)> {
    let nl = set.len();
    let na = lin_axes.len();
    let cols: Vec<usize> = set.iter().chain(lin_axes).copied().collect();
    let q = nl + na + 1;
    let g = gram(model, x, y, fs, &cols);
    let at = |i: usize, j: usize| g[i * q + j];
    let mut gll = vec![0.0; nl * nl];
    for i in 0..nl {
        for j in 0..nl {
            gll[i * nl + j] = at(i, j);
        }
    }
    moves
        .iter()
        .map(|dv| {
            // r_v = r + J_A Δ: b = J_Lᵀ r_v, ‖r_v‖²
            let b: Vec<f64> = (0..nl)
                .map(|i| at(i, q - 1) + (0..na).map(|a| at(i, nl + a) * dv[a]).sum::<f64>())
                .collect();
            let mut rr = at(q - 1, q - 1);
            for a in 0..na {
                rr += 2.0 * dv[a] * at(nl + a, q - 1);
                for c in 0..na {
                    rr += dv[a] * dv[c] * at(nl + a, nl + c);
                }
            }
            // min_δ ‖r_v + J_L δ‖²: G δ = −b
            let d = solve_psd(&gll, &b, nl);
            let explained: f64 = d.iter().zip(&b).map(|(u, v)| u * v).sum();
            (
                (rr - explained).max(0.0),
                d.into_iter().map(|v| -v).collect(),
            )
        })
        .collect()
}
