//! The effect catalog (MODEL.md §3). Each effect is one unit: its parameters (name, unit,
//! bounds, default), its terms in p(t) and their derivatives, its spectral signature, and
//! its WGSL part. The nominal model is `rotation + mesh`.

mod breakage_pulse;
mod breakage_shift;
mod clearance_gain;
mod formula;
mod line_family;
mod mesh;
mod mesh_am;
mod mesh_fm;
mod rev_pulse;
mod rotation;
mod speed_drift;

pub use super::shared::{order_cycles, pulse_mean};
pub(crate) use super::shared::{set_if_free, set_pair};
pub use breakage_pulse::BreakagePulse;
pub use breakage_shift::BreakageShift;
pub use clearance_gain::ClearanceGain;
pub use formula::{Contribution, DescribedEffect, Description, FormulaEffect, Linearity, Target};
pub use line_family::{FamilyMember, LineFamily};
pub use mesh::Mesh;
pub use mesh_am::MeshAm;
pub use mesh_fm::MeshFm;
pub use rev_pulse::RevPulse;
pub use rotation::Rotation;
pub use speed_drift::SpeedDrift;

use super::basis::{Relaxed, Term};
use super::block::{Block, BlockState, JacBlock};
use super::params::{ParamSpec, ParamTable};
use super::ModelConfig;

/// Every coded effect, in MODEL.md §3 order, then the catalog beyond Eq. 12.
pub const CATALOG: &[&str] = &[
    "rotation",
    "mesh",
    "mesh_am",
    "mesh_fm",
    "clearance_gain",
    "breakage_shift",
    "breakage_pulse",
    "mesh_high",
    "speed_drift",
    "rev_pulse",
];

/// Where an effect's lines fall: frequencies m·f_z + k·f_r for m in m_lo..=m_hi and
/// k in k_lo..=k_hi (m = 0: rotational orders), or a non-line signature.
#[derive(Debug, Clone, PartialEq)]
pub struct SignatureFamily {
    pub kind: SignatureKind,
    pub m_lo: i32,
    pub m_hi: i32,
    pub k_lo: i32,
    pub k_hi: i32,
    pub note: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignatureKind {
    /// New lines at m f_z + k f_r.
    Lines,
    /// Existing mesh lines displaced (to m(f_z + √K_m)): residual pairs around m f_z.
    ShiftedMesh,
    /// Mesh lines smeared (high orders more): residual skirts around the lines.
    Smear,
    /// No new lines: amplitudes scaled against a reference.
    Gain,
}

impl SignatureFamily {
    pub fn lines(m: (i32, i32), k: (i32, i32), note: &str) -> Self {
        SignatureFamily {
            kind: SignatureKind::Lines,
            m_lo: m.0,
            m_hi: m.1,
            k_lo: k.0,
            k_hi: k.1,
            note: note.into(),
        }
    }
    pub fn other(kind: SignatureKind, m: (i32, i32), note: &str) -> Self {
        SignatureFamily {
            kind,
            m_lo: m.0,
            m_hi: m.1,
            k_lo: 0,
            k_hi: 0,
            note: note.into(),
        }
    }
}

/// One unit of the model. All methods see the parameter vector in the internal
/// representation (see [`ParamSpec::transform`]).
pub trait Effect: Send + Sync {
    fn name(&self) -> &str;
    /// One line for `--help`/reports.
    fn describe(&self) -> String;
    /// Evaluation stage: 0 sets the mesh gain, 1 creates carriers, 2 modulates them, 3 additive.
    fn stage(&self) -> u8 {
        3
    }
    /// Whether the effect modulates the mesh carriers (needs `mesh` in the model).
    fn needs_mesh(&self) -> bool {
        false
    }
    /// Parameters this effect declares (shared ones such as `phi` may repeat across effects).
    fn params(&self, cfg: &ModelConfig) -> Vec<ParamSpec>;
    /// Resolve parameter indices once the model's table is complete.
    fn bind(&mut self, p: &ParamTable);
    /// Add the effect's terms to the block accumulators.
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState);
    /// Add ∂p/∂x for its parameters (and its ∂p/∂θ parts) after the block was evaluated.
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock);
    /// Extra shaft revolutions w(t) (speed drift): returns (param index, w, ∂w/∂param).
    fn warp(&self, _x: &[f64], _t: &[f64]) -> Option<(usize, Vec<f64>, Vec<f64>)> {
        None
    }
    /// Where its lines fall.
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily>;
    /// Per-order sign canonicalisation (amplitude ≥ 0 with its phase + π).
    fn canonicalize_orders(&self, _p: &ParamTable, _x: &mut [f64]) {}
    /// Its part of the batch evaluator: host packing of one candidate's parameters, WGSL
    /// snippets and CPU tile kernels (`crate::model::kernel::part`); None: not batch-evaluable.
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        None
    }
    /// Its terms of the relaxed linear basis (MODEL.md §5, [`super::basis`]): the columns
    /// its linear parameters multiply once its nonlinear ones are given.
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        Vec::new()
    }
    /// Read its parameters back from solved basis coefficients (only those not `fixed`).
    fn from_relaxed(&self, _r: &Relaxed, _x: &mut [f64], _fixed: &[bool]) {}
    /// Whether its terms change under the φ → φ + π symmetry of [`crate::model::Model::canonicalize`]
    /// (a formula in `theta`): then the model is not flipped.
    fn breaks_phi_symmetry(&self) -> bool {
        false
    }
    /// Values (public) its parameters take in the batch tests and benches where the preset
    /// and the defaults leave them inactive (the testkit in `batch/testkit.rs`).
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
    /// Its description (parameters and contributions with targets,
    /// [`formula::Description`]): the one statement of its terms that its f64 value and
    /// derivatives, linear parameters and derivable signature are checked against (or come
    /// from). None: not written as one (line_family has family_formula.rs).
    fn description(&self, _cfg: &ModelConfig) -> Option<Description> {
        None
    }
}

/// Construct a coded effect by its public name.
pub fn effect_by_name(name: &str, cfg: &ModelConfig) -> Option<Box<dyn Effect>> {
    Some(match name {
        "rotation" => Box::new(Rotation::new(cfg.nl)),
        "mesh" => Box::new(Mesh::new("mesh", 1, cfg.m, cfg.teeth)),
        "mesh_high" => Box::new(Mesh::new("mesh_high", cfg.m + 1, cfg.m_high, cfg.teeth)),
        "mesh_am" => Box::new(MeshAm::new(cfg.m)),
        "mesh_fm" => Box::new(MeshFm::new(cfg.m)),
        "clearance_gain" => Box::new(ClearanceGain::default()),
        "breakage_shift" => Box::new(BreakageShift::default()),
        "breakage_pulse" => Box::new(BreakagePulse::new(cfg.m)),
        "speed_drift" => Box::new(SpeedDrift::default()),
        "rev_pulse" => Box::new(RevPulse::new(cfg)),
        _ => return None,
    })
}

/// The shared rotation-phase parameter φ (rad).
pub(crate) fn phi_spec() -> ParamSpec {
    ParamSpec::angle("phi")
}

/// The shared breakage intensity K_m (Hz²), fitted as s = √K_m.
pub(crate) fn k_m_spec() -> ParamSpec {
    ParamSpec::new("k_m", "Hz^2", 0.0, 10.0, 0.0).squared()
}
