//! Sensitivity of a fitted record: how J and each mesh harmonic respond to each fault
//! parameter around the optimum (profile curves evaluated on a batch backend), the
//! parameter correlation matrix from the Jacobian at the optimum, and each fault
//! parameter's profile likelihood ([`profile_likelihood`]: J with every other parameter
//! re-fitted, its likelihood-ratio intervals beside the Jacobian's ±SE).
//!
//! Files: `params` (the fault parameters profiled by default; names to free indices),
//! `profiles` (J and the mesh lines along each parameter, the correlation matrix),
//! `likelihood` (profile likelihoods and their intervals), `plot` (the SVG/PNG figures).

mod likelihood;
mod params;
mod plot;
mod profiles;

pub use likelihood::{profile_likelihood, LrProfile, CHI2_68, CHI2_95};
pub use params::fault_params;
pub use plot::{plot, plot_likelihood};
pub use profiles::{sensitivity, Profile, Sensitivity};
