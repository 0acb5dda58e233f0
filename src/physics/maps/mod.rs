//! Maps from the physical parameters of a pump to the spectral parameters an Eq. 12 fit
//! identifies, built by simulating the pump and *fitting* the simulated records (not by
//! reading lines off the simulator), so that a fit of a measured record can be inverted
//! with the same estimator that built the map.
//!
//! * [`simulate_record`]: one simulated record + sidecar with the physical truth.
//! * [`clearance_map`]: identified g_d (± stderr) versus d_gap; least-squares κ and d_ref of
//!   g_d(d) = 1 + κ((d/d_ref)³ − 1) (Eq. 7, MODEL.md §2); [`invert_d_gap`] inverts the
//!   tabulated map (monotone cubic Hermite, Fritsch–Carlson) inside the table and the
//!   fitted cubic form only outside it (the cubic form is poor for this physics: Eq. 5's
//!   Couette term is linear in d, so the leakage is not cubic; see `mod.rs`).
//! * [`breakage_map`]: the breakage-pulse parameters (k_km,m·K_m, θ_b, κ_b) and the K_m of
//!   `breakage_shift` versus breakage severity.
//! * [`PumpMap`] JSON ([`save_map`], [`load_map`]) and [`d_gap_from_fit`] for `fit`.

/// JSON has no NaN: written as `null`, read back as NaN.
pub(crate) mod nan_null {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

pub(crate) mod nan_null_vec {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let o: Vec<Option<f64>> = v.iter().map(|x| x.is_finite().then_some(*x)).collect();
        o.serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect())
    }
}

/// Version of the map JSON layout.
pub const MAP_FORMAT: u32 = 1;

mod breakage;
mod clearance;
mod fitting;
mod inversion;
mod io;
mod plot;
mod sidecar;

pub use breakage::*;
pub use clearance::*;
pub use fitting::*;
pub use inversion::*;
pub use io::*;
pub use plot::{plot_breakage_map, plot_clearance_map};
pub use sidecar::*;
