//! The descriptions of staged effects ([`Description`]: parameters + contributions with a
//! [`Target`] — additive, envelope or phase of carrier m, mesh gain, revolution warp — over
//! order ranges): [`Description::linearity`] says how each parameter enters,
//! [`Description::signature`] derives the lines where it can; [`super::DescribedEffect`]
//! evaluates one in f64 (value and derivatives) and its batch part is generated from it
//! ([`crate::model::kernel::described`]). Every catalog effect states its description
//! (`Effect::description`); tests/effect_descriptions.rs checks its f64 code against it,
//! tests/described_kernels.rs its hand batch kernels against the generated ones.

use std::collections::BTreeSet;

use super::term_lines::{orders, COMB_HALF_WIDTH};
use super::{ModelConfig, ParamSpec, SignatureFamily};
use crate::model::expr::{Expr, S};

/// [`super::BlockState`] (Eq. 12: p = c0 + additive + Σ_m E_m cos Φ_m, E_m carrying the gain g).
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
/// value and derivatives ([`super::DescribedEffect`]), its linear parameters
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
