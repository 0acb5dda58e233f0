//! Figures of the pump maps: the clearance map (g_d ± stderr, the tabulated interpolant,
//! the cubic form) and the breakage map against severity.

use std::path::Path;

use plotters::prelude::*;

use super::{BreakageMap, ClearanceMap};
use crate::error::{Error, Result};
use crate::{bail, fail};

fn perr<E: std::fmt::Display>(e: E) -> Error {
    fail!("plot: {e}")
}

/// Plot the clearance map (g_d ± stderr, the tabulated interpolant, the cubic form) to SVG
/// or PNG by extension.
pub fn plot_clearance_map(path: &Path, map: &ClearanceMap, title: &str) -> Result<()> {
    crate::plotting::draw_by_extension!(path, (1000, 650), |area| draw_clearance(area, map, title))
        .unwrap_or_else(|| bail!("{}: plot format by extension: .svg or .png", path.display()))
}

fn draw_clearance<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    map: &ClearanceMap,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(perr)?;
    let p = &map.points;
    let (d0, d1) = (p[0].d_gap * 1e6, p[p.len() - 1].d_gap * 1e6);
    let (mut g0, mut g1) = (f64::INFINITY, f64::NEG_INFINITY);
    for q in p {
        g0 = g0.min(q.g_d - q.g_d_stderr);
        g1 = g1.max(q.g_d + q.g_d_stderr);
    }
    let pad = 0.08 * (g1 - g0).max(1e-4);
    let mut ch = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(d0 - 2.0..d1 + 2.0, g0 - pad..g1 + pad)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("side clearance d_gap (um)")
        .y_desc("identified g_d")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let n = 300;
    let curve: Vec<(f64, f64)> = (0..=n)
        .map(|i| d0 + (d1 - d0) * i as f64 / n as f64)
        .map(|d| (d, map.g_of_d(d * 1e-6).0))
        .collect();
    ch.draw_series(LineSeries::new(curve, BLUE.stroke_width(2)))
        .map_err(perr)?
        .label("table (monotone Hermite)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    let cubic: Vec<(f64, f64)> = (0..=n)
        .map(|i| d0 + (d1 - d0) * i as f64 / n as f64)
        .map(|d| {
            (
                d,
                1.0 + map.kappa * ((d * 1e-6 / map.kappa_d_ref).powi(3) - 1.0),
            )
        })
        .collect();
    ch.draw_series(LineSeries::new(cubic, RED.stroke_width(1)))
        .map_err(perr)?
        .label(format!(
            "1 + k((d/d_ref)^3 - 1), k = {:.2e}, d_ref = {:.1} um",
            map.kappa,
            map.kappa_d_ref * 1e6
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    ch.draw_series(p.iter().map(|q| {
        PathElement::new(
            vec![
                (q.d_gap * 1e6, q.g_d - q.g_d_stderr),
                (q.d_gap * 1e6, q.g_d + q.g_d_stderr),
            ],
            BLACK,
        )
    }))
    .map_err(perr)?;
    ch.draw_series(
        p.iter()
            .map(|q| Circle::new((q.d_gap * 1e6, q.g_d), 4, BLACK.filled())),
    )
    .map_err(perr)?
    .label("fitted g_d (Eq. 12 + clearance_gain)")
    .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(perr)?;
    area.present().map_err(perr)?;
    Ok(())
}

/// Plot the breakage map (pulse amplitude per order and its norm versus severity).
pub fn plot_breakage_map(path: &Path, map: &BreakageMap, title: &str) -> Result<()> {
    crate::plotting::draw_by_extension!(path, (1000, 650), |area| draw_breakage(area, map, title))
        .unwrap_or_else(|| bail!("{}: plot format by extension: .svg or .png", path.display()))
}

fn draw_breakage<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    map: &BreakageMap,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(perr)?;
    let p = &map.points;
    let s1 = p.iter().fold(0.0f64, |m, q| m.max(q.severity));
    let top = p.iter().fold(1.0f64, |m, q| m.max(q.pulse_norm)) * 1.1 / 1e3;
    let top = top.max(1e-3);
    let mut ch = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..s1.max(0.1) * 1.05, (1e-3..top).log_scale())
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("breakage severity (fraction of addendum lost)")
        .y_desc("pulse k_km,m K_m (kPa, log)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let norm: Vec<(f64, f64)> = p
        .iter()
        .map(|q| (q.severity, (q.pulse_norm / 1e3).max(1e-3)))
        .collect();
    ch.draw_series(LineSeries::new(norm.clone(), BLACK.stroke_width(2)))
        .map_err(perr)?
        .label("peak |k_km K_m|, norm over orders")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    ch.draw_series(
        norm.iter()
            .map(|&(x, y)| Circle::new((x, y), 4, BLACK.filled())),
    )
    .map_err(perr)?;
    for m in 0..map.options.m.min(6) {
        let c = Palette99::pick(m).to_rgba();
        let pts: Vec<(f64, f64)> = p
            .iter()
            .map(|q| (q.severity, (q.pulse_rev1[m].abs() / 1e3).max(1e-3)))
            .collect();
        ch.draw_series(LineSeries::new(pts, c.stroke_width(1)))
            .map_err(perr)?
            .label(format!("once-per-rev content, order {}", m + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(perr)?;
    area.present().map_err(perr)?;
    Ok(())
}
