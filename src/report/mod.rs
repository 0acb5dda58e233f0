//! `compare` / `--report DIR`: where the model fails, as a directory that opens without a
//! server: `index.html` (one file: the interactive spectrum's library and data inlined) with
//! the static SVG figures beside it (for papers) and `report.json`.
//!
//! The report is a list of sections ([`SECTIONS`]); each is one file that computes what it
//! shows, draws its static figure and returns its HTML fragment:
//! - [`summary`]: record, model, error against the noise floor, once-per-turn index, diagnosis;
//! - [`time`]: `time.svg`, measured and model over a few revolutions, and the residual;
//! - [`spectrum`]: `spectrum.svg` and the zoomable spectrum (measured / model / residual,
//!   the lines of each effect and the unexplained lines marked by their orders);
//! - [`fold`]: `fold.svg`, the residual and its mesh-demodulated envelope folded on shaft
//!   angle (rad) with θ_b and the fitted model's envelope drawn over it;
//! - [`budget`]: `budget.svg` + table, the error budget by band and the effects whose lines
//!   fall in each band;
//! - [`train_budget`]: with a gear train, `train_budget.svg` + the tables of the energy by
//!   shaft and by mesh (model parts and residual);
//! - [`ledger`]: `ledger.svg` + table, the error ledger (`ledger.json`/`ledger.csv`,
//!   appended by [`append_ledger`] on every fit);
//! - [`params`]: the fitted parameters with their units.
//!
//! A new panel is one file with a `section` function plus one entry in [`SECTIONS`].

pub mod budget;
mod context;
mod fold;
pub mod grid;
mod html;
pub mod ledger;
mod params;
mod plot;
mod spectrum;
mod summary;
mod time;
pub mod train_budget;
mod train_section;
pub mod tsa;
pub mod turn;
mod units;

use std::path::{Path, PathBuf};

use serde::Serialize;

pub use budget::{error_budget, BudgetBand, ErrorBudget};
pub use ledger::{append_ledger, read_ledger, write_ledger, LedgerEntry};
pub use train_budget::train_budget;
pub use turn::{once_per_turn, shaft_indices, OncePerTurn, TurnIndex, TURN_BAND_HZ};

use crate::diagnose::Diagnosis;
use crate::fit::driver::FitOutcome;
use crate::model::{ModelConfig, ModelError};
use context::Ctx;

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
    /// With a gear train: the error budget by shaft and by mesh.
    pub train_budget: Option<crate::fit::result::TrainBudget>,
    /// Steps in the record's error ledger (the report's ledger table and curve).
    pub ledger_steps: usize,
}

/// What sections hand back besides their HTML.
#[derive(Default)]
pub(crate) struct Out {
    pub files: Vec<PathBuf>,
    pub envelope_peak_deg: Option<f64>,
    pub residual_peak_deg: Option<f64>,
}

/// A section: draws its figures into the report directory, records them in `Out`, and
/// returns its HTML fragment.
pub(crate) type Section = fn(&Ctx, &Path, &mut Out) -> Result<String, ReportError>;

/// The report's sections, in page order.
pub(crate) const SECTIONS: &[(&str, Section)] = &[
    ("summary", summary::section),
    ("time", time::section),
    ("spectrum", spectrum::section),
    ("fold", fold::section),
    ("budget", budget::section),
    ("train_budget", train_section::section),
    ("ledger", ledger::section),
    ("params", params::section),
];

/// Write the report into `dir` (created if needed). The ledger shown is the one already in
/// `dir` (append the fit with [`append_ledger`] first).
pub fn write_report(dir: &Path, inp: &ReportInput) -> Result<ReportSummary, ReportError> {
    std::fs::create_dir_all(dir)?;
    let ctx = Ctx::new(dir, inp)?;
    let mut out = Out::default();
    let mut body = String::new();
    for (name, section) in SECTIONS {
        let frag = section(&ctx, dir, &mut out)?;
        if frag.is_empty() {
            continue; // a section with nothing to show (the train's budget without a train)
        }
        body.push_str(&format!("<section id=\"{name}\">\n{frag}</section>\n"));
    }

    #[derive(Serialize)]
    struct Json<'a> {
        record: &'a str,
        model: Vec<String>,
        rel_error: f64,
        noise_floor_rel: f64,
        budget: &'a ErrorBudget,
        once_per_turn: &'a OncePerTurn,
        #[serde(skip_serializing_if = "Option::is_none")]
        train_budget: Option<&'a crate::fit::result::TrainBudget>,
        diagnosis: Option<&'a Diagnosis>,
    }
    let js = Json {
        record: inp.record,
        model: ctx.model.effect_names(),
        rel_error: ctx.budget.rel_error,
        noise_floor_rel: ctx.budget.noise_floor_rel,
        budget: &ctx.budget,
        once_per_turn: &ctx.turn,
        train_budget: ctx.train_budget.as_ref(),
        diagnosis: inp.diagnosis,
    };
    let f = dir.join("report.json");
    std::fs::write(&f, serde_json::to_string_pretty(&js).unwrap_or_default())?;
    out.files.push(f);

    let index = dir.join("index.html");
    std::fs::write(&index, html::page(inp.record, &body))?;
    Ok(ReportSummary {
        index,
        files: out.files,
        budget: ctx.budget.clone(),
        envelope_peak_deg: out.envelope_peak_deg,
        residual_peak_deg: out.residual_peak_deg,
        once_per_turn: ctx.turn,
        train_budget: ctx.train_budget.clone(),
        ledger_steps: ctx.ledger.len(),
    })
}
