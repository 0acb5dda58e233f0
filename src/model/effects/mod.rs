//! The effect catalog (MODEL.md §3). Each effect is one unit: its parameters (name, unit,
//! bounds, default), its terms in p(t) and their derivatives, its spectral signature, and
//! its WGSL part. The nominal model is [`super::NOMINAL`].

mod breakage_pulse;
mod breakage_shift;
mod clearance_gain;
mod described_effect;
mod description;
mod formula;
mod generated_f64;
pub mod hints;
mod line_family;
mod mesh;
mod mesh_am;
mod mesh_fm;
mod rev_pulse;
mod rotation;
mod speed_drift;
mod speed_profile;
mod term_lines;

pub use super::shared::{order_cycles, pulse_mean};
pub(crate) use super::shared::{set_if_free, set_pair};
pub use breakage_pulse::BreakagePulse;
pub use breakage_shift::BreakageShift;
pub use clearance_gain::ClearanceGain;
pub use described_effect::{DescribedEffect, GeneratedKernels};
pub use description::{Contribution, Description, Linearity, Target};
pub use formula::FormulaEffect;
pub use generated_f64::GeneratedF64;
pub use line_family::{FamilyMember, LineFamily};
pub use mesh::Mesh;
pub use mesh_am::MeshAm;
pub use mesh_fm::MeshFm;
pub use rev_pulse::RevPulse;
pub use rotation::Rotation;
pub use speed_drift::SpeedDrift;
pub use speed_profile::{SpeedProfile, KNOTS_MAX};
/// The profile's hats and their integrals (the start's least squares).
pub mod speed_profile_fns {
    pub use super::speed_profile::{hat, hat_integral, knots};
}

pub use hints::{DiagnoseContext, ScreenAxis, SetPublic, Sideband, SidebandStart, TrialRecord};

use super::basis::{Relaxed, Term};
use super::block::{Block, BlockState, JacBlock};
use super::params::{ParamSpec, ParamTable};
use super::ModelConfig;

/// Extra shaft revolutions of an effect at each time asked: w(t) and, per parameter it
/// reads, ∂w/∂param (Block::warp_grads spreads ∂p/∂θ_rot onto them).
pub struct Warp {
    pub rev: Vec<f64>,
    pub grads: Vec<(usize, Vec<f64>)>,
}

impl Warp {
    /// A warp of one parameter.
    pub fn one(idx: usize, rev: Vec<f64>, grad: Vec<f64>) -> Warp {
        Warp {
            rev,
            grads: vec![(idx, grad)],
        }
    }
}

/// How a catalog effect is built for a configuration.
pub type NewEffect = fn(&ModelConfig) -> Box<dyn Effect>;

/// Every coded effect, in MODEL.md §3 order, then the catalog beyond Eq. 12: its public
/// name and its constructor. Adding an effect is its file (with its `mod` line above) and
/// one line here; everything else reads the effect through [`Effect`].
const ENTRIES: &[(&str, NewEffect)] = &[
    ("rotation", |c| Box::new(Rotation::new(c))),
    ("mesh", |c| Box::new(Mesh::new("mesh", 1, c.m, c))),
    ("mesh_am", |c| Box::new(MeshAm::new(c))),
    ("mesh_fm", |c| Box::new(MeshFm::new(c))),
    ("clearance_gain", |c| Box::new(ClearanceGain::new(c))),
    ("breakage_shift", |c| Box::new(BreakageShift::new(c))),
    ("breakage_pulse", |c| Box::new(BreakagePulse::new(c))),
    ("mesh_high", |c| {
        Box::new(Mesh::new("mesh_high", c.m + 1, c.m_high, c))
    }),
    ("speed_drift", |c| Box::new(SpeedDrift::new(c))),
    ("rev_pulse", |c| Box::new(RevPulse::new(c))),
    ("speed_profile", |_| Box::new(SpeedProfile::default())),
];

const N_ENTRIES: usize = ENTRIES.len();

const fn entry_names() -> [&'static str; N_ENTRIES] {
    let mut out = [""; N_ENTRIES];
    let mut i = 0;
    while i < N_ENTRIES {
        out[i] = ENTRIES[i].0;
        i += 1;
    }
    out
}

/// Every coded effect's public name, in catalog order.
pub const CATALOG: &[&str] = &entry_names();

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
    /// Extra shaft revolutions w(t) (a speed drift, a speed profile): w and ∂w/∂param for
    /// each parameter it reads ([`Warp`]).
    fn warp(&self, _x: &[f64], _t: &[f64]) -> Option<Warp> {
        None
    }
    /// Whether its warp is a speed profile that the relaxed basis of the global search does
    /// not hold (only a linear drift is there): the fit then starts the profile from the
    /// record's ridge track (fit/start.rs `profile_start`) instead of searching.
    fn is_speed_profile(&self) -> bool {
        false
    }
    /// Parameters a fit window of the record's first `t_window` seconds cannot identify
    /// (a speed profile's knots beyond it): held at their values on that window.
    fn holds_on_window(&self, _x: &[f64], _t_window: f64) -> Vec<usize> {
        Vec::new()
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

    // Hints: what the searches above the model ask of an effect instead of matching its
    // name (contexts in [`hints`]). The defaults say "nothing to add".

    /// The mesh orders (lo, hi) whose carriers it creates (`mesh`, `mesh_high`).
    fn carrier_orders(&self) -> Option<(usize, usize)> {
        None
    }
    /// The parameter (index, once bound) whose internal value s moves mesh line m to
    /// m (f_z + s) (Eq. 4, `breakage_shift`): the mesh lines' frequency for the start, the
    /// screen's (f_r, f_z) grid, diagnose's line names and sensitivity's mesh response.
    fn mesh_shift_param(&self) -> Option<usize> {
        None
    }
    /// Whether its terms make the modulation phase φ identifiable (Eq. 12's θ-modulation of
    /// the envelopes); terms that see φ only through θ − θ_x leave it degenerate with θ_x.
    fn determines_phi(&self) -> bool {
        false
    }
    /// Whether it sees φ only through θ − θ_x, θ_x an angle of its own (Eq. 8's b(θ − θ_b)):
    /// without an effect that [`Effect::determines_phi`], φ is then exactly degenerate with
    /// θ_x and `Model::new` holds it.
    fn phi_only_relative(&self) -> bool {
        false
    }
    /// Spectral start (fit/start.rs), before the lines are projected: its parameters from
    /// the shaft speed f_r, the tooth count and the spectrum's mesh line (Hz, when found).
    /// Returns the offset s (Hz) it puts on the mesh lines (f_z = z f_r + s), if any.
    fn start_mesh(
        &self,
        _f_r: f64,
        _teeth: u32,
        _f_mesh: Option<f64>,
        _set: &mut SetPublic<'_>,
    ) -> Option<f64> {
        None
    }
    /// Spectral start (fit/start.rs), after the lines: its parameters from the mesh lines'
    /// first sidebands.
    fn start_sidebands(&self, _sb: &SidebandStart, _set: &mut SetPublic<'_>) {}
    /// Directions the batch screen scans once after the start (angles whose basins do not
    /// narrow with the window).
    fn screen_axes(&self) -> Vec<ScreenAxis> {
        Vec::new()
    }
    /// Why it is only identifiable against a reference fit (None: it is on its own).
    fn needs_reference(&self) -> Option<&'static str> {
        None
    }
    /// Whether diagnose may try adding it to a model (besides `needs_mesh` and
    /// [`Effect::needs_reference`]).
    fn diagnose_eligible(&self, _ctx: &DiagnoseContext) -> bool {
        true
    }
    /// Diagnose's trial refit adding it: start values (public) the spectral start cannot
    /// give, from the record's estimates.
    fn trial_start(&self, _r: &dyn TrialRecord, _set: &mut SetPublic<'_>) {}
    /// Its once-per-revolution pulse b(θ − θ_x) of width κ_x (Eq. 8): the (angle, width)
    /// parameter names, whose basins no spectrum gives.
    fn pulse(&self) -> Option<(&'static str, &'static str)> {
        None
    }
    /// Its fault parameters, which `sensitivity` profiles by default.
    fn fault_params(&self) -> Vec<String> {
        Vec::new()
    }
    /// Its description (parameters and contributions with targets,
    /// [`Description`]): the one statement of its terms that its f64 value and
    /// derivatives, linear parameters and derivable signature are checked against (or come
    /// from). None: not written as one (line_family has family_formula.rs).
    fn description(&self, _cfg: &ModelConfig) -> Option<Description> {
        None
    }
}

/// Construct a coded effect by its public name.
pub fn effect_by_name(name: &str, cfg: &ModelConfig) -> Option<Box<dyn Effect>> {
    ENTRIES.iter().find(|e| e.0 == name).map(|e| (e.1)(cfg))
}

/// The parameter whose internal value s moves every mesh line to m (f_z + s), when an
/// effect of `effects` has one ([`Effect::mesh_shift_param`]).
pub fn mesh_shift_param(effects: &[Box<dyn Effect>]) -> Option<usize> {
    effects.iter().find_map(|e| e.mesh_shift_param())
}

/// Whether an effect of `effects` makes φ identifiable ([`Effect::determines_phi`]).
pub fn determines_phi(effects: &[Box<dyn Effect>]) -> bool {
    effects.iter().any(|e| e.determines_phi())
}

/// The shared rotation-phase parameter φ (rad).
pub(crate) fn phi_spec() -> ParamSpec {
    ParamSpec::angle("phi")
}

/// The shared breakage intensity K_m (Hz²), fitted as s = √K_m.
pub(crate) fn k_m_spec() -> ParamSpec {
    ParamSpec::new("k_m", "Hz^2", 0.0, 10.0, 0.0).squared()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// "One file plus one line": every catalog name builds by `effect_by_name` into an
    /// effect of that name, each name once, and nothing else builds.
    #[test]
    fn every_catalog_entry_builds_under_its_name() {
        let cfg = ModelConfig::default();
        for n in CATALOG {
            let e = effect_by_name(n, &cfg).unwrap_or_else(|| panic!("{n} does not build"));
            assert_eq!(e.name(), *n);
            assert!(!e.describe().is_empty(), "{n}");
        }
        let mut names = CATALOG.to_vec();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), CATALOG.len(), "a catalog name twice");
        assert_eq!(CATALOG.len(), ENTRIES.len());
        assert!(effect_by_name("no_such_effect", &cfg).is_none());
        assert!(effect_by_name("", &cfg).is_none());
    }

    /// The hints say what the searches' name matches said before (issue 11 part 3): the
    /// mesh shift only `breakage_shift`, φ from `mesh_am`/`mesh_fm`, a reference for
    /// `clearance_gain`, the φ circle and the pulse axis, the carriers of `mesh`/`mesh_high`.
    #[test]
    fn hints_name_the_effects_the_name_matches_named() {
        let cfg = ModelConfig {
            m_high: 8,
            ..ModelConfig::default()
        };
        let with = |f: &dyn Fn(&dyn Effect) -> bool| -> Vec<&str> {
            CATALOG
                .iter()
                .copied()
                .filter(|n| f(effect_by_name(n, &cfg).unwrap().as_ref()))
                .collect()
        };
        assert_eq!(
            with(&|e| e.mesh_shift_param().is_some()),
            ["breakage_shift"]
        );
        assert_eq!(with(&|e| e.determines_phi()), ["mesh_am", "mesh_fm"]);
        assert_eq!(with(&|e| e.phi_only_relative()), ["breakage_pulse"]);
        assert_eq!(with(&|e| e.needs_reference().is_some()), ["clearance_gain"]);
        assert_eq!(
            with(&|e| !e.screen_axes().is_empty()),
            ["mesh_am", "mesh_fm", "breakage_pulse"]
        );
        assert_eq!(
            with(&|e| e.carrier_orders().is_some()),
            ["mesh", "mesh_high"]
        );
        assert_eq!(
            with(&|e| e.pulse().is_some()),
            ["breakage_pulse", "rev_pulse"]
        );
        let orders = |n: &str| effect_by_name(n, &cfg).unwrap().carrier_orders();
        assert_eq!(orders("mesh"), Some((1, cfg.m)));
        assert_eq!(orders("mesh_high"), Some((cfg.m + 1, 8)));
        let pulse = effect_by_name("breakage_pulse", &cfg)
            .unwrap()
            .screen_axes();
        let ScreenAxis::Pulse { theta, kappa, amps } = &pulse[0] else {
            panic!("{pulse:?}")
        };
        assert_eq!((theta.as_str(), kappa.as_str()), ("theta_b", "kappa_b"));
        assert_eq!(amps.len(), cfg.m);
        assert_eq!(amps[0], "k_km1");
        // mesh_high is a candidate only above M and on a mesh
        let ctx = |has_mesh| DiagnoseContext {
            has_mesh,
            has_reference: false,
        };
        let high = |m_high| {
            let c = ModelConfig {
                m_high,
                ..ModelConfig::default()
            };
            effect_by_name("mesh_high", &c).unwrap()
        };
        assert!(high(cfg.m + 1).diagnose_eligible(&ctx(true)));
        assert!(!high(cfg.m + 1).diagnose_eligible(&ctx(false)));
        assert!(!high(cfg.m).diagnose_eligible(&ctx(true)));
        assert!(effect_by_name("mesh", &cfg)
            .unwrap()
            .diagnose_eligible(&ctx(false)));
    }

    /// The start hints write what fit/start.rs wrote: k_m = s², s = (f_mesh − z f_r)⁺;
    /// a_m = 2 Re w, β_m = −2 Im w / A_m (none for A_m = 0), φ.
    #[test]
    fn start_hints_write_the_sideband_and_shift_values() {
        let cfg = ModelConfig::default();
        let mut got: Vec<(String, f64)> = Vec::new();
        let s = effect_by_name("breakage_shift", &cfg).unwrap().start_mesh(
            17.5,
            cfg.teeth,
            Some(17.5 * cfg.teeth as f64 + 0.25),
            &mut |k, v| got.push((k.into(), v)),
        );
        assert_eq!(s, Some(0.25));
        assert_eq!(got, [("k_m".to_string(), 0.0625)]);
        got.clear();
        let below = effect_by_name("breakage_shift", &cfg).unwrap().start_mesh(
            17.5,
            cfg.teeth,
            Some(17.5 * cfg.teeth as f64 - 0.25),
            &mut |k, v| got.push((k.into(), v)),
        );
        assert_eq!((below, got[0].1), (Some(0.0), 0.0));
        let sb = SidebandStart {
            phi: 0.3,
            orders: vec![
                Sideband {
                    m: 1,
                    carrier: 2.0,
                    re: 0.5,
                    im: -0.25,
                },
                Sideband {
                    m: 2,
                    carrier: 0.0,
                    re: 1.0,
                    im: 1.0,
                },
            ],
        };
        let mut got: Vec<(String, f64)> = Vec::new();
        for n in ["mesh_am", "mesh_fm"] {
            effect_by_name(n, &cfg)
                .unwrap()
                .start_sidebands(&sb, &mut |k, v| got.push((k.into(), v)));
        }
        let want = [
            ("phi", 0.3),
            ("am1", 1.0),
            ("am2", 2.0),
            ("phi", 0.3),
            ("beta1", 0.25),
        ];
        let want: Vec<(String, f64)> = want.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        assert_eq!(got, want);
    }
}
