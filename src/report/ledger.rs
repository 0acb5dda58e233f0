//! The error ledger of a record: one row per fit (model, parameter count, rel error, BIC,
//! time; a walk's steps also what they added and why, the noise floor, and on the last one
//! why the walk stopped), kept beside the report as `ledger.json` (the source) and
//! `ledger.csv`; and its report section: `ledger.svg` (error against step, each point labelled by the effect that
//! step added) and the table.

use std::path::Path;

use serde::{Deserialize, Serialize};

use plotters::prelude::*;

use super::context::Ctx;
use super::html::esc;
use super::plot::{BLUE as PBLUE, RED as PRED};
use super::{Out, ReportError};
use crate::diagnose::pct;
use crate::fit::driver::FitResult;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LedgerEntry {
    /// 1, 2, … in order of appending.
    pub step: usize,
    pub record: String,
    /// The model spec (or effect list) of the fit.
    pub model: String,
    /// Free parameters.
    pub n_params: usize,
    pub rel_error: f64,
    pub j: f64,
    pub bic: f64,
    /// Fit time, s.
    pub seconds: f64,
    /// When the entry was appended (UTC, RFC 3339).
    pub time: String,
    /// A walk's step: what it added to the previous step's model (an effect or a model
    /// file, as the diagnosis named it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub added: Option<String>,
    /// A walk's step: the diagnosis' evidence for what it added.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evidence: Option<String>,
    /// A walk's step: the diagnosis' ΔBIC of what it added (< 0: it paid for itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_bic: Option<f64>,
    /// A walk's step: the noise floor of the record (noise variance over the record's
    /// variance, the diagnosis' estimate): the best reachable rel error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_floor_rel: Option<f64>,
    /// A walk's last step: why the walk stopped there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<String>,
}

impl LedgerEntry {
    /// Entry of a fit (`step` and `time` are set by [`append_ledger`]).
    pub fn from_fit(record: &str, model: &str, fit: &FitResult) -> Self {
        LedgerEntry {
            step: 0,
            record: record.to_string(),
            model: model.to_string(),
            n_params: fit.n_free_params,
            rel_error: fit.rel_error,
            j: fit.j,
            bic: fit.bic,
            seconds: fit.seconds,
            time: String::new(),
            added: None,
            evidence: None,
            delta_bic: None,
            noise_floor_rel: None,
            stop: None,
        }
    }
}

/// The ledger in `dir` (empty when there is none yet).
pub fn read_ledger(dir: &Path) -> Result<Vec<LedgerEntry>, ReportError> {
    let p = dir.join("ledger.json");
    if !p.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&p)?;
    serde_json::from_str(&text).map_err(|e| ReportError::Ledger(format!("{}: {e}", p.display())))
}

/// Append an entry to `dir/ledger.json` and rewrite `dir/ledger.csv`; returns the ledger.
pub fn append_ledger(dir: &Path, mut entry: LedgerEntry) -> Result<Vec<LedgerEntry>, ReportError> {
    std::fs::create_dir_all(dir)?;
    let mut all = read_ledger(dir)?;
    entry.step = all.len() + 1;
    all.push(entry);
    write_ledger(dir, &mut all)?;
    Ok(all)
}

/// Write the whole ledger (`dir/ledger.json` and `dir/ledger.csv`), replacing any there:
/// a walk rewrites its ledger as each step is known (its last step's `stop` comes last).
/// Entries without a time get the current one.
pub fn write_ledger(dir: &Path, all: &mut [LedgerEntry]) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir)?;
    for e in all.iter_mut().filter(|e| e.time.is_empty()) {
        e.time = now_rfc3339();
    }
    let json =
        serde_json::to_string_pretty(&all).map_err(|e| ReportError::Ledger(e.to_string()))?;
    std::fs::write(dir.join("ledger.json"), json)?;
    // the CSV has the same columns on every row (a plain fit's walk columns are empty)
    let mut w = csv::Writer::from_path(dir.join("ledger.csv"))
        .map_err(|e| ReportError::Ledger(e.to_string()))?;
    w.write_record([
        "step",
        "record",
        "model",
        "n_params",
        "rel_error",
        "j",
        "bic",
        "seconds",
        "time",
        "added",
        "evidence",
        "delta_bic",
        "noise_floor_rel",
        "stop",
    ])
    .map_err(|e| ReportError::Ledger(e.to_string()))?;
    let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    for e in all.iter() {
        w.write_record([
            e.step.to_string(),
            e.record.clone(),
            e.model.clone(),
            e.n_params.to_string(),
            e.rel_error.to_string(),
            e.j.to_string(),
            e.bic.to_string(),
            e.seconds.to_string(),
            e.time.clone(),
            e.added.clone().unwrap_or_default(),
            e.evidence.clone().unwrap_or_default(),
            opt(e.delta_bic),
            opt(e.noise_floor_rel),
            e.stop.clone().unwrap_or_default(),
        ])
        .map_err(|e| ReportError::Ledger(e.to_string()))?;
    }
    w.flush()?;
    Ok(())
}

/// Current UTC time as RFC 3339 (seconds).
pub fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let days = secs.div_euclid(86400);
    let rem = secs.rem_euclid(86400);
    // civil from days (H. Hinnant)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// What each step changed: the effects of its model not in the previous step's
/// ("+breakage_pulse"), the first step's model itself, or "refit" when nothing was added.
pub(crate) fn step_labels(led: &[LedgerEntry]) -> Vec<String> {
    let parts = |m: &str| -> Vec<String> { m.split(',').map(|s| s.trim().to_string()).collect() };
    led.iter()
        .enumerate()
        .map(|(i, e)| {
            if i == 0 {
                return e.model.clone();
            }
            let prev = parts(&led[i - 1].model);
            let now = parts(&e.model);
            let added: Vec<String> = now.iter().filter(|p| !prev.contains(p)).cloned().collect();
            let removed: Vec<String> = prev.iter().filter(|p| !now.contains(p)).cloned().collect();
            let mut l: Vec<String> = added.iter().map(|a| format!("+{a}")).collect();
            l.extend(removed.iter().map(|r| format!("−{r}")));
            if l.is_empty() {
                "refit".into()
            } else {
                l.join(" ")
            }
        })
        .collect()
}

fn draw(
    path: &Path,
    led: &[LedgerEntry],
    labels: &[String],
    noise: f64,
) -> Result<(), ReportError> {
    let perr = |e: &dyn std::fmt::Display| ReportError::Plot(e.to_string());
    crate::plotting::register_font();
    let root = SVGBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(&e))?;
    let ys: Vec<f64> = led.iter().map(|e| 100.0 * e.rel_error.max(1e-12)).collect();
    let lo = ys
        .iter()
        .copied()
        .chain([100.0 * noise])
        .filter(|v| *v > 0.0)
        .fold(f64::MAX, f64::min);
    let hi = ys
        .iter()
        .copied()
        .chain([100.0 * noise])
        .fold(1e-12, f64::max);
    let n = led.len() as i32;
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "error ledger: relative error by model step",
            ("sans-serif", 18),
        )
        .margin(15)
        .margin_right(40)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0i32..n + 1, (lo / 4.0..hi * 2.5).log_scale())
        .map_err(|e| perr(&e))?;
    ch.configure_mesh()
        .x_desc("model step [no.]")
        .y_desc("relative error J/Σ(y−ȳ)² [%]")
        .x_labels((n + 2) as usize)
        .x_label_formatter(&|v| {
            if *v >= 1 && *v <= n {
                v.to_string()
            } else {
                String::new()
            }
        })
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| perr(&e))?;
    let pts: Vec<(i32, f64)> = ys
        .iter()
        .enumerate()
        .map(|(i, y)| (i as i32 + 1, *y))
        .collect();
    ch.draw_series(LineSeries::new(pts.clone(), PBLUE.stroke_width(2)))
        .map_err(|e| perr(&e))?
        .label("relative error")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], PBLUE.stroke_width(2)));
    ch.draw_series(pts.iter().map(|p| Circle::new(*p, 5, PBLUE.filled())))
        .map_err(|e| perr(&e))?;
    ch.draw_series(std::iter::once(PathElement::new(
        vec![(0, 100.0 * noise), (n + 1, 100.0 * noise)],
        PRED.stroke_width(2),
    )))
    .map_err(|e| perr(&e))?
    .label("noise floor (this report's record)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], PRED.stroke_width(2)));
    let style = ("sans-serif", 13).into_font().into_text_style(&root).pos(
        plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Bottom,
        ),
    );
    for (p, l) in pts.iter().zip(labels) {
        let (px, py) = ch.backend_coord(p);
        root.draw(&Text::new(l.clone(), (px, py - 9), style.clone()))
            .map_err(|e| perr(&e))?;
    }
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| perr(&e))?;
    root.present().map_err(|e| perr(&e))?;
    Ok(())
}

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let led = &c.ledger;
    let mut h = String::from("<h2>Error ledger</h2>\n");
    if led.is_empty() {
        h.push_str("<p>(no ledger yet)</p>\n");
        return Ok(h);
    }
    let labels = step_labels(led);
    let f = dir.join("ledger.svg");
    draw(&f, led, &labels, c.budget.noise_floor_rel)?;
    out.files.push(f);
    h.push_str("<p><a href=\"ledger.csv\">ledger.csv</a> · <a href=\"ledger.json\">ledger.json</a></p>\n<table id=ledger-table><tr><th>step</th><th class=l>added</th><th class=l>model</th><th>free parameters</th><th>rel error [%]</th><th>BIC [1]</th><th>fit time [s]</th><th class=l>time (UTC)</th></tr>\n");
    for (e, l) in led.iter().zip(&labels) {
        h.push_str(&format!(
            "<tr><td>{}</td><td class=l>{}</td><td class=l>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.2}</td><td class=l>{}</td></tr>\n",
            e.step,
            esc(l),
            esc(&e.model),
            e.n_params,
            pct(e.rel_error),
            e.bic,
            e.seconds,
            esc(&e.time)
        ));
    }
    h.push_str("</table>\n");
    if let Some(stop) = led.last().and_then(|e| e.stop.as_deref()) {
        h.push_str(&format!(
            "<p id=walk-stop>walk stopped: {}</p>\n",
            esc(stop)
        ));
    }
    h.push_str("<img src=\"ledger.svg\" alt=\"error ledger\">\n");
    Ok(h)
}
