//! Spectrum plots (`plot_spectrum`): log-amplitude spectrum with line-table markers, to SVG
//! or PNG by file extension ([`crate::plotting`]).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{LineRow, Spectrum, SpectrumError};

fn perr<E: std::fmt::Display>(e: E) -> SpectrumError {
    SpectrumError::Plot(e.to_string())
}

/// Plot the log-amplitude spectrum from 0 to `fmax` Hz (decimated to a per-pixel maximum so
/// lines survive), with markers at the rows of a line table: rotation (blue circles), mesh
/// (red triangles), sideband (green crosses). The format is chosen by the extension of
/// `path` (`.svg` or `.png`); `unit` labels the amplitude axis.
pub fn plot_spectrum(
    spec: &Spectrum,
    rows: &[LineRow],
    fmax: f64,
    title: &str,
    unit: &str,
    path: &Path,
) -> Result<(), SpectrumError> {
    const W: u32 = 1200;
    const H: u32 = 700;
    crate::plotting::draw_by_extension!(path, (W, H), |root| draw(
        root, spec, rows, fmax, title, unit
    ))
    .unwrap_or_else(|| Err(SpectrumError::Extension(crate::plotting::extension(path))))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    spec: &Spectrum,
    rows: &[LineRow],
    fmax: f64,
    title: &str,
    unit: &str,
) -> Result<(), SpectrumError>
where
    DB::ErrorType: 'static,
{
    let fmax = if fmax > 0.0 && fmax.is_finite() {
        fmax.min(spec.fs / 2.0)
    } else {
        spec.fs / 2.0
    };
    let nb = ((fmax / spec.df).floor() as usize + 1)
        .min(spec.amp.len())
        .max(1);
    let pts = column_maxima(spec, nb);
    let (ymin, ymax) = amplitude_range(spec, rows, nb, fmax);
    let clamp = |v: f64| v.max(ymin);

    root.fill(&WHITE).map_err(perr)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0f64..fmax, (ymin..ymax).log_scale())
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("Frequency [Hz]")
        .y_desc(format!("Amplitude [{unit}]"))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(perr)?;
    chart
        .draw_series(LineSeries::new(
            pts.into_iter().map(|(f, a)| (f, clamp(a))),
            RGBColor(80, 80, 80).stroke_width(1),
        ))
        .map_err(perr)?
        .label("spectrum")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(80, 80, 80)));

    let sel = |kind: &'static str| {
        rows.iter()
            .filter(move |r| r.kind == kind && r.freq <= fmax)
    };
    chart
        .draw_series(
            sel("rotation").map(|r| Circle::new((r.freq, clamp(r.amplitude)), 5, BLUE.filled())),
        )
        .map_err(perr)?
        .label("rotation n·f_r")
        .legend(|(x, y)| Circle::new((x + 9, y), 5, BLUE.filled()));
    chart
        .draw_series(
            sel("mesh").map(|r| TriangleMarker::new((r.freq, clamp(r.amplitude)), 7, RED.filled())),
        )
        .map_err(perr)?
        .label("mesh m·f_mesh")
        .legend(|(x, y)| TriangleMarker::new((x + 9, y), 7, RED.filled()));
    let green = RGBColor(0, 150, 0);
    chart
        .draw_series(
            sel("sideband")
                .map(|r| Cross::new((r.freq, clamp(r.amplitude)), 5, green.stroke_width(2))),
        )
        .map_err(perr)?
        .label("sideband m·f_mesh ± f_r")
        .legend(move |(x, y)| Cross::new((x + 9, y), 5, green.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)?;
    Ok(())
}

/// The first `nb` bins decimated to at most 2400 points, each a column's maximum (so that
/// lines survive), at the maximum's frequency.
fn column_maxima(spec: &Spectrum, nb: usize) -> Vec<(f64, f64)> {
    // per-pixel-column maxima
    let cols = 2400usize.min(nb);
    let per = nb.div_ceil(cols);
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(cols);
    let mut i = 0;
    while i < nb {
        let j = (i + per).min(nb);
        let (mut bi, mut bv) = (i, f64::NEG_INFINITY);
        for q in i..j {
            let v = spec.amp.get(q).copied().unwrap_or(0.0);
            if v > bv {
                bv = v;
                bi = q;
            }
        }
        pts.push((spec.freq(bi), bv));
        i = j;
    }
    pts
}

/// The amplitude axis: 3 × the largest line or bin up to `fmax`, down to a third of the
/// 10th-percentile bin (within 1e-9..1e-2 of the top).
fn amplitude_range(spec: &Spectrum, rows: &[LineRow], nb: usize, fmax: f64) -> (f64, f64) {
    let mut sorted: Vec<f64> = spec.amp[..nb.min(spec.amp.len())]
        .iter()
        .copied()
        .filter(|v| *v > 0.0)
        .collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let peak = rows
        .iter()
        .filter(|r| r.freq <= fmax)
        .map(|r| r.amplitude)
        .chain(sorted.last().copied())
        .fold(0.0, f64::max);
    let ymax = if peak > 0.0 { peak * 3.0 } else { 1.0 };
    let floor = sorted
        .get(sorted.len() / 10)
        .copied()
        .unwrap_or(ymax * 1e-6);
    let ymin = (floor / 3.0).max(ymax * 1e-9).min(ymax * 1e-2);
    (ymin, ymax)
}
