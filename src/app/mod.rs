//! App: the workflows the CLI runs (load → model → fit → outputs), kept in the library so
//! that the binary is only argument parsing and printing, and tests and the Python binding
//! drive the same code. Each workflow returns data; progress and notes go to the
//! [`Obs`](crate::observe::Obs) observer the caller passes; errors are [`crate::Error`].
//!
//! - [`checks`]: the refusals every command makes before work (orders, length, paths, axes);
//! - [`fitting`]: the [`FitRequest`], one record's fit, many records in parallel, fit JSON;
//! - [`synthesize`], [`grid`], [`sensitivity`], [`walk`]: one workflow each;
//! - [`maps`]: a pump's clearance and breakage maps built and written;
//! - [`report`]: a fit's report and diagnosis.

pub mod checks;
pub mod fitting;
pub mod grid;
pub mod maps;
pub mod report;
pub mod sensitivity;
pub mod synthesize;
pub mod walk;

pub use crate::error::{bad_input, Error, Result};
pub use checks::*;
pub use fitting::*;
pub use grid::*;
pub use maps::*;
pub use report::*;
pub use sensitivity::*;
pub use synthesize::*;
pub use walk::*;

/// Highest order accepted for `--nl`, `--m` and `--m-high` (each order adds parameters).
pub const MAX_ORDER: usize = 64;
/// A fit needs at least this many samples per free parameter.
pub const MIN_SAMPLES_PER_PARAM: usize = 4;
/// A record must cover at least this many shaft revolutions at the nominal speed.
pub const MIN_REVOLUTIONS: f64 = 2.0;
/// Most grid cells (`--vary` counts multiplied).
pub const MAX_GRID_CELLS: usize = 10_000_000;
/// Most points of a sensitivity profile.
pub const MAX_PROFILE_POINTS: usize = 1001;
/// Most grid axes.
pub const MAX_GRID_AXES: usize = 8;
