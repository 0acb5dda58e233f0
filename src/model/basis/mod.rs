//! The relaxed linear basis of a model (MODEL.md §5, variable projection): given the
//! parameters that enter nonlinearly (f_r, √K_m, drift, pulse angles and widths), p(t) is
//! linear in a set of coefficients that least squares solves exactly per candidate.
//!
//! Each effect declares its terms ([`Term`], via [`super::Effect::relaxed_terms`]); the
//! basis is their union (duplicates merged: `mesh_am` and `mesh_fm` share the sidebands).
//! Every line A cos(x + ψ) is written c cos x + d sin x, so (c, d) enter linearly.
//! Relaxations (their profiled J is a lower bound of the tied model's):
//! - `mesh_am`/`mesh_fm`: a free (c, d) pair per sideband m f_z ± k f_r (k = 1 with AM,
//!   1..2 with FM): φ, a_m and β_m leave the search; they are read back from the sideband
//!   phasors and LM on the tied model restores the ties (a_m and β_m share ζ_m and φ).
//! - `breakage_pulse`: the m-th envelope's pulse coefficient as a (c, d) pair on
//!   b(θ − θ_b)·(cos, sin) of carrier m, untied from ζ_m; k_km,m = its projection on ζ_m.
//! - `clearance_gain`: the carriers are free; g_d is the least-squares ratio of the fitted
//!   carrier amplitudes to the reference's.
//!
//! Files: `layout` (the terms, their column offsets, the ties a solve restores), `columns`
//! (the columns at samples: phasor products, pulse factors), `relaxed` (the solved
//! coefficients read back into the model's parameters).

mod columns;
pub mod derive;
mod layout;
mod relaxed;

pub(crate) use columns::pulse_constants;
pub use columns::PulseFactors;
pub use layout::{Basis, ClockLine, Term, TiedOrder, Ties};
pub use relaxed::{Relaxed, SidebandOrder};
