//! `breakage_shift`: the order-dependent frequency shift of tooth breakage, 2π m √K_m t in
//! the carrier phase of Eq. 12 (Eq. 4): harmonic m moves to m (f_z + √K_m). Fitted as
//! s = √K_m ≥ 0.

use super::{
    k_m_spec, Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily, SignatureKind, Target,
};

#[derive(Default)]
pub struct BreakageShift {
    i_s: usize,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl BreakageShift {
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = BreakageShift::default();
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
    /// Phase term of carrier m, 2π m √K_m t (Eq. 4); `k_m` is read in its internal
    /// representation s = √K_m. Linear in t: the generated batch kernel reduces it in 64-bit
    /// fixed point (m s / fs cycles per sample).
    pub const PHASE: &'static str = "2 * pi * {m} * k_m * t";
}

impl Effect for BreakageShift {
    fn name(&self) -> &str {
        "breakage_shift"
    }
    fn describe(&self) -> String {
        "breakage frequency shift: mesh harmonic m at m (f_z + √K_m)".into()
    }
    fn mesh_shift_param(&self) -> Option<usize> {
        Some(self.i_s)
    }
    fn start_mesh(
        &self,
        f_r: f64,
        teeth: u32,
        f_mesh: Option<f64>,
        set: &mut super::SetPublic<'_>,
    ) -> Option<f64> {
        // s = √K_m ≥ 0 from the mesh line's offset against z f_r
        let mut s = 0.0;
        if let Some(fm) = f_mesh {
            s = (fm - teeth as f64 * f_r).max(0.0);
        }
        set("k_m", s * s);
        Some(s)
    }
    fn trial_start(&self, r: &dyn super::TrialRecord, set: &mut super::SetPublic<'_>) {
        if let Some(s0) = r.mesh_shift() {
            set("k_m", s0 * s0);
        }
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["k_m".into()]
    }
    fn stage(&self) -> u8 {
        2
    }
    fn needs_mesh(&self) -> bool {
        true
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![k_m_spec()]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.i_s = p.idx("k_m");
        self.kernels.bind(p);
        self.f64.bind(p);
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::other(
            SignatureKind::ShiftedMesh,
            (1, cfg.m as i32),
            "mesh lines displaced to m (f_z + √K_m), offset growing with m",
        )]
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(
            Target::Phase,
            Some((1, cfg.m_total())),
            Self::PHASE,
        ))
    }
}
