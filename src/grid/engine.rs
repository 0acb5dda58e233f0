//! Profile grids on the profiled batch engine (MODEL.md §5, "Profile grids"): every cell is
//! scored as the global search scores a candidate ([`crate::fit::global`]): the relaxed
//! basis of the model with its ties restored ([`Basis::with_ties`]), its coefficients solved
//! by least squares per cell ([`crate::batch::profile`] on the CPU, `shaders/profile.wgsl`
//! on the GPU, through [`SharedBatch::profile`]), J = min over the coefficients.
//!
//! Axes that the basis reads (f_r, k_m = √K_m, drift, φ, pulse angles and widths) set the
//! cell's candidate. An axis that is one of the basis's linear coefficients (c0, a_l{n},
//! a_h{m}, k_km{m}, a_rp) is held at its grid value by moving its column to the right-hand
//! side: y − v·u with u its term's column(s) along the phase that the cell's free solve gives
//! (the carrier's ζ_m for k_km{m}, which multiplies K_m; a line's own phase for a_l, a_h),
//! the term left out of the basis. On the CPU from the cell group's one Gram matrix (the
//! right-hand side and yᵀy moved, the term's rows dropped), on the GPU one evaluation of
//! y − v·u per cell; the same J to rounding. Any other axis (am, beta, g_d, psi, zeta, …) is
//! not a basis quantity: [`basis_grid`] returns None and the caller takes the model's own
//! profile ([`super::profile_grid`]).

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;

use super::{axis_indices, grid_point, Axis, GridResult, Surface};
use crate::backend::SharedBatch;
use crate::batch::profile::{gram_at, solve_basis, subset, Profiled};
use crate::error::Result;
use crate::fail;
use crate::model::basis::{Basis, Relaxed, Term};
use crate::model::Model;

/// Candidate-samples the automatic sample count aims at over the whole grid (about half a
/// second of the CPU's profiled rate on 2 cores).
const BUDGET: f64 = 4.0e6;

/// How many samples a cell is scored on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Samples {
    /// Every sample of the record.
    All,
    /// At most this many (a stride ≤ the basis's alias limit over a centred window).
    Max(usize),
    /// [`BUDGET`] spread over the grid's evaluations, at least the search's count.
    Auto,
}

impl Samples {
    pub fn parse(s: &str) -> Option<Samples> {
        match s {
            "all" => Some(Samples::All),
            "auto" => Some(Samples::Auto),
            _ => s.parse().ok().filter(|&n| n > 0).map(Samples::Max),
        }
    }
}

/// How a linear axis's fixed coefficient is laid along its term's columns.
#[derive(Debug, Clone, Copy)]
enum Along {
    /// A one-column term (c0, an additive pulse): the value itself.
    Single,
    /// A line pair at its own solved phase (a_l{n}, a_h{m}; times g_d for a carrier).
    Own,
    /// A pulse pair at carrier m's solved phase ζ_m, times K_m (k_km{m}).
    Carrier(u32),
}

/// A linear axis: its term in the full basis and how its value enters.
#[derive(Debug, Clone)]
struct LinAxis {
    axis: usize,
    term: usize,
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
fn reduced(full: &Basis, drop: &[usize]) -> (Basis, Vec<usize>) {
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

/// The profiled surface on the batch engine (module doc). `base` holds the internal values
/// of everything the axes do not set; `backend` scores the cells (the CPU path or the GPU,
/// the same numbers to ~1e-6). None where an axis is not a basis quantity.
#[allow(clippy::too_many_arguments)]
pub fn basis_grid(
    model: &Model,
    y: &[f64],
    fs: f64,
    base: &[f64],
    axes: &[Axis],
    backend: &SharedBatch,
    samples: Samples,
    keep: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Option<GridResult>> {
    let (idx, total) = axis_indices(model, axes)?;
    let np = model.n_params();
    let specs = &model.params.specs;
    let to_internal = |d: usize, v: f64| specs[idx[d]].to_internal(v);
    // the basis at the highest speed and shift the grid reaches
    let axis_max = |i: usize| -> f64 {
        let mut m = base[i];
        for (d, a) in axes.iter().enumerate() {
            if idx[d] == i {
                m = m.max(to_internal(d, a.lo)).max(to_internal(d, a.hi));
            }
        }
        m
    };
    let f_r_hi = axis_max(model.i_fr);
    let relaxed = Basis::new(model, fs, f_r_hi);
    let s_hi = relaxed.i_s.map(axis_max).unwrap_or(0.0);
    let (pulses, _) = relaxed.distinct_pulses();
    let nonlinear: Vec<usize> = [
        Some(relaxed.i_fr),
        relaxed.i_s,
        relaxed.i_drift,
        relaxed.i_phi,
    ]
    .into_iter()
    .flatten()
    .chain(pulses.iter().flat_map(|&(a, k)| [a, k]))
    .collect();
    let mut lin = Vec::new();
    for (d, a) in axes.iter().enumerate() {
        if nonlinear.contains(&idx[d]) {
            continue;
        }
        match linear_term(model, &relaxed, &a.name) {
            Some((t, along)) => match relaxed.find(&t) {
                Some(term) => lin.push(LinAxis {
                    axis: d,
                    term,
                    along,
                }),
                None => return Ok(None),
            },
            None => return Ok(None),
        }
    }
    let t0 = Instant::now();
    let fixed = model.params.fixed();
    let phi_axis = relaxed.i_phi.and_then(|i| idx.iter().position(|&k| k == i));
    // φ held at the base's value where it is not free, at the cell's where it is an axis
    let phi_held = |x: &[f64]| {
        relaxed
            .i_phi
            .filter(|&i| fixed[i] || phi_axis.is_some())
            .map(|i| x[i])
    };
    let n = y.len();
    let mean = y.iter().sum::<f64>() / n.max(1) as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();

    // cells grouped by their nonlinear axes' values: one candidate (and Gram) per group
    let values: Vec<Vec<f64>> = (0..total).map(|c| grid_point(axes, c)).collect();
    let nl_axes: Vec<usize> = (0..axes.len())
        .filter(|d| lin.iter().all(|l| l.axis != *d))
        .collect();
    let mut groups: BTreeMap<Vec<u64>, Vec<usize>> = BTreeMap::new();
    for (c, v) in values.iter().enumerate() {
        groups
            .entry(nl_axes.iter().map(|&d| v[d].to_bits()).collect())
            .or_default()
            .push(c);
    }
    let groups: Vec<Vec<usize>> = groups.into_values().collect();
    let xg: Vec<Vec<f64>> = groups
        .iter()
        .map(|cells| {
            let mut x = base.to_vec();
            for &d in &nl_axes {
                x[idx[d]] = to_internal(d, values[cells[0]][d]);
            }
            x
        })
        .collect();

    // the samples: the search's subset rule (stride below the alias limit) over a centred
    // window, as many as the budget gives each evaluation
    let d_max = (fs / (2.2 * relaxed.max_freq(f_r_hi, s_hi)))
        .floor()
        .max(1.0) as usize;
    let evals = match backend {
        SharedBatch::Gpu(_) if !lin.is_empty() => groups.len() + total,
        _ => groups.len(),
    };
    let floor = (48 * relaxed.n_cols).max(2048);
    let per = match samples {
        Samples::All => n,
        Samples::Max(m) => m,
        Samples::Auto => ((BUDGET / evals as f64) as usize).max(floor),
    }
    .min(n);
    let n_win = if per >= n {
        n
    } else {
        n.min(per.saturating_mul(d_max))
    };
    let k0 = (n - n_win) / 2;
    let ks: Vec<usize> = subset(n_win, per, d_max)
        .into_iter()
        .map(|k| k + k0)
        .collect();
    let ys: Vec<f64> = ks.iter().map(|&k| yc[k]).collect();
    let ys_mean = ys.iter().sum::<f64>() / ys.len() as f64;
    let var_s: f64 = ys.iter().map(|v| (v - ys_mean) * (v - ys_mean)).sum();

    let mut warnings: Vec<String> = Vec::new();
    let mut j = vec![0.0; total];
    let mut coef_of: Vec<(usize, Vec<f64>)> = vec![(0, Vec::new()); total];
    // the bases by φ (one when φ is not an axis): 0 the full one, 1 the reduced one
    let tied_for = |b: &Basis, x: &[f64]| b.with_ties(phi_held(x));
    let drop: Vec<usize> = lin.iter().map(|l| l.term).collect();
    let (red_relaxed, keep_cols) = reduced(&relaxed, &drop);
    let h_cols: Vec<usize> = lin
        .iter()
        .flat_map(|l| {
            let o = relaxed.offset[l.term];
            o..o + relaxed.terms[l.term].width()
        })
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let tick = |k: usize| {
        let d = done.fetch_add(k, std::sync::atomic::Ordering::Relaxed) + k;
        progress(d.min(total), total);
    };

    if lin.is_empty() {
        // calls of candidates that share f_r, √K_m, drift and φ (a pulse grid takes the
        // shared-column path), the rest in mixed calls
        let key = |x: &[f64]| -> Vec<u64> {
            [
                Some(relaxed.i_fr),
                relaxed.i_s,
                relaxed.i_drift,
                relaxed.i_phi,
            ]
            .into_iter()
            .flatten()
            .map(|i| x[i].to_bits())
            .collect()
        };
        let mut by_key: BTreeMap<Vec<u64>, Vec<usize>> = BTreeMap::new();
        for (g, x) in xg.iter().enumerate() {
            by_key.entry(key(x)).or_default().push(g);
        }
        let mut calls: Vec<Vec<usize>> = Vec::new();
        let mut mixed: Vec<usize> = Vec::new();
        for (_, gs) in by_key {
            if gs.len() >= 4 {
                calls.push(gs);
            } else {
                mixed.extend(gs);
            }
        }
        calls.extend(mixed.chunks(64).map(|c| c.to_vec()));
        for gs in calls {
            let b = tied_for(&relaxed, &xg[gs[0]]);
            let flat: Vec<f64> = gs.iter().flat_map(|&g| xg[g].iter().copied()).collect();
            let (pr, w) = backend.profile(&b, &flat, np, &yc, fs, &ks);
            warnings.extend(w);
            for (&g, p) in gs.iter().zip(pr) {
                for &c in &groups[g] {
                    j[c] = p.j;
                    coef_of[c] = (0, p.coef.clone());
                }
            }
            tick(gs.iter().map(|&g| groups[g].len()).sum());
        }
    } else {
        // a linear axis needs the phases of its group's free solve
        let solved: Vec<Vec<(usize, f64, Vec<f64>)>> = match backend {
            SharedBatch::Cpu => groups
                .par_iter()
                .zip(&xg)
                .map(|(cells, x)| {
                    let full = tied_for(&relaxed, x);
                    let red = tied_for(&red_relaxed, x);
                    let (g, b, yy) = gram_at(&full, x, &ys, fs, &ks);
                    let free = solve_basis(&full, &g, &b);
                    let p = relaxed.n_cols;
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
                            let h = fixed_coefficients(&relaxed, &lin, &values[c], x, &free, mean);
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
                .collect(),
            SharedBatch::Gpu(_) => {
                let mut all = Vec::new();
                // the free solves of every group in one call (per φ basis)
                let mut free: Vec<Profiled> = Vec::with_capacity(xg.len());
                for x in &xg {
                    let b = tied_for(&relaxed, x);
                    let (mut pr, w) = backend.profile(&b, x, np, &yc, fs, &ks);
                    warnings.extend(w);
                    free.push(pr.remove(0));
                }
                let one_basis = |t: usize| Basis {
                    terms: vec![relaxed.terms[t].clone()],
                    offset: vec![0],
                    n_cols: relaxed.terms[t].width(),
                    ties: None,
                    ..relaxed.clone()
                };
                for ((cells, x), fr) in groups.iter().zip(&xg).zip(&free) {
                    let red = tied_for(&red_relaxed, x);
                    // the linear axes' columns at the samples, in h order
                    let mut cols_h: Vec<Vec<f64>> = Vec::new();
                    for l in &lin {
                        let ob = one_basis(l.term);
                        let w = ob.n_cols;
                        let mut buf = vec![0.0; ks.len() * w];
                        ob.columns_at(x, fs, &ks, &mut buf);
                        for c in 0..w {
                            cols_h.push(buf.iter().skip(c).step_by(w).copied().collect());
                        }
                    }
                    for &c in cells {
                        let h = fixed_coefficients(&relaxed, &lin, &values[c], x, &fr.coef, mean);
                        let mut y2 = vec![0.0; n];
                        for (i, &k) in ks.iter().enumerate() {
                            y2[k] = yc[k]
                                - cols_h
                                    .iter()
                                    .zip(&h)
                                    .map(|(col, hv)| col[i] * hv)
                                    .sum::<f64>();
                        }
                        let (mut pr, w) = backend.profile(&red, x, np, &y2, fs, &ks);
                        warnings.extend(w);
                        let p = pr.remove(0);
                        all.push(vec![(c, p.j, p.coef)]);
                        tick(1);
                    }
                }
                all
            }
        };
        for (c, jc, cr) in solved.into_iter().flatten() {
            j[c] = jc;
            coef_of[c] = (1, cr);
        }
    }
    warnings.dedup();
    let seconds_eval = t0.elapsed().as_secs_f64();
    let scale = n as f64 / ks.len() as f64;
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| j[a].total_cmp(&j[b]));
    // the K best cells' starts: the solved coefficients read back into model parameters
    let (lower, upper) = (model.params.lower(), model.params.upper());
    let best_x = order
        .iter()
        .take(keep.max(1))
        .map(|&c| {
            let g = groups
                .iter()
                .position(|cells| cells.contains(&c))
                .unwrap_or(0);
            let mut x = xg[g].clone();
            let (which, coef) = &coef_of[c];
            let b = if *which == 0 {
                tied_for(&relaxed, &x)
            } else {
                tied_for(&red_relaxed, &x)
            };
            if !coef.is_empty() {
                model.apply_relaxed(
                    &Relaxed {
                        basis: &b,
                        coef: coef.clone(),
                    },
                    &mut x,
                );
                x[model.i_c0] += mean;
            }
            for (d, &i) in idx.iter().enumerate() {
                x[i] = to_internal(d, values[c][d]);
            }
            for (i, v) in x.iter_mut().enumerate() {
                *v = v.clamp(lower[i], upper[i]);
            }
            x
        })
        .collect();
    let resolved: Vec<String> = (0..np)
        .filter(|&i| !fixed[i] && !nonlinear.contains(&i) && !idx.contains(&i))
        .map(|i| specs[i].name.clone())
        .collect();
    let adapter = format!(
        "{} (profiled basis, {} columns)",
        backend.name(),
        relaxed.n_cols
    );
    if j.iter().any(|v| !v.is_finite()) {
        return Err(fail!("profiled grid: a cell's J is not finite"));
    }
    Ok(Some(GridResult {
        surface: Surface::Profile,
        resolved,
        held_products: Vec::new(),
        axes: axes.to_vec(),
        rel_error: j.iter().map(|v| v / var_s).collect(),
        j: j.iter().map(|v| v * scale).collect(),
        values,
        best_index: order[0],
        best_x,
        seconds_eval,
        adapter,
        samples: ks.len(),
        window_s: n_win as f64 / fs,
        warnings,
        engine: "basis".into(),
    }))
}
