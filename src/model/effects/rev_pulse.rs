//! `rev_pulse` (beyond Eq. 12): an additive once-per-revolution pressure pulse
//! a_rp b(θ_rot − θ_rp), b the mean-free von Mises pulse of `breakage_pulse` with width
//! κ_rp. Its lines are a comb at n f_r reaching far above NL.

//!
//! Written once as a description ([`RevPulse::TERM`], a [`FormulaEffect`]): its f64 value
//! and derivatives ([`super::GeneratedF64`]) and its linear parameter come from the
//! formula, its batch kernels are generated from it.

use super::{
    pulse_mean, set_if_free, Block, BlockState, Description, Effect, FormulaEffect, JacBlock,
    ModelConfig, ParamSpec, ParamTable, Relaxed, SignatureFamily, Target, Term,
};

pub struct RevPulse {
    f: FormulaEffect,
    i_a: usize,
    i_t: usize,
    i_k: usize,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl RevPulse {
    /// The term, in the formula language of [`crate::model::expr`].
    pub const TERM: &'static str = "a_rp * pulse(theta_rot - theta_rp, kappa_rp)";

    pub fn new(cfg: &ModelConfig) -> Self {
        let params = vec![
            ParamSpec::new("a_rp", "Pa", -1e12, 1e12, 0.0),
            ParamSpec::angle("theta_rp"),
            ParamSpec::new("kappa_rp", "1", 1.0, 400.0, 20.0),
        ];
        let f = FormulaEffect::new("rev_pulse", Self::TERM, params, &[], cfg)
            .expect("rev_pulse description");
        let mut e = RevPulse {
            f,
            i_a: 0,
            i_t: 0,
            i_k: 0,
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(Effect::description(&e, cfg), cfg);
        e
    }
    /// The description as an effect of its own (tests, benches).
    pub fn description(&self) -> &FormulaEffect {
        &self.f
    }
}

impl Effect for RevPulse {
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        vec![("a_rp", 800.0), ("theta_rp", 0.4)]
    }
    fn name(&self) -> &str {
        "rev_pulse"
    }
    fn describe(&self) -> String {
        "additive once-per-revolution pressure pulse a_rp b(θ − θ_rp) (comb at n f_r)".into()
    }
    fn trial_start(&self, r: &dyn super::TrialRecord, set: &mut super::SetPublic<'_>) {
        // a_rp from the folded residual's peak: b(0) = 1 − mean of the mean-free pulse
        if let Some((ang, peak, kappa)) = r.revolution_pulse() {
            let (mean, _) = pulse_mean(kappa);
            set("theta_rp", ang);
            set("kappa_rp", kappa);
            set("a_rp", peak / (1.0 - mean).max(0.05));
        }
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["a_rp".into()]
    }
    fn pulse(&self) -> Option<(&'static str, &'static str)> {
        Some(("theta_rp", "kappa_rp"))
    }
    fn params(&self, cfg: &ModelConfig) -> Vec<ParamSpec> {
        self.f.params(cfg)
    }
    fn bind(&mut self, p: &ParamTable) {
        self.f.bind(p);
        self.i_a = p.idx("a_rp");
        self.i_t = p.idx("theta_rp");
        self.i_k = p.idx("kappa_rp");
        self.kernels.bind(p);
        self.f64.bind(p);
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::lines(
            (0, 0),
            (1, 200),
            "comb of rotational orders n f_r far above NL",
        )]
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        vec![Term::Pulse {
            i_theta: self.i_t,
            i_kappa: self.i_k,
        }]
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        let t = Term::Pulse {
            i_theta: self.i_t,
            i_kappa: self.i_k,
        };
        if let Some(a) = r.single(&t) {
            set_if_free(x, fixed, Some(self.i_a), a);
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels
            .part(self.name(), Effect::description(self, cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(Target::Additive, None, Self::TERM))
    }
}
