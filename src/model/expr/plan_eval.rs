//! Evaluation of a plan's array program over one block (values and, per slot it depends
//! on, derivative arrays) and the accumulation kernels the generated effects use.

use std::f64::consts::TAU;

use super::{ALeaf, AtomVals, Plan, Src, UVals};
use crate::model::expr::ir::Ins;
use crate::model::shared::order_cycles;
use crate::model::trig;

/// An array's values and its derivative arrays (aligned with its op's deps).
type Arrays = (Vec<f64>, Vec<Vec<f64>>);

/// Values (and derivative arrays, aligned with the op's deps) of an array program.
pub struct AVals {
    pub v: Vec<Vec<f64>>,
    pub d: Vec<Vec<Vec<f64>>>,
}

impl AVals {
    /// ∂(array k)/∂slot, None where it cannot depend on it.
    pub fn der<'a>(&'a self, plan: &Plan, k: usize, slot: usize) -> Option<&'a [f64]> {
        let j = plan.a.prog.deps[k].iter().position(|&s| s == slot)?;
        Some(&self.d[k][j])
    }
}

impl Plan {
    /// Evaluate the array program on a block.
    pub fn eval_arrays(&self, at: &AtomVals, u: &UVals, with_der: bool) -> AVals {
        let len = at.inp().len;
        let n = self.a.prog.len();
        let mut out = AVals {
            v: Vec::with_capacity(n),
            d: Vec::with_capacity(n),
        };
        for k in 0..n {
            let (v, d) = self.step(k, at, u, with_der, &out, len);
            out.v.push(v);
            out.d.push(d);
        }
        out
    }

    fn step(&self, k: usize, at: &AtomVals, u: &UVals, wd: bool, o: &AVals, len: usize) -> Arrays {
        let leaf = match self.a.prog.ins[k] {
            Ins::Leaf(l) => l,
            ins => return self.chain(k, (u, o), wd, len, |x, y| ins.fwd(x, y, trig::sin_cos)),
        };
        match leaf {
            ALeaf::Atom(j) => self.atom_op(at, wd, j),
            ALeaf::VonMises(..) => self.chain(k, (u, o), wd, len, |c, k| {
                let d = c - 1.0;
                let e = (k * d).exp();
                (e, e * k, e * d)
            }),
            ALeaf::Rot { c, s, cu, su } => self.rot(k, at, u, wd, [c, s, cu, su]),
            ALeaf::CosP(m, a) => self.cos_p(k, (at, u, o), wd, m, a, true),
            ALeaf::SinP(m, a) => self.cos_p(k, (at, u, o), wd, m, a, false),
            ALeaf::Ratio(q) => self.ratio(k, at, u, wd, q),
        }
    }

    /// Operation k on its operands (x, y; a missing one reads 0) with the value and the
    /// chain-rule factors per sample from `f`; per dep slot d = fa·da + fb·db.
    fn chain(
        &self,
        k: usize,
        (u, o): (&UVals, &AVals),
        wd: bool,
        len: usize,
        f: impl Fn(f64, f64) -> (f64, f64, f64),
    ) -> Arrays {
        let deps = &self.a.prog.deps[k];
        let [a, b] = self.a.prog.ins[k].operands();
        // an operand's value, and its derivative in a slot (0 where it does not depend)
        let val = |s: Option<Src>| -> Opnd<'_> {
            match s {
                None => Opnd::C(0.0),
                Some(Src::U(r)) => Opnd::C(u.v[r]),
                Some(Src::A(r)) => Opnd::S(&o.v[r]),
            }
        };
        let der = |s: Src, slot: usize| -> Opnd<'_> {
            match s {
                Src::U(r) => Opnd::C(if slot < self.sl.nl {
                    u.der(r, slot)
                } else {
                    0.0
                }),
                Src::A(r) => o.der(self, r, slot).map_or(Opnd::C(0.0), Opnd::S),
            }
        };
        let (va, vb) = (val(a), val(b));
        let mut v = Vec::with_capacity(len);
        let (mut fa, mut fb) = (Vec::with_capacity(len), Vec::new());
        if b.is_some() {
            fb.reserve(len);
            for i in 0..len {
                let (x, p, q) = f(va.at(i), vb.at(i));
                v.push(x);
                fa.push(p);
                fb.push(q);
            }
        } else {
            for i in 0..len {
                let (x, p, _) = f(va.at(i), 0.0);
                v.push(x);
                fa.push(p);
            }
        }
        let d = match (wd, a) {
            (true, Some(a)) => deps
                .iter()
                .map(|&s| {
                    let mut d = der(a, s).scaled(&fa);
                    if let Some(b) = b {
                        der(b, s).scaled_add(&fb, &mut d);
                    }
                    d
                })
                .collect(),
            _ => Vec::new(),
        };
        (v, d)
    }
}

impl Plan {
    /// cos/sin(α + o) from the atoms of α and cos o, sin o ([`ALeaf::Rot`]).
    fn rot(&self, k: usize, at: &AtomVals, u: &UVals, wd: bool, r: [usize; 4]) -> Arrays {
        let [c, s, cu, su] = r;
        let (deps, len) = (&self.a.prog.deps[k], at.inp().len);
        let map = |f: &dyn Fn(usize) -> f64| -> Vec<f64> { (0..len).map(f).collect() };
        let (ca, sa) = (at.get(c), at.get(s));
        let (cv, sv) = (u.v[cu], u.v[su]);
        let v = map(&|i| ca[i] * cv - sa[i] * sv);
        let own = self.a.atoms[c].der(self.sl);
        let d = if wd {
            deps.iter()
                .map(|&slot| match own {
                    // d(c cu − s su)/dα = f_c s cu − f_s c su (atoms' derivatives)
                    Some((os, fc, _)) if os == slot => {
                        let fs = self.a.atoms[s].der(self.sl).map_or(0.0, |d| d.1);
                        map(&|i| fc * sa[i] * cv - fs * ca[i] * sv)
                    }
                    _ => {
                        let (dc, ds) = (u.der(cu, slot), u.der(su, slot));
                        map(&|i| ca[i] * dc - sa[i] * ds)
                    }
                })
                .collect()
        } else {
            Vec::new()
        };
        (v, d)
    }

    /// cos/sin(m θ_rot (exact) + a) for an offset a the Rot form does not take
    /// ([`ALeaf::CosP`], [`ALeaf::SinP`]).
    fn cos_p(
        &self,
        k: usize,
        (at, u, o): (&AtomVals, &UVals, &AVals),
        wd: bool,
        m: i64,
        a: Src,
        is_cos: bool,
    ) -> Arrays {
        let (deps, inp) = (&self.a.prog.deps[k], at.inp());
        let len = inp.len;
        let off = |i: usize| match a {
            Src::A(r) => o.v[r][i],
            Src::U(r) => u.v[r],
        };
        let (mut v, mut fa) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for i in 0..len {
            let ang = TAU * order_cycles(m as f64, inp.rot_int[i], inp.rot_cyc[i]) + off(i);
            let (s, c) = ang.sin_cos();
            v.push(if is_cos { c } else { s });
            fa.push(if is_cos { -s } else { c });
        }
        let d = if wd {
            deps.iter()
                .map(|&slot| {
                    let own = if slot == self.sl.rot() { m as f64 } else { 0.0 };
                    // ∂a/∂slot: an array's derivative, a uniform's (parameters only), or 0
                    let (arr, uni) = match a {
                        Src::A(r) => (o.der(self, r, slot), 0.0),
                        Src::U(r) if slot < self.sl.nl => (None, u.der(r, slot)),
                        Src::U(_) => (None, 0.0),
                    };
                    match arr {
                        Some(da) => (0..len).map(|i| fa[i] * (da[i] + own)).collect(),
                        None => fa.iter().map(|f| f * (uni + own)).collect(),
                    }
                })
                .collect()
        } else {
            Vec::new()
        };
        (v, d)
    }

    /// q·θ_rot for a real q, reduced exactly ([`ALeaf::Ratio`]).
    fn ratio(&self, k: usize, at: &AtomVals, u: &UVals, wd: bool, q: usize) -> Arrays {
        let (deps, len) = (&self.a.prog.deps[k], at.inp().len);
        let map = |f: &dyn Fn(usize) -> f64| -> Vec<f64> { (0..len).map(f).collect() };
        let inp = at.inp();
        let qv = u.v[q];
        let v = map(&|i| TAU * order_cycles(qv, inp.rot_int[i], inp.rot_cyc[i]));
        let d = if wd {
            deps.iter()
                .map(|&slot| {
                    if slot == self.sl.rot() {
                        vec![qv; len]
                    } else {
                        // ∂(q θ_rot)/∂q = θ_rot (unwrapped)
                        let dq = u.der(q, slot);
                        map(&|i| TAU * (inp.rot_int[i] + inp.rot_cyc[i]) * dq)
                    }
                })
                .collect()
        } else {
            Vec::new()
        };
        (v, d)
    }

    /// An atom's array and its derivative ([`ALeaf::Atom`]).
    fn atom_op(&self, at: &AtomVals, wd: bool, j: usize) -> Arrays {
        let len = at.inp().len;
        let v = at.get(j).to_vec();
        let d = match (wd, self.a.atoms[j].der(self.sl)) {
            (true, Some((_, f, p))) => vec![match p {
                Some(p) => at.by_kind(p).iter().map(|x| f * x).collect(),
                None => vec![f; len],
            }],
            _ => Vec::new(),
        };
        (v, d)
    }
}

/// An operand over the block: a constant or an array.
#[derive(Clone, Copy)]
enum Opnd<'a> {
    C(f64),
    S(&'a [f64]),
}

impl Opnd<'_> {
    #[inline(always)]
    fn at(&self, i: usize) -> f64 {
        match self {
            Opnd::C(c) => *c,
            Opnd::S(a) => a[i],
        }
    }
    /// f[i]·self[i].
    fn scaled(&self, f: &[f64]) -> Vec<f64> {
        match self {
            Opnd::C(c) => f.iter().map(|x| x * c).collect(),
            Opnd::S(a) => f.iter().zip(*a).map(|(x, y)| x * y).collect(),
        }
    }
    /// d[i] += f[i]·self[i].
    fn scaled_add(&self, f: &[f64], d: &mut [f64]) {
        match self {
            Opnd::C(c) => {
                if *c != 0.0 {
                    d.iter_mut().zip(f).for_each(|(d, x)| *d += x * c)
                }
            }
            Opnd::S(a) => d
                .iter_mut()
                .zip(f.iter().zip(*a))
                .for_each(|(d, (x, y))| *d += x * y),
        }
    }
}

/// out[i] += w[i]·(c0 + Σ_j c_j a_j[i]) (w = 1 when None): one pass, specialised for up
/// to three array terms.
pub fn acc(out: &mut [f64], w: Option<&[f64]>, c0: f64, terms: &[(f64, &[f64])]) {
    let n = out.len();
    #[inline(always)]
    fn go(out: &mut [f64], w: Option<&[f64]>, f: impl Fn(usize) -> f64) {
        match w {
            Some(w) => {
                let w = &w[..out.len()];
                for (i, o) in out.iter_mut().enumerate() {
                    *o += w[i] * f(i);
                }
            }
            None => {
                for (i, o) in out.iter_mut().enumerate() {
                    *o += f(i);
                }
            }
        }
    }
    match terms {
        [] => go(out, w, |_| c0),
        [(c1, a1)] => {
            let a1 = &a1[..n];
            if c0 == 0.0 {
                go(out, w, |i| c1 * a1[i])
            } else {
                go(out, w, |i| c0 + c1 * a1[i])
            }
        }
        [(c1, a1), (c2, a2)] => {
            let (a1, a2) = (&a1[..n], &a2[..n]);
            go(out, w, |i| c0 + c1 * a1[i] + c2 * a2[i])
        }
        [(c1, a1), (c2, a2), (c3, a3)] => {
            let (a1, a2, a3) = (&a1[..n], &a2[..n], &a3[..n]);
            go(out, w, |i| c0 + c1 * a1[i] + c2 * a2[i] + c3 * a3[i])
        }
        _ => {
            let mut s = vec![c0; n];
            for (c, a) in terms {
                for (si, ai) in s.iter_mut().zip(&a[..n]) {
                    *si += c * ai;
                }
            }
            go(out, w, |i| s[i])
        }
    }
}

/// out[i] += Σ_j om_j[i]·a_j[i] (a_j = 1 when None), a pass per pair.
pub fn acc_prod(out: &mut [f64], pairs: &[(&[f64], Option<&[f64]>)]) {
    let n = out.len();
    if let [(o1, Some(a1)), (o2, a2)] = pairs {
        let (o1, a1, o2) = (&o1[..n], &a1[..n], &o2[..n]);
        match a2 {
            Some(a2) => {
                let a2 = &a2[..n];
                for i in 0..n {
                    out[i] += o1[i] * a1[i] + o2[i] * a2[i];
                }
            }
            None => {
                for i in 0..n {
                    out[i] += o1[i] * a1[i] + o2[i];
                }
            }
        }
        return;
    }
    for (om, a) in pairs {
        let om = &om[..n];
        match a {
            Some(a) => {
                let a = &a[..n];
                for i in 0..n {
                    out[i] += om[i] * a[i];
                }
            }
            None => {
                for i in 0..n {
                    out[i] += om[i];
                }
            }
        }
    }
}
