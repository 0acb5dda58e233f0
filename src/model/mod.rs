//! Model: the Eq. 12 outlet-pressure model assembled from effects (MODEL.md §2–3).
//!
//! A [`Model`] is an ordered list of [`Effect`]s plus the parameter table they declare.
//! Everything else (CPU reference evaluation and Jacobian, GPU shader, diagnosis) reads the
//! model through the effects, so adding an effect touches one file in `effects/`.
//!
//! Evaluation works on blocks of consecutive samples ([`Block`]): the model fills the shaft
//! angle, then each effect adds its terms to the additive sum, or to the envelope E_m and
//! phase Φ_m of mesh order m; finally p = c0 + additive + Σ_m E_m cos Φ_m (Eq. 12).

pub mod basis;
pub mod block;
pub mod defs;
pub mod effects;
pub mod expr;
pub mod family_formula;
pub mod fixed;
pub mod kernel;
pub mod params;
pub mod shared;
pub mod spec;
pub mod train;
pub mod trig;

pub use block::{Block, BlockState, JacBlock};
pub use effects::{effect_by_name, Effect, SignatureFamily, CATALOG};
pub use params::{ParamSpec, ParamTable, Transform};

use std::f64::consts::PI;

/// The nominal model (Eq. 12 with K_m = 0 and d_gap = d_ref): the default model of every
/// fitting command, the walk's first fits, the synthetic presets' base, and the Python
/// package's `pulsefit.NOMINAL`. The one place the list is written; [`nominal_effects`]
/// splits it.
pub const NOMINAL: &str = "rotation,mesh,mesh_am,mesh_fm";

/// The effects of [`NOMINAL`], in order.
pub fn nominal_effects() -> Vec<&'static str> {
    NOMINAL.split(',').collect()
}

use thiserror::Error;

#[derive(Debug, Error)]
pub enum ModelError {
    #[error("unknown effect '{0}' (known: {known})", known = CATALOG.join(", "))]
    UnknownEffect(String),
    #[error("effect '{0}' listed twice")]
    Duplicate(String),
    #[error("model needs 'mesh' for effect '{0}'")]
    NeedsMesh(String),
    #[error("unknown parameter '{0}'")]
    UnknownParam(String),
    #[error("bad model: {0}")]
    Bad(String),
}

/// Orders and rig constants shared by all effects of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    /// Number of rotational harmonics NL.
    pub nl: usize,
    /// Number of mesh harmonics M.
    pub m: usize,
    /// Tooth count z (f_z = z f_r).
    pub teeth: u32,
    /// Highest mesh order of `mesh_high` (orders M+1..=m_high).
    pub m_high: usize,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            nl: 6,
            m: 6,
            teeth: 12,
            m_high: 10,
        }
    }
}

/// A model: effects in order and their parameters.
pub struct Model {
    pub config: ModelConfig,
    pub effects: Vec<Box<dyn Effect>>,
    pub params: ParamTable,
    /// Global parameter indices of the always-present base parameters.
    pub i_c0: usize,
    pub i_fr: usize,
    /// Effect names in the order the user gave them (evaluation runs by stage).
    pub spec_order: Vec<String>,
    /// The gear train the model was generated from (`[[mesh]]` tables), if any.
    pub train: Option<train::Train>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("effects", &self.effect_names())
            .field("config", &self.config)
            .finish()
    }
}

impl Model {
    /// Build from effect names (MODEL.md §3 spelling).
    pub fn new(names: &[&str], config: ModelConfig) -> Result<Model, ModelError> {
        let mut effects: Vec<Box<dyn Effect>> = Vec::new();
        for n in names {
            let n = n.trim();
            if n.is_empty() {
                continue;
            }
            if effects.iter().any(|e| e.name() == n) {
                return Err(ModelError::Duplicate(n.to_string()));
            }
            effects.push(
                effect_by_name(n, &config)
                    .ok_or_else(|| ModelError::UnknownEffect(n.to_string()))?,
            );
        }
        Self::from_effects(effects, config)
    }

    /// Build from already constructed effects (custom line families from model files).
    pub fn from_effects(
        mut effects: Vec<Box<dyn Effect>>,
        config: ModelConfig,
    ) -> Result<Model, ModelError> {
        let has_mesh = effects.iter().any(|e| e.name() == "mesh");
        for e in &effects {
            if e.needs_mesh() && !has_mesh {
                return Err(ModelError::NeedsMesh(e.name().to_string()));
            }
        }
        if config.teeth == 0 {
            return Err(ModelError::Bad("tooth count z must be ≥ 1".into()));
        }
        let spec_order = effects.iter().map(|e| e.name().to_string()).collect();
        // Effects that modulate the mesh carriers run after `mesh`; order otherwise kept.
        effects.sort_by_key(|e| e.stage());
        let mut params = ParamTable::default();
        params.declare(ParamSpec::new("c0", "Pa", -1e12, 1e12, 0.0));
        params.declare(ParamSpec::new("f_r", "Hz", 0.01, 1e5, 17.5));
        for e in &effects {
            for p in e.params(&config) {
                params.declare(p);
            }
        }
        let names: Vec<&str> = effects.iter().map(|e| e.name()).collect();
        // K_m is shared by breakage_shift and breakage_pulse; without the shift it only
        // scales k_km,m (a product), so it is held (MODEL.md §2, identifiability).
        if names.contains(&"breakage_pulse") && !names.contains(&"breakage_shift") {
            if let Some(i) = params.index("k_m") {
                params.specs[i].fixed = true;
            }
        }
        // φ seen only through θ − θ_b (the pulse without AM or FM): exactly degenerate with
        // θ_b, so it is held at its value and θ_b carries the angle (MODEL.md §2).
        let declares_phi = |e: &dyn Effect| e.params(&config).iter().any(|p| p.name == "phi");
        let phi_users: Vec<&dyn Effect> = effects
            .iter()
            .map(|e| e.as_ref())
            .filter(|e| declares_phi(*e))
            .collect();
        if !phi_users.is_empty()
            && !effects::determines_phi(&effects)
            && phi_users.iter().all(|e| e.phi_only_relative())
        {
            if let Some(i) = params.index("phi") {
                params.specs[i].fixed = true;
            }
        }
        for e in effects.iter_mut() {
            e.bind(&params);
        }
        let i_c0 = params.index("c0").unwrap();
        let i_fr = params.index("f_r").unwrap();
        Ok(Model {
            config,
            effects,
            params,
            i_c0,
            i_fr,
            spec_order,
            train: None,
        })
    }

    /// Effect names in the user's order.
    pub fn effect_names(&self) -> Vec<String> {
        self.spec_order.clone()
    }

    pub fn has(&self, name: &str) -> bool {
        self.effects.iter().any(|e| e.name() == name)
    }

    pub fn n_params(&self) -> usize {
        self.params.len()
    }

    /// Mesh frequency f_z = z f_r.
    pub fn f_z(&self, x: &[f64]) -> f64 {
        self.config.teeth as f64 * x[self.i_fr]
    }

    /// Default parameter vector (internal representation).
    /// The shaft's revolutions as a polynomial r0 + r1 t + r2 t² (f_r and the warps, which
    /// the batch path holds to degree 2): what a clock at a real ratio to the shaft follows.
    /// A speed profile is not such a polynomial: it is left out here, and the batch layout
    /// refuses a clock at a real ratio beside it (`batch::part::Layout::new`).
    pub fn rev_poly(&self, x: &[f64]) -> [f64; 3] {
        let mut r = [0.0, x[self.i_fr], 0.0];
        let t = [0.0, 1.0, 2.0];
        for e in self.effects.iter().filter(|e| !e.is_speed_profile()) {
            if let Some(w) = e.warp(x, &t) {
                let w = w.rev;
                let c2 = 0.5 * (w[2] - 2.0 * w[1] + w[0]);
                r[0] += w[0];
                r[1] += w[1] - w[0] - c2;
                r[2] += c2;
            }
        }
        r
    }
    /// The shaft's revolutions at times `t` (s), unreduced: f_r t plus every warp (drift,
    /// speed profile, a described warp), as [`Block::new`] forms them before reducing.
    /// None when no effect warps the angle (the shaft turns at f_r throughout).
    pub fn revolutions(&self, x: &[f64], t: &[f64]) -> Option<Vec<f64>> {
        let mut rev: Vec<f64> = t.iter().map(|&t| x[self.i_fr] * t).collect();
        let mut warped = false;
        for e in &self.effects {
            if let Some(w) = e.warp(x, t) {
                rev.iter_mut().zip(&w.rev).for_each(|(r, w)| *r += w);
                warped = true;
            }
        }
        warped.then_some(rev)
    }
    pub fn defaults(&self) -> Vec<f64> {
        self.params.specs.iter().map(|p| p.default).collect()
    }

    /// Evaluate p(t_k) for k in [k0, k0+out.len()).
    pub fn eval_range(&self, x: &[f64], fs: f64, k0: usize, out: &mut [f64]) {
        let mut st = BlockState::new(self.config.m_total(), out.len());
        let mut k = k0;
        for chunk in out.chunks_mut(block::BLOCK) {
            let b = Block::new(self, x, fs, k, chunk.len());
            self.eval_block(x, &b, &mut st);
            chunk.copy_from_slice(&st.y[..chunk.len()]);
            k += chunk.len();
        }
    }

    /// Evaluate the model on one block: fills `st.y` (and the mesh envelopes/phases).
    pub fn eval_block(&self, x: &[f64], b: &Block, st: &mut BlockState) {
        st.reset(b.len, x[self.i_c0]);
        for e in &self.effects {
            e.add_terms(b, x, st);
        }
        st.finish_mesh(b.len);
    }

    /// Jacobian of the model on one block (after `eval_block` on the same block).
    pub fn jacobian_block(&self, x: &[f64], b: &Block, st: &BlockState, jac: &mut JacBlock) {
        jac.reset(b.len, self.n_params());
        jac.col_mut(self.i_c0).iter_mut().for_each(|v| *v = 1.0);
        for e in &self.effects {
            e.add_jacobian(b, x, st, jac);
        }
        jac.finish(b, self.i_fr, self.params.index("phi"));
        for (i, p) in self.params.specs.iter().enumerate() {
            if p.fixed {
                jac.col_mut(i).iter_mut().for_each(|v| *v = 0.0);
            }
        }
    }

    /// First samples of `count` blocks of `len` samples spread evenly over a record of `n`
    /// (first and last block at its ends), for [`Model::jacobian_at`].
    pub fn spread_blocks(n: usize, len: usize, count: usize) -> Vec<usize> {
        let last = n.saturating_sub(len);
        let mut starts: Vec<usize> = (0..count).map(|q| last * q / (count.max(2) - 1)).collect();
        starts.dedup();
        starts
    }

    /// Model values and Jacobian columns (one per parameter, held ones zero) over blocks of
    /// `len` samples starting at each of `starts`: the small samples of the record that
    /// tests of the model's local shape read (linearity, curvature).
    pub fn jacobian_at(
        &self,
        x: &[f64],
        fs: f64,
        starts: &[usize],
        len: usize,
    ) -> (Vec<f64>, Vec<Vec<f64>>) {
        let p = self.n_params();
        let mut vals = Vec::with_capacity(starts.len() * len);
        let mut cols = vec![Vec::with_capacity(starts.len() * len); p];
        let mut st = BlockState::new(self.config.m_total(), len);
        let mut jac = JacBlock::new(p, len);
        for &k0 in starts {
            let b = Block::new(self, x, fs, k0, len);
            self.eval_block(x, &b, &mut st);
            self.jacobian_block(x, &b, &st, &mut jac);
            vals.extend_from_slice(&st.y[..len]);
            for (c, j) in cols.iter_mut().zip(&jac.cols) {
                c.extend_from_slice(&j[..len]);
            }
        }
        (vals, cols)
    }

    /// Each effect's checked formulas, in the effects' order: None for an effect without a
    /// description (or whose description does not check), whose terms no formula shows.
    pub fn formulas(&self) -> Vec<Option<Vec<expr::Expr>>> {
        self.effects
            .iter()
            .map(|e| {
                let d = e.description(&self.config)?;
                let exprs = d.exprs(&self.config).ok()?;
                Some(exprs.into_iter().map(|(_, _, ex)| ex).collect())
            })
            .collect()
    }

    /// All spectral signatures of the model's effects (for diagnosis).
    pub fn signatures(&self) -> Vec<(String, SignatureFamily)> {
        let mut v = Vec::new();
        for e in &self.effects {
            for s in e.signature(&self.config) {
                v.push((e.name().to_string(), s));
            }
        }
        v
    }

    /// Bring the parameters to the canonical form of MODEL.md §2: apply the exact symmetry
    /// (φ, a_m, β_m, θ_b) → (φ+π, −a_m, −β_m, θ_b+π) so that the largest |a_m| (else the
    /// largest |β_m|) is ≥ 0, make each harmonic amplitude ≥ 0 with its phase + π, and
    /// wrap all angles to (−π, π].
    pub fn canonicalize(&self, x: &mut [f64]) {
        for e in &self.effects {
            e.canonicalize_orders(&self.params, x);
        }
        let pick = |prefix: &str| -> Option<f64> {
            let mut best: Option<f64> = None;
            for m in 1..=self.config.m_total() {
                if let Some(i) = self.params.index(&format!("{prefix}{m}")) {
                    if !self.params.specs[i].fixed && best.is_none_or(|b| x[i].abs() > b.abs()) {
                        best = Some(x[i]);
                    }
                }
            }
            best.filter(|v| *v != 0.0)
        };
        // a formula in θ = θ_rot + φ is not invariant under the flip: keep φ as fitted
        let flip_ok = !self.effects.iter().any(|e| e.breaks_phi_symmetry());
        let lead = pick("am").or_else(|| pick("beta")).filter(|_| flip_ok);
        if let (Some(v), Some(iphi)) = (lead, self.params.index("phi")) {
            if v < 0.0 && !self.params.specs[iphi].fixed {
                x[iphi] += PI;
                for m in 1..=self.config.m_total() {
                    for pre in ["am", "beta"] {
                        if let Some(i) = self.params.index(&format!("{pre}{m}")) {
                            x[i] = -x[i];
                        }
                    }
                }
                if let Some(i) = self.params.index("theta_b") {
                    x[i] += PI;
                }
            }
        }
        for (i, p) in self.params.specs.iter().enumerate() {
            if p.unit == "rad" && p.wrap {
                x[i] = wrap_angle(x[i]);
            }
        }
    }
}

impl ModelConfig {
    /// Highest mesh order any effect may use (M, or m_high with `mesh_high`).
    pub fn m_total(&self) -> usize {
        self.m.max(self.m_high)
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

#[cfg(test)]
mod identifiability_tests {
    use super::*;

    /// The model's own identifiability rules (MODEL.md §2): without the shift K_m is held;
    /// with the pulse as φ's only user φ is held (degenerate with θ_b); AM makes φ free.
    #[test]
    fn degenerate_parameters_are_held() {
        let cfg = ModelConfig::default();
        let fixed = |effects: &[&str], name: &str| {
            let m = Model::new(effects, cfg.clone()).unwrap();
            m.params.specs[m.params.idx(name)].fixed
        };
        assert!(fixed(&["rotation", "mesh", "breakage_pulse"], "phi"));
        assert!(fixed(&["rotation", "mesh", "breakage_pulse"], "k_m"));
        assert!(!fixed(
            &["rotation", "mesh", "mesh_am", "breakage_pulse"],
            "phi"
        ));
        assert!(!fixed(
            &[
                "rotation",
                "mesh",
                "mesh_fm",
                "breakage_shift",
                "breakage_pulse"
            ],
            "phi"
        ));
        assert!(!fixed(
            &["rotation", "mesh", "breakage_shift", "breakage_pulse"],
            "k_m"
        ));
    }
}

#[cfg(test)]
mod nominal_tests {
    use super::*;

    /// The nominal list builds as a model of catalog effects, Eq. 12's healthy terms: the
    /// rotational lines, the mesh carriers and their amplitude and phase modulation.
    #[test]
    fn nominal_is_the_healthy_part_of_eq12() {
        let names = nominal_effects();
        assert_eq!(names, ["rotation", "mesh", "mesh_am", "mesh_fm"]);
        assert!(names.iter().all(|n| CATALOG.contains(n)));
        let m = Model::new(&names, ModelConfig::default()).unwrap();
        // NL = M = 6: a_l, psi (12) + a_h, zeta (12) + am (6) + beta (6) + c0, f_r, phi
        assert_eq!(m.n_params(), 39);
        assert!(m.params.index("k_m").is_none() && m.params.index("g_d").is_none());
    }
}
