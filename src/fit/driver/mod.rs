//! The fit of one record: start from the spectrum, Levenberg–Marquardt over growing windows
//! (0.1 s → 0.4 → 1.6 → 6.4 → all: the error surface in f_r narrows as 1/T, so each window's
//! optimum is inside the next one's basin), multi-start over the breakage-pulse angle,
//! standard errors from the final Jacobian, canonical form.
//!
//! A pipeline of named stages, each a type with its input and its output:
//!
//! ```text
//! record, options ─▶ SpectralStart ─▶ Search ──────▶ Windows ───────▶ Pick ───────▶ Finish ─▶ FitOutcome
//!                    (spectral.rs)    (search.rs)     (windows.rs)     (pick.rs)     (finish.rs)
//!                    start x, alt     LM paths: the   each path's LM   best path,    full-rate J,
//!                    start, notes     plain one and   over growing     iterations,   bounds look,
//!                                     the global      windows; each    notes         SEs, result
//!                                     search's basins window's starts
//!                                                     race (race.rs)
//! ```
//!
//! The windows run the paths in lockstep (lockstep.rs); a path's state between windows is
//! paths.rs's `PathRun`; a parameter at a bound is looked inside of in bounds.rs.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::model::Model;

mod bounds;
mod finish;
mod lockstep;
mod paths;
mod pick;
mod race;
mod search;
mod spectral;
mod windows;

use finish::Finish;
use pick::Pick;
use search::Search;
use spectral::SpectralStart;
use windows::Windows;

/// What every stage reads: the record's samples, its sampling rate and the fit's options.
#[derive(Clone, Copy)]
struct Rec<'a> {
    y: &'a [f64],
    fs: f64,
    opts: &'a FitOptions,
}

/// Options of a fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Nominal shaft speed, Hz (a hint refined from the data).
    pub f_r_hint: f64,
    /// The hint is a tachometer measurement.
    pub tach: bool,
    /// Healthy reference: its mesh amplitudes a_h{m} are held (identifies g_d).
    pub reference: Option<BTreeMap<String, f64>>,
    /// Parameters held at given public values.
    pub hold: BTreeMap<String, f64>,
    /// Start from these public values instead of the spectrum (a previous fit).
    pub from: Option<BTreeMap<String, f64>>,
    /// Window lengths in seconds before the full record.
    pub windows: Vec<f64>,
    pub max_iter: usize,
    /// Where the fit reports its windows and its end (default: nowhere).
    pub obs: crate::observe::Obs,
    /// Batch screen before each window ([`super::screen`]) on this backend; None: no screen.
    pub screen: Option<crate::backend::SharedBatch>,
    /// Global search over the nonlinear parameters before LM ([`super::global`]).
    pub global: bool,
    /// Shaft-speed range the global search covers, Hz; default the hint ± 10 %.
    pub f_r_range: Option<(f64, f64)>,
    /// Run the long LM windows on the decimated record ([`super::decimate`]); false: every
    /// window at the full rate.
    pub decimate: bool,
    /// A tachometer's revolution start times (s, records' `TachSpeed::rev_times`): a
    /// speed profile starts from them ([`super::start::profile_start`]).
    pub tach_revs: Option<Vec<f64>>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            f_r_hint: 17.5,
            tach: false,
            reference: None,
            hold: BTreeMap::new(),
            from: None,
            windows: vec![0.1, 0.4, 1.6, 6.4],
            max_iter: 200,
            obs: Default::default(),
            screen: None,
            global: true,
            f_r_range: None,
            decimate: true,
            tach_revs: None,
        }
    }
}

pub use super::result::{bic, FitOutcome, FitResult, GlobalInfo, FIT_SCHEMA_VERSION};

/// Fit `model` to the samples `y` (f_s `fs`): the stages in order.
pub fn fit_samples(model: &mut Model, y: &[f64], fs: f64, opts: &FitOptions) -> FitOutcome {
    let t0 = Instant::now();
    let rec = Rec { y, fs, opts };
    let start = SpectralStart::run(model, rec);
    let model = &*model;
    let search = Search::run(model, rec, &start);
    let windows = Windows::run(model, rec, &search);
    let pick = Pick::run(model, rec, &search, &windows);
    Finish {
        start,
        search,
        windows,
        pick,
        t0,
    }
    .run(model, rec)
}

/// Relative half-width of the speed range searched around a hint.
pub const HINT_RANGE: f64 = 0.10;
/// The speed range searched around a hint: every f_r of which the hint is within
/// ±HINT_RANGE (plus 1 % margin), i.e. hint/(1 + r) … hint/(1 − r).
pub fn hint_range(hint: f64) -> (f64, f64) {
    (
        hint / (1.0 + HINT_RANGE + 0.01),
        hint / (1.0 - HINT_RANGE - 0.01),
    )
}

/// Relative half-width of the speed range searched around a previous fit's f_r when an
/// effect was added (its lines fix f_r far better; the margin covers what the new effect's
/// correlations move).
const FROM_RANGE: f64 = 0.005;
/// First-stage steps across that range (even: the previous f_r itself is a grid point).
const FROM_STEPS: usize = 8;
/// Basins whose profiled J is above the best's times this get no LM (the relaxed J is a lower
/// bound of the tied model's, so a basin this far up cannot win).
const PRUNE: f64 = 1.5;
/// Paths whose cost at the common window exceeds the best's by more than this many σ̂²
/// (σ̂² = best cost / samples there) stop there. Both paths are converged LM minima of the
/// same model on the same samples, so the excess is a log-likelihood ratio: 100 σ̂² is
/// e^-50 against the worse one, far outside what noise moves, while a ratio of costs (the
/// earlier rule, 1.5×) let a basin 30 % worse — 10⁴ σ̂² on a 1.6-s window — run LM on the
/// whole record. On a record the model does not explain, σ̂² holds the misfit too, so the
/// rule widens with it.
const PRUNE_CHI2: f64 = 100.0;
/// LM iterations of each round of a multi-start window's race ((race.rs)): after each, the
/// clearly worse unconverged starts stop. (40 in one look before the noise-scale stop and
/// the resumed rounds: the two wrong pulse basins of a 2-s breakage fit's common window ran
/// 25–37 iterations each to converge 10³ σ̂² above the right one; stopped after 10 now.)
const RACE_ITER: usize = 10;
/// Iteration limit of the plain path's windows shorter than the global search's (0.1 and
/// 0.4 s): they only carry the spectral start into the common window's basin, where LM
/// goes on. On the 0.1-s window (1.75 revolutions) a start could crawl 200 iterations along
/// a curved valley that the longer windows leave in 2–5.
const EARLY_ITER: usize = 40;
/// The LM noise-scale stop ([`crate::fit::lm::LmOptions::chi2_tol`]) on the windows before the
/// whole record: within 0.1 σ of that window's minimum, which the next window moves anyway.
const WINDOW_CHI2: f64 = 1e-2;
/// The same on the whole record (and the bound look's restarts): within 0.01 σ, so that
/// the reported values and J are the converged fit's to far below their standard errors.
const RECORD_CHI2: f64 = 1e-4;
/// Two paths on one window are at the same point when their J differ by at most this many
/// σ̂² and their f_r by at most this many of its standard errors (or the old relative
/// tolerances 1e-6 and 1e-7, whichever is wider): the noise-scale stop leaves two runs to
/// one minimum up to √WINDOW_CHI2 = 0.1 SE apart each.
const SAME_CHI2: f64 = 0.1;
const SAME_SE: f64 = 0.3;
/// A tachometer within this fraction of the fitted f_r agrees with it.
const TACH_AGREE: f64 = 0.005;
/// Lines beyond the tachometer's band overrule it only where the model leaves less than
/// this share of the record's energy unexplained (rel error on the path's last window).
const TACH_EXPLAINED: f64 = 0.5;
/// A hint further off than this is mentioned.
const HINT_NOTE: f64 = 0.02;
