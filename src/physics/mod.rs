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
//!   ripple" reading. Larger d_gap adds leakage conductance, which lowers the mean pressure
//!   at a fixed orifice and raises the damping conductance of the outlet volume, so the mesh
//!   harmonics *decrease*; no new lines appear. Measured on `cbw10.toml` (test
//!   `mesh_harmonics_versus_side_clearance`): A(f_z) = 75.57 / 75.38 / 74.78 / 73.17 /
//!   70.36 kPa at d = 15 / 25 / 40 / 60 / 80 µm (g_1 = 1.0026 / 1 / 0.9921 / 0.9708 / 0.9335),
//!   mean p 503 / 501 / 497 / 487 / 471 kPa; least-squares κ = −2.1e-3 (order 1), −1.6e-3,
//!   −1.2e-3 (orders 2, 3); pointwise κ drifts from −3.4e-3 (15 µm) to −2.1e-3 (80 µm), so
//!   the cubic form is approximate. The pressure-driven leakage is exactly cubic in d_gap
//!   (slope 3.000), but Eq. 5's Couette term (∝ d) is 96 % of the clearance leakage at 10 µm
//!   and 19 % at 100 µm at 0.5 MPa, so the total clearance leakage has slope 1.69.
//! * K_m frequency shift (Eq. 4, 2π m √K_m t): not supported. A broken tooth cannot change
//!   the mesh frequency of a rigid constant-speed pump; everything it does repeats once per
//!   revolution, so all energy stays on the lines k f_r (off-grid DFT at f_z + f_r/2: 1e-14 of
//!   A(f_z); peak search: offset 0.000 Hz at orders 1-3). It adds the f_r harmonics and the
//!   sidebands m f_z ± k f_r (the `breakage_pulse` signature) through (1) the enlarged tip
//!   gap while the tooth is in the sealing arc (a ~200° leakage step: A(f_r) ≈ 1.6 kPa,
//!   saturated from 5 % of the addendum lost, sidebands ~50 Pa), and (2) above breakage 0.323
//!   the early end of its contact in the mesh (a flow jump during one tooth passage; contact
//!   loss above 0.610): A(f_r) 0.22 / 7.3 / 21 kPa, A(f_z − f_r) 1.7 / 8.0 / 18.5 kPa at
//!   breakage 0.5 / 0.7 / 0.9. The two contributions partly cancel at f_r near 0.5.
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
pub mod maps;
pub mod sim;
pub mod spec;
pub mod spectral;

pub use calibrate::{clearance_gain_curve, fit_kappa, GainPoint};
pub use kinematics::{
    breakage_thresholds, displacement, kinematic_flow, kinematic_flow_broken, mean_flow,
    ripple_harmonic, ripple_peak_to_peak,
};
pub use leakage::{mean_leakage, LeakCoeffs, LeakageModel};
pub use maps::{
    breakage_map, clearance_map, d_gap_from_fit, invert_d_gap, load_map, simulate_record,
    BreakageMap, ClearanceMap, MapOptions, PumpMap,
};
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
