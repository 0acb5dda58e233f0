//! The one instruction set of a flattened formula: registers in order (children first),
//! each an operation every program shares (a constant, + − × ÷, integer powers, exp,
//! sqrt, cos, sin, the pulse mean of Eq. 8) on earlier registers, or a leaf of the
//! program's own (what it reads from the sample or the record: a parameter, t, an exact
//! phase, an atom of the block, a record word, …).
//!
//! It owns what the programs would otherwise each write: the reading of a checked node as
//! a shared operation on its children ([`shared_of`]), the structural dedupe on push (a
//! shared sub-expression is one register), the derivative slots of a register (its own
//! and the union of its operands'), and the f64 forward-mode step of the shared
//! operations (the value and the chain-rule factors), which the per-sample
//! [`super::eval::Tape`], the uniform program [`super::plan::UProg`] and the array program
//! of a plan use (and, values only, the record words' [`super::eval::eval_uniform`]). The
//! f32 tile interpreter (`crate::model::kernel::formula`) runs the same
//! instructions with its own arithmetic (exp_neg, the u32 phases).

use std::convert::Infallible;

use super::check::{P, S};
use crate::model::shared::pulse_mean;

/// One instruction: a shared operation on registers `R`, or a leaf `Lf`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ins<Lf, R = usize> {
    Leaf(Lf),
    Num(f64),
    Neg(R),
    Add(R, R),
    Sub(R, R),
    Mul(R, R),
    Div(R, R),
    Powi(R, i32),
    Exp(R),
    Sqrt(R),
    Cos(R),
    Sin(R),
    PulseMean(R),
}

/// A program's own leaf: the registers it reads (none for a pure sample quantity).
pub trait Leaf<R>: Copy + PartialEq {
    fn operands(&self) -> [Option<R>; 2];
}

impl<Lf: Leaf<R>, R: Copy + PartialEq> Ins<Lf, R> {
    /// The registers it reads (first, second).
    #[inline(always)]
    pub fn operands(&self) -> [Option<R>; 2] {
        match *self {
            Ins::Leaf(l) => l.operands(),
            Ins::Num(_) => [None, None],
            Ins::Neg(a)
            | Ins::Powi(a, _)
            | Ins::Exp(a)
            | Ins::Sqrt(a)
            | Ins::Cos(a)
            | Ins::Sin(a)
            | Ins::PulseMean(a) => [Some(a), None],
            Ins::Add(a, b) | Ins::Sub(a, b) | Ins::Mul(a, b) | Ins::Div(a, b) => [Some(a), Some(b)],
        }
    }

    /// The same instruction: equal, constants to the bit (−0 is not 0, a NaN is itself).
    fn same(&self, o: &Self) -> bool {
        match (self, o) {
            (Ins::Num(a), Ins::Num(b)) => a.to_bits() == b.to_bits(),
            _ => self == o,
        }
    }
}

impl<Lf, R> Ins<Lf, R> {
    /// The f64 forward-mode step of a shared operation from its operands' values x, y
    /// (y unused by the unary ones): (value, fa, fb) with d = fa·d_x + fb·d_y; `sin_cos`
    /// the program's (sin, cos). NaN for a leaf (the program evaluates its own).
    #[inline(always)]
    pub fn fwd(&self, x: f64, y: f64, sin_cos: impl Fn(f64) -> (f64, f64)) -> (f64, f64, f64) {
        match *self {
            Ins::Leaf(_) => (f64::NAN, 0.0, 0.0),
            Ins::Num(c) => (c, 0.0, 0.0),
            Ins::Neg(_) => (-x, -1.0, 0.0),
            Ins::Add(..) => (x + y, 1.0, 1.0),
            Ins::Sub(..) => (x - y, 1.0, -1.0),
            Ins::Mul(..) => (x * y, y, x),
            Ins::Div(..) => {
                let q = x / y;
                (q, 1.0 / y, -q / y)
            }
            Ins::Powi(_, n) => (x.powi(n), n as f64 * x.powi(n - 1), 0.0),
            Ins::Exp(_) => {
                let e = x.exp();
                (e, e, 0.0)
            }
            Ins::Sqrt(_) => {
                let r = x.sqrt();
                (r, 0.5 / r, 0.0)
            }
            Ins::Cos(_) => {
                let (s, c) = sin_cos(x);
                (c, -s, 0.0)
            }
            Ins::Sin(_) => {
                let (s, c) = sin_cos(x);
                (s, c, 0.0)
            }
            Ins::PulseMean(_) => {
                let (m, dm) = pulse_mean(x);
                (m, dm, 0.0)
            }
        }
    }
}

impl<R> Leaf<R> for Infallible {
    fn operands(&self) -> [Option<R>; 2] {
        match *self {}
    }
}

impl<R> Ins<Infallible, R> {
    /// The same shared operation on operands `f` gives (in order: first, then second).
    pub fn try_map<Lf, R2, E>(
        self,
        mut f: impl FnMut(R) -> Result<R2, E>,
    ) -> Result<Ins<Lf, R2>, E> {
        Ok(match self {
            Ins::Leaf(n) => match n {},
            Ins::Num(c) => Ins::Num(c),
            Ins::Neg(a) => Ins::Neg(f(a)?),
            Ins::Add(a, b) => Ins::Add(f(a)?, f(b)?),
            Ins::Sub(a, b) => Ins::Sub(f(a)?, f(b)?),
            Ins::Mul(a, b) => Ins::Mul(f(a)?, f(b)?),
            Ins::Div(a, b) => Ins::Div(f(a)?, f(b)?),
            Ins::Powi(a, n) => Ins::Powi(f(a)?, n),
            Ins::Exp(a) => Ins::Exp(f(a)?),
            Ins::Sqrt(a) => Ins::Sqrt(f(a)?),
            Ins::Cos(a) => Ins::Cos(f(a)?),
            Ins::Sin(a) => Ins::Sin(f(a)?),
            Ins::PulseMean(a) => Ins::PulseMean(f(a)?),
        })
    }
    /// [`Self::try_map`] with an `f` that cannot fail.
    pub fn map<Lf, R2>(self, mut f: impl FnMut(R) -> R2) -> Ins<Lf, R2> {
        let r: Result<_, Infallible> = self.try_map(|a| Ok(f(a)));
        match r {
            Ok(i) => i,
            Err(e) => match e {},
        }
    }
}

/// A node of a checked formula that is no shared operation: what each program reads in
/// its own way.
#[derive(Debug, Clone, Copy)]
pub enum Own<'a> {
    Param(usize),
    T,
    Ratio(&'a S),
    /// cos/sin of a phase with a θ_rot multiple (mult ≠ 0).
    Cos(&'a P),
    Sin(&'a P),
}

/// A checked node as a shared operation on its children (cos/sin of a phase without a
/// θ_rot multiple: of its offset), else the program's own node: the one reading of the
/// tree every flattening and evaluation starts from.
pub fn shared_of(s: &S) -> Result<Ins<Infallible, &S>, Own<'_>> {
    Ok(match s {
        S::Num(v) => Ins::Num(*v),
        S::Neg(a) => Ins::Neg(a),
        S::Add(a, b) => Ins::Add(a, b),
        S::Sub(a, b) => Ins::Sub(a, b),
        S::Mul(a, b) => Ins::Mul(a, b),
        S::Div(a, b) => Ins::Div(a, b),
        S::Powi(a, n) => Ins::Powi(a, *n),
        S::Exp(a) => Ins::Exp(a),
        S::Sqrt(a) => Ins::Sqrt(a),
        S::PulseMean(a) => Ins::PulseMean(a),
        S::Cos(p) if p.mult == 0 => Ins::Cos(&p.off),
        S::Sin(p) if p.mult == 0 => Ins::Sin(&p.off),
        S::Param(i) => return Err(Own::Param(*i)),
        S::T => return Err(Own::T),
        S::Ratio(q) => return Err(Own::Ratio(q)),
        S::Cos(p) => return Err(Own::Cos(p)),
        S::Sin(p) => return Err(Own::Sin(p)),
    })
}

/// The sorted union of two slot lists.
pub fn union(a: &[usize], b: &[usize]) -> Vec<usize> {
    let mut d = a.to_vec();
    d.extend_from_slice(b);
    d.sort_unstable();
    d.dedup();
    d
}

/// Instructions with, per register, the derivative slots it can depend on (sorted).
#[derive(Debug, Clone)]
pub struct Prog<Lf, R = usize> {
    pub ins: Vec<Ins<Lf, R>>,
    pub deps: Vec<Vec<usize>>,
}

impl<Lf, R> Default for Prog<Lf, R> {
    fn default() -> Self {
        Prog {
            ins: Vec::new(),
            deps: Vec::new(),
        }
    }
}

impl<Lf: Leaf<R>, R: Copy + PartialEq> Prog<Lf, R> {
    pub fn len(&self) -> usize {
        self.ins.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ins.is_empty()
    }
    /// The register of `ins`: an earlier one that is the same, else a new one whose slots
    /// are `own` and its operands' (`slots_of` gives an operand's).
    pub fn push_with(
        &mut self,
        ins: Ins<Lf, R>,
        own: &[usize],
        slots_of: impl Fn(&Self, R) -> Vec<usize>,
    ) -> usize {
        if let Some(k) = self.ins.iter().position(|o| o.same(&ins)) {
            return k;
        }
        let mut d = own.to_vec();
        for r in ins.operands().into_iter().flatten() {
            d = union(&d, &slots_of(self, r));
        }
        d.sort_unstable();
        d.dedup();
        self.ins.push(ins);
        self.deps.push(d);
        self.ins.len() - 1
    }
}

impl<Lf: Leaf<usize>> Prog<Lf> {
    /// [`Prog::push_with`] for operands that are this program's registers.
    pub fn push(&mut self, ins: Ins<Lf>, own: &[usize]) -> usize {
        self.push_with(ins, own, |p, r| p.deps[r].clone())
    }

    /// Row k of the dense derivatives (rows of `nv`) and value k of a shared operation:
    /// d_k = fa·d_a + fb·d_b over its slots (the other entries of the row stay zero).
    #[inline]
    pub fn step_f64(
        &self,
        k: usize,
        val: &mut [f64],
        der: &mut [f64],
        nv: usize,
        with_der: bool,
        sin_cos: impl Fn(f64) -> (f64, f64),
    ) {
        let ins = &self.ins[k];
        let [a, b] = ins.operands();
        let (x, y) = (a.map_or(0.0, |a| val[a]), b.map_or(0.0, |b| val[b]));
        let (v, fa, fb) = ins.fwd(x, y, sin_cos);
        val[k] = v;
        if with_der {
            for &j in &self.deps[k] {
                let mut d = 0.0;
                if let Some(a) = a {
                    d += fa * der[a * nv + j];
                }
                if let Some(b) = b {
                    d += fb * der[b * nv + j];
                }
                der[k * nv + j] = d;
            }
        }
    }
}

/// A parameter (local index): the leaf of a program of the parameters alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Param(pub usize);

impl<R> Leaf<R> for Param {
    fn operands(&self) -> [Option<R>; 2] {
        [None, None]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shared sub-expressions are one register, constants merged only to the bit, and a
    /// register's slots are its own and its operands'.
    #[test]
    fn push_merges_and_unions() {
        let mut p: Prog<Param> = Prog::default();
        let a = p.push(Ins::Leaf(Param(3)), &[3]);
        let b = p.push(Ins::Leaf(Param(1)), &[1]);
        let s = p.push(Ins::Add(a, b), &[]);
        assert_eq!(p.push(Ins::Add(a, b), &[]), s);
        assert_eq!(p.push(Ins::Leaf(Param(3)), &[3]), a);
        assert_eq!(p.deps[s], vec![1, 3]);
        let z = p.push(Ins::Num(0.0), &[]);
        assert_ne!(p.push(Ins::Num(-0.0), &[]), z);
        assert_eq!(p.len(), 5);
    }

    /// The forward step: x/y with its factors (1/y, −x/y²), and the chain rule through a
    /// product d(a·b) = b·da + a·db.
    #[test]
    fn forward_step_factors() {
        let ins: Ins<Param> = Ins::Div(0, 1);
        let (v, fa, fb) = ins.fwd(3.0, 4.0, f64::sin_cos);
        assert_eq!((v, fa, fb), (0.75, 0.25, -0.1875));
        let mut p: Prog<Param> = Prog::default();
        let a = p.push(Ins::Leaf(Param(0)), &[0]);
        let b = p.push(Ins::Leaf(Param(1)), &[1]);
        let m = p.push(Ins::Mul(a, b), &[]);
        let (mut val, mut der) = (vec![2.0, 5.0, 0.0], vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        p.step_f64(m, &mut val, &mut der, 2, true, f64::sin_cos);
        assert_eq!(val[m], 10.0);
        assert_eq!(&der[4..], &[5.0, 2.0]);
    }
}
