//! `rotation`: rotational harmonics Σ_n A_nL cos(n ω_L t + ψ_n), n = 1..NL (Eq. 9, Eq. 12).

use std::f64::consts::PI;

use super::{
    set_pair, Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    Relaxed, SignatureFamily, Target, Term,
};
use crate::model::trig;

pub struct Rotation {
    nl: usize,
    idx: Vec<(usize, usize)>,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
}

impl Rotation {
    /// Eq. 9's harmonic n (written with the order index m = n), additive.
    pub const TERM: &'static str = "a_l{m} * cos(order({m}) + psi{m})";
    pub fn new(nl: usize) -> Self {
        Rotation {
            nl,
            idx: Vec::new(),
            kernels: Default::default(),
        }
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
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let len = b.len;
        harmonics(b, self.idx.len(), |n, cn, sn| {
            let (ia, ip) = self.idx[n];
            // A cos(nθ + ψ) = (A cos ψ) cos nθ − (A sin ψ) sin nθ
            let (sp, cp) = trig::sin_cos(x[ip]);
            let (ac, as_) = (x[ia] * cp, x[ia] * sp);
            for i in 0..len {
                st.y[i] += ac * cn[i] - as_ * sn[i];
            }
        });
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        let len = b.len;
        harmonics(b, self.idx.len(), |n, cn, sn| {
            let (ia, ip) = self.idx[n];
            let order = (n + 1) as f64;
            let (sp, cp) = trig::sin_cos(x[ip]);
            let a = x[ia];
            for i in 0..len {
                // cos(nθ + ψ) and sin(nθ + ψ) by the angle sum
                let co = cp * cn[i] - sp * sn[i];
                let s = sp * cn[i] + cp * sn[i];
                jac.cols[ia][i] += co;
                jac.cols[ip][i] -= a * s;
                jac.drot[i] -= a * s * order;
            }
        });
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

/// Calls `f(n − 1, cos nθ, sin nθ)` for n = 1..=nl over the block's samples, θ the shaft angle
/// without φ: one sin_cos per sample, the higher orders by the angle-sum recurrence
/// ([`trig::powers_across`]).
fn harmonics(b: &Block, nl: usize, mut f: impl FnMut(usize, &[f64], &[f64])) {
    let (s1, c1): (Vec<f64>, Vec<f64>) = b.rot_cyc[..b.len]
        .iter()
        .map(|&u| trig::sin_cos_turns(u))
        .unzip();
    trig::powers_across(&c1, &s1, nl, |n, cn, sn| f(n - 1, cn, sn));
}
