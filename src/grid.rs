//! Grid search over fault severity (and any free parameter): build the candidate grid around
//! a starting fit, evaluate Eq. 14 for every candidate on a batch backend (GPU or CPU), refine
//! the K best with Levenberg–Marquardt in parallel (multi-start), write the error surface
//! (CSV) and its picture (1-D profile or 2-D heatmap).

use std::path::Path;
use std::time::Instant;

// the library's error macros under the names this file's bodies were written with
use crate::error::Result;
use crate::{bail, fail as anyhow};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use crate::batch::BatchEvaluator;
use crate::fit::lm::levenberg_marquardt;
use crate::fit::problem::RecordProblem;
use crate::model::Model;

/// One grid axis: `NAME=LO:HI:COUNT` (public units, inclusive ends).
#[derive(Debug, Clone, Serialize)]
pub struct Axis {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
}

impl Axis {
    pub fn parse(s: &str) -> Result<Axis> {
        let bad = || anyhow!("--vary '{s}': expected NAME=LO:HI:COUNT (e.g. k_m=0:0.1:41)");
        let (name, rest) = s.split_once('=').ok_or_else(bad)?;
        let parts: Vec<&str> = rest.split(':').collect();
        if parts.len() != 3 {
            return Err(bad());
        }
        let lo: f64 = parts[0].trim().parse().map_err(|_| bad())?;
        let hi: f64 = parts[1].trim().parse().map_err(|_| bad())?;
        let count: usize = parts[2].trim().parse().map_err(|_| bad())?;
        if count == 0 || !lo.is_finite() || !hi.is_finite() || (count > 1 && hi < lo) {
            return Err(bad());
        }
        Ok(Axis {
            name: name.trim().to_string(),
            lo,
            hi,
            count,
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

/// Result of a grid search.
#[derive(Debug, Clone, Serialize)]
pub struct GridResult {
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
        idx.push(i);
    }
    let total: usize = axes.iter().map(|a| a.count).product();
    if total == 0 {
        bail!("grid is empty");
    }
    if total > 50_000_000 {
        bail!("grid of {total} candidates is too large (limit 5e7)");
    }
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let var: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let grid_point = |c: usize| -> Vec<f64> {
        let mut rem = c;
        let mut v = vec![0.0; axes.len()];
        for (d, a) in axes.iter().enumerate().rev() {
            v[d] = a.value(rem % a.count);
            rem /= a.count;
        }
        v
    };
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
        axes: axes.to_vec(),
        values,
        j,
        rel_error,
        best_index: order[0],
        best_x,
        seconds_eval,
        adapter: backend.name(),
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

/// Picture of the error surface: a 1-D profile of rel error (log axis) or a 2-D heatmap of
/// log10 rel error over the first two axes (others at their best value). SVG or PNG.
pub fn plot(path: &Path, g: &GridResult, truth: Option<&[f64]>) -> Result<()> {
    crate::plotting::draw_by_extension!(path, (900, 640), |root| draw(root, g, truth))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    g: &GridResult,
    truth: Option<&[f64]>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow!("plot: {x}");
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let best = &g.values[g.best_index];
    if g.axes.len() == 1 || g.axes.iter().skip(1).all(|a| a.count == 1) {
        let a = &g.axes[0];
        let pts: Vec<(f64, f64)> = g
            .values
            .iter()
            .zip(&g.rel_error)
            .map(|(v, r)| (v[0], r.max(1e-300)))
            .collect();
        let (ymin, ymax) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
        let xr = if a.hi > a.lo {
            a.lo..a.hi
        } else {
            a.lo - 0.5..a.lo + 0.5
        };
        let mut ch = ChartBuilder::on(&root)
            .caption(format!("error profile over {}", a.name), ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(xr, (ymin * 0.8..ymax * 1.25).log_scale())
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc(a.name.as_str())
            .y_desc("rel error J/Σ(y−ȳ)²")
            .draw()
            .map_err(|x| e(&x))?;
        ch.draw_series(LineSeries::new(pts.clone(), &BLUE))
            .map_err(|x| e(&x))?;
        ch.draw_series(pts.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(|x| e(&x))?;
        ch.draw_series(std::iter::once(Circle::new(
            (best[0], g.rel_error[g.best_index].max(1e-300)),
            7,
            RED.stroke_width(2),
        )))
        .map_err(|x| e(&x))?;
        if let Some(t) = truth {
            ch.draw_series(std::iter::once(PathElement::new(
                vec![(t[0], ymin * 0.8), (t[0], ymax * 1.25)],
                GREEN.stroke_width(2),
            )))
            .map_err(|x| e(&x))?;
        }
    } else {
        let (a, b) = (&g.axes[0], &g.axes[1]);
        // cells of the (a, b) plane with the other axes at the best candidate's values
        let cells: Vec<(f64, f64, f64)> = g
            .values
            .iter()
            .zip(&g.rel_error)
            .filter(|(v, _)| {
                v.iter()
                    .skip(2)
                    .zip(best.iter().skip(2))
                    .all(|(x, y)| x == y)
            })
            .map(|(v, r)| (v[0], v[1], r.max(1e-300).log10()))
            .collect();
        let (lo, hi) = cells
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), c| (l.min(c.2), h.max(c.2)));
        let da = if a.count > 1 {
            (a.hi - a.lo) / (a.count - 1) as f64
        } else {
            1.0
        };
        let db = if b.count > 1 {
            (b.hi - b.lo) / (b.count - 1) as f64
        } else {
            1.0
        };
        let mut ch = ChartBuilder::on(&root)
            .caption(format!("log10 rel error over {} × {} (yellow = lowest, red ring = best, white cross = truth)", a.name, b.name), ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(a.lo - da / 2.0..a.hi + da / 2.0, b.lo - db / 2.0..b.hi + db / 2.0)
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc(a.name.as_str())
            .y_desc(b.name.as_str())
            .disable_mesh()
            .draw()
            .map_err(|x| e(&x))?;
        ch.draw_series(cells.iter().map(|&(x, y, v)| {
            let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
            let col = heat(1.0 - t);
            Rectangle::new(
                [(x - da / 2.0, y - db / 2.0), (x + da / 2.0, y + db / 2.0)],
                col.filled(),
            )
        }))
        .map_err(|x| e(&x))?;
        ch.draw_series(std::iter::once(Circle::new(
            (best[0], best[1]),
            8,
            RED.stroke_width(3),
        )))
        .map_err(|x| e(&x))?;
        if let Some(t) = truth {
            ch.draw_series(std::iter::once(Cross::new(
                (t[0], t[1]),
                8,
                WHITE.stroke_width(3),
            )))
            .map_err(|x| e(&x))?;
        }
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// A viridis-like ramp: dark blue (0) → teal → yellow (1).
fn heat(t: f64) -> RGBColor {
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let i = (t.floor() as usize).min(stops.len() - 2);
    let f = t - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}
