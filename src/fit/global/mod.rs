//! Global identification: a coarse-to-fine search over the parameters that enter
//! nonlinearly, each candidate scored by its profiled J (linear parameters solved per
//! candidate, [`crate::batch::profile`]), so that a candidate in the right basin scores well
//! whatever the amplitudes were at the start.
//!
//! Coordinates: f_r and, with `breakage_shift`, the carrier frequency f_mesh = z f_r + √K_m
//! (nearly orthogonal in J: f_mesh moves the strong carriers, f_r the rotational lines and
//! sidebands; f_r and √K_m themselves correlate at −0.9998). Stage 0 grids the whole speed
//! range on a short window (a few revolutions) in steps of a third of a basin (1/(3 H T), H
//! the highest line order the grid coordinate moves); the pulse angle and width are then
//! gridded at the best basins; each further stage doubles the window and grids ±1 previous
//! step around each kept basin. The pulse stages and the read-back solve with the sideband
//! and pulse ties restored ([`crate::batch::tied`]); the frequency stages with the relaxed
//! basis. Then every fitted clock parameter of a model file (a ratio in `order(r)`, a
//! frequency in `clock(f)`; read off the model's Jacobian, `clock::clock_axes`) is gridded at
//! each kept basin over its stated bounds or ±2 % of its start, each candidate scored with
//! the whole model's amplitudes and phases solved in f64 (`clock::clock_profile`; the relaxed
//! basis has no clock terms, so this stage runs on the CPU whatever the backend). The kept
//! basins' coefficients are read back into model parameters (LM restores the rest of the
//! model, [`super::driver`]).
//!
//! The stages, each over the kept basins (`shaft::Kept`: each stage's input and output):
//!
//! ```text
//! Frame ─▶ shaft::grid0 ─▶ pulse::first_basin ─▶ shaft::refine_stages ─▶ pulse::every_basin
//!          (stage 0: f_r,   (θ_b, κ_b at the     (window ×2, ±1 step,    (θ_b, κ_b at every
//!           √K_m grid)       best basin)          drift options)          basin, last window)
//!   ─▶ pulse::narrow ─▶ clock::stage ─▶ basins::read_back ─▶ SearchReport
//!      (f_r by a narrow   (clock axes    (linear parameters read
//!       pulse's lines)     of a model     back, next-best pulses,
//!                          file)          best first)
//! ```

use std::time::Instant;

mod basins;
mod clock;
mod frame;
mod pulse;
mod shaft;

use frame::Frame;

use crate::model::Model;

/// What the search is given.
#[derive(Debug, Clone)]
pub struct SearchOptions {
    /// Shaft-speed range searched, Hz.
    pub f_r_lo: f64,
    pub f_r_hi: f64,
    /// Basins kept from stage to stage (and handed to LM).
    pub keep: usize,
    /// Longest window the search runs on, s (LM takes over on longer windows).
    pub t_max: f64,
    /// Batch backend of the profiled evaluations (None: the CPU path).
    pub backend: Option<crate::backend::SharedBatch>,
    /// At least this many steps across the speed range in the first stage (0: the basin
    /// width decides alone). An even count puts a point on the range's centre, which a
    /// narrow range around a previous fit's f_r needs.
    pub min_steps: usize,
    /// Where the search's trace goes (default: nowhere).
    pub obs: crate::observe::Obs,
}

impl SearchOptions {
    /// ±`rel` around a nominal speed.
    pub fn around(f_r: f64, rel: f64) -> Self {
        SearchOptions {
            f_r_lo: f_r * (1.0 - rel),
            f_r_hi: f_r * (1.0 + rel),
            keep: 3,
            t_max: 1.0,
            backend: None,
            min_steps: 0,
            obs: Default::default(),
        }
    }
}

/// Next-best pulse angles handed to LM besides the best.
const ALT_PULSES: usize = 2;

/// One basin found: internal parameters (linear ones read back from the profile), its
/// profiled J on the search's last window.
#[derive(Debug, Clone)]
pub struct Basin {
    pub x: Vec<f64>,
    pub j: f64,
}

/// The search's outcome.
#[derive(Debug, Clone, Default)]
pub struct SearchReport {
    /// Best first.
    pub basins: Vec<Basin>,
    /// Profiled candidates evaluated.
    pub candidates: usize,
    pub stages: usize,
    /// Length of the last window, s.
    pub window_s: f64,
    pub seconds: f64,
    /// Lines of the model left out of the basis (above Nyquist at the top of the range).
    pub dropped_terms: usize,
    /// Backend fallbacks.
    pub warnings: Vec<String>,
    /// Profiled J of the start `x0` itself on the last window (how the spectral start
    /// compares with the basins).
    pub start_j: f64,
    /// What the clock axes searched (one line per axis and basin) and why a parameter that
    /// looked like a clock was not searched; for the fit trace.
    pub clock_notes: Vec<String>,
}

/// Nonlinear coordinates of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    f_r: f64,
    /// f_mesh − z f_r = √K_m (0 without breakage_shift).
    s: f64,
}

/// Search `y` (f_s `fs`) for the global basin. `x0` holds held parameters and the values of
/// nonlinear parameters the search does not grid (φ, drift); it is not otherwise trusted.
/// Search `y` (f_s `fs`) for the global basin. `x0` holds held parameters and the values of
/// nonlinear parameters the search does not grid (φ, drift); it is not otherwise trusted.
pub fn global_search(
    model: &Model,
    y: &[f64],
    fs: f64,
    x0: &[f64],
    opts: &SearchOptions,
) -> SearchReport {
    let t_start = Instant::now();
    let f = Frame::new(model, y, fs, x0, opts);
    let mut report = SearchReport {
        dropped_terms: f.basis.dropped.len(),
        ..Default::default()
    };
    let (mut k, n0) = shaft::grid0(&f, &mut report.candidates);
    report.stages = 1;
    let drift = shaft::drift_options(&f, &k.kept);
    let pulses = pulse::pulses(&f);
    let alt_first = pulse::first_basin(&f, &pulses, &mut k, n0, &mut report.candidates);
    report.stages += shaft::refine_stages(&f, &mut k, drift, &mut report.candidates);
    report.window_s = k.t;
    let n = ((k.t * fs) as usize).min(y.len());
    let (alt_pulses, alt_of) = pulse::every_basin(&f, &pulses, &mut k, n, &mut report.candidates);
    report.stages += pulse::narrow(&f, &pulses, &mut k, n, &mut report.candidates);
    clock::stage(&f, &mut k, &mut report);
    let alts = basins::alternatives(&k, alt_first, alt_pulses, alt_of);
    let (basins, start_j) = basins::read_back(&f, &k, &alts, alt_of, n);
    report.start_j = start_j;
    report.basins = basins;
    report.warnings = f.warnings.into_inner().unwrap();
    report.seconds = t_start.elapsed().as_secs_f64();
    report
}
