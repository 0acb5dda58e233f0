//! `compare` / `--report DIR`: where the model fails, as a directory that opens without a
//! server (`index.html` with relative SVG figures beside it):
//! - `time.svg`: measured and model over a few revolutions (range selectable), and the residual;
//! - `spectrum.svg`: measured, model and residual spectra on one log axis, rotational orders
//!   n f_r and mesh orders m f_z marked;
//! - `fold.svg`: the residual folded on shaft angle, and the mesh-demodulated residual envelope
//!   (in-phase part, per mesh order) folded on angle: a once-per-turn event is a bump at its angle;
//! - `budget.svg` + table: the error budget (share of J per rotational order, mesh order,
//!   sidebands, broadband; each band's excess over the noise floor);
//! - `ledger.svg` + table: the error ledger (`ledger.json`/`ledger.csv`, appended by
//!   [`append_ledger`] on every fit): error against model step;
//! - `report.json`: the budget (and the diagnosis when given).

pub mod budget;
pub mod ledger;
mod plot;
pub mod turn;

use std::path::{Path, PathBuf};

use plotters::style::RGBColor;
use serde::Serialize;

pub use budget::{error_budget, BudgetBand, ErrorBudget};
pub use ledger::{append_ledger, read_ledger, LedgerEntry};
pub use turn::{once_per_turn, OncePerTurn, TurnIndex, TURN_BAND_HZ};

use crate::diagnose::{angle, mesh_freq, pct, residual, x_from_fit, Diagnosis};
use crate::fit::driver::FitOutcome;
use crate::model::spec::parse_spec;
use crate::model::{ModelConfig, ModelError};
use crate::spectrum::{amplitude_spectrum, noise_floor, Window};
use plot::{decimate_max, draw_bars, draw_panels, Panel, Series};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("plot: {0}")]
    Plot(String),
    #[error("ledger: {0}")]
    Ledger(String),
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}

/// What a report shows.
pub struct ReportInput<'a> {
    pub record: &'a str,
    pub y: &'a [f64],
    pub fs: f64,
    /// The model spec of the fit.
    pub spec: &'a str,
    pub cfg: &'a ModelConfig,
    pub fit: &'a FitOutcome,
    /// Signal unit for the axes ("Pa").
    pub unit: &'a str,
    /// Time range of the overlay, s (default: the first 4 revolutions).
    pub time_range: Option<(f64, f64)>,
    /// Highest frequency of the spectrum figure, Hz (default: above the highest mesh order).
    pub fmax: Option<f64>,
    pub diagnosis: Option<&'a Diagnosis>,
}

/// What was written.
#[derive(Debug, Clone, Serialize)]
pub struct ReportSummary {
    pub index: PathBuf,
    pub files: Vec<PathBuf>,
    pub budget: ErrorBudget,
    /// Shaft angle (deg, θ_rot) of the largest deviation of the strongest folded mesh envelope.
    pub envelope_peak_deg: Option<f64>,
    /// Shaft angle (deg) of the largest deviation of the folded residual.
    pub residual_peak_deg: Option<f64>,
    /// Once-per-turn modulation index of the input mesh (envelope of the 2–12 kHz band at
    /// 1·f_r over its median floor; see [`turn`]).
    pub once_per_turn: OncePerTurn,
    /// Steps in the record's error ledger (the report's ledger table and curve).
    pub ledger_steps: usize,
}

const GREY: RGBColor = RGBColor(90, 90, 90);
const BLUE: RGBColor = RGBColor(30, 90, 200);
const RED: RGBColor = RGBColor(210, 40, 40);
const GREEN: RGBColor = RGBColor(0, 140, 60);

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Write the report into `dir` (created if needed). The ledger shown is the one already in
/// `dir` (append the fit with [`append_ledger`] first).
pub fn write_report(dir: &Path, inp: &ReportInput) -> Result<ReportSummary, ReportError> {
    std::fs::create_dir_all(dir)?;
    let model = parse_spec(inp.spec, inp.cfg)?;
    let x = x_from_fit(&model, inp.fit);
    let (y, fs) = (inp.y, inp.fs);
    let n = y.len();
    let t_rec = n as f64 / fs;
    let f_r = x[model.i_fr];
    let f_mesh = mesh_freq(&model, &x);
    let mut yhat = vec![0.0; n];
    model.eval_range(&x, fs, 0, &mut yhat);
    let res = residual(&model, &x, y, fs);
    let mean = y.iter().sum::<f64>() / n.max(1) as f64;
    let var_y: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let unit = inp.unit;
    let mut files = Vec::new();

    // time overlay
    let (t0, t1) = inp.time_range.unwrap_or((0.0, (4.0 / f_r).min(t_rec)));
    let (i0, i1) = (
        ((t0 * fs) as usize).min(n),
        ((t1 * fs).ceil() as usize).min(n),
    );
    let (i0, i1) = if i1 > i0 + 1 {
        (i0, i1)
    } else {
        (0, n.min(4096))
    };
    let tpts = |v: &[f64]| -> Vec<(f64, f64)> { (i0..i1).map(|k| (k as f64 / fs, v[k])).collect() };
    let mut p1 = Panel::new(
        &format!("{}: measured and model", inp.record),
        "time [s]",
        &format!("pressure [{unit}]"),
    );
    p1.series.push(Series::line("measured", GREY, tpts(y)));
    p1.series.push(Series {
        width: 2,
        ..Series::line("model", RED, tpts(&yhat))
    });
    // revolution marks
    let mut k = (t0 * f_r).ceil();
    while k / f_r <= t1 && p1.vlines.len() < 200 {
        p1.vlines.push((k / f_r, BLUE));
        k += 1.0;
    }
    let mut p2 = Panel::new(
        "residual (measured − model)",
        "time [s]",
        &format!("[{unit}]"),
    );
    p2.series.push(Series::line("residual", GREEN, tpts(&res)));
    let f = dir.join("time.svg");
    draw_panels(&f, (1200, 800), &[p1, p2])?;
    files.push(f);

    // spectra
    let fmax = inp
        .fmax
        .unwrap_or(((model.config.m_total() as f64 + 1.0) * f_mesh).max(30.0 * f_r))
        .min(fs / 2.0);
    let sp = |v: &[f64]| amplitude_spectrum(v, fs, Window::Hann);
    let (sy, sm, sr) = (sp(y), sp(&yhat), sp(&res));
    let floor = noise_floor(
        &sr,
        &crate::diagnose::signature_freqs(
            &model
                .signatures()
                .into_iter()
                .map(|s| s.1)
                .collect::<Vec<_>>(),
            f_r,
            f_mesh,
            fs / 2.0,
        ),
        (4.0 / t_rec).min(0.25 * f_r),
    );
    let spts = |s: &crate::spectrum::Spectrum| -> Vec<(f64, f64)> {
        let nb = ((fmax / s.df) as usize).min(s.amp.len());
        let v: Vec<(f64, f64)> = (1..nb).map(|i| (s.freq(i), s.amp[i])).collect();
        decimate_max(&v, 2500)
    };
    let mut ps = Panel::new(
        &format!("{}: spectra (Hann)", inp.record),
        "frequency [Hz]",
        &format!("amplitude [{unit}]"),
    );
    ps.log_y = true;
    ps.series.push(Series::line("measured", GREY, spts(&sy)));
    ps.series.push(Series::line("model", RED, spts(&sm)));
    ps.series.push(Series::line("residual", GREEN, spts(&sr)));
    let nrot = (fmax / f_r) as usize;
    if nrot <= 400 {
        for k in 1..=nrot {
            ps.vlines.push((k as f64 * f_r, BLUE));
        }
    }
    let mut m = 1;
    while m as f64 * f_mesh <= fmax {
        ps.vlines.push((m as f64 * f_mesh, RED));
        ps.notes.push((
            m as f64 * f_mesh,
            sy.amp_at(m as f64 * f_mesh) * 1.5,
            format!("{m}f_z"),
        ));
        m += 1;
    }
    ps.vline_labels.push(("orders n f_r".into(), BLUE));
    ps.vline_labels.push(("mesh orders m f_z".into(), RED));
    let f = dir.join("spectrum.svg");
    draw_panels(&f, (1400, 700), &[ps])?;
    files.push(f);

    // folds on shaft angle
    const NB: usize = 360;
    let sa = angle::shaft_angle(&model, &x, fs, n);
    let fr_fold = angle::fold(&res, &sa.rot_cyc, NB);
    let deg = |i: usize| (i as f64 + 0.5) * 360.0 / NB as f64;
    let mut pf = Panel::new(
        "residual folded on shaft angle θ_rot = 2π·(shaft revolutions)",
        "shaft angle [deg]",
        &format!("mean residual [{unit}]"),
    );
    pf.series.push(Series {
        width: 2,
        ..Series::line(
            "residual",
            GREEN,
            fr_fold
                .iter()
                .enumerate()
                .map(|(i, v)| (deg(i), *v))
                .collect(),
        )
    });
    let spec_r = angle::fft_real(&res);
    let peak_deg = |v: &[f64]| -> Option<(f64, f64)> {
        let m = v.iter().filter(|x| x.is_finite()).sum::<f64>() / v.len().max(1) as f64;
        let e: f64 = v
            .iter()
            .filter(|x| x.is_finite())
            .map(|x| (x - m) * (x - m))
            .sum();
        v.iter()
            .enumerate()
            .filter(|p| p.1.is_finite())
            .max_by(|a, b| (a.1 - m).abs().total_cmp(&(b.1 - m).abs()))
            .map(|(i, _)| (deg(i), e))
    };
    let residual_peak_deg = peak_deg(&fr_fold).map(|p| p.0);
    let mut envelope_peak: Option<(f64, f64)> = None;
    let mut pe = Panel::new(
        "mesh-demodulated residual envelope (in phase with carrier m) folded on shaft angle",
        "shaft angle [deg]",
        &format!("envelope [{unit}]"),
    );
    let palette = [
        RED,
        BLUE,
        GREEN,
        RGBColor(160, 90, 0),
        RGBColor(130, 0, 160),
        RGBColor(0, 140, 160),
    ];
    for mo in 1..=model.config.m_total() {
        let ph = &sa.carrier_phase[mo - 1];
        if ph.is_empty()
            || mo as f64 * f_mesh + 0.5 * model.f_z(&x) > 0.5 * fs
            || pe.series.len() >= palette.len()
        {
            continue;
        }
        let d = angle::demodulate(
            &spec_r,
            fs,
            mo as f64 * f_mesh,
            0.45 * model.f_z(&x).max(f_r),
            ph,
        );
        let re: Vec<f64> = d.iter().map(|c| c.re).collect();
        let fo = angle::fold(&re, &sa.rot_cyc, NB);
        if let Some(p) = peak_deg(&fo) {
            if envelope_peak.is_none_or(|b| p.1 > b.1) {
                envelope_peak = Some(p);
            }
        }
        pe.series.push(Series::line(
            &format!("m = {mo}"),
            palette[pe.series.len()],
            fo.iter().enumerate().map(|(i, v)| (deg(i), *v)).collect(),
        ));
    }
    let f = dir.join("fold.svg");
    let mut panels = vec![pf];
    if !pe.series.is_empty() {
        panels.push(pe);
    }
    draw_panels(&f, (1200, 800), &panels)?;
    files.push(f);

    // error budget
    let budget = error_budget(
        &res,
        fs,
        f_r,
        f_mesh,
        model.config.teeth,
        model.config.m_total(),
        floor.variance,
        var_y,
    );
    let bars: Vec<(String, f64)> = budget
        .bands
        .iter()
        .filter(|b| b.share > 1e-5)
        .map(|b| (b.band.clone(), b.share))
        .collect();
    let f = dir.join("budget.svg");
    draw_bars(
        &f,
        &format!(
            "error budget: share of J (total {} of the signal; noise floor {})",
            pct(budget.rel_error),
            pct(budget.noise_floor_rel)
        ),
        "share of J",
        &bars,
        None,
    )?;
    files.push(f);

    // ledger
    let led = read_ledger(dir)?;
    let mut ledger_img = false;
    if !led.is_empty() {
        let mut pl = Panel::new(
            "error ledger: relative error by model step",
            "step",
            "relative error",
        );
        pl.log_y = true;
        let pts: Vec<(f64, f64)> = led
            .iter()
            .map(|e| (e.step as f64, e.rel_error.max(1e-12)))
            .collect();
        pl.series.push(Series {
            width: 2,
            points: true,
            ..Series::line("rel error", BLUE, pts.clone())
        });
        pl.series.push(Series::line(
            "noise floor",
            RED,
            vec![
                (1.0, budget.noise_floor_rel),
                ((led.len() as f64).max(1.5), budget.noise_floor_rel),
            ],
        ));
        for (e, p) in led.iter().zip(&pts) {
            let short = e.model.rsplit(',').next().unwrap_or(&e.model).to_string();
            pl.notes.push((p.0, p.1 * 1.25, short));
        }
        let f = dir.join("ledger.svg");
        draw_panels(&f, (1000, 500), &[pl])?;
        files.push(f);
        ledger_img = true;
    }

    // once-per-turn modulation of the input mesh
    let opt = once_per_turn(y, &res, fs, f_r, model.config.teeth, TURN_BAND_HZ);

    // report.json and index.html
    #[derive(Serialize)]
    struct Json<'a> {
        record: &'a str,
        model: Vec<String>,
        rel_error: f64,
        noise_floor_rel: f64,
        budget: &'a ErrorBudget,
        once_per_turn: &'a OncePerTurn,
        diagnosis: Option<&'a Diagnosis>,
    }
    let js = Json {
        record: inp.record,
        model: model.effect_names(),
        rel_error: budget.rel_error,
        noise_floor_rel: budget.noise_floor_rel,
        budget: &budget,
        once_per_turn: &opt,
        diagnosis: inp.diagnosis,
    };
    let f = dir.join("report.json");
    std::fs::write(&f, serde_json::to_string_pretty(&js).unwrap_or_default())?;
    files.push(f);

    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>pulsefit report</title>\n<style>body{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 1em}table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 8px;text-align:right}th{background:#eee}td.l,th.l{text-align:left}img{max-width:100%;border:1px solid #ddd}</style></head><body>\n");
    h.push_str(&format!("<h1>pulsefit: {}</h1>\n", esc(inp.record)));
    h.push_str(&format!(
        "<p>model <b>{}</b> ({} free parameters); {} samples at {} Hz ({:.2} s); f_r = {:.5} Hz, mesh line {:.4} Hz (z = {}).</p>\n",
        esc(&model.effect_names().join(", ")),
        inp.fit.result.n_free_params,
        n,
        fs,
        t_rec,
        f_r,
        f_mesh,
        model.config.teeth
    ));
    h.push_str(&format!(
        "<p>relative error <b>{}</b>, noise floor {} — the residual is <b>{:.2} ×</b> the noise floor. J = {:.4e} {unit}², BIC = {:.1}.</p>\n",
        pct(budget.rel_error),
        pct(budget.noise_floor_rel),
        budget.over_noise,
        budget.j,
        inp.fit.result.bic
    ));
    h.push_str(&format!(
        "<p>once-per-turn modulation index of the input mesh <b>{:.1}</b> (envelope of the {:.0}–{:.0} Hz band, mesh orders {:.1}–{:.1} of z·f_r: its line at 1·f_r = {:.4e} {unit} over the median floor {:.4e} {unit}; on the residual {:.1}).</p>\n",
        opt.record.index,
        opt.band_lo_hz,
        opt.band_hi_hz,
        opt.mesh_order_lo,
        opt.mesh_order_hi,
        opt.record.line,
        opt.record.floor,
        opt.residual.index
    ));
    if let Some(d) = inp.diagnosis {
        h.push_str(&format!(
            "<h2>Diagnosis</h2>\n<p><b>{}</b></p>\n",
            esc(&d.summary)
        ));
        if !d.tried.is_empty() {
            h.push_str("<table><tr><th class=l>effect</th><th>rel error after</th><th>ΔBIC</th><th class=l>evidence</th></tr>\n");
            for s in &d.tried {
                h.push_str(&format!(
                    "<tr><td class=l>{}</td><td>{}</td><td>{:.1}</td><td class=l>{}</td></tr>\n",
                    esc(&s.effect),
                    pct(s.rel_error_after),
                    s.delta_bic,
                    esc(&s.evidence)
                ));
            }
            h.push_str("</table>\n");
        }
        if !d.unexplained.is_empty() {
            h.push_str("<p>Unexplained residual lines:</p><table><tr><th class=l>line</th><th>Hz</th><th>order of f_r</th><th>order of f_z</th><th>amplitude</th></tr>\n");
            for u in d.unexplained.iter().take(30) {
                h.push_str(&format!(
                    "<tr><td class=l>{}</td><td>{:.3}</td><td>{:.4}</td><td>{:.4}</td><td>{:.1}</td></tr>\n",
                    esc(&u.name),
                    u.freq_hz,
                    u.order_fr,
                    u.order_fz,
                    u.amplitude_pa
                ));
            }
            h.push_str("</table>\n");
        }
        for hint in &d.family_hints {
            h.push_str(&format!(
                "<p>model-file family for unexplained lines:</p><pre>{}</pre>\n",
                esc(hint)
            ));
        }
    }
    h.push_str(
        "<h2>Measured and model in time</h2>\n<img src=\"time.svg\" alt=\"time overlay\">\n",
    );
    h.push_str("<h2>Spectra</h2>\n<img src=\"spectrum.svg\" alt=\"spectra\">\n");
    h.push_str(
        "<h2>Residual on shaft angle</h2>\n<img src=\"fold.svg\" alt=\"folded residual\">\n",
    );
    h.push_str(&format!(
        "<h2>Error budget</h2>\n<p>Line bands are ±{:.3} Hz around each order; “× noise” is the band's residual energy over the white-noise energy expected in its bins.</p>\n<table><tr><th class=l>band</th><th>share of J</th><th>J</th><th>× noise</th></tr>\n",
        budget.line_half_width_hz
    ));
    for b in &budget.bands {
        if b.share < 1e-5 && b.band != "broadband" {
            continue;
        }
        h.push_str(&format!(
            "<tr><td class=l>{}</td><td>{}</td><td>{:.3e}</td><td>{:.2}</td></tr>\n",
            esc(&b.band),
            pct(b.share),
            b.j,
            b.over_noise
        ));
    }
    h.push_str("</table>\n<img src=\"budget.svg\" alt=\"error budget\">\n");
    h.push_str("<h2>Error ledger</h2>\n");
    if led.is_empty() {
        h.push_str("<p>(no ledger yet)</p>\n");
    } else {
        h.push_str("<p><a href=\"ledger.csv\">ledger.csv</a> · <a href=\"ledger.json\">ledger.json</a></p>\n<table><tr><th>step</th><th class=l>model</th><th>params</th><th>rel error</th><th>BIC</th><th>fit s</th><th class=l>time</th></tr>\n");
        for e in &led {
            h.push_str(&format!(
                "<tr><td>{}</td><td class=l>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.2}</td><td class=l>{}</td></tr>\n",
                e.step,
                esc(&e.model),
                e.n_params,
                pct(e.rel_error),
                e.bic,
                e.seconds,
                esc(&e.time)
            ));
        }
        h.push_str("</table>\n");
        if ledger_img {
            h.push_str("<img src=\"ledger.svg\" alt=\"error ledger\">\n");
        }
    }
    h.push_str("<h2>Parameters</h2>\n<table><tr><th class=l>name</th><th>value</th><th>std. error</th></tr>\n");
    for (k, v) in &inp.fit.result.params {
        let se = inp.fit.result.stderr.get(k).copied().unwrap_or(f64::NAN);
        h.push_str(&format!(
            "<tr><td class=l>{}</td><td>{:.6e}</td><td>{:.2e}</td></tr>\n",
            esc(k),
            v,
            se
        ));
    }
    h.push_str("</table>\n</body></html>\n");
    let index = dir.join("index.html");
    std::fs::write(&index, h)?;
    Ok(ReportSummary {
        index,
        files,
        budget,
        envelope_peak_deg: envelope_peak.map(|p| p.0),
        residual_peak_deg,
        once_per_turn: opt,
        ledger_steps: led.len(),
    })
}
