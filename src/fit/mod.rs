//! Fitting: generic nonlinear least-squares solvers, kept apart from any model.

pub mod curvature;
pub mod decimate;
pub mod driver;
pub mod global;
pub mod lm;
pub mod problem;
pub mod result;
pub mod screen;
pub mod start;
