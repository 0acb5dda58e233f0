//! Physics: a lumped-parameter external-gear-pump simulator (the chain of Eqs. 1, 2, 3, 5, 6),
//! producing physically generated outlet-pressure records and the physical-to-spectral
//! mapping (Eq. 7's g_d). Modules: `spec` (pump file, geometry), `kinematics` (Manring &
//! Kasaragadda flow), `leakage` (Couette–Poiseuille paths), `sim` (outlet volume + orifice,
//! RK4), `spectral` (single-line DFT), `calibrate` (g_d and κ from the simulator).
//!
//! # What this physics supports of Eq. 12 (honest scope)
//!
//! * Mesh harmonics A_mH: yes — the kinematic ripple (∝ 1/m² in flow) filtered by the outlet
//!   volume (first-order, corner f_c = B G /(2π V)), so pressure harmonics fall faster.
//! * g_d (side clearance): only weakly, and with the opposite sign to a "leakage adds
//!   ripple" reading. Larger d_gap adds d³ leakage conductance, which lowers the mean
//!   pressure at a fixed orifice and raises the damping conductance of the outlet volume, so
//!   the mesh harmonics *decrease*: κ < 0 and small (see `calibrate`, tests `physics_sim`).
//!   No new lines appear. The d³ law holds for the leakage itself (slope 3 over a decade).
//! * K_m frequency shift (Eq. 4, 2π m √K_m t): not supported. A broken tooth cannot change
//!   the mesh frequency of a rigid constant-speed pump; everything it does repeats once per
//!   revolution, so all energy stays on the lines k f_r. It adds the f_r harmonics and the
//!   sidebands m f_z ± k f_r (the `breakage_pulse` signature: AM/PM by a once-per-turn
//!   pattern), through (1) the enlarged tip gap while the tooth is in the sealing arc (a
//!   ~half-revolution leakage step) and (2), above a threshold breakage, the early end of
//!   its contact in the mesh (a flow jump of one tooth passage).
//! * a_m, β_m (rotational AM/FM): with identical teeth and constant speed there is no
//!   rotational modulation in the healthy pump (its lines are m f_z only); the simulator
//!   does not model eccentricity, speed ripple or tooth-to-tooth errors.
//!
//! Not modelled: tooth-space pressures as separate control volumes (the sealing chain is
//! quasi-static), trapped-volume pressure (ideal relief), line dynamics/resonance,
//! cavitation, speed variation.

pub mod calibrate;
pub mod kinematics;
pub mod leakage;
pub mod sim;
pub mod spec;
pub mod spectral;

pub use calibrate::{clearance_gain_curve, fit_kappa, GainPoint};
pub use kinematics::{
    breakage_thresholds, displacement, kinematic_flow, kinematic_flow_broken, mean_flow, ripple_harmonic,
    ripple_peak_to_peak,
};
pub use leakage::{leakage_at, mean_leakage, LeakCoeffs, LeakageModel};
pub use sim::{simulate, SimOptions, SimResult};
pub use spec::{GearGeometry, PumpSpec};
pub use spectral::{tone, tone_amplitude};

/// Errors of the physics module (each message one line).
#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    #[error("cannot read pump file {path}: {msg}")]
    Io { path: String, msg: String },
    #[error("cannot parse pump file {path}: {msg}")]
    Parse { path: String, msg: String },
    #[error("invalid pump spec: {0}")]
    Invalid(String),
    #[error("invalid simulation options: {0}")]
    BadOptions(String),
    #[error("simulation unstable: {0}")]
    Unstable(String),
}
