//! `FormulaEffect`: an additive effect written as a formula ([`crate::model::expr`]) with
//! its parameters — the `[[effect]]` tables of model files with a `term`. Value and
//! derivatives (f64, forward mode), batch record, WGSL and CPU tile program, linear
//! parameters and spectral signature all come from the one formula.
//!
//! The descriptions of staged effects are [`super::Description`] (description.rs), evaluated
//! by [`super::DescribedEffect`] (described_effect.rs); the lines a formula falls on are in
//! term_lines.rs.

use super::term_lines::signature_of;
use super::{
    phi_spec, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily,
};
use crate::model::expr::eval::{Samples, Tape};
use crate::model::expr::{Expr, ExprError, Lowered};

pub struct FormulaEffect {
    name: String,
    about: String,
    /// Local parameters (φ last when the formula uses `theta` and does not declare it).
    specs: Vec<ParamSpec>,
    expr: Expr,
    tape: Tape,
    lowered: Lowered,
    linear: Vec<bool>,
    /// Model index of each local parameter (after `bind`).
    idx: Vec<usize>,
}

impl FormulaEffect {
    /// An effect `name` with term `formula` over `params`; `linear` overrides are checked
    /// against the detection (a parameter declared linear must be).
    pub fn new(
        name: &str,
        formula: &str,
        params: Vec<ParamSpec>,
        linear: &[(String, bool)],
        cfg: &ModelConfig,
    ) -> Result<FormulaEffect, String> {
        let names: Vec<String> = params.iter().map(|p| p.name.clone()).collect();
        let expr = Expr::new(formula, &names, cfg.teeth)
            .map_err(|e: ExprError| format!("effect '{name}': term \"{formula}\": {e}"))?;
        let mut specs = params;
        if expr.phi.is_some_and(|i| i >= specs.len()) {
            specs.push(phi_spec());
        }
        let mut lin = expr.linear();
        for (p, want) in linear {
            let i = expr.params.iter().position(|n| n == p).ok_or(format!(
                "effect '{name}': 'linear' names unknown parameter '{p}'"
            ))?;
            if *want && !lin[i] {
                return Err(format!(
                    "effect '{name}': parameter '{p}' is declared linear but the term is not affine in it (or it multiplies another linear parameter)"
                ));
            }
            lin[i] &= *want;
        }
        let tape = Tape::new(&expr.body, expr.params.len());
        let lowered = expr.lower();
        Ok(FormulaEffect {
            name: name.to_string(),
            about: format!("{name} = {formula}"),
            idx: vec![0; specs.len()],
            specs,
            expr,
            tape,
            lowered,
            linear: lin,
        })
    }

    pub fn expr(&self) -> &Expr {
        &self.expr
    }
    /// Which local parameters (in [`Expr::params`] order) enter linearly.
    pub fn linear(&self) -> &[bool] {
        &self.linear
    }
    pub fn lowered(&self) -> &Lowered {
        &self.lowered
    }
    fn local(&self, x: &[f64]) -> Vec<f64> {
        self.idx.iter().map(|&i| x[i]).collect()
    }
    fn samples<'b>(b: &'b Block) -> Samples<'b> {
        Samples {
            t: &b.t[..b.len],
            rot_int: &b.rot_int[..b.len],
            rot_cyc: &b.rot_cyc[..b.len],
        }
    }
}

impl Effect for FormulaEffect {
    fn name(&self) -> &str {
        &self.name
    }
    fn describe(&self) -> String {
        self.about.clone()
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        self.specs.clone()
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = self.specs.iter().map(|s| p.idx(&s.name)).collect();
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let xl = self.local(x);
        self.tape
            .eval(&xl, &Self::samples(b), false, |i, v, _| st.y[i] += v);
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        let xl = self.local(x);
        let np = self.idx.len();
        let deps = self.tape.out_deps();
        self.tape.eval(&xl, &Self::samples(b), true, |i, _, d| {
            for &j in deps {
                if j < np {
                    jac.cols[self.idx[j]][i] += d[j];
                } else {
                    // θ_rot = 2π·rev: JacBlock::finish spreads it to f_r and the warps
                    jac.drot[i] += d[np];
                }
            }
        });
    }
    fn breaks_phi_symmetry(&self) -> bool {
        self.expr.phi.is_some()
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        signature_of(&self.expr.body, cfg)
    }
    /// Its lines, where the formula is a sum of lines ([`crate::model::basis::derive`]).
    fn relaxed_terms(&self, _cfg: &ModelConfig, p: &ParamTable) -> Vec<crate::model::basis::Term> {
        let idx: Option<Vec<usize>> = self.specs.iter().map(|s| p.index(&s.name)).collect();
        idx.and_then(|idx| {
            crate::model::basis::derive::additive_terms(&self.expr, &self.specs, &idx)
        })
        .unwrap_or_default()
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        Some(crate::model::kernel::formula::part(
            &self.lowered,
            &self.idx,
        ))
    }
}
