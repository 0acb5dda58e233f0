//! The array program of a plan: the sample-dependent parts of its formulas that are not
//! a uniform times an atom, as [`Ins`] over operands that are uniform or array registers,
//! with the leaves the block gives (atoms, the angle-sum rotation of an atom pair, exact
//! phases, a ratio's phase, the von Mises pulse in one pass).

use super::{sampled, Atom, Plan};
use crate::model::expr::check::{P, S};
use crate::model::expr::ir::{shared_of, Ins, Leaf, Prog};

/// An operand of an array operation: a uniform register or an array register.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Src {
    U(usize),
    A(usize),
}

/// The array program's own leaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum ALeaf {
    Atom(usize),
    /// cos/sin(c·cu − s·su) form: value c[i] cu − s[i] su of atoms (c, s) = (cos, sin)
    /// of an angle α, i.e. cos(α + o) with cu = cos o, su = sin o (or sin(α + o) with
    /// (c, s, cu, su) = (sin, cos, cos o, −sin o)); cu, su uniform registers.
    Rot {
        c: usize,
        s: usize,
        cu: usize,
        su: usize,
    },
    /// cos/sin(mult·θ_rot (exact) + off) for an offset that depends on the sample.
    CosP(i64, Src),
    SinP(i64, Src),
    /// q·θ_rot for a real q (uniform register), reduced exactly (a clock at a ratio).
    Ratio(usize),
    /// exp(κ (r − 1)) for an array r (cos x) and a κ, the von Mises pulse of Eq. 8 in one
    /// pass (the generic Sub, Mul, Exp would write three arrays and their derivatives).
    VonMises(Src, Src),
}

impl Leaf<Src> for ALeaf {
    fn operands(&self) -> [Option<Src>; 2] {
        match *self {
            ALeaf::Atom(_) => [None, None],
            ALeaf::Rot { cu, su, .. } => [Some(Src::U(cu)), Some(Src::U(su))],
            ALeaf::CosP(_, a) | ALeaf::SinP(_, a) => [Some(a), None],
            ALeaf::Ratio(q) => [Some(Src::U(q)), None],
            ALeaf::VonMises(a, b) => [Some(a), Some(b)],
        }
    }
}

/// An operation of the array program.
pub(super) type AOp = Ins<ALeaf, Src>;

/// Sample expressions evaluated array-at-a-time with forward-mode derivative arrays.
#[derive(Debug, Clone, Default)]
pub struct AProg {
    pub(super) prog: Prog<ALeaf, Src>,
    pub atoms: Vec<Atom>,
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

impl Plan {
    fn push_a(&mut self, op: AOp) -> usize {
        let sl = self.sl;
        // an atom's own slot (θ or θ_rot; t has none), a phase's θ_rot
        let own: Vec<usize> = match op {
            Ins::Leaf(ALeaf::Atom(i) | ALeaf::Rot { c: i, .. }) => self.a.atoms[i]
                .der(sl)
                .map(|(s, _, _)| s)
                .into_iter()
                .collect(),
            Ins::Leaf(ALeaf::CosP(..) | ALeaf::SinP(..) | ALeaf::Ratio(_)) => vec![sl.rot()],
            _ => Vec::new(),
        };
        let u = &self.u;
        self.a.prog.push_with(op, &own, |p, s| match s {
            Src::U(k) => u.deps(k).to_vec(),
            Src::A(k) => p.deps[k].clone(),
        })
    }
    fn src(&mut self, s: &S) -> Result<Src, String> {
        if sampled(s) {
            Ok(Src::A(self.arr(s)?))
        } else {
            Ok(Src::U(self.u.of(s)?))
        }
    }
    /// Array register of a sample-dependent scalar expression.
    pub(super) fn arr(&mut self, s: &S) -> Result<usize, String> {
        let vm = match s {
            S::Exp(a) => von_mises(a),
            _ => None,
        };
        let op = match (s, vm) {
            (_, Some((r, k))) => Ins::Leaf(ALeaf::VonMises(self.src(r)?, self.src(k)?)),
            (S::T, _) => Ins::Leaf(ALeaf::Atom(self.atom(Atom::T))),
            (S::Cos(p) | S::Sin(p), _) => Ins::Leaf(self.trig(p, matches!(s, S::Cos(_)))?),
            (S::Ratio(q), _) => Ins::Leaf(ALeaf::Ratio(self.u.of(q)?)),
            (S::Num(_) | S::Param(_) | S::PulseMean(_), _) => {
                return Err("internal: a uniform in an array".into())
            }
            _ => match shared_of(s) {
                Ok(ins) => ins.try_map(|c| self.src(c))?,
                Err(_) => return Err("internal: a sample node as an array operation".into()),
            },
        };
        Ok(self.push_a(op))
    }
    /// The leaf of cos/sin(p): the rotation of an atom pair, else the exact phase form.
    fn trig(&mut self, p: &P, is_cos: bool) -> Result<ALeaf, String> {
        let Some((ca, sa, o)) = self.angle(p) else {
            let off = self.src(&p.off)?;
            return Ok(if is_cos {
                ALeaf::CosP(p.mult, off)
            } else {
                ALeaf::SinP(p.mult, off)
            });
        };
        let (co, so) = self.cos_sin(&o)?;
        Ok(if is_cos {
            ALeaf::Rot {
                c: ca,
                s: sa,
                cu: co,
                su: so,
            }
        } else {
            let nso = self.u.neg(so);
            ALeaf::Rot {
                c: sa,
                s: ca,
                cu: co,
                su: nso,
            }
        })
    }
    /// The atoms the array program reads (with their derivatives' partners).
    pub fn arr_atoms(&self) -> Vec<bool> {
        let mut need = vec![false; self.a.atoms.len()];
        for op in &self.a.prog.ins {
            match *op {
                Ins::Leaf(ALeaf::Atom(j)) => {
                    need[j] = true;
                    if let Some((_, _, Some(p))) = self.a.atoms[j].der(self.sl) {
                        if let Some(q) = self.a.atoms.iter().position(|b| *b == p) {
                            need[q] = true;
                        }
                    }
                }
                Ins::Leaf(ALeaf::Rot { c, s, .. }) => {
                    need[c] = true;
                    need[s] = true;
                }
                _ => {}
            }
        }
        need
    }
    pub fn arr_deps(&self, k: usize) -> &[usize] {
        &self.a.prog.deps[k]
    }
}
