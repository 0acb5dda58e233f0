//! `speed_drift` (beyond Eq. 12): a slow linear speed drift f_r(t) = f_r + drift·t, which
//! adds drift·t²/2 shaft revolutions to θ and to every harmonic (smears high orders most).

use super::{
    Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily, SignatureKind, Target,
};

#[derive(Default)]
pub struct SpeedDrift {
    i_d: usize,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its warp, generated from its description.
    f64: super::GeneratedF64,
}

impl SpeedDrift {
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = SpeedDrift::default();
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
    /// Extra shaft revolutions drift·t²/2.
    pub const WARP: &'static str = "drift * t^2 / 2";
}

impl Effect for SpeedDrift {
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        vec![("drift", 0.004)]
    }
    fn name(&self) -> &str {
        "speed_drift"
    }
    fn describe(&self) -> String {
        "linear shaft-speed drift f_r(t) = f_r + drift·t (smears high orders)".into()
    }
    fn trial_start(&self, r: &dyn super::TrialRecord, set: &mut super::SetPublic<'_>) {
        if let Some((drift, f_r0)) = r.mesh_line_drift() {
            set("drift", drift);
            // f_r at t = 0 for f_r(t) = f_r + drift t, matching the mean speed
            set("f_r", f_r0);
        }
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["drift".into()]
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![ParamSpec::new("drift", "Hz/s", -10.0, 10.0, 0.0)]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.kernels.bind(p);
        self.f64.bind(p);
        self.i_d = p.idx("drift");
    }
    fn warp(&self, x: &[f64], t: &[f64]) -> Option<super::Warp> {
        self.f64.warp(x, t)
    }
    fn add_terms(&self, _b: &Block, _x: &[f64], _st: &mut BlockState) {}
    fn add_jacobian(&self, _b: &Block, _x: &[f64], _st: &BlockState, _jac: &mut JacBlock) {}
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::other(
            SignatureKind::Smear,
            (1, cfg.m as i32),
            "line skirts widening with order",
        )]
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(Target::Warp, None, Self::WARP))
    }
}
