//! `clearance_gain`: the side-clearance amplitude gain g_d of the mesh harmonics (Eq. 7,
//! Eq. 12: g_d A_mH). No new lines; only g_d·A_mH is observable, so g_d needs the healthy
//! A_mH held from a reference fit.

use super::{
    set_if_free, Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec,
    ParamTable, Relaxed, SignatureFamily, SignatureKind, Target, Term,
};

#[derive(Default)]
pub struct ClearanceGain {
    i_g: usize,
    /// (order index o = m−1, a_h index) of every carrier in the model.
    a_h: Vec<(usize, usize)>,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl ClearanceGain {
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = ClearanceGain::default();
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
    /// The mesh gain g = g_d (Eq. 7).
    pub const GAIN: &'static str = "g_d";
}

impl Effect for ClearanceGain {
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        vec![("g_d", 1.2)]
    }
    fn name(&self) -> &str {
        "clearance_gain"
    }
    fn describe(&self) -> String {
        "side-clearance gain g_d scaling all mesh amplitudes (needs --reference)".into()
    }
    fn needs_reference(&self) -> Option<&'static str> {
        Some("only g_d·A_mH is observable")
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["g_d".into()]
    }
    fn stage(&self) -> u8 {
        0
    }
    fn needs_mesh(&self) -> bool {
        true
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![ParamSpec::new("g_d", "1", 0.0, 100.0, 1.0)]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.kernels.bind(p);
        self.f64.bind(p);
        self.i_g = p.idx("g_d");
        self.a_h = (1..=64)
            .filter_map(|m| p.index(&format!("a_h{m}")).map(|i| (m - 1, i)))
            .collect();
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::other(
            SignatureKind::Gain,
            (1, cfg.m as i32),
            "mesh amplitudes scaled together vs. a healthy reference",
        )]
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        // g_d·A_mH is what the carriers measure; with the reference's A_mH held, g_d is the
        // least-squares ratio (without a reference g_d and A_mH are one product: g_d kept).
        let (mut num, mut den) = (0.0, 0.0);
        for &(o, ia) in &self.a_h {
            if !fixed[ia] {
                return;
            }
            if let Some((a, _)) = r.line(&Term::Line {
                m: o as u32 + 1,
                n: 0,
            }) {
                num += a * x[ia];
                den += x[ia] * x[ia];
            }
        }
        if den > 0.0 {
            set_if_free(x, fixed, Some(self.i_g), num / den);
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(Target::Gain, None, Self::GAIN))
    }
}
