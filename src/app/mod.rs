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
