//! Profile grids on the profiled batch engine (MODEL.md §5, "Profile grids"): every cell is
//! scored as the global search scores a candidate ([`crate::fit::global`]): the relaxed
//! basis of the model with its ties restored ([`Basis::with_ties`]), its coefficients solved
//! by least squares per cell ([`crate::batch::profile`] on the CPU, `shaders/profile.wgsl`
//! on the GPU, through [`SharedBatch::profile`]), J = min over the coefficients.
//!
//! Axes that the basis reads (f_r, k_m = √K_m, drift, φ, pulse angles and widths, a
//! formula's fitted clock ratios and frequencies) set the cell's candidate. An axis that is one of the basis's linear coefficients (c0, a_l{n},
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

mod linear;

use super::{axis_indices, grid_point, Axis, GridResult, Surface};
use crate::backend::SharedBatch;
use crate::batch::profile::subset;
use crate::error::Result;
use crate::fail;
use crate::model::basis::{Basis, Relaxed};
use crate::model::Model;
use linear::LinAxis;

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

/// The parameters the basis reads (f_r, √K_m, drift, φ, the pulses' angles and widths, a
/// formula's fitted clock ratios and frequencies).
fn nonlinear_params(relaxed: &Basis) -> Vec<usize> {
    let (pulses, _) = relaxed.distinct_pulses();
    let mut out: Vec<usize> = [
        Some(relaxed.i_fr),
        relaxed.i_s,
        relaxed.i_drift,
        relaxed.i_phi,
    ]
    .into_iter()
    .flatten()
    .chain(pulses.iter().flat_map(|&(a, k)| [a, k]))
    .collect();
    for t in &relaxed.terms {
        if let crate::model::basis::Term::Clock(c) = t {
            for (i, _) in [c.ratio, c.rate].into_iter().flatten() {
                if !out.contains(&i) {
                    out.push(i);
                }
            }
        }
    }
    out
}

/// The samples a cell is scored on: the search's subset rule (stride below the alias
/// limit) over a centred window.
struct Window {
    /// The record, centred.
    yc: Vec<f64>,
    /// Its mean (c0 holds it back).
    mean: f64,
    /// Sample indices scored.
    ks: Vec<usize>,
    /// The window's length in samples.
    n_win: usize,
    /// The centred record at `ks`.
    ys: Vec<f64>,
    /// Σ (ys − mean(ys))², the relative error's denominator.
    var_s: f64,
}

impl Window {
    /// As many samples as the budget gives each of `evals` evaluations (`samples`), at a
    /// stride ≤ `d_max`; `n_cols` the basis's width (the automatic count's floor).
    fn new(y: &[f64], samples: Samples, evals: usize, n_cols: usize, d_max: usize) -> Window {
        let n = y.len();
        let mean = y.iter().sum::<f64>() / n.max(1) as f64;
        let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
        let floor = (48 * n_cols).max(2048);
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
        Window {
            yc,
            mean,
            ks,
            n_win,
            ys,
            var_s,
        }
    }
}

/// What the scoring of a grid's cells reads: the full and reduced bases, the linear axes,
/// the cells grouped by their nonlinear axes' values (one candidate and Gram per group).
struct Plan<'a> {
    model: &'a Model,
    fs: f64,
    /// The relaxed basis at the highest speed and shift the grid reaches.
    relaxed: Basis,
    /// It without the linear axes' terms, and per kept column its column in `relaxed`.
    red_relaxed: Basis,
    keep_cols: Vec<usize>,
    /// The columns of the linear axes' terms in `relaxed`, in h order.
    h_cols: Vec<usize>,
    lin: Vec<LinAxis>,
    /// The parameters the basis reads.
    nonlinear: Vec<usize>,
    /// The largest sample stride below the basis's alias limit.
    d_max: usize,
    /// The parameter φ is held at in the ties (the cell's value), where it is held.
    phi_held: Option<usize>,
    /// Each cell's axis values.
    values: Vec<Vec<f64>>,
    /// The cells of each group and the group's candidate (internal values).
    groups: Vec<Vec<usize>>,
    xg: Vec<Vec<f64>>,
}

impl Plan<'_> {
    /// The plan of a grid over `axes` (model indices `idx`, `total` cells) around `base`;
    /// None where an axis is not a basis quantity.
    fn new<'a>(
        model: &'a Model,
        fs: f64,
        base: &[f64],
        axes: &[Axis],
        idx: &[usize],
        total: usize,
    ) -> Option<Plan<'a>> {
        let specs = &model.params.specs;
        // the basis at the highest speed and shift the grid reaches
        let axis_max = |i: usize| -> f64 {
            let mut m = base[i];
            for (d, a) in axes.iter().enumerate() {
                if idx[d] == i {
                    let s = &specs[idx[d]];
                    m = m.max(s.to_internal(a.lo)).max(s.to_internal(a.hi));
                }
            }
            m
        };
        let f_r_hi = axis_max(model.i_fr);
        let relaxed = Basis::new(model, fs, f_r_hi);
        let s_hi = relaxed.i_s.map(axis_max).unwrap_or(0.0);
        let nonlinear = nonlinear_params(&relaxed);
        let lin = linear::linear_axes(model, &relaxed, axes, idx, &nonlinear)?;
        let fixed = model.params.fixed();
        let phi_axis = relaxed.i_phi.and_then(|i| idx.iter().position(|&k| k == i));
        // φ held at the base's value where it is not free, at the cell's where it is an axis
        let phi_held = relaxed.i_phi.filter(|&i| fixed[i] || phi_axis.is_some());
        let (values, groups, xg) = group_cells(model, axes, idx, total, base, &lin);
        // the stride limit: below the basis's alias limit at the grid's top speed
        let d_max = (fs / (2.2 * relaxed.max_freq(f_r_hi, s_hi)))
            .floor()
            .max(1.0) as usize;
        let drop: Vec<usize> = lin.iter().map(|l| l.term).collect();
        let (red_relaxed, keep_cols) = linear::reduced(&relaxed, &drop);
        let h_cols: Vec<usize> = lin
            .iter()
            .flat_map(|l| {
                let o = relaxed.offset[l.term];
                o..o + relaxed.terms[l.term].width()
            })
            .collect();
        Some(Plan {
            model,
            fs,
            relaxed,
            red_relaxed,
            keep_cols,
            h_cols,
            lin,
            nonlinear,
            d_max,
            phi_held,
            values,
            groups,
            xg,
        })
    }

    /// The basis `b` with its ties restored at candidate x.
    fn tied_for(&self, b: &Basis, x: &[f64]) -> Basis {
        b.with_ties(self.phi_held.map(|i| x[i]))
    }

    /// The profiled J and coefficients of every cell when no axis is linear: calls of
    /// candidates that share f_r, √K_m, drift and φ (a pulse grid takes the shared-column
    /// path), the rest in mixed calls.
    fn score_free(
        &self,
        backend: &SharedBatch,
        w: &Window,
        tick: &(dyn Fn(usize) + Sync),
        out: &mut Scores,
    ) {
        let r = &self.relaxed;
        let np = self.model.n_params();
        let key = |x: &[f64]| -> Vec<u64> {
            [Some(r.i_fr), r.i_s, r.i_drift, r.i_phi]
                .into_iter()
                .flatten()
                .map(|i| x[i].to_bits())
                .collect()
        };
        let mut by_key: BTreeMap<Vec<u64>, Vec<usize>> = BTreeMap::new();
        for (g, x) in self.xg.iter().enumerate() {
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
            let b = self.tied_for(r, &self.xg[gs[0]]);
            let flat: Vec<f64> = gs
                .iter()
                .flat_map(|&g| self.xg[g].iter().copied())
                .collect();
            let (pr, warn) = backend.profile(&b, &flat, np, &w.yc, self.fs, &w.ks);
            out.warnings.extend(warn);
            for (&g, p) in gs.iter().zip(pr) {
                for &c in &self.groups[g] {
                    out.j[c] = p.j;
                    out.coef_of[c] = (0, p.coef.clone());
                }
            }
            tick(gs.iter().map(|&g| self.groups[g].len()).sum());
        }
    }

    /// The start of cell c: its group's candidate with the solved coefficients read back
    /// into model parameters, the axes at the cell's values, clamped to the bounds.
    fn start_of(
        &self,
        c: usize,
        coef_of: &(usize, Vec<f64>),
        idx: &[usize],
        mean: f64,
    ) -> Vec<f64> {
        let model = self.model;
        let specs = &model.params.specs;
        let (lower, upper) = (model.params.lower(), model.params.upper());
        let g = self
            .groups
            .iter()
            .position(|cells| cells.contains(&c))
            .unwrap_or(0);
        let mut x = self.xg[g].clone();
        let (which, coef) = coef_of;
        let b = if *which == 0 {
            self.tied_for(&self.relaxed, &x)
        } else {
            self.tied_for(&self.red_relaxed, &x)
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
            x[i] = specs[i].to_internal(self.values[c][d]);
        }
        for (i, v) in x.iter_mut().enumerate() {
            *v = v.clamp(lower[i], upper[i]);
        }
        x
    }
}

/// Per cell: J, and which basis (0 full, 1 reduced) its coefficients are on; the backend's
/// warnings.
struct Scores {
    j: Vec<f64>,
    coef_of: Vec<(usize, Vec<f64>)>,
    warnings: Vec<String>,
}

/// Each cell's axis values, the cells of each group, each group's candidate.
type Cells = (Vec<Vec<f64>>, Vec<Vec<usize>>, Vec<Vec<f64>>);

/// Each cell's axis values, the cells grouped by their nonlinear axes' values, and each
/// group's candidate (`base` with the group's nonlinear axes set, internal values).
fn group_cells(
    model: &Model,
    axes: &[Axis],
    idx: &[usize],
    total: usize,
    base: &[f64],
    lin: &[LinAxis],
) -> Cells {
    let specs = &model.params.specs;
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
                x[idx[d]] = specs[idx[d]].to_internal(values[cells[0]][d]);
            }
            x
        })
        .collect();
    (values, groups, xg)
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
    let t0 = Instant::now();
    let Some(plan) = Plan::new(model, fs, base, axes, &idx, total) else {
        return Ok(None);
    };
    let n = y.len();
    // as many samples as the budget gives each evaluation
    let evals = match backend {
        SharedBatch::Gpu(_) if !plan.lin.is_empty() => plan.groups.len() + total,
        _ => plan.groups.len(),
    };
    let w = Window::new(y, samples, evals, plan.relaxed.n_cols, plan.d_max);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let tick = |k: usize| {
        let d = done.fetch_add(k, std::sync::atomic::Ordering::Relaxed) + k;
        progress(d.min(total), total);
    };
    let mut s = Scores {
        j: vec![0.0; total],
        coef_of: vec![(0, Vec::new()); total],
        warnings: Vec::new(),
    };
    if plan.lin.is_empty() {
        plan.score_free(backend, &w, &tick, &mut s);
    } else {
        // a linear axis needs the phases of its group's free solve
        let solved = match backend {
            SharedBatch::Cpu => plan.solve_linear_cpu(&w, &tick),
            SharedBatch::Gpu(_) => plan.solve_linear_gpu(backend, &w, &tick, &mut s.warnings),
        };
        for (c, jc, cr) in solved.into_iter().flatten() {
            s.j[c] = jc;
            s.coef_of[c] = (1, cr);
        }
    }
    let Scores {
        j,
        coef_of,
        mut warnings,
    } = s;
    warnings.dedup();
    let seconds_eval = t0.elapsed().as_secs_f64();
    let scale = n as f64 / w.ks.len() as f64;
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| j[a].total_cmp(&j[b]));
    // the K best cells' starts: the solved coefficients read back into model parameters
    let best_x = order
        .iter()
        .take(keep.max(1))
        .map(|&c| plan.start_of(c, &coef_of[c], &idx, w.mean))
        .collect();
    let fixed = model.params.fixed();
    let resolved: Vec<String> = (0..np)
        .filter(|&i| !fixed[i] && !plan.nonlinear.contains(&i) && !idx.contains(&i))
        .map(|i| specs[i].name.clone())
        .collect();
    let adapter = format!(
        "{} (profiled basis, {} columns)",
        backend.name(),
        plan.relaxed.n_cols
    );
    if j.iter().any(|v| !v.is_finite()) {
        return Err(fail!("profiled grid: a cell's J is not finite"));
    }
    Ok(Some(GridResult {
        surface: Surface::Profile,
        resolved,
        held_products: Vec::new(),
        axes: axes.to_vec(),
        rel_error: j.iter().map(|v| v / w.var_s).collect(),
        j: j.iter().map(|v| v * scale).collect(),
        values: plan.values,
        best_index: order[0],
        best_x,
        seconds_eval,
        adapter,
        samples: w.ks.len(),
        window_s: w.n_win as f64 / fs,
        warnings,
        engine: "basis".into(),
    }))
}
