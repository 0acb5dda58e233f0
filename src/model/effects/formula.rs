//! `FormulaEffect`: an additive effect written as a formula ([`crate::model::expr`]) with
//! its parameters — the catalog's descriptions and the `[[effect]]` tables of model files.
//! Value and derivatives (f64, forward mode), batch record, WGSL and CPU tile program,
//! linear parameters and spectral signature all come from the one formula.
//!
//! Also the descriptions of staged effects ([`Description`]: parameters + contributions
//! with a [`Target`] — additive, envelope or phase of carrier m, mesh gain, revolution warp —
//! over order ranges): [`DescribedEffect`] evaluates one in f64 (value and derivatives),
//! [`Description::linearity`] says how each parameter enters, [`Description::signature`]
//! derives the lines where it can, and its batch part is generated from it
//! ([`crate::model::kernel::described`]). Every catalog effect states its description
//! (`Effect::description`); tests/effect_descriptions.rs checks its f64 code against it,
//! tests/described_kernels.rs its hand batch kernels against the generated ones.

use std::collections::BTreeSet;

use super::{
    phi_spec, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily,
};
use crate::model::expr::eval::{Samples, Tape};
use crate::model::expr::{Expr, ExprError, Lowered, P, S};
use crate::model::kernel::described::{Generated, Site};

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
        // a clock's lines are off the shaft's orders: callers check `has_clock` first
        S::Num(_) | S::Param(_) | S::T | S::PulseMean(_) | S::Ratio(_) => zero(),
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
    if s.has_clock() {
        // lines at a clock's frequency are no (m, k) family of the shaft
        return out;
    }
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

// ---------------------------------------------------------------------------------------
// Descriptions of staged effects: parameters + contributions with a target.

/// Where a contribution of a [`Description`] goes: the evaluation stages of
/// [`BlockState`] (Eq. 12: p = c0 + additive + Σ_m E_m cos Φ_m, E_m carrying the gain g).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// y += term (stage 3).
    Additive,
    /// E_m += term: the envelope of carrier m.
    Envelope,
    /// Φ_m += term, rad: a phase (its θ_rot multiple reduced exactly) or a scalar offset.
    Phase,
    /// g = term: the common gain of the mesh amplitudes (stage 0), read as `gain`.
    Gain,
    /// Extra shaft revolutions w(t) added to θ_rot and so to every phase (a function of t).
    Warp,
}

/// One contribution: a target, an order range (`{m}` in the formula and in parameter
/// names is replaced by each order m of the range), and the formula.
#[derive(Debug, Clone, PartialEq)]
pub struct Contribution {
    pub target: Target,
    /// Orders m, inclusive; None: one contribution without an order.
    pub orders: Option<(usize, usize)>,
    pub formula: String,
}

/// An effect written once: its parameters and its contributions. From it come the f64
/// value and derivatives ([`DescribedEffect`]), its linear parameters
/// ([`Description::linearity`]) and, where derivable, its spectral signature.
#[derive(Debug, Clone)]
pub struct Description {
    pub params: Vec<ParamSpec>,
    pub terms: Vec<Contribution>,
    /// Its envelope/phase contributions create the carriers (mesh) instead of modulating
    /// existing ones.
    pub carrier: bool,
}

/// How a parameter enters a description (what a relaxed linear basis can do with it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Linearity {
    /// p is affine in it (jointly with the other linear ones).
    Linear,
    /// Only as the phase ψ of a cos/sin whose factor is free of it:
    /// A cos(x + ψ) = (A cos ψ) cos x − (A sin ψ) sin x, a linear pair.
    Pair,
    /// Affine inside a carrier phase: linear to first order (E cos(Φ + βu) ≈ E cos Φ − βuE sin Φ).
    FirstOrder,
    /// A pair inside a carrier phase: a linear pair to first order.
    FirstOrderPair,
    Nonlinear,
}

impl Description {
    pub fn new(params: Vec<ParamSpec>) -> Self {
        Description {
            params,
            terms: Vec::new(),
            carrier: false,
        }
    }
    /// Add a contribution.
    pub fn term(mut self, target: Target, orders: Option<(usize, usize)>, formula: &str) -> Self {
        self.terms.push(Contribution {
            target,
            orders,
            formula: formula.to_string(),
        });
        self
    }
    /// Its envelope/phase contributions create the carriers.
    pub fn carrier(mut self) -> Self {
        self.carrier = true;
        self
    }
    /// Each contribution expanded per order: (target, m (0 without an order), formula text).
    pub fn expanded(&self) -> Vec<(Target, usize, String)> {
        let mut v = Vec::new();
        for c in &self.terms {
            match c.orders {
                None => v.push((c.target, 0, c.formula.clone())),
                Some((lo, hi)) => {
                    for m in lo..=hi {
                        v.push((c.target, m, c.formula.replace("{m}", &m.to_string())));
                    }
                }
            }
        }
        v
    }
    /// Local names the formulas see: the parameters, then the mesh gain `gain`.
    fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = self.params.iter().map(|p| p.name.clone()).collect();
        n.push("gain".into());
        n
    }
    /// The checked formulas, per expanded contribution.
    pub fn exprs(&self, cfg: &ModelConfig) -> Result<Vec<(Target, usize, Expr)>, String> {
        let names = self.names();
        let mut out = Vec::new();
        for (target, m, src) in self.expanded() {
            let e = if target == Target::Phase {
                Expr::new_phase(&src, &names, cfg.teeth)
            } else {
                Expr::new(&src, &names, cfg.teeth)
            }
            .map_err(|e| format!("\"{src}\": {e}"))?;
            if e.params.len() != names.len() {
                return Err(format!("\"{src}\": uses theta: declare phi"));
            }
            match target {
                Target::Gain if e.body.depends_on_sample() => {
                    return Err(format!("\"{src}\": a gain is one value per record"))
                }
                Target::Warp if uses_rot(&e.body) || e.mult != 0 => {
                    return Err(format!("\"{src}\": a warp is a function of t only"))
                }
                _ => {}
            }
            out.push((target, m, e));
        }
        Ok(out)
    }

    /// How each parameter (in `params` order) enters: per contribution, then the
    /// parameters linear everywhere are made jointly linear greedily in declaration
    /// order (as [`Expr::linear`]). Another effect's quantities (the gain g, the carrier
    /// phases Φ_m) count as given.
    pub fn linearity(&self, cfg: &ModelConfig) -> Result<Vec<Linearity>, String> {
        let exprs = self.exprs(cfg)?;
        let np = self.params.len();
        let mut class = vec![None::<Linearity>; np];
        for (target, _, e) in &exprs {
            for (p, c) in class.iter_mut().enumerate() {
                if !e.body.reads_param(p) {
                    continue;
                }
                let one: Vec<bool> = (0..=np).map(|i| i == p).collect();
                let here = match target {
                    Target::Warp => Linearity::Nonlinear,
                    Target::Phase => match coef(&e.body, p) {
                        Some(k) if k.abs() == 1.0 => Linearity::Pair,
                        _ if e.body.degree(&one) == 1 => Linearity::FirstOrder,
                        _ if trig(&e.body, p) == Tri::Trig => Linearity::FirstOrderPair,
                        _ => Linearity::Nonlinear,
                    },
                    _ if e.body.degree(&one) == 1 => Linearity::Linear,
                    _ if trig(&e.body, p) == Tri::Trig => Linearity::Pair,
                    _ => Linearity::Nonlinear,
                };
                *c = Some(c.map_or(here, |c| c.max(here)));
            }
        }
        let mut out: Vec<Linearity> = class
            .into_iter()
            .map(|c| c.unwrap_or(Linearity::Nonlinear))
            .collect();
        // jointly affine: a product of two linear parameters leaves the later one nonlinear
        let mut set = vec![false; np + 1];
        for p in 0..np {
            if out[p] != Linearity::Linear {
                continue;
            }
            set[p] = true;
            let joint = exprs
                .iter()
                .all(|(t, _, e)| *t == Target::Phase || e.body.degree(&set) <= 1);
            if !joint {
                set[p] = false;
                out[p] = Linearity::Nonlinear;
            }
        }
        Ok(out)
    }

    /// The spectral signature derived from the formulas (lines of additive terms; lines
    /// relative to carrier m of envelope terms; a comb for a phase modulation), or None
    /// where it cannot be derived (a gain, a warp, a phase growing with raw t).
    pub fn signature(&self, cfg: &ModelConfig) -> Option<Vec<SignatureFamily>> {
        let z = cfg.teeth as i64;
        let exprs = self.exprs(cfg).ok()?;
        // (m, k, comb) of every line: frequency m f_z + k f_r
        let mut pts: BTreeSet<(i64, i64, bool)> = BTreeSet::new();
        for (target, m, e) in &exprs {
            let m = *m as i64;
            if e.body.has_clock() || e.body.any(&|x| matches!(x, S::Ratio(_))) {
                return None; // a clock's lines are off the shaft's orders
            }
            match target {
                Target::Gain | Target::Warp => return None,
                Target::Additive => {
                    for (q, comb) in orders(&e.body) {
                        if q > 0 || (q == 0 && comb) {
                            let mm = (q + z / 2) / z;
                            pts.insert((mm, q - mm * z, comb));
                        }
                    }
                }
                Target::Envelope => {
                    for (q, comb) in orders(&e.body) {
                        pts.insert((m, q, comb));
                    }
                }
                Target::Phase => {
                    if e.body.uses_t() {
                        return None;
                    }
                    let o = orders(&e.body);
                    if o.iter().all(|&(q, c)| q == 0 && !c) {
                        pts.insert((m, 0, false)); // a constant phase: the carrier itself
                    } else {
                        pts.insert((m, 0, true)); // a periodic phase modulation: Bessel comb
                    }
                }
            }
        }
        // per m, one k range (a comb widens its centre); then equal ranges over a run of m
        let mut per_m: Vec<(i64, i64, i64, bool)> = Vec::new();
        for (m, k, comb) in pts {
            let (lo, hi) = if comb {
                (k - COMB_HALF_WIDTH as i64, k + COMB_HALF_WIDTH as i64)
            } else {
                (k, k)
            };
            match per_m.last_mut() {
                Some(l) if l.0 == m => {
                    l.1 = l.1.min(lo);
                    l.2 = l.2.max(hi);
                    l.3 |= comb;
                }
                _ => per_m.push((m, lo, hi, comb)),
            }
        }
        let mut out: Vec<SignatureFamily> = Vec::new();
        for (m, lo, hi, comb) in per_m {
            if let Some(f) = out.last_mut() {
                if f.m_hi as i64 + 1 == m && f.k_lo as i64 == lo && f.k_hi as i64 == hi {
                    f.m_hi = m as i32;
                    continue;
                }
            }
            let note = if comb {
                "comb (derived from the description)"
            } else {
                "lines (derived from the description)"
            };
            out.push(SignatureFamily::lines(
                (m as i32, m as i32),
                (lo as i32, hi as i32),
                note,
            ));
        }
        Some(out)
    }
}

/// Whether `s` reads the shaft angle (a phase with a θ_rot multiple, or a ratio of it).
fn uses_rot(s: &S) -> bool {
    s.any(&|x| match x {
        S::Cos(p) | S::Sin(p) => p.mult != 0,
        S::Ratio(_) => true,
        _ => false,
    })
}

/// k when `s` = k·p + (terms free of p) with k a numeric constant.
fn coef(s: &S, p: usize) -> Option<f64> {
    if !s.reads_param(p) {
        return Some(0.0);
    }
    match s {
        S::Param(_) => Some(1.0),
        S::Neg(a) => coef(a, p).map(|k| -k),
        S::Add(a, b) => Some(coef(a, p)? + coef(b, p)?),
        S::Sub(a, b) => Some(coef(a, p)? - coef(b, p)?),
        S::Mul(a, b) => match (&**a, &**b) {
            (S::Num(v), o) | (o, S::Num(v)) => coef(o, p).map(|k| k * v),
            _ => None,
        },
        _ => None,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tri {
    /// Free of p.
    Free,
    /// C + A cos p + B sin p with A, B, C free of p.
    Trig,
    Bad,
}

fn trig(s: &S, p: usize) -> Tri {
    if !s.reads_param(p) {
        return Tri::Free;
    }
    match s {
        S::Neg(a) => trig(a, p),
        S::Add(a, b) | S::Sub(a, b) => match (trig(a, p), trig(b, p)) {
            (Tri::Bad, _) | (_, Tri::Bad) => Tri::Bad,
            _ => Tri::Trig,
        },
        S::Mul(a, b) => match (trig(a, p), trig(b, p)) {
            (Tri::Free, t) | (t, Tri::Free) => t,
            _ => Tri::Bad,
        },
        S::Div(a, b) if !b.reads_param(p) => trig(a, p),
        S::Cos(q) | S::Sin(q) => match coef(&q.off, p) {
            Some(k) if k.abs() == 1.0 => Tri::Trig,
            _ => Tri::Bad,
        },
        _ => Tri::Bad,
    }
}

struct Unit {
    target: Target,
    /// Order index o = m − 1 (envelope, phase).
    o: usize,
    tape: Tape,
}

/// The f64 value and derivatives of a [`Description`]: every contribution on the
/// forward-mode [`Tape`], its partials put through the framework's chain rule (a carrier
/// E_m cos Φ_m: ∂/∂E_m = cos Φ_m, ∂/∂Φ_m = −E_m sin Φ_m; the gain through
/// [`JacBlock::dgain`]; θ_rot through [`JacBlock::drot`], which carries the warps).
pub struct DescribedEffect {
    name: String,
    about: String,
    specs: Vec<ParamSpec>,
    units: Vec<Unit>,
    carrier: bool,
    stage: u8,
    modulates: bool,
    /// The parameters its warp reads (local indices; empty without a warp).
    warp_params: Vec<usize>,
    desc: Description,
    idx: Vec<usize>,
    /// The batch kernels generated from the description, or why they cannot be.
    kernels: Result<Generated, String>,
}

impl DescribedEffect {
    pub fn new(name: &str, desc: Description, cfg: &ModelConfig) -> Result<Self, String> {
        let exprs = desc
            .exprs(cfg)
            .map_err(|e| format!("effect '{name}': {e}"))?;
        let mut warp_params: Vec<usize> = Vec::new();
        let mut has_warp = false;
        let mut units = Vec::new();
        let sites: Vec<(Site, &Expr)> = exprs
            .iter()
            .map(|(t, m, e)| {
                let site = match t {
                    Target::Additive => Site::Additive,
                    Target::Envelope => Site::Envelope(*m),
                    Target::Phase => Site::Phase(*m),
                    Target::Gain => Site::Gain,
                    Target::Warp => Site::Warp,
                };
                (site, e)
            })
            .collect();
        let kernels = Generated::new(&sites, desc.params.len(), desc.carrier)
            .map_err(|e| format!("effect '{name}': batch kernels: {e}"));
        for (target, m, e) in &exprs {
            if *target == Target::Warp {
                let used: Vec<usize> = (0..desc.params.len())
                    .filter(|&p| e.body.reads_param(p))
                    .collect();
                if used.is_empty() || has_warp {
                    return Err(format!(
                        "effect '{name}': one warp, reading at least one parameter"
                    ));
                }
                has_warp = true;
                warp_params = used;
            }
            if matches!(target, Target::Envelope | Target::Phase) && (*m == 0 || *m > cfg.m_total())
            {
                return Err(format!(
                    "effect '{name}': carrier order {m} outside 1..={}",
                    cfg.m_total()
                ));
            }
            units.push(Unit {
                target: *target,
                o: m.saturating_sub(1),
                tape: Tape::of(e),
            });
        }
        let has = |t: Target| units.iter().any(|u| u.target == t);
        let stage = if has(Target::Gain) {
            0
        } else if desc.carrier {
            1
        } else if has(Target::Envelope) || has(Target::Phase) {
            2
        } else {
            3
        };
        let modulates =
            !desc.carrier && (has(Target::Gain) || has(Target::Envelope) || has(Target::Phase));
        let about = desc
            .terms
            .iter()
            .map(|c| {
                format!(
                    "{:?}{}: {}",
                    c.target,
                    c.orders
                        .map_or(String::new(), |(a, b)| format!("[{a}..={b}]")),
                    c.formula
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        Ok(DescribedEffect {
            name: name.to_string(),
            about,
            specs: desc.params.clone(),
            units,
            carrier: desc.carrier,
            stage,
            modulates,
            warp_params,
            idx: vec![0; desc.params.len()],
            desc,
            kernels,
        })
    }
    pub fn description(&self) -> &Description {
        &self.desc
    }
    /// The batch kernels generated from the description, or why they cannot be (the term
    /// f32 cannot evaluate accurately).
    pub fn kernels(&self) -> Result<&Generated, &str> {
        self.kernels.as_ref().map_err(|e| e.as_str())
    }
    /// Local values: the parameters, then the gain g.
    fn local(&self, x: &[f64], gain: f64) -> Vec<f64> {
        let mut v: Vec<f64> = self.idx.iter().map(|&i| x[i]).collect();
        v.push(gain);
        v
    }
    fn samples(b: &Block, n: usize) -> Samples<'_> {
        Samples {
            t: &b.t[..n],
            rot_int: &b.rot_int[..n],
            rot_cyc: &b.rot_cyc[..n],
        }
    }
    /// Whether carrier o takes this unit (a modulation of an absent carrier is nothing).
    fn on(&self, st: &BlockState, o: usize) -> bool {
        self.carrier || st.active[o]
    }
}

impl Effect for DescribedEffect {
    fn name(&self) -> &str {
        &self.name
    }
    fn describe(&self) -> String {
        self.about.clone()
    }
    fn stage(&self) -> u8 {
        self.stage
    }
    fn needs_mesh(&self) -> bool {
        self.modulates
    }
    fn carrier_orders(&self) -> Option<(usize, usize)> {
        // a description that creates the carriers (mesh) covers its contributions' orders
        if !self.carrier {
            return None;
        }
        self.desc
            .terms
            .iter()
            .filter_map(|c| c.orders)
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        self.specs.clone()
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = self.specs.iter().map(|s| p.idx(&s.name)).collect();
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let xl = self.local(x, st.gain);
        let s = Self::samples(b, b.len);
        for u in &self.units {
            match u.target {
                Target::Additive => u.tape.eval(&xl, &s, false, |i, v, _| st.y[i] += v),
                Target::Envelope | Target::Phase => {
                    if self.carrier {
                        st.active[u.o] = true;
                    } else if !st.active[u.o] {
                        continue;
                    }
                    let acc = if u.target == Target::Envelope {
                        &mut st.env[u.o]
                    } else {
                        &mut st.phase[u.o]
                    };
                    u.tape.eval(&xl, &s, false, |i, v, _| acc[i] += v);
                }
                Target::Gain => {
                    let mut g = 1.0;
                    u.tape
                        .eval(&xl, &Self::samples(b, 1), false, |_, v, _| g = v);
                    st.gain = g;
                }
                Target::Warp => {}
            }
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        let xl = self.local(x, st.gain);
        let s = Self::samples(b, b.len);
        let np = self.idx.len();
        for u in &self.units {
            // w(i): the factor of the chain rule from the unit's value to p
            let w: Box<dyn Fn(usize) -> f64> = match u.target {
                Target::Additive => Box::new(|_| 1.0),
                Target::Envelope if self.on(st, u.o) => Box::new(|i| st.cos_ph[u.o][i]),
                Target::Phase if self.on(st, u.o) => {
                    Box::new(|i| -st.env[u.o][i] * st.sin_ph[u.o][i])
                }
                Target::Gain => {
                    let mut grads = Vec::new();
                    u.tape.eval(&xl, &Self::samples(b, 1), true, |_, _, d| {
                        for (j, &dj) in d.iter().enumerate().take(np) {
                            if dj != 0.0 {
                                grads.push((self.idx[j], dj));
                            }
                        }
                    });
                    jac.gain_grads.extend(grads);
                    continue;
                }
                _ => continue,
            };
            let dgain = jac.wants_dgain();
            let deps = u.tape.out_deps();
            u.tape.eval(&xl, &s, true, |i, _, d| {
                let wi = w(i);
                for &j in deps {
                    if j < np {
                        jac.cols[self.idx[j]][i] += d[j] * wi;
                    } else if j == np {
                        if dgain {
                            jac.dgain[i] += d[np] * wi;
                        }
                    } else {
                        // θ_rot: JacBlock::finish spreads it to f_r and the warps
                        jac.drot[i] += d[np + 1] * wi;
                    }
                }
            });
        }
    }
    fn warp(&self, x: &[f64], t: &[f64]) -> Option<super::Warp> {
        if self.warp_params.is_empty() {
            return None;
        }
        let u = self.units.iter().find(|u| u.target == Target::Warp)?;
        let xl = self.local(x, 1.0);
        let zeros = vec![0.0; t.len()];
        let s = Samples {
            t,
            rot_int: &zeros,
            rot_cyc: &zeros,
        };
        let mut w = vec![0.0; t.len()];
        let mut g = vec![vec![0.0; t.len()]; self.warp_params.len()];
        u.tape.eval(&xl, &s, true, |i, v, d| {
            w[i] = v;
            for (gk, &j) in g.iter_mut().zip(&self.warp_params) {
                gk[i] = d[j];
            }
        });
        Some(super::Warp {
            rev: w,
            grads: self
                .warp_params
                .iter()
                .zip(g)
                .map(|(&j, gk)| (self.idx[j], gk))
                .collect(),
        })
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        self.desc.signature(cfg).unwrap_or_default()
    }
    /// Generated from the description ([`Generated`]); None (the batch evaluators then
    /// refuse the model, naming the effect) where a term cannot be evaluated in f32.
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.as_ref().ok().map(|g| g.part(&self.idx))
    }
}
