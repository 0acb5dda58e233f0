//! `FormulaEffect`: an additive effect written as a formula ([`crate::model::expr`]) with
//! its parameters — the catalog's descriptions and the `[[effect]]` tables of model files.
//! Value and derivatives (f64, forward mode), batch record, WGSL and CPU tile program,
//! linear parameters and spectral signature all come from the one formula.

use std::collections::BTreeSet;

use super::{
    phi_spec, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily,
};
use crate::model::expr::eval::{Samples, Tape};
use crate::model::expr::{Expr, ExprError, Lowered, P, S};

/// Half width (in f_r) of the comb a pulse-shaped envelope spreads around its centre line.
const COMB_HALF_WIDTH: i32 = 12;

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
        self.tape.eval(&xl, &Self::samples(b), true, |i, _, d| {
            for j in 0..np {
                jac.cols[self.idx[j]][i] += d[j];
            }
            // θ_rot = 2π·rev: JacBlock::finish spreads it to f_r and the warps
            jac.drot[i] += d[np];
        });
    }
    fn breaks_phi_symmetry(&self) -> bool {
        self.expr.phi.is_some()
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        signature_of(&self.expr.body, cfg)
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        Some(crate::model::kernel::formula::part(
            &self.lowered,
            &self.idx,
        ))
    }
}

/// Orders (multiples of f_r) a term's lines fall on: (centre, comb) — comb: the centre
/// line spread into a comb (an exponential of a periodic function, e.g. a pulse).
fn orders(s: &S) -> BTreeSet<(i64, bool)> {
    let zero = || BTreeSet::from([(0, false)]);
    let of_p = |p: &P| -> BTreeSet<(i64, bool)> {
        let mut o = BTreeSet::new();
        for (c, comb) in orders(&p.off) {
            o.insert((p.mult + c, comb));
            o.insert((-p.mult - c, comb));
        }
        o
    };
    let sumset = |a: &BTreeSet<(i64, bool)>, b: &BTreeSet<(i64, bool)>| {
        let mut o = BTreeSet::new();
        for &(x, cx) in a {
            for &(y, cy) in b {
                o.insert((x + y, cx || cy));
            }
        }
        o
    };
    match s {
        S::Num(_) | S::Param(_) | S::T | S::PulseMean(_) => zero(),
        S::Neg(a) | S::Div(a, _) | S::Sqrt(a) => orders(a),
        S::Add(a, b) | S::Sub(a, b) => orders(a).union(&orders(b)).cloned().collect(),
        S::Mul(a, b) => sumset(&orders(a), &orders(b)),
        S::Powi(a, n) => {
            let base = orders(a);
            let mut o = zero();
            for _ in 0..n.unsigned_abs().min(4) {
                o = sumset(&o, &base);
            }
            o
        }
        S::Exp(a) => {
            let o = orders(a);
            if o.iter().all(|&(c, comb)| c == 0 && !comb) {
                zero()
            } else {
                BTreeSet::from([(0, true)])
            }
        }
        S::Cos(p) | S::Sin(p) => of_p(p),
    }
}

fn signature_of(s: &S, cfg: &ModelConfig) -> Vec<SignatureFamily> {
    let z = cfg.teeth as i64;
    let mut out = Vec::new();
    for (q, comb) in orders(s) {
        if q < 0 || (q == 0 && !comb) {
            continue; // a negative order is its opposite line; order 0 is the mean
        }
        let m = (q + z / 2) / z;
        let k = (q - m * z) as i32;
        let (lo, hi) = if comb {
            (k - COMB_HALF_WIDTH, k + COMB_HALF_WIDTH)
        } else {
            (k, k)
        };
        let note = if comb {
            format!("comb around {q} f_r (m = {m})")
        } else {
            format!("line at {q} f_r")
        };
        out.push(SignatureFamily::lines(
            (m as i32, m as i32),
            (lo, hi),
            &note,
        ));
    }
    out
}
