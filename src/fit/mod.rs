//! Fitting: generic nonlinear least-squares solvers, kept apart from any model.

pub mod lm;
pub mod problem;
pub mod start;
pub mod driver;
