//! The sensitivity figures: profiles (ΔJ/J and mesh amplitudes), the correlation heatmap,
//! and the profile likelihoods with their intervals.

use std::path::Path;

use plotters::prelude::*;

use super::likelihood::{LrProfile, CHI2_68, CHI2_95};
use super::profiles::Sensitivity;
use crate::error::{Error, Result};
use crate::{bail, fail};

/// The profile likelihoods as one SVG/PNG, one panel per parameter: ΔJ/σ̂² against the
/// value, the χ²₁ levels (68 %, 95 %), the likelihood-ratio intervals (blue) and ±z·SE
/// (red), marked where they disagree.
pub fn plot_likelihood(lr: &[LrProfile], path: &Path) -> Result<()> {
    let rows = lr.len().max(1) as u32;
    crate::plotting::draw_by_extension!(path, (900, 280 * rows), |root| draw_lr(root, lr))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))
}

fn draw_lr<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    lr: &[LrProfile],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((lr.len().max(1), 1));
    for (r, pr) in lr.iter().enumerate() {
        let mut lo = pr.values.iter().cloned().fold(f64::INFINITY, f64::min);
        let mut hi = pr.values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        for v in [pr.se95.0, pr.se95.1] {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !(hi > lo) {
            lo -= 1.0;
            hi += 1.0;
        }
        let ymax = pr
            .dj_sigma2
            .iter()
            .cloned()
            .fold(1.5 * CHI2_95, f64::max)
            .min(4.0 * CHI2_95);
        let tag = match &pr.disagree {
            Some(w) => format!(" — LR and ±SE disagree ({w})"),
            None => String::new(),
        };
        let mut ch = ChartBuilder::on(&panels[r])
            .caption(
                format!("profile likelihood ΔJ/σ̂² vs {}{tag}", pr.name),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, 0.0..ymax)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        ch.draw_series(LineSeries::new(
            pr.values
                .iter()
                .cloned()
                .zip(pr.dj_sigma2.iter().map(|d| d.min(ymax))),
            BLUE.stroke_width(2),
        ))
        .map_err(perr)?;
        for (level, (a, b), (c, d)) in [(CHI2_68, pr.lr68, pr.se68), (CHI2_95, pr.lr95, pr.se95)] {
            ch.draw_series(LineSeries::new(
                [(lo, level), (hi, level)],
                BLACK.mix(0.3).stroke_width(1),
            ))
            .map_err(perr)?;
            ch.draw_series(LineSeries::new(
                [(a, level), (b, level)],
                BLUE.stroke_width(4),
            ))
            .map_err(perr)?;
            ch.draw_series(LineSeries::new(
                [(c.max(lo), level * 1.06), (d.min(hi), level * 1.06)],
                RED.stroke_width(3),
            ))
            .map_err(perr)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Profiles (ΔJ/J and mesh amplitudes relative to the optimum) as one SVG/PNG, one row per
/// parameter; the correlation matrix as a heatmap in `corr_path`.
pub fn plot(s: &Sensitivity, path: &Path, corr_path: &Path) -> Result<()> {
    let rows = s.profiles.len().max(1) as u32;
    crate::plotting::draw_by_extension!(path, (1000, 260 * rows), |root| draw_profiles(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))?;
    crate::plotting::draw_by_extension!(corr_path, (900, 900), |root| draw_corr(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", corr_path.display()))?;
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> Error {
    fail!("plot: {e}")
}

fn draw_profiles<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((s.profiles.len().max(1), 2));
    for (r, pr) in s.profiles.iter().enumerate() {
        let (lo, hi) = (pr.values[0], *pr.values.last().unwrap());
        let xr = if hi > lo { lo..hi } else { lo - 1.0..lo + 1.0 };
        let ymax = pr.rel_dj.iter().cloned().fold(1e-12, f64::max);
        let mut ch = ChartBuilder::on(&panels[2 * r])
            .caption(format!("ΔJ/J₀ vs {}", pr.name), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr.clone(), -0.05 * ymax..ymax * 1.05)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        ch.draw_series(LineSeries::new(
            pr.values.iter().cloned().zip(pr.rel_dj.iter().cloned()),
            BLUE.stroke_width(2),
        ))
        .map_err(perr)?;
        let mid = pr.values.len() / 2;
        let norm: Vec<f64> = pr.mesh_amp[mid].clone();
        let (mut amin, mut amax) = (f64::MAX, f64::MIN);
        for row in &pr.mesh_amp {
            for (a, n) in row.iter().zip(&norm) {
                let v = if *n > 0.0 { a / n } else { 1.0 };
                amin = amin.min(v);
                amax = amax.max(v);
            }
        }
        if !(amax > amin) {
            amin -= 0.01;
            amax += 0.01;
        }
        let mut ch2 = ChartBuilder::on(&panels[2 * r + 1])
            .caption(
                format!("mesh line amplitudes A_m / A_m(opt) vs {}", pr.name),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr, amin..amax)
            .map_err(perr)?;
        ch2.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        for m in 0..norm.len() {
            let col = Palette99::pick(m);
            ch2.draw_series(LineSeries::new(
                pr.values
                    .iter()
                    .zip(&pr.mesh_amp)
                    .map(|(v, row)| (*v, if norm[m] > 0.0 { row[m] / norm[m] } else { 1.0 })),
                col.stroke_width(2),
            ))
            .map_err(perr)?
            .label(format!("m = {}", m + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
        }
        ch2.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

fn draw_corr<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let n = s.names.len();
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "parameter correlation (blue −1 … white 0 … red +1)",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(70)
        .y_label_area_size(70)
        .build_cartesian_2d(0..n, 0..n)
        .map_err(perr)?;
    let names = s.names.clone();
    let names2 = s.names.clone();
    ch.configure_mesh()
        .disable_mesh()
        .x_labels(n)
        .y_labels(n)
        .x_label_formatter(&move |i| names.get(*i).cloned().unwrap_or_default())
        .y_label_formatter(&move |i| names2.get(*i).cloned().unwrap_or_default())
        .x_label_style(("sans-serif", 10))
        .y_label_style(("sans-serif", 10))
        .draw()
        .map_err(perr)?;
    ch.draw_series(
        (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| {
                let c = s.correlation[i][j].clamp(-1.0, 1.0);
                let col = if c >= 0.0 {
                    RGBColor(255, (255.0 * (1.0 - c)) as u8, (255.0 * (1.0 - c)) as u8)
                } else {
                    RGBColor((255.0 * (1.0 + c)) as u8, (255.0 * (1.0 + c)) as u8, 255)
                };
                Rectangle::new([(i, n - 1 - j), (i + 1, n - j)], col.filled())
            }),
    )
    .map_err(perr)?;
    root.present().map_err(perr)?;
    Ok(())
}
