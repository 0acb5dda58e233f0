//! `time.svg`: measured and model over a few revolutions (range selectable) and the residual,
//! pressures in kPa/MPa; blue verticals mark the start of each shaft revolution (θ_rot = 0).

use std::path::Path;

use super::context::Ctx;
use super::plot::{draw_panels, Panel, Series, BLUE, GREEN, GREY, RED};
use super::units::signal_scale;
use super::{Out, ReportError};

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let inp = c.inp;
    let (y, fs) = (inp.y, inp.fs);
    let n = y.len();
    let f_r = c.f_r;
    let (t0, t1) = inp
        .time_range
        .unwrap_or((0.0, (4.0 / f_r).min(n as f64 / fs)));
    let (i0, i1) = (
        ((t0 * fs) as usize).min(n),
        ((t1 * fs).ceil() as usize).min(n),
    );
    let (i0, i1) = if i1 > i0 + 1 {
        (i0, i1)
    } else {
        (0, n.min(4096))
    };
    let amax = y[i0..i1].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let sc = signal_scale(inp.unit, amax);
    let rmax = c.res[i0..i1].iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let sr = signal_scale(inp.unit, rmax);
    let pts = |v: &[f64], s: &super::units::Scale| -> Vec<(f64, f64)> {
        (i0..i1).map(|k| (k as f64 / fs, s.show(v[k]))).collect()
    };
    let mut p1 = Panel::new(
        &format!("{}: measured and model", inp.record),
        "time [s]",
        &format!("pressure [{}]", sc.unit),
    );
    if inp.unit != "Pa" {
        p1.ylabel = format!("signal [{}]", sc.unit);
    }
    p1.series.push(Series::line("measured", GREY, pts(y, &sc)));
    p1.series.push(Series {
        width: 2,
        ..Series::line("model", RED, pts(&c.yhat, &sc))
    });
    let mut k = (t0 * f_r).ceil();
    while k / f_r <= t1 && p1.vlines.len() < 200 {
        p1.vlines.push((k / f_r, BLUE));
        k += 1.0;
    }
    p1.vline_labels
        .push(("revolution start (θ_rot = 0)".into(), BLUE));
    let mut p2 = Panel::new(
        "residual (measured − model)",
        "time [s]",
        &format!("residual [{}]", sr.unit),
    );
    p2.series
        .push(Series::line("residual", GREEN, pts(&c.res, &sr)));
    let f = dir.join("time.svg");
    draw_panels(&f, (1200, 800), &[p1, p2])?;
    out.files.push(f);
    Ok(format!(
        "<h2>Measured and model in time</h2>\n<p class=note>{:.3}–{:.3} s ({:.1} revolutions); blue verticals: start of each shaft revolution (θ_rot = 0, see the fold below).</p>\n<img src=\"time.svg\" alt=\"time overlay\">\n",
        i0 as f64 / fs,
        i1 as f64 / fs,
        (i1 - i0) as f64 / fs * f_r
    ))
}
