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
use crate::model::shared::pulse_mean;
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

#[derive(Debug, Clone, Copy, PartialEq)]
enum UOp {
    Num(f64),
    Param(usize),
    Neg(usize),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Powi(usize, i32),
    Exp(usize),
    Sqrt(usize),
    Cos(usize),
    Sin(usize),
    PulseMean(usize),
}

/// Parameter-only expressions, each once (structurally equal ones merged), with the local
/// slots each can depend on.
#[derive(Debug, Clone, Default)]
pub struct UProg {
    ops: Vec<UOp>,
    deps: Vec<Vec<usize>>,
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

fn union(a: &[usize], b: &[usize]) -> Vec<usize> {
    let mut d = a.to_vec();
    d.extend_from_slice(b);
    d.sort_unstable();
    d.dedup();
    d
}

impl UProg {
    pub fn new(nl: usize) -> Self {
        UProg {
            nl,
            ..Default::default()
        }
    }
    fn push(&mut self, op: UOp) -> usize {
        if let Some(k) = self.ops.iter().position(|o| *o == op) {
            return k;
        }
        let d = match op {
            UOp::Num(_) => Vec::new(),
            UOp::Param(i) => vec![i],
            UOp::Neg(a)
            | UOp::Powi(a, _)
            | UOp::Exp(a)
            | UOp::Sqrt(a)
            | UOp::Cos(a)
            | UOp::Sin(a)
            | UOp::PulseMean(a) => self.deps[a].clone(),
            UOp::Add(a, b) | UOp::Sub(a, b) | UOp::Mul(a, b) | UOp::Div(a, b) => {
                union(&self.deps[a], &self.deps[b])
            }
        };
        self.ops.push(op);
        self.deps.push(d);
        self.ops.len() - 1
    }
    pub fn deps(&self, k: usize) -> &[usize] {
        &self.deps[k]
    }
    pub fn num(&mut self, v: f64) -> usize {
        self.push(UOp::Num(v))
    }
    /// Whether register k is the constant v.
    pub fn is_num(&self, k: usize, v: f64) -> bool {
        matches!(self.ops[k], UOp::Num(w) if w == v)
    }
    pub fn mul(&mut self, a: usize, b: usize) -> usize {
        if self.is_num(a, 1.0) {
            return b;
        }
        if self.is_num(b, 1.0) {
            return a;
        }
        self.push(UOp::Mul(a, b))
    }
    pub fn neg(&mut self, a: usize) -> usize {
        if let UOp::Num(v) = self.ops[a] {
            return self.num(-v);
        }
        self.push(UOp::Neg(a))
    }
    pub fn add(&mut self, a: usize, b: usize) -> usize {
        self.push(UOp::Add(a, b))
    }
    pub fn cos(&mut self, a: usize) -> usize {
        self.push(UOp::Cos(a))
    }
    pub fn sin(&mut self, a: usize) -> usize {
        self.push(UOp::Sin(a))
    }
    /// Register of a parameter-only expression.
    pub fn of(&mut self, s: &S) -> Result<usize, String> {
        let op = match s {
            S::Num(v) => UOp::Num(*v),
            S::Param(i) => UOp::Param(*i),
            S::Neg(a) => {
                let a = self.of(a)?;
                return Ok(self.neg(a));
            }
            S::Add(a, b) => UOp::Add(self.of(a)?, self.of(b)?),
            S::Sub(a, b) => UOp::Sub(self.of(a)?, self.of(b)?),
            S::Mul(a, b) => {
                let (a, b) = (self.of(a)?, self.of(b)?);
                return Ok(self.mul(a, b));
            }
            S::Div(a, b) => UOp::Div(self.of(a)?, self.of(b)?),
            S::Powi(a, n) => UOp::Powi(self.of(a)?, *n),
            S::Exp(a) => UOp::Exp(self.of(a)?),
            S::Sqrt(a) => UOp::Sqrt(self.of(a)?),
            S::PulseMean(a) => UOp::PulseMean(self.of(a)?),
            S::Cos(p) if p.mult == 0 => UOp::Cos(self.of(&p.off)?),
            S::Sin(p) if p.mult == 0 => UOp::Sin(self.of(&p.off)?),
            _ => return Err("internal: a sample quantity in a uniform".into()),
        };
        Ok(self.push(op))
    }
    /// Evaluate every register at the local values `x` (gradients when `with_der`).
    pub fn eval(&self, x: &[f64], with_der: bool, out: &mut UVals) {
        let (n, nl) = (self.ops.len(), self.nl);
        out.nl = nl;
        out.v.clear();
        out.v.resize(n, 0.0);
        out.d.clear();
        if with_der {
            out.d.resize(n * nl, 0.0);
        }
        for k in 0..n {
            let v = &out.v;
            // value and the chain-rule factors: d_k = fa d_a + fb d_b
            let (val, a, fa, b, fb) = match self.ops[k] {
                UOp::Num(c) => (c, None, 0.0, None, 0.0),
                UOp::Param(i) => {
                    if with_der {
                        out.d[k * nl + i] = 1.0;
                    }
                    out.v[k] = x[i];
                    continue;
                }
                UOp::Neg(a) => (-v[a], Some(a), -1.0, None, 0.0),
                UOp::Add(a, b) => (v[a] + v[b], Some(a), 1.0, Some(b), 1.0),
                UOp::Sub(a, b) => (v[a] - v[b], Some(a), 1.0, Some(b), -1.0),
                UOp::Mul(a, b) => (v[a] * v[b], Some(a), v[b], Some(b), v[a]),
                UOp::Div(a, b) => {
                    let q = v[a] / v[b];
                    (q, Some(a), 1.0 / v[b], Some(b), -q / v[b])
                }
                UOp::Powi(a, p) => (
                    v[a].powi(p),
                    Some(a),
                    p as f64 * v[a].powi(p - 1),
                    None,
                    0.0,
                ),
                UOp::Exp(a) => {
                    let e = v[a].exp();
                    (e, Some(a), e, None, 0.0)
                }
                UOp::Sqrt(a) => {
                    let r = v[a].sqrt();
                    (r, Some(a), 0.5 / r, None, 0.0)
                }
                UOp::Cos(a) => {
                    let (s, c) = trig::sin_cos(v[a]);
                    (c, Some(a), -s, None, 0.0)
                }
                UOp::Sin(a) => {
                    let (s, c) = trig::sin_cos(v[a]);
                    (s, Some(a), c, None, 0.0)
                }
                UOp::PulseMean(a) => {
                    let (m, dm) = pulse_mean(v[a]);
                    (m, Some(a), dm, None, 0.0)
                }
            };
            out.v[k] = val;
            if with_der {
                for &j in &self.deps[k] {
                    let mut d = 0.0;
                    if let Some(a) = a {
                        d += fa * out.d[a * nl + j];
                    }
                    if let Some(b) = b {
                        d += fb * out.d[b * nl + j];
                    }
                    out.d[k * nl + j] = d;
                }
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

/// An operand of an array operation: a uniform register or an array register.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Src {
    U(usize),
    A(usize),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum AOp {
    Atom(usize),
    Neg(Src),
    Add(Src, Src),
    Sub(Src, Src),
    Mul(Src, Src),
    Div(Src, Src),
    Powi(Src, i32),
    Exp(Src),
    Sqrt(Src),
    /// cos/sin(c·cu − s·su) form: value c[i] cu − s[i] su of atoms (c, s) = (cos, sin)
    /// of an angle α (slot `slot`, factor `k`), i.e. cos(α + o) with cu = cos o,
    /// su = sin o (or sin(α + o) with (c, s, cu, su) = (sin, cos, cos o, −sin o)).
    Rot {
        c: usize,
        s: usize,
        cu: usize,
        su: usize,
    },
    /// cos/sin(mult·θ_rot (exact) + off) for an offset that depends on the sample.
    CosP(i64, Src),
    SinP(i64, Src),
    /// q·θ_rot for a real q (a clock at a ratio), reduced exactly.
    Ratio(usize),
    /// exp(κ (r − 1)) for an array r (cos x) and a κ, the von Mises pulse of Eq. 8 in one
    /// pass (the generic Sub, Mul, Exp would write three arrays and their derivatives).
    VonMises(Src, Src),
}

/// Sample expressions evaluated array-at-a-time with forward-mode derivative arrays.
#[derive(Debug, Clone, Default)]
pub struct AProg {
    ops: Vec<AOp>,
    deps: Vec<Vec<usize>>,
    pub atoms: Vec<Atom>,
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

/// (cos x, κ) when `a` is κ (cos x − 1) with κ free of the sample: the exponent of the
/// pulse b(x; κ) as the formula checker writes it (Eq. 8).
fn von_mises(a: &S) -> Option<(&S, &S)> {
    let S::Mul(k, c) = a else { return None };
    let S::Sub(r, one) = c.as_ref() else {
        return None;
    };
    (matches!(one.as_ref(), S::Num(v) if *v == 1.0)
        && matches!(r.as_ref(), S::Cos(_))
        && !sampled(k))
    .then_some((r.as_ref(), k.as_ref()))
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
                let c = self.u.push(UOp::Div(one, bb));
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
    fn push_a(&mut self, op: AOp) -> usize {
        if let Some(k) = self.a.ops.iter().position(|o| *o == op) {
            return k;
        }
        let (sl, deps) = (self.sl, |pl: &Plan, s: Src| match s {
            Src::U(k) => pl.u.deps(k).to_vec(),
            Src::A(k) => pl.a.deps[k].clone(),
        });
        let d = match op {
            AOp::Atom(i) => self.a.atoms[i]
                .der(sl)
                .map(|(s, _, _)| vec![s])
                .unwrap_or_default(),
            AOp::Neg(a) | AOp::Powi(a, _) | AOp::Exp(a) | AOp::Sqrt(a) => deps(self, a),
            AOp::Add(a, b)
            | AOp::Sub(a, b)
            | AOp::Mul(a, b)
            | AOp::Div(a, b)
            | AOp::VonMises(a, b) => union(&deps(self, a), &deps(self, b)),
            AOp::Rot { c, cu, su, .. } => {
                let own = self.a.atoms[c].der(sl).map(|(s, _, _)| s);
                let d = union(self.u.deps(cu), self.u.deps(su));
                union(&d, own.as_slice())
            }
            AOp::CosP(_, a) | AOp::SinP(_, a) => union(&deps(self, a), &[sl.rot()]),
            AOp::Ratio(q) => union(self.u.deps(q), &[sl.rot()]),
        };
        self.a.ops.push(op);
        self.a.deps.push(d);
        self.a.ops.len() - 1
    }
    fn src(&mut self, s: &S) -> Result<Src, String> {
        if sampled(s) {
            Ok(Src::A(self.arr(s)?))
        } else {
            Ok(Src::U(self.u.of(s)?))
        }
    }
    /// Array register of a sample-dependent scalar expression.
    fn arr(&mut self, s: &S) -> Result<usize, String> {
        let op = match s {
            S::T => AOp::Atom(self.atom(Atom::T)),
            S::Neg(a) => AOp::Neg(self.src(a)?),
            S::Add(a, b) => AOp::Add(self.src(a)?, self.src(b)?),
            S::Sub(a, b) => AOp::Sub(self.src(a)?, self.src(b)?),
            S::Mul(a, b) => AOp::Mul(self.src(a)?, self.src(b)?),
            S::Div(a, b) => AOp::Div(self.src(a)?, self.src(b)?),
            S::Powi(a, n) => AOp::Powi(self.src(a)?, *n),
            S::Exp(a) => match von_mises(a) {
                Some((r, k)) => AOp::VonMises(self.src(r)?, self.src(k)?),
                None => AOp::Exp(self.src(a)?),
            },
            S::Sqrt(a) => AOp::Sqrt(self.src(a)?),
            S::Cos(p) | S::Sin(p) => {
                let is_cos = matches!(s, S::Cos(_));
                if let Some((ca, sa, o)) = self.angle(p) {
                    let (co, so) = self.cos_sin(&o)?;
                    if is_cos {
                        AOp::Rot {
                            c: ca,
                            s: sa,
                            cu: co,
                            su: so,
                        }
                    } else {
                        let nso = self.u.neg(so);
                        AOp::Rot {
                            c: sa,
                            s: ca,
                            cu: co,
                            su: nso,
                        }
                    }
                } else {
                    let off = self.src(&p.off)?;
                    if is_cos {
                        AOp::CosP(p.mult, off)
                    } else {
                        AOp::SinP(p.mult, off)
                    }
                }
            }
            S::Ratio(q) => AOp::Ratio(self.u.of(q)?),
            S::Num(_) | S::Param(_) | S::PulseMean(_) => {
                return Err("internal: a uniform in an array".into())
            }
        };
        Ok(self.push_a(op))
    }
    /// The atoms the array program reads (with their derivatives' partners).
    pub fn arr_atoms(&self) -> Vec<bool> {
        let mut need = vec![false; self.a.atoms.len()];
        for op in &self.a.ops {
            match *op {
                AOp::Atom(j) => {
                    need[j] = true;
                    if let Some((_, _, Some(p))) = self.a.atoms[j].der(self.sl) {
                        if let Some(q) = self.a.atoms.iter().position(|b| *b == p) {
                            need[q] = true;
                        }
                    }
                }
                AOp::Rot { c, s, .. } => {
                    need[c] = true;
                    need[s] = true;
                }
                _ => {}
            }
        }
        need
    }
    pub fn arr_deps(&self, k: usize) -> &[usize] {
        &self.a.deps[k]
    }
}

#[path = "plan_atoms.rs"]
mod plan_atoms;
pub use plan_atoms::{phase_of, AtomVals, BlockIn};
#[path = "plan_eval.rs"]
mod plan_eval;
pub use plan_eval::{acc, acc_prod, AVals};
