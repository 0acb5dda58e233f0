//! `rotation`: rotational harmonics Σ_n A_nL cos(n ω_L t + ψ_n), n = 1..NL (Eq. 9, Eq. 12).

use std::f64::consts::PI;

use super::{
    set_pair, Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    Relaxed, SignatureFamily, Target, Term,
};

pub struct Rotation {
    nl: usize,
    idx: Vec<(usize, usize)>,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl Rotation {
    /// Eq. 9's harmonic n (written with the order index m = n), additive.
    pub const TERM: &'static str = "a_l{m} * cos(order({m}) + psi{m})";
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = Rotation {
            nl: cfg.nl,
            idx: Vec::new(),
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
}

impl Effect for Rotation {
    fn name(&self) -> &str {
        "rotation"
    }
    fn describe(&self) -> String {
        format!(
            "rotational harmonics A_nL cos(n ω_L t + ψ_n), n = 1..{}",
            self.nl
        )
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut v = Vec::new();
        for n in 1..=self.nl {
            v.push(ParamSpec::new(
                &format!("a_l{n}"),
                "Pa",
                -1e12,
                1e12,
                1000.0 / n as f64,
            ));
            v.push(ParamSpec::angle(&format!("psi{n}")));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = (1..=self.nl)
            .map(|n| (p.idx(&format!("a_l{n}")), p.idx(&format!("psi{n}"))))
            .collect();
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
            (1, self.nl as i32),
            "rotational harmonics n f_r",
        )]
    }
    fn canonicalize_orders(&self, _p: &ParamTable, x: &mut [f64]) {
        for &(ia, ip) in &self.idx {
            if x[ia] < 0.0 {
                x[ia] = -x[ia];
                x[ip] += PI;
            }
        }
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        (1..=self.idx.len() as i32)
            .map(|n| Term::Line { m: 0, n })
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        for (n, &(ia, ip)) in self.idx.iter().enumerate() {
            if let Some((a, psi)) = r.line(&Term::Line {
                m: 0,
                n: n as i32 + 1,
            }) {
                set_pair(x, fixed, (ia, a), (ip, psi));
            }
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(
            Target::Additive,
            Some((1, self.nl)),
            Self::TERM,
        ))
    }
}
