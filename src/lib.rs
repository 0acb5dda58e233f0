//! pulsefit: identify gear-pump parameters from outlet-pressure records with the Eq. 12
//! model of Li, Li, Li & Mba (2026). A library crate; the `pulsefit` binary is a thin CLI.

pub mod app;
pub mod backend;
pub mod batch;
pub mod diagnose;
pub mod error;
pub mod fit;
pub mod gpu;
pub mod grid;
pub mod model;
pub mod observe;
pub mod physics;
pub mod plotting;
pub mod records;
pub mod report;
pub mod sensitivity;
pub mod spectrum;
pub mod synth;

pub use error::{Error, Result};
