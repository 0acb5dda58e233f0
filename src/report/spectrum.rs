//! Spectra: measured, model and residual (Hann amplitude spectra) as `spectrum.svg` (static,
//! for papers) and as the report's zoomable spectrum (uPlot, drawn by `assets/report.js`).
//!
//! The zoomable spectrum ships every bin up to `fmax` (in dB re 1 unit, 0.01-dB steps as
//! base64 16-bit integers: ~2.7 bytes a bin and series) and decimates in the browser with
//! max-hold per pixel column (peaks kept), so zooming to a 1-Hz span shows every bin. The
//! model's noise-free comb is cut at the residual's median bin level − 20 dB (it would fill
//! the plot with its numerical floor otherwise). Line markers: the lines of each effect of
//! the model (its signature families, MODEL.md §3), labelled by their orders, and the
//! diagnosis's unexplained lines.

use std::path::Path;

use serde::Serialize;

use super::context::Ctx;
use super::html::esc;
use super::plot::{decimate_max, draw_panels, Panel, Series, GREEN, GREY, RED};
use super::units::signal_scale;
use super::{Out, ReportError};
use crate::model::effects::SignatureKind;
use crate::spectrum::{amplitude_spectrum, Spectrum, Window};

/// At most this many marked lines per group (a breakage comb has thousands).
const MAX_LINES: usize = 4000;
/// Quantised dB value of "no data" (the model below its display floor).
const NO_DATA: i16 = i16::MIN;

#[derive(Serialize)]
struct SeriesData {
    label: &'static str,
    color: &'static str,
    /// dB re 1 unit × 100, little-endian i16, base64.
    data: String,
}

#[derive(Serialize)]
struct Group {
    name: String,
    color: &'static str,
    /// (frequency Hz, label)
    lines: Vec<(f64, String)>,
}

#[derive(Serialize)]
struct Data {
    title: String,
    xlabel: String,
    ylabel: String,
    unit: String,
    df: f64,
    first_bin: usize,
    fmin: f64,
    fmax: f64,
    ymin_db: f64,
    ymax_db: f64,
    noise_db: f64,
    /// A span around the strongest mesh line, for the self-test's scripted zoom.
    zoom_test: (f64, f64),
    series: Vec<SeriesData>,
    groups: Vec<Group>,
}

const PALETTE: [&str; 8] = [
    "#1f5fd0", "#d07a00", "#8a2be2", "#008b8b", "#b8860b", "#c71585", "#2e8b57", "#444444",
];

fn b64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let v = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                s.push(T[(v >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

fn db(a: f64) -> f64 {
    20.0 * a.max(1e-300).log10()
}

/// Label of the line m·f_z + k·f_r.
pub(crate) fn order_label(m: i32, k: i32) -> String {
    match (m, k) {
        (0, k) => format!("{k}f_r"),
        (m, 0) => format!("{m}f_z"),
        (m, k) if k > 0 => format!("{m}f_z+{k}f_r"),
        (m, k) => format!("{m}f_z−{}f_r", -k),
    }
}

fn groups(c: &Ctx) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for (effect, fam) in c.model.signatures() {
        let gi = match out.iter().position(|g| g.name == effect) {
            Some(i) => i,
            None => {
                out.push(Group {
                    name: effect.clone(),
                    color: PALETTE[out.len() % (PALETTE.len() - 1)],
                    lines: Vec::new(),
                });
                out.len() - 1
            }
        };
        let g = &mut out[gi];
        let (k_lo, k_hi) = match fam.kind {
            SignatureKind::Lines => (fam.k_lo, fam.k_hi),
            // shifted or smeared mesh lines: mark the mesh orders they act on
            _ => (0, 0),
        };
        for m in fam.m_lo.max(0)..=fam.m_hi {
            for k in k_lo..=k_hi {
                let f = m as f64 * c.f_mesh + k as f64 * c.f_r;
                if f > 0.0 && f <= c.fmax && g.lines.len() < MAX_LINES {
                    g.lines.push((f, order_label(m, k)));
                }
            }
        }
    }
    out.retain(|g| !g.lines.is_empty());
    if let Some(d) = c.inp.diagnosis {
        let lines: Vec<(f64, String)> = d
            .unexplained
            .iter()
            .filter(|u| u.freq_hz <= c.fmax)
            .map(|u| {
                let l = if u.name.is_empty() {
                    format!("{:.2}f_r", u.order_fr)
                } else {
                    u.name.clone()
                };
                (u.freq_hz, l)
            })
            .collect();
        if !lines.is_empty() {
            out.push(Group {
                name: "unexplained (diagnosis)".into(),
                color: "#e00000",
                lines,
            });
        }
        // the lines each paying proposal claims, under its name
        for s in d.suggestions.iter() {
            let Some(p) = &s.proposal else { continue };
            let lines: Vec<(f64, String)> = p
                .lines_hz
                .iter()
                .filter(|&&f| f <= c.fmax)
                .map(|&f| (f, format!("{f:.2} Hz")))
                .collect();
            if !lines.is_empty() {
                out.push(Group {
                    name: format!("proposed: {}", s.effect),
                    color: PALETTE[out.len() % (PALETTE.len() - 1)],
                    lines,
                });
            }
        }
    }
    for g in &mut out {
        g.lines.sort_by(|a, b| a.0.total_cmp(&b.0));
        g.lines.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-9);
    }
    out
}

/// The three Hann spectra (measured, model, residual) up to bin `nb` from `first`, the
/// residual's median bin (noise), the model's display floor 20 dB under it, and the
/// measured spectrum's peak.
struct Spectra {
    sy: Spectrum,
    sm: Spectrum,
    sr: Spectrum,
    df: f64,
    nb: usize,
    first: usize,
    noise: f64,
    floor: f64,
    peak: f64,
}

impl Spectra {
    fn new(c: &Ctx) -> Spectra {
        let inp = c.inp;
        let fs = inp.fs;
        let sp = |v: &[f64]| amplitude_spectrum(v, fs, Window::Hann);
        let (sy, sm, sr) = (sp(inp.y), sp(&c.yhat), sp(&c.res));
        let df = sy.df;
        let nb = ((c.fmax / df) as usize).min(sy.amp.len());
        let first = 1usize;
        let mut lv: Vec<f64> = sr.amp[first..nb.max(first + 1)].to_vec();
        lv.sort_by(f64::total_cmp);
        let noise = lv.get(lv.len() / 2).copied().unwrap_or(1e-12).max(1e-300);
        // −20 dB under the residual's median bin: the noise-free model's comb stops there
        let floor = noise / 10.0;
        let peak = sy.amp[first..nb.max(first + 1)]
            .iter()
            .fold(0.0f64, |a, v| a.max(*v));
        Spectra {
            sy,
            sm,
            sr,
            df,
            nb,
            first,
            noise,
            floor,
            peak,
        }
    }
}

/// The static figure (`spectrum.svg`, for papers), in kPa (or the record's unit), with the
/// mesh orders marked.
fn static_figure(c: &Ctx, sp: &Spectra, dir: &Path, out: &mut Out) -> Result<(), ReportError> {
    let inp = c.inp;
    let (nb, first, floor, peak) = (sp.nb, sp.first, sp.floor, sp.peak);
    let sc = signal_scale(inp.unit, peak);
    let spts = |s: &Spectrum, cut: bool| -> Vec<(f64, f64)> {
        let v: Vec<(f64, f64)> = (first..nb)
            .map(|i| {
                let a = s.amp[i];
                (s.freq(i), sc.show(if cut && a < floor { floor } else { a }))
            })
            .collect();
        decimate_max(&v, 2500)
    };
    let mut ps = Panel::new(
        &format!("{}: spectra (Hann)", inp.record),
        "frequency [Hz]",
        &format!("amplitude [{}]", sc.unit),
    );
    ps.log_y = true;
    ps.y_floor = Some(sc.show(floor));
    ps.series
        .push(Series::line("residual", GREEN, spts(&sp.sr, false)));
    ps.series
        .push(Series::line("measured", GREY, spts(&sp.sy, false)));
    ps.series.push(Series::line(
        "model (cut at noise − 20 dB)",
        RED,
        spts(&sp.sm, true),
    ));
    let n_mesh = (c.fmax / c.f_mesh) as usize;
    let every = n_mesh.div_ceil(16).max(1);
    for m in 1..=n_mesh {
        let f = m as f64 * c.f_mesh;
        ps.vlines.push((f, RED));
        if m % every == 0 && f < 0.97 * c.fmax {
            ps.notes.push((f, sc.show(peak) * 1.6, format!("{m}f_z")));
        }
    }
    ps.vline_labels.push(("mesh orders m f_z".into(), RED));
    let f = dir.join("spectrum.svg");
    draw_panels(&f, (1400, 700), &[ps])?;
    out.files.push(f);

    Ok(())
}

/// The zoomable spectrum's data: every bin up to fmax of the three series (dB × 100 as
/// base64 i16, the model below its floor as no data), the line groups.
fn interactive_data(c: &Ctx, sp: &Spectra) -> Data {
    let inp = c.inp;
    let (nb, first, floor, peak, df) = (sp.nb, sp.first, sp.floor, sp.peak, sp.df);
    // interactive data: every bin up to fmax
    let q = |s: &Spectrum, cut: bool| -> String {
        let mut b = Vec::with_capacity(2 * (nb - first));
        for i in first..nb {
            let a = s.amp[i];
            let v = if cut && a < floor {
                NO_DATA
            } else {
                (100.0 * db(a)).round().clamp(-32000.0, 32000.0) as i16
            };
            b.extend_from_slice(&v.to_le_bytes());
        }
        b64(&b)
    };
    let noise_db = db(sp.noise);
    let fz = c.f_mesh;
    Data {
        title: format!("{}: spectra (Hann), df = {:.4} Hz", inp.record, df),
        xlabel: "frequency [Hz]".into(),
        ylabel: format!("amplitude [dB re 1 {}]", inp.unit),
        unit: inp.unit.into(),
        df,
        first_bin: first,
        fmin: first as f64 * df,
        fmax: (nb.max(first + 1) - 1) as f64 * df,
        ymin_db: (db(floor) / 10.0).floor() * 10.0,
        ymax_db: (db(peak) / 10.0).ceil() * 10.0 + 10.0,
        noise_db,
        zoom_test: (fz - c.f_r, fz + c.f_r),
        series: vec![
            SeriesData {
                label: "residual",
                color: "#008c3c",
                data: q(&sp.sr, false),
            },
            SeriesData {
                label: "measured",
                color: "rgba(70,70,70,0.75)",
                data: q(&sp.sy, false),
            },
            SeriesData {
                label: "model",
                color: "#d22828",
                data: q(&sp.sm, true),
            },
        ],
        groups: groups(c),
    }
}

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let inp = c.inp;
    let sp = Spectra::new(c);
    let (df, nb, first, floor) = (sp.df, sp.nb, sp.first, sp.floor);
    static_figure(c, &sp, dir, out)?;
    let d = interactive_data(c, &sp);
    let json = serde_json::to_string(&d)
        .unwrap_or_default()
        .replace("</", "<\\/");
    let mb = (json.len() as f64) / 1e6;
    Ok(format!(
        "<h2>Spectra</h2>\n<p class=note>Drag across the plot to zoom (every bin of df = {df:.4} Hz is kept: the display takes the maximum per pixel column), double-click or <i>reset</i> to see all; click a legend entry to hide measured, model or residual; tick a line group to mark its lines by their orders (labels where there is room). The model is drawn down to the residual's median bin level − 20 dB ({:.1} dB re 1 {}); below it its noise-free comb would fill the plot. Spectrum data: {} bins × 3 series, {mb:.2} MB of this page.</p>\n<div class=ctl id=spec-ctl></div>\n<div id=spec-plot></div>\n<script type=\"application/json\" id=\"spec-data\">{json}</script>\n<details><summary>static figure (spectrum.svg, for papers)</summary><img src=\"spectrum.svg\" alt=\"spectra\"></details>\n",
        db(floor),
        esc(inp.unit),
        nb - first,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_and_labels() {
        assert_eq!(b64(b"Man"), "TWFu");
        assert_eq!(b64(b"Ma"), "TWE=");
        assert_eq!(b64(b"M"), "TQ==");
        assert_eq!(order_label(2, -3), "2f_z−3f_r");
        assert_eq!(order_label(0, 5), "5f_r");
    }
}
