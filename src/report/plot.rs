//! Small SVG chart helpers for the report (plotters; text in the bundled DejaVu Sans).

use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::ReportError;

pub(crate) const GREY: RGBColor = RGBColor(90, 90, 90);
pub(crate) const BLUE: RGBColor = RGBColor(30, 90, 200);
pub(crate) const RED: RGBColor = RGBColor(210, 40, 40);
pub(crate) const GREEN: RGBColor = RGBColor(0, 140, 60);

use crate::plotting::register_font;

fn perr<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

pub(crate) struct Series {
    pub label: String,
    pub color: RGBColor,
    pub pts: Vec<(f64, f64)>,
    pub width: u32,
    pub points: bool,
}

impl Series {
    pub fn line(label: &str, color: RGBColor, pts: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            color,
            pts,
            width: 1,
            points: false,
        }
    }
}

pub(crate) struct Panel {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub series: Vec<Series>,
    pub log_y: bool,
    /// Vertical markers (x, colour, label for the legend of the first of each colour).
    pub vlines: Vec<(f64, RGBColor)>,
    pub vline_labels: Vec<(String, RGBColor)>,
    /// Text annotations at data coordinates.
    pub notes: Vec<(f64, f64, String)>,
    /// Lowest value of a log axis (below it the series are clipped): keeps a noise-free
    /// model's comb from filling the plot.
    pub y_floor: Option<f64>,
    /// Labelled vertical marks (x, colour, label in the legend), e.g. θ_b on a fold.
    pub marks: Vec<(f64, RGBColor, String)>,
}

impl Panel {
    pub fn new(title: &str, xlabel: &str, ylabel: &str) -> Self {
        Panel {
            title: title.into(),
            xlabel: xlabel.into(),
            ylabel: ylabel.into(),
            series: Vec::new(),
            log_y: false,
            vlines: Vec::new(),
            vline_labels: Vec::new(),
            notes: Vec::new(),
            y_floor: None,
            marks: Vec::new(),
        }
    }
}

/// Per-column maxima of (x, y) points sorted by x, for at most `cols` columns.
pub(crate) fn decimate_max(pts: &[(f64, f64)], cols: usize) -> Vec<(f64, f64)> {
    if pts.len() <= 2 * cols {
        return pts.to_vec();
    }
    let per = pts.len().div_ceil(cols);
    pts.chunks(per)
        .map(|c| *c.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap())
        .collect()
}

/// Draw panels stacked vertically into an SVG file.
pub(crate) fn draw_panels(
    path: &Path,
    size: (u32, u32),
    panels: &[Panel],
) -> Result<(), ReportError> {
    register_font();
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (p, area) in panels.iter().zip(areas) {
        let all = p
            .series
            .iter()
            .flat_map(|s| s.pts.iter())
            .filter(|v| v.0.is_finite() && v.1.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in all {
            if p.log_y && y <= 0.0 {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 1.0, 10.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let mut cb = ChartBuilder::on(&area);
        cb.caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(75);
        if p.log_y {
            let ymax = y1 * 3.0;
            let ymin = match p.y_floor {
                Some(f) if f > 0.0 && f < ymax => f,
                _ => y0.max(ymax * 1e-8) / 2.0,
            };
            let mut chart = cb
                .build_cartesian_2d(x0..x1, (ymin..ymax).log_scale())
                .map_err(perr)?;
            // on a log axis values below its floor are drawn at the floor
            draw_body(&mut chart, p, (x0, x1), (ymin, ymax), Some(ymin), 0.35)?;
        } else {
            let pad = 0.05 * (y1 - y0).abs().max(1e-12);
            let (ymin, ymax) = (y0 - pad, y1 + pad);
            let mut chart = cb.build_cartesian_2d(x0..x1, ymin..ymax).map_err(perr)?;
            draw_body(&mut chart, p, (x0, x1), (ymin, ymax), None, 0.5)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// What a panel draws inside its axes, for either kind of y axis: grid and labels, vertical
/// lines (`vline_alpha`), labelled marks, series (values below `clip` drawn at `clip`),
/// notes and the legend.
fn draw_body<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    p: &Panel,
    (x0, x1): (f64, f64),
    (ymin, ymax): (f64, f64),
    clip: Option<f64>,
    vline_alpha: f64,
) -> Result<(), ReportError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let floor = |y: f64| clip.map_or(y, |c| y.max(c));
    chart
        .configure_mesh()
        .x_desc(p.xlabel.as_str())
        .y_desc(p.ylabel.as_str())
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(perr)?;
    for &(x, c) in &p.vlines {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x, ymin), (x, ymax)],
                c.mix(vline_alpha).stroke_width(1),
            )))
            .map_err(perr)?;
    }
    for (l, c) in &p.vline_labels {
        let c = *c;
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(perr)?
            .label(l.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], c.stroke_width(2))
            });
    }
    for (x, c, l) in &p.marks {
        let c = *c;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*x, ymin), (*x, ymax)],
                c.stroke_width(2),
            )))
            .map_err(perr)?
            .label(l.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], c.stroke_width(3))
            });
        // label beside the mark, on the side with room
        let right = *x > 0.5 * (x0 + x1);
        let h = if right { HPos::Right } else { HPos::Left };
        let style = TextStyle::from(("sans-serif", 14).into_font())
            .color(&c)
            .pos(Pos::new(h, VPos::Top));
        let dx = if right { -0.01 } else { 0.01 } * (x1 - x0);
        chart
            .draw_series(std::iter::once(Text::new(
                l.split(':').next().unwrap_or("").to_string(),
                (*x + dx, ymax - 0.03 * (ymax - ymin)),
                style,
            )))
            .map_err(perr)?;
    }
    for s in &p.series {
        let c = s.color;
        let pts: Vec<(f64, f64)> = s.pts.iter().map(|&(x, y)| (x, floor(y))).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(s.width)))
            .map_err(perr)?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        if s.points {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(perr)?;
        }
    }
    for (x, y, t) in &p.notes {
        chart
            .draw_series(std::iter::once(Text::new(
                t.clone(),
                (*x, floor(*y)),
                ("sans-serif", 12),
            )))
            .map_err(perr)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    Ok(())
}

/// One bar of [`draw_bars`]: its label (left of the axis), value (> 0) and a note drawn
/// right of the bar.
pub(crate) struct Bar {
    pub label: String,
    pub value: f64,
    pub note: String,
}

/// Horizontal bars on a log axis, each labelled by its own text element (not by axis ticks,
/// which plotters thins out), e.g. the error budget.
pub(crate) fn draw_bars(
    path: &Path,
    title: &str,
    xlabel: &str,
    bars: &[Bar],
    marker: Option<(f64, String)>,
) -> Result<(), ReportError> {
    register_font();
    let h = (110 + 26 * bars.len()).max(220) as u32;
    let root = SVGBackend::new(path, (1200, h)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mk = marker.as_ref().map(|m| m.0);
    // two decades of room right of the longest bar for its note
    let vmax = bars.iter().map(|b| b.value).chain(mk).fold(1e-12, f64::max) * 100.0;
    let vmin = bars
        .iter()
        .map(|b| b.value)
        .filter(|v| *v > 0.0)
        .chain(mk)
        .fold(vmax, f64::min)
        .max(vmax * 1e-9)
        / 2.0;
    let nb = bars.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 17))
        .margin(10)
        .margin_right(20)
        .x_label_area_size(45)
        .y_label_area_size(190)
        .build_cartesian_2d((vmin..vmax).log_scale(), 0f64..nb as f64)
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .disable_y_mesh()
        .y_labels(0)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(perr)?;
    chart
        .draw_series(bars.iter().enumerate().map(|(i, b)| {
            let y = (nb - 1 - i) as f64;
            Rectangle::new(
                [(vmin, y + 0.15), (b.value.max(vmin), y + 0.85)],
                RGBColor(70, 110, 180).filled(),
            )
        }))
        .map_err(perr)?;
    let left = ("sans-serif", 13)
        .into_font()
        .into_text_style(&root)
        .pos(Pos::new(HPos::Right, VPos::Center));
    let right = ("sans-serif", 12)
        .into_font()
        .color(&GREY)
        .into_text_style(&root)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (i, b) in bars.iter().enumerate() {
        let y = (nb - 1 - i) as f64 + 0.5;
        let (px0, py) = chart.backend_coord(&(vmin, y));
        let (px1, _) = chart.backend_coord(&(b.value.max(vmin), y));
        root.draw(&Text::new(b.label.clone(), (px0 - 8, py), left.clone()))
            .map_err(perr)?;
        if !b.note.is_empty() {
            root.draw(&Text::new(b.note.clone(), (px1 + 6, py), right.clone()))
                .map_err(perr)?;
        }
    }
    if let Some((m, l)) = marker {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(m, 0.0), (m, nb as f64)],
                RED.stroke_width(2),
            )))
            .map_err(perr)?
            .label(l)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}
