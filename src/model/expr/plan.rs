//! Compiled f64 plans of checked formulas (the f64 value and Jacobian of a description,
//! array-at-a-time instead of the per-sample [`super::eval::Tape`]):
//! - a formula becomes a linear form Σ_k c_k N_k: coefficients c_k of the parameters
//!   alone ([`UProg`], evaluated once per block with forward-mode gradients, shared
//!   sub-expressions once) times sample nodes N_k — 1, the block's cos θ / sin θ, t, the
//!   shaft harmonics cos nθ_rot / sin nθ_rot, an exact carrier phase, or an array
//!   expression ([`AProg`], forward mode over whole blocks, shared across the formulas);
//! - cos(q θ_rot + o) with o of the parameters alone is split by the angle sum
//!   (c_1 = cos o, c_2 = −sin o on cos q θ_rot, sin q θ_rot), so θ's terms reuse the
//!   block's cos θ, sin θ and no sample computes a cosine.
//!
//! Derivative slots: the local values 0..nl (the parameters, then the gain g), then
//! [`Slots::theta`] (∂/∂θ, θ = θ_rot + φ) and [`Slots::rot`] (∂/∂θ_rot without φ).

use super::check::{P, S};
use super::ir::{shared_of, Ins, Own, Param, Prog};
use crate::model::trig;

/// The derivative slots of a plan with `nl` local values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slots {
    pub nl: usize,
}

impl Slots {
    pub fn theta(&self) -> usize {
        self.nl
    }
    pub fn rot(&self) -> usize {
        self.nl + 1
    }
}

/// An operation of the uniform program (its leaves the local values).
type UOp = Ins<Param>;

/// Parameter-only expressions, each once (structurally equal ones merged), with the local
/// slots each can depend on.
#[derive(Debug, Clone, Default)]
pub struct UProg {
    prog: Prog<Param>,
    nl: usize,
}

/// Values of a [`UProg`] and their gradients (row k: ∂op_k/∂local, dense over nl).
#[derive(Debug, Clone, Default)]
pub struct UVals {
    pub v: Vec<f64>,
    pub d: Vec<f64>,
    nl: usize,
}

impl UVals {
    #[inline]
    pub fn der(&self, k: usize, j: usize) -> f64 {
        self.d[k * self.nl + j]
    }
}

impl UProg {
    pub fn new(nl: usize) -> Self {
        UProg {
            nl,
            ..Default::default()
        }
    }
    fn push(&mut self, op: UOp) -> usize {
        let own = match op {
            Ins::Leaf(Param(i)) => vec![i],
            _ => Vec::new(),
        };
        self.prog.push(op, &own)
    }
    pub fn deps(&self, k: usize) -> &[usize] {
        &self.prog.deps[k]
    }
    pub fn num(&mut self, v: f64) -> usize {
        self.push(Ins::Num(v))
    }
    /// Whether register k is the constant v.
    pub fn is_num(&self, k: usize, v: f64) -> bool {
        matches!(self.prog.ins[k], Ins::Num(w) if w == v)
    }
    pub fn mul(&mut self, a: usize, b: usize) -> usize {
        if self.is_num(a, 1.0) {
            return b;
        }
        if self.is_num(b, 1.0) {
            return a;
        }
        self.push(Ins::Mul(a, b))
    }
    pub fn neg(&mut self, a: usize) -> usize {
        if let Ins::Num(v) = self.prog.ins[a] {
            return self.num(-v);
        }
        self.push(Ins::Neg(a))
    }
    pub fn add(&mut self, a: usize, b: usize) -> usize {
        self.push(Ins::Add(a, b))
    }
    pub fn cos(&mut self, a: usize) -> usize {
        self.push(Ins::Cos(a))
    }
    pub fn sin(&mut self, a: usize) -> usize {
        self.push(Ins::Sin(a))
    }
    /// Register of a parameter-only expression.
    pub fn of(&mut self, s: &S) -> Result<usize, String> {
        match shared_of(s) {
            Ok(Ins::Neg(a)) => {
                let a = self.of(a)?;
                Ok(self.neg(a))
            }
            Ok(Ins::Mul(a, b)) => {
                let (a, b) = (self.of(a)?, self.of(b)?);
                Ok(self.mul(a, b))
            }
            Ok(ins) => {
                let op = ins.try_map(|c| self.of(c))?;
                Ok(self.push(op))
            }
            Err(Own::Param(i)) => Ok(self.push(Ins::Leaf(Param(i)))),
            Err(_) => Err("internal: a sample quantity in a uniform".into()),
        }
    }
    /// Evaluate every register at the local values `x` (gradients when `with_der`).
    pub fn eval(&self, x: &[f64], with_der: bool, out: &mut UVals) {
        let (n, nl) = (self.prog.len(), self.nl);
        out.nl = nl;
        out.v.clear();
        out.v.resize(n, 0.0);
        out.d.clear();
        if with_der {
            out.d.resize(n * nl, 0.0);
        }
        for k in 0..n {
            match self.prog.ins[k] {
                Ins::Leaf(Param(i)) => {
                    if with_der {
                        out.d[k * nl + i] = 1.0;
                    }
                    out.v[k] = x[i];
                }
                _ => self
                    .prog
                    .step_f64(k, &mut out.v, &mut out.d, nl, with_der, trig::sin_cos),
            }
        }
    }
}

/// A sample quantity the block holds or a plan computes once per block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Atom {
    /// cos θ, sin θ of the block (θ = θ_rot + φ, Eq. 12).
    CosTh,
    SinTh,
    T,
    /// cos n θ_rot, sin n θ_rot (n ≥ 1).
    CosRot(u32),
    SinRot(u32),
    /// mult·θ_rot reduced exactly to [0, 2π).
    Phase(i64),
}

impl Atom {
    /// Its derivative: (slot, factor, atom; None: the constant 1).
    pub fn der(&self, sl: Slots) -> Option<(usize, f64, Option<Atom>)> {
        match *self {
            Atom::CosTh => Some((sl.theta(), -1.0, Some(Atom::SinTh))),
            Atom::SinTh => Some((sl.theta(), 1.0, Some(Atom::CosTh))),
            Atom::T => None,
            Atom::CosRot(n) => Some((sl.rot(), -(n as f64), Some(Atom::SinRot(n)))),
            Atom::SinRot(n) => Some((sl.rot(), n as f64, Some(Atom::CosRot(n)))),
            Atom::Phase(m) => Some((sl.rot(), m as f64, None)),
        }
    }
}

/// Where a term's sample factor comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    One,
    Atom(usize),
    Arr(usize),
}

/// c·node terms of a linear form (c a uniform register).
pub type Form = Vec<(usize, Node)>;

/// The compiler of a set of formulas: the shared uniform and array programs.
#[derive(Debug, Clone)]
pub struct Plan {
    pub u: UProg,
    pub a: AProg,
    pub sl: Slots,
    /// Local index of φ (the θ atoms are used only when formulas' θ is θ_rot + that φ).
    pub phi: Option<usize>,
}

/// Whether `s` reads the sample (t, a phase with a θ_rot multiple, a ratio of θ_rot); a
/// cos/sin of parameters alone is uniform here (unlike [`S::depends_on_sample`]).
pub fn sampled(s: &S) -> bool {
    match s {
        S::Num(_) | S::Param(_) => false,
        S::T | S::Ratio(_) => true,
        S::Cos(p) | S::Sin(p) => p.mult != 0 || sampled(&p.off),
        S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => sampled(a),
        S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => sampled(a) || sampled(b),
    }
}

/// `off` − φ when off is φ plus terms free of it at its top level (θ + o); None otherwise.
fn drop_phi(off: &S, phi: usize) -> Option<S> {
    match off {
        S::Param(i) if *i == phi => Some(S::Num(0.0)),
        S::Add(a, b) => drop_phi(a, phi)
            .map(|a| S::Add(Box::new(a), b.clone()))
            .or_else(|| drop_phi(b, phi).map(|b| S::Add(a.clone(), Box::new(b)))),
        S::Sub(a, b) => drop_phi(a, phi).map(|a| S::Sub(Box::new(a), b.clone())),
        _ => None,
    }
    .filter(|s| !s.reads_param(phi))
}

impl Plan {
    pub fn new(nl: usize, phi: Option<usize>) -> Self {
        Plan {
            u: UProg::new(nl),
            a: AProg::default(),
            sl: Slots { nl },
            phi,
        }
    }
    fn atom(&mut self, a: Atom) -> usize {
        match self.a.atoms.iter().position(|b| *b == a) {
            Some(i) => i,
            None => {
                self.a.atoms.push(a);
                self.a.atoms.len() - 1
            }
        }
    }
    /// The (cos, sin) atoms and the uniform offset of cos/sin(mult θ_rot + off), off free
    /// of the sample: θ's when off = φ + o, else the shaft harmonic's.
    fn angle(&mut self, p: &P) -> Option<(usize, usize, S)> {
        if p.mult <= 0 || sampled(&p.off) {
            return None;
        }
        if let (1, Some(phi)) = (p.mult, self.phi) {
            if let Some(o) = drop_phi(&p.off, phi) {
                return Some((self.atom(Atom::CosTh), self.atom(Atom::SinTh), o));
            }
        }
        let n = p.mult as u32;
        Some((
            self.atom(Atom::CosRot(n)),
            self.atom(Atom::SinRot(n)),
            p.off.clone(),
        ))
    }
    /// cos o and sin o registers (o uniform).
    fn cos_sin(&mut self, o: &S) -> Result<(usize, usize), String> {
        if let S::Num(v) = o {
            let (s, c) = v.sin_cos();
            return Ok((self.u.num(c), self.u.num(s)));
        }
        let r = self.u.of(o)?;
        Ok((self.u.cos(r), self.u.sin(r)))
    }
    /// The linear form of a scalar formula.
    pub fn form(&mut self, s: &S) -> Result<Form, String> {
        if !sampled(s) {
            return Ok(vec![(self.u.of(s)?, Node::One)]);
        }
        let scale = |pl: &mut Plan, f: Form, c: usize| -> Form {
            f.into_iter().map(|(k, n)| (pl.u.mul(c, k), n)).collect()
        };
        Ok(match s {
            S::T => vec![(self.u.num(1.0), Node::Atom(self.atom(Atom::T)))],
            S::Neg(a) => {
                let f = self.form(a)?;
                f.into_iter().map(|(k, n)| (self.u.neg(k), n)).collect()
            }
            S::Add(a, b) => {
                let mut f = self.form(a)?;
                f.extend(self.form(b)?);
                f
            }
            S::Sub(a, b) => {
                let mut f = self.form(a)?;
                let g = self.form(b)?;
                f.extend(g.into_iter().map(|(k, n)| (self.u.neg(k), n)));
                f
            }
            S::Mul(a, b) if !sampled(a) => {
                let c = self.u.of(a)?;
                let f = self.form(b)?;
                scale(self, f, c)
            }
            S::Mul(a, b) if !sampled(b) => {
                let c = self.u.of(b)?;
                let f = self.form(a)?;
                scale(self, f, c)
            }
            S::Div(a, b) if !sampled(b) => {
                let one = self.u.num(1.0);
                let bb = self.u.of(b)?;
                let c = self.u.push(Ins::Div(one, bb));
                let f = self.form(a)?;
                scale(self, f, c)
            }
            S::Cos(p) | S::Sin(p) if self.angle(p).is_some() => {
                let (ca, sa, o) = self.angle(p).expect("checked");
                let (co, so) = self.cos_sin(&o)?;
                if matches!(s, S::Cos(_)) {
                    // cos(α + o) = cos α cos o − sin α sin o
                    let nso = self.u.neg(so);
                    vec![(co, Node::Atom(ca)), (nso, Node::Atom(sa))]
                } else {
                    vec![(co, Node::Atom(sa)), (so, Node::Atom(ca))]
                }
            }
            _ => vec![(self.u.num(1.0), Node::Arr(self.arr(s)?))],
        }
        .into_iter()
        .filter(|(k, _)| !self.u.is_num(*k, 0.0))
        .collect())
    }
    /// The linear form of a phase-valued formula: mult θ_rot (exact) + its offset.
    pub fn phase_form(&mut self, mult: i64, off: &S) -> Result<Form, String> {
        let mut f = self.form(off)?;
        if mult != 0 {
            let a = self.atom(Atom::Phase(mult));
            f.push((self.u.num(1.0), Node::Atom(a)));
        }
        Ok(f)
    }
}

#[path = "plan_arr.rs"]
mod plan_arr;
use plan_arr::ALeaf;
pub use plan_arr::{AProg, Src};
#[path = "plan_atoms.rs"]
mod plan_atoms;
pub use plan_atoms::{phase_of, AtomVals, BlockIn};
#[path = "plan_eval.rs"]
mod plan_eval;
pub use plan_eval::{acc, acc_prod, AVals};
