//! `grid`'s picture of the error surface (`grid.png`/`.svg`): a 1-D profile of the relative
//! error (log axis) or a 2-D heatmap of log10 relative error over the first two axes (the
//! others at the best candidate's values) with its colour bar; axes in the units `fit` prints
//! the parameters in (kPa/Hz², µm, …).

use std::path::Path;

use crate::error::Result;
use crate::{bail, fail as anyhow};
use plotters::prelude::*;

use crate::grid::GridResult;
use crate::model::Model;

/// Draw the surface of `g` (SVG or PNG by extension); `truth` marks the true axis values
/// (white cross / green line) when known; units are read from `model`'s parameters.
pub fn plot(path: &Path, g: &GridResult, truth: Option<&[f64]>, model: &Model) -> Result<()> {
    // axes in the unit `fit` prints (kPa/Hz², µm, …: the one `--vary ...:UNIT` accepts)
    let scale: Vec<(f64, String)> = g
        .axes
        .iter()
        .map(|a| {
            let u = model
                .params
                .specs
                .iter()
                .find(|s| s.name == a.name)
                .map(|s| s.unit)
                .unwrap_or("");
            crate::grid::display_unit(u, a.hi)
        })
        .collect();
    let labels: Vec<String> = g
        .axes
        .iter()
        .zip(&scale)
        .map(|(a, (_, u))| format!("{} [{}]", a.name, if u.is_empty() { "1" } else { u }))
        .collect();
    let mut gs = g.clone();
    for (a, (f, _)) in gs.axes.iter_mut().zip(&scale) {
        a.lo /= f;
        a.hi /= f;
    }
    for v in gs.values.iter_mut() {
        for (x, (f, _)) in v.iter_mut().zip(&scale) {
            *x /= f;
        }
    }
    let truth: Option<Vec<f64>> =
        truth.map(|t| t.iter().zip(&scale).map(|(v, (f, _))| v / f).collect());
    let g = &gs;
    let truth = truth.as_deref();
    crate::plotting::draw_by_extension!(path, (1000, 680), |root| draw(root, g, truth, &labels))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    g: &GridResult,
    truth: Option<&[f64]>,
    labels: &[String],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow!("plot: {x}");
    root.fill(&WHITE).map_err(|x| e(&x))?;
    if g.axes.len() == 1 || g.axes.iter().skip(1).all(|a| a.count == 1) {
        draw_profile(&root, g, truth, labels)?;
    } else {
        draw_heatmap(&root, g, truth, labels)?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// The 1-D profile: relative error (log axis) over the first axis, the best ringed, the
/// truth a green line.
fn draw_profile<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    g: &GridResult,
    truth: Option<&[f64]>,
    labels: &[String],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow!("plot: {x}");
    let best = &g.values[g.best_index];
    let a = &g.axes[0];
    let pts: Vec<(f64, f64)> = g
        .values
        .iter()
        .zip(&g.rel_error)
        .map(|(v, r)| (v[0], 100.0 * r.max(1e-300)))
        .collect();
    let (ymin, ymax) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    let xr = if a.hi > a.lo {
        a.lo..a.hi
    } else {
        a.lo - 0.5..a.lo + 0.5
    };
    let mut ch = ChartBuilder::on(root)
        .caption(
            format!(
                "error {} over {} (red ring: best)",
                g.surface.name(),
                a.name
            ),
            ("sans-serif", 22),
        )
        .margin(15)
        .margin_right(30)
        .x_label_area_size(45)
        .y_label_area_size(90)
        .build_cartesian_2d(xr, (ymin * 0.8..ymax * 1.25).log_scale())
        .map_err(|x| e(&x))?;
    ch.configure_mesh()
        .x_desc(labels[0].as_str())
        .y_desc("relative error J/Σ(y−ȳ)² [%]")
        .draw()
        .map_err(|x| e(&x))?;
    ch.draw_series(LineSeries::new(pts.clone(), &BLUE))
        .map_err(|x| e(&x))?;
    ch.draw_series(pts.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
        .map_err(|x| e(&x))?;
    ch.draw_series(std::iter::once(Circle::new(
        (best[0], 100.0 * g.rel_error[g.best_index].max(1e-300)),
        7,
        RED.stroke_width(2),
    )))
    .map_err(|x| e(&x))?;
    if let Some(t) = truth {
        ch.draw_series(std::iter::once(PathElement::new(
            vec![(t[0], ymin * 0.8), (t[0], ymax * 1.25)],
            GREEN.stroke_width(2),
        )))
        .map_err(|x| e(&x))?
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], GREEN.stroke_width(2)));
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

/// The 2-D heatmap of log10 relative error over the first two axes (the others at the best
/// cell's values), the best ringed, the truth a white cross, and its colour bar.
fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    g: &GridResult,
    truth: Option<&[f64]>,
    labels: &[String],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow!("plot: {x}");
    let best = &g.values[g.best_index];
    let (a, b) = (&g.axes[0], &g.axes[1]);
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
        .map(|(v, r)| (v[0], v[1], (100.0 * r.max(1e-300)).log10()))
        .collect();
    let (lo, hi) = cells
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), c| (l.min(c.2), h.max(c.2)));
    let step = |ax: &crate::grid::Axis| {
        if ax.count > 1 {
            (ax.hi - ax.lo) / (ax.count - 1) as f64
        } else {
            1.0
        }
    };
    let (da, db) = (step(a), step(b));
    let (main, bar) = root.split_horizontally(850);
    let mut ch = ChartBuilder::on(&main)
        .caption(
            format!(
                "relative error ({}) over {} × {}",
                g.surface.name(),
                a.name,
                b.name
            ),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(60)
        .y_label_area_size(90)
        .build_cartesian_2d(
            a.lo - da / 2.0..a.hi + da / 2.0,
            b.lo - db / 2.0..b.hi + db / 2.0,
        )
        .map_err(|x| e(&x))?;
    ch.configure_mesh()
        .x_desc(format!(
            "{}   (red ring: best; white cross: truth)",
            labels[0]
        ))
        .y_desc(labels[1].as_str())
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .disable_mesh()
        .draw()
        .map_err(|x| e(&x))?;
    let t_of = |v: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
    ch.draw_series(cells.iter().map(|&(x, y, v)| {
        Rectangle::new(
            [(x - da / 2.0, y - db / 2.0), (x + da / 2.0, y + db / 2.0)],
            heat(1.0 - t_of(v)).filled(),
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
    colour_bar(&bar, lo, hi)
}

/// The colour bar of log10 relative errors lo..hi: relative error in % on a log axis,
/// yellow = lowest.
fn colour_bar<DB: DrawingBackend>(
    bar: &DrawingArea<DB, plotters::coord::Shift>,
    lo: f64,
    hi: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow!("plot: {x}");
    let t_of = |v: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
    // colour bar: relative error in % on a log axis, yellow = lowest
    let (l10, h10) = (10f64.powf(lo), 10f64.powf(hi.max(lo + 1e-9)));
    let mut cb = ChartBuilder::on(bar)
        .margin_top(60)
        .margin_bottom(75)
        .margin_right(10)
        .y_label_area_size(95)
        .build_cartesian_2d(0f64..1.0, (l10..h10).log_scale())
        .map_err(|x| e(&x))?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .x_labels(0)
        .y_desc("relative error [%]")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(|x| e(&x))?;
    let nstep = 64;
    cb.draw_series((0..nstep).map(|i| {
        let (v0, v1) = (
            lo + (hi - lo) * i as f64 / nstep as f64,
            lo + (hi - lo) * (i + 1) as f64 / nstep as f64,
        );
        Rectangle::new(
            [(0.0, 10f64.powf(v0)), (1.0, 10f64.powf(v1))],
            heat(1.0 - t_of(0.5 * (v0 + v1))).filled(),
        )
    }))
    .map_err(|x| e(&x))?;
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
