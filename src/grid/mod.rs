//! Grid search over fault severity (and any free parameter): build the candidate grid around
//! a starting fit, score every cell — by default its profile, the linear parameters re-solved
//! per cell ([`profile`], f64 on the CPU), or as a slice, every other parameter at the start's
//! value, Eq. 14 evaluated on a batch backend (GPU or CPU) — refine the K best with
//! Levenberg–Marquardt in parallel (multi-start), write the error surface (CSV); its picture
//! is drawn by [`crate::report::grid`].

pub mod engine;
pub mod profile;

use std::path::Path;
use std::time::Instant;

// the library's error macros under the names this file's bodies were written with
use crate::error::Result;
use crate::{bail, fail as anyhow};
use rayon::prelude::*;
use serde::Serialize;

use crate::batch::BatchEvaluator;
use crate::fit::lm::levenberg_marquardt;
use crate::fit::problem::RecordProblem;
use crate::model::Model;

/// One grid axis: `NAME=LO:HI:COUNT[:UNIT]` (inclusive ends; without a unit the
/// parameter's SI unit, with one the unit as `fit` prints it: kPa, MPa, kPa/Hz², µm, …).
/// `lo` and `hi` are held in SI.
#[derive(Debug, Clone, Serialize)]
pub struct Axis {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    /// The unit the axis was given in (None: SI), checked against the parameter's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
}

/// A display unit's SI factor and its SI unit: "kPa/Hz²" → (1e3, "Pa/Hz^2").
pub fn unit_factor(unit: &str) -> Option<(f64, String)> {
    let u = unit.trim().replace('²', "^2").replace("um", "µm");
    for (pre, f, si) in [
        ("MPa", 1e6, "Pa"),
        ("kPa", 1e3, "Pa"),
        ("Pa", 1.0, "Pa"),
        ("µm", 1e-6, "m"),
        ("mm", 1e-3, "m"),
    ] {
        if let Some(rest) = u.strip_prefix(pre) {
            return Some((f, format!("{si}{rest}")));
        }
    }
    (!u.is_empty()).then(|| (1.0, u.to_string()))
}

/// The unit `fit` prints a parameter of SI unit `unit` in, and its factor (shown = SI /
/// factor): Pa → kPa (MPa from 1e5 up), Pa/Hz² → kPa/Hz², m → µm, Hz^2 → Hz².
pub fn display_unit(unit: &str, typical: f64) -> (f64, String) {
    match unit {
        "Pa" if typical.abs() >= 1e5 => (1e6, "MPa".into()),
        "Pa" => (1e3, "kPa".into()),
        "Pa/Hz^2" => (1e3, "kPa/Hz²".into()),
        "Hz^2" => (1.0, "Hz²".into()),
        "m" => (1e-6, "µm".into()),
        "" | "1" => (1.0, String::new()),
        u => (1.0, u.into()),
    }
}

impl Axis {
    pub fn parse(s: &str) -> Result<Axis> {
        let bad = || {
            anyhow!(
                "--vary '{s}': expected NAME=LO:HI:COUNT or NAME=LO:HI:COUNT:UNIT (e.g. k_m=0:0.1:41, k_km1=0:100:11:kPa/Hz^2)"
            )
        };
        let (name, rest) = s.split_once('=').ok_or_else(bad)?;
        let parts: Vec<&str> = rest.splitn(4, ':').collect();
        if parts.len() < 3 {
            return Err(bad());
        }
        let lo: f64 = parts[0].trim().parse().map_err(|_| bad())?;
        let hi: f64 = parts[1].trim().parse().map_err(|_| bad())?;
        let count: usize = parts[2].trim().parse().map_err(|_| bad())?;
        if count == 0 || !lo.is_finite() || !hi.is_finite() || (count > 1 && hi < lo) {
            return Err(bad());
        }
        let (unit, f) = match parts.get(3) {
            Some(u) => {
                let (f, _) = unit_factor(u).ok_or_else(bad)?;
                (Some(u.trim().to_string()), f)
            }
            None => (None, 1.0),
        };
        Ok(Axis {
            name: name.trim().to_string(),
            lo: lo * f,
            hi: hi * f,
            count,
            unit,
        })
    }
    pub fn value(&self, i: usize) -> f64 {
        if self.count == 1 {
            self.lo
        } else {
            self.lo + (self.hi - self.lo) * i as f64 / (self.count - 1) as f64
        }
    }
}

/// What a grid cell's J is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// The linear parameters re-solved per cell (J minimised over them).
    Profile,
    /// Every other parameter at the start's value.
    Slice,
    /// The model's own linear parameters re-solved per cell, phases and everything else
    /// held at the start's values ([`profile_grid`], f64: the slower surface before the
    /// basis engine).
    Model,
}

impl Surface {
    pub fn name(self) -> &'static str {
        match self {
            Surface::Profile => "profile",
            Surface::Slice => "slice",
            Surface::Model => "model",
        }
    }
    pub fn parse(s: &str) -> Option<Surface> {
        match s {
            "profile" => Some(Surface::Profile),
            "slice" => Some(Surface::Slice),
            "model" => Some(Surface::Model),
            _ => None,
        }
    }
}

/// Result of a grid search.
#[derive(Debug, Clone, Serialize)]
pub struct GridResult {
    pub surface: Surface,
    /// Parameters re-solved per cell (public names; empty for a slice).
    pub resolved: Vec<String>,
    /// Linear parameters held because they multiply a re-solved one ("g_d × a_mh1").
    pub held_products: Vec<String>,
    pub axes: Vec<Axis>,
    /// Axis values (public) and J of every candidate, in grid order (last axis fastest).
    pub values: Vec<Vec<f64>>,
    pub j: Vec<f64>,
    pub rel_error: Vec<f64>,
    pub best_index: usize,
    /// Internal parameter vectors of the K best candidates, best first.
    pub best_x: Vec<Vec<f64>>,
    pub seconds_eval: f64,
    pub adapter: String,
    /// Samples each cell was scored on (the record's length unless the profiled engine took
    /// a subset) and the window they span, s.
    pub samples: usize,
    pub window_s: f64,
    /// Backend fallbacks (a GPU that failed and the CPU finished).
    pub warnings: Vec<String>,
    /// Which evaluation scored the cells: "basis" (the profiled batch engine,
    /// [`engine`]), "model" (the model's own linear parameters, [`profile`]) or "slice".
    pub engine: String,
}

/// Evaluate every grid candidate around `base` (internal values). `progress(done, total)` is
/// called after each sub-batch.
pub fn evaluate_grid(
    model: &Model,
    y: &[f64],
    fs: f64,
    base: &[f64],
    axes: &[Axis],
    backend: &mut dyn BatchEvaluator,
    keep: usize,
    progress: &dyn Fn(usize, usize),
) -> Result<GridResult> {
    let p = model.n_params();
    let (idx, total) = axis_indices(model, axes)?;
    let var = variance_sum(y);
    let grid_point = |c: usize| grid_point(axes, c);
    // the candidate of one grid point: the base with the axes' values (public → internal)
    let cand_x = |v: &[f64]| {
        let mut x = base.to_vec();
        for (d, &i) in idx.iter().enumerate() {
            x[i] = model.params.specs[i].to_internal(v[d]);
        }
        x
    };
    let t0 = Instant::now();
    let sub = 4096usize;
    let mut j = Vec::with_capacity(total);
    let mut values = Vec::with_capacity(total);
    let mut start = 0;
    while start < total {
        let end = (start + sub).min(total);
        let mut cands = Vec::with_capacity((end - start) * p);
        for c in start..end {
            let v = grid_point(c);
            cands.extend_from_slice(&cand_x(&v));
            values.push(v);
        }
        let js = backend
            .evaluate(model, y, fs, &cands)
            .map_err(|e| anyhow!("batch evaluation: {e}"))?;
        j.extend(js);
        start = end;
        progress(start, total);
    }
    let seconds_eval = t0.elapsed().as_secs_f64();
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| j[a].total_cmp(&j[b]));
    let best_x = order
        .iter()
        .take(keep.max(1))
        .map(|&c| cand_x(&values[c]))
        .collect();
    let rel_error = j.iter().map(|v| v / var).collect();
    Ok(GridResult {
        surface: Surface::Slice,
        resolved: Vec::new(),
        held_products: Vec::new(),
        axes: axes.to_vec(),
        values,
        j,
        rel_error,
        best_index: order[0],
        best_x,
        seconds_eval,
        adapter: backend.name(),
        samples: y.len(),
        window_s: y.len() as f64 / fs,
        warnings: Vec::new(),
        engine: "slice".into(),
    })
}

/// An axis given with a unit (`NAME=LO:HI:COUNT:UNIT`) must be in its parameter's dimension.
pub fn check_unit(a: &Axis, spec: &crate::model::params::ParamSpec) -> Result<()> {
    if let Some(u) = &a.unit {
        let si = unit_factor(u).map(|(_, si)| si).unwrap_or_default();
        let want = spec.unit;
        if si != want && !(want.is_empty() && si == "1") {
            bail!(
                "--vary {}: unit '{u}' is not one of this parameter's (its SI unit is '{}')",
                a.name,
                if want.is_empty() { "1" } else { want }
            );
        }
    }
    Ok(())
}

/// Every axis's unit against its parameter in `model` (unknown names are left to the
/// caller's own check).
pub fn check_units(axes: &[Axis], model: &Model) -> Result<()> {
    for a in axes {
        if let Some(i) = model.params.index(&a.name) {
            check_unit(a, &model.params.specs[i])?;
        }
    }
    Ok(())
}

/// Model index of each axis and the number of cells.
fn axis_indices(model: &Model, axes: &[Axis]) -> Result<(Vec<usize>, usize)> {
    let mut idx = Vec::new();
    for a in axes {
        let i = model.params.index(&a.name).ok_or_else(|| {
            anyhow!(
                "--vary {}: the model has no parameter '{}' (it has: {})",
                a.name,
                a.name,
                model.params.names().join(", ")
            )
        })?;
        if model.params.specs[i].fixed {
            bail!("--vary {}: this parameter is held in this model", a.name);
        }
        check_unit(a, &model.params.specs[i])?;
        idx.push(i);
    }
    let total: usize = axes.iter().map(|a| a.count).product();
    if total == 0 {
        bail!("grid is empty");
    }
    if total > 50_000_000 {
        bail!("grid of {total} candidates is too large (limit 5e7)");
    }
    Ok((idx, total))
}

/// Σ (y − ȳ)²: the denominator of the relative error.
fn variance_sum(y: &[f64]) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    y.iter().map(|v| (v - mean) * (v - mean)).sum()
}

/// Axis values (public) of cell `c` (last axis fastest).
fn grid_point(axes: &[Axis], c: usize) -> Vec<f64> {
    let mut rem = c;
    let mut v = vec![0.0; axes.len()];
    for (d, a) in axes.iter().enumerate().rev() {
        v[d] = a.value(rem % a.count);
        rem /= a.count;
    }
    v
}

/// The cells (by index into `values`) grouped by their values on the axes `by`, in the
/// order of those values' bits.
fn group_by_axes(values: &[Vec<f64>], by: &[usize]) -> Vec<Vec<usize>> {
    let mut groups: std::collections::BTreeMap<Vec<u64>, Vec<usize>> = Default::default();
    for (c, v) in values.iter().enumerate() {
        let key = by.iter().map(|&d| v[d].to_bits()).collect();
        groups.entry(key).or_default().push(c);
    }
    groups.into_values().collect()
}

/// The profiled surface around `base` (internal values): per cell, J minimised over the
/// model's jointly linear parameters ([`profile`]); the K best cells' starts carry their
/// solved values (clamped into bounds). `progress(done, total)` counts cells.
pub fn profile_grid(
    model: &Model,
    y: &[f64],
    fs: f64,
    base: &[f64],
    axes: &[Axis],
    keep: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<GridResult> {
    let (idx, total) = axis_indices(model, axes)?;
    let var = variance_sum(y);
    let t0 = Instant::now();
    let to_internal = |d: usize, v: f64| model.params.specs[idx[d]].to_internal(v);
    // the linearity test at a cell of the grid (an axis value of 0 may switch a term off)
    let mut probe = base.to_vec();
    for (d, a) in axes.iter().enumerate() {
        probe[idx[d]] = to_internal(d, a.value(a.count / 2));
    }
    let set = profile::linear_set(model, &probe, fs, y.len(), &idx);
    let lin: Vec<usize> = (0..axes.len()).filter(|&d| set.linear_axes[d]).collect();
    let nonlin: Vec<usize> = (0..axes.len()).filter(|&d| !set.linear_axes[d]).collect();
    // cells grouped by their nonlinear axes' values: one Gram matrix per group
    let values: Vec<Vec<f64>> = (0..total).map(|c| grid_point(axes, c)).collect();
    let groups = group_by_axes(&values, &nonlin);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let lin_idx: Vec<usize> = lin.iter().map(|&d| idx[d]).collect();
    let solved: Vec<Vec<(usize, f64, Vec<f64>)>> = groups
        .par_iter()
        .map(|cells| {
            let v0 = &values[cells[0]];
            let mut x = base.to_vec();
            for &d in &nonlin {
                x[idx[d]] = to_internal(d, v0[d]);
            }
            let moves: Vec<Vec<f64>> = cells
                .iter()
                .map(|&c| {
                    lin.iter()
                        .map(|&d| to_internal(d, values[c][d]) - base[idx[d]])
                        .collect()
                })
                .collect();
            let out = profile::profile_group(model, &x, y, fs, &set.idx, &lin_idx, &moves);
            let n = done.fetch_add(cells.len(), std::sync::atomic::Ordering::Relaxed);
            progress(n + cells.len(), total);
            cells
                .iter()
                .zip(out)
                .map(|(&c, (j, d))| (c, j, d))
                .collect()
        })
        .collect();
    let mut j = vec![0.0; total];
    let mut delta: Vec<Vec<f64>> = vec![Vec::new(); total];
    for (c, jc, d) in solved.into_iter().flatten() {
        j[c] = jc;
        delta[c] = d;
    }
    let seconds_eval = t0.elapsed().as_secs_f64();
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| j[a].total_cmp(&j[b]));
    let (lower, upper) = (model.params.lower(), model.params.upper());
    let best_x = order
        .iter()
        .take(keep.max(1))
        .map(|&c| {
            let mut x = base.to_vec();
            for (d, &i) in idx.iter().enumerate() {
                x[i] = to_internal(d, values[c][d]);
            }
            for (&i, dv) in set.idx.iter().zip(&delta[c]) {
                x[i] = (x[i] + dv).clamp(lower[i], upper[i]);
            }
            x
        })
        .collect();
    let names = |i: usize| model.params.specs[i].name.clone();
    Ok(GridResult {
        surface: Surface::Profile,
        resolved: set.idx.iter().map(|&i| names(i)).collect(),
        held_products: set
            .products
            .iter()
            .map(|&(i, k)| format!("{} × {}", names(i), names(k)))
            .collect(),
        axes: axes.to_vec(),
        rel_error: j.iter().map(|v| v / var).collect(),
        values,
        j,
        best_index: order[0],
        best_x,
        seconds_eval,
        adapter: "cpu f64 (rayon)".into(),
        samples: y.len(),
        window_s: y.len() as f64 / fs,
        warnings: Vec::new(),
        engine: "model".into(),
    })
}

/// Refine each start with LM on the whole record (rayon over starts); returns the best
/// (internal x, J, stderr) and every refined J.
pub fn refine(
    model: &Model,
    y: &[f64],
    fs: f64,
    starts: &[Vec<f64>],
) -> (Vec<f64>, f64, Vec<f64>, Vec<f64>) {
    let prob = RecordProblem::new(model, y, fs);
    let lm = crate::fit::problem::lm_options(model, 100);
    let res: Vec<_> = starts
        .par_iter()
        .map(|x0| levenberg_marquardt(&prob, x0, &lm))
        .collect();
    let all: Vec<f64> = res.iter().map(|r| r.cost).collect();
    let best = res
        .into_iter()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .expect("at least one start");
    (best.x, best.cost, best.stderr, all)
}

/// Write the error surface as CSV: one column per axis, then j and rel_error.
pub fn write_csv(path: &Path, g: &GridResult) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head: Vec<String> = g.axes.iter().map(|a| a.name.clone()).collect();
    head.extend(["j".to_string(), "rel_error".to_string()]);
    w.write_record(&head)?;
    for (v, (j, r)) in g.values.iter().zip(g.j.iter().zip(&g.rel_error)) {
        let mut row: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        row.push(format!("{j}"));
        row.push(format!("{r}"));
        w.write_record(&row)?;
    }
    // whole or not at all (temporary file and rename)
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    crate::records::write_atomic(path, &bytes).map_err(|e| anyhow!("{}: {e}", path.display()))
}
