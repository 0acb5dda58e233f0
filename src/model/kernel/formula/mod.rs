#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! Batch part of a formula effect ([`crate::model::expr`]): its record (the hoisted
//! parameter-only values, packed in f64 on the host), its WGSL term, and a CPU tile
//! interpreter of the same lowered expression (one loop over the tile per operation, f32
//! like the GPU, phases in u32 fixed point, compiled for AVX2+FMA where present).

use super::part::{BatchPart, PackCtx};
use super::tile::{cos_u32, exp_neg, rad_to_u32, Tile, T};
use crate::model::expr::ir::{Ins, Leaf, Prog};
use crate::model::expr::{wgsl, Lowered, Ph, L, P, S};

mod tiles;
use tiles::{add_line, add_line1, add_pulse, add_pulse1, add_uniform, run_tile};

/// A record value: a number, word i, the record's gain times word i.
#[derive(Debug, Clone, Copy)]
pub(crate) enum UVal {
    Num(f32),
    Word(usize),
    GainWord(usize),
}

impl UVal {
    /// The same word `off` further on (a unit's word in the effect's record).
    pub(crate) fn shifted(self, off: usize) -> UVal {
        match self {
            UVal::Word(i) => UVal::Word(i + off),
            UVal::GainWord(i) => UVal::GainWord(i + off),
            n => n,
        }
    }
    /// Its value from the record words and the gain.
    #[inline(always)]
    pub(crate) fn value(self, w: &[u32], gain: f32) -> f32 {
        match self {
            UVal::Num(v) => v,
            UVal::Word(i) => f32::from_bits(w[i]),
            UVal::GainWord(i) => gain * f32::from_bits(w[i]),
        }
    }
}

/// What the tile program reads besides the shared operations ([`Ins`]; its `Num` is an f32
/// held in f64, `Exp` is exp_neg, `Cos`/`Sin` of a register in rad go through the u32
/// phase, as on the GPU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TLeaf {
    Word(usize),
    T,
    Gain,
    /// cos/sin of shaft multiple, clock words (first word index) and register offset.
    Cos(u32, Option<usize>, usize),
    Sin(u32, Option<usize>, usize),
    /// c1·a + s1·b ([`L::Rot1`]).
    Rot1(usize, usize),
}

impl Leaf<usize> for TLeaf {
    fn operands(&self) -> [Option<usize>; 2] {
        match *self {
            TLeaf::Word(_) | TLeaf::T | TLeaf::Gain => [None, None],
            TLeaf::Cos(_, _, a) | TLeaf::Sin(_, _, a) => [Some(a), None],
            TLeaf::Rot1(a, b) => [Some(a), Some(b)],
        }
    }
}

/// One operation of the tile program; operands are earlier registers.
pub type TOp = Ins<TLeaf>;

/// A lowered formula as tile operations (register k = result of op k; the last is the term).
#[derive(Debug, Clone)]
pub struct TileProg {
    /// The operations, shared sub-expressions once (no derivative slots: f32 values only).
    pub prog: Prog<TLeaf>,
    pub inv_fs: usize,
    fast: Fast,
}

/// Whether a lowered expression is one value per record (no t, no phase).
fn uniform(l: &L) -> bool {
    match l {
        L::Num(_) | L::Word(_) | L::Gain => true,
        // cos/sin of a record value (no θ_rot multiple, no clock), e.g. cos φ
        L::Cos(ph, a) | L::Sin(ph, a) if ph.is_zero() => uniform(a),
        L::T | L::Cos(..) | L::Sin(..) | L::Rot1(..) => false,
        L::Neg(a) | L::Powi(a, _) | L::Exp(a) | L::Sqrt(a) => uniform(a),
        L::Add(a, b) | L::Sub(a, b) | L::Mul(a, b) | L::Div(a, b) => uniform(a) && uniform(b),
    }
}

/// The value of a uniform expression (f32, as the tile loop).
fn eval_uniform_l(l: &L, w: &[u32], gain: f32) -> f32 {
    let e = |a: &L| eval_uniform_l(a, w, gain);
    match l {
        L::Num(v) => *v,
        L::Word(i) => f32::from_bits(w[*i]),
        L::Gain => gain,
        L::Neg(a) => -e(a),
        L::Add(a, b) => e(a) + e(b),
        L::Sub(a, b) => e(a) - e(b),
        L::Mul(a, b) => e(a) * e(b),
        L::Div(a, b) => e(a) / e(b),
        L::Powi(a, n) => e(a).powi(*n),
        L::Exp(a) => exp_neg(e(a)),
        L::Sqrt(a) => e(a).sqrt(),
        // as the tile loop: the phase in u32 cycles, the cos polynomial
        L::Cos(ph, a) if ph.is_zero() => cos_u32(rad_to_u32(e(a))),
        L::Sin(ph, a) if ph.is_zero() => cos_u32(rad_to_u32(e(a)).wrapping_sub(0x4000_0000)),
        L::T | L::Cos(..) | L::Sin(..) | L::Rot1(..) => f32::NAN, // not uniform
    }
}

/// A uniform lowered expression over the local parameters (its words' expressions);
/// None where it reads the gain.
fn l_to_s(l: &L, words: &[S]) -> Option<S> {
    let e = |a: &L| l_to_s(a, words).map(Box::new);
    Some(match l {
        L::Num(v) => S::Num(*v as f64),
        L::Word(i) => words.get(*i)?.clone(),
        L::Neg(a) => S::Neg(e(a)?),
        L::Add(a, b) => S::Add(e(a)?, e(b)?),
        L::Sub(a, b) => S::Sub(e(a)?, e(b)?),
        L::Mul(a, b) => S::Mul(e(a)?, e(b)?),
        L::Div(a, b) => S::Div(e(a)?, e(b)?),
        L::Powi(a, n) => S::Powi(e(a)?, *n),
        L::Exp(a) => S::Exp(e(a)?),
        L::Sqrt(a) => S::Sqrt(e(a)?),
        L::Cos(ph, a) | L::Sin(ph, a) if ph.is_zero() => {
            let p = Box::new(P {
                mult: 0,
                off: l_to_s(a, words)?,
            });
            if matches!(l, L::Cos(..)) {
                S::Cos(p)
            } else {
                S::Sin(p)
            }
        }
        L::T | L::Gain | L::Cos(..) | L::Sin(..) | L::Rot1(..) => return None,
    })
}

/// c + a·f with c, a uniform (f the rest), as lowered expressions.
#[derive(Debug, Clone)]
struct Affine {
    c: L,
    a: L,
}

/// The forms run as one fused loop instead of a pass per operation:
/// c + a·cos(qθ_rot + ψ) (a line, cos θ, cos φ − cos θ), optionally inside
/// c2 + a2·exp(·) (the von Mises pulses), ψ, c, a, c2, a2 one value per record.
#[derive(Debug, Clone)]
struct Fused {
    core: Core,
    inner: Affine,
    outer: Option<Affine>,
}

/// The per-sample core of a fused form.
#[derive(Debug, Clone)]
enum Core {
    /// cos(qθ_rot + ψ) (sin: ψ − π/2), the cosine polynomial.
    Poly { q: u32, psi: L, sin: bool },
    /// c1·a + s1·b (θ_rot + ψ from the tile's cos/sin θ_rot, [`L::Rot1`]).
    Rot1 { a: L, b: L },
}

fn bx(l: L) -> Box<L> {
    Box::new(l)
}

/// l = c + a·g(x) with g matched by `core` (returns the core's data and its own affine).
fn affine<R>(l: &L, core: &dyn Fn(&L) -> Option<R>) -> Option<(R, Affine)> {
    if let Some(r) = core(l) {
        return Some((
            r,
            Affine {
                c: L::Num(0.0),
                a: L::Num(1.0),
            },
        ));
    }
    let (r, f, u, op) = match l {
        L::Neg(x) => {
            let (r, f) = affine(x, core)?;
            return Some((
                r,
                Affine {
                    c: L::Neg(bx(f.c)),
                    a: L::Neg(bx(f.a)),
                },
            ));
        }
        L::Mul(x, u) | L::Add(x, u) | L::Sub(x, u) if uniform(u) => {
            let (r, f) = affine(x, core)?;
            (r, f, (**u).clone(), l)
        }
        L::Mul(u, x) | L::Add(u, x) if uniform(u) => {
            let (r, f) = affine(x, core)?;
            (r, f, (**u).clone(), l)
        }
        L::Sub(u, x) if uniform(u) => {
            let (r, f) = affine(x, core)?;
            return Some((
                r,
                Affine {
                    c: L::Sub(bx((**u).clone()), bx(f.c)),
                    a: L::Neg(bx(f.a)),
                },
            ));
        }
        _ => return None,
    };
    let f = match op {
        L::Mul(..) => Affine {
            c: L::Mul(bx(f.c), bx(u.clone())),
            a: L::Mul(bx(f.a), bx(u)),
        },
        L::Add(..) => Affine {
            c: L::Add(bx(f.c), bx(u)),
            a: f.a,
        },
        _ => Affine {
            c: L::Sub(bx(f.c), bx(u)),
            a: f.a,
        },
    };
    Some((r, f))
}

fn fused_of(l: &L) -> Option<Fused> {
    let trig = |l: &L| match l {
        L::Cos(Ph { mult, clock: None }, psi) | L::Sin(Ph { mult, clock: None }, psi)
            if uniform(psi) =>
        {
            Some(Core::Poly {
                q: *mult,
                psi: (**psi).clone(),
                sin: matches!(l, L::Sin(..)),
            })
        }
        L::Rot1(a, b) if uniform(a) && uniform(b) => Some(Core::Rot1 {
            a: (**a).clone(),
            b: (**b).clone(),
        }),
        _ => None,
    };
    if let Some((core, inner)) = affine(l, &trig) {
        return Some(Fused {
            core,
            inner,
            outer: None,
        });
    }
    let ex = |l: &L| match l {
        L::Exp(x) => affine(x, &trig),
        _ => None,
    };
    let ((core, inner), outer) = affine(l, &ex)?;
    Some(Fused {
        core,
        inner,
        outer: Some(outer),
    })
}

/// Programs run without the per-operation passes: one value per record (evaluated once
/// per tile), or a [`Fused`] form.
#[derive(Debug, Clone)]
enum Fast {
    No,
    Uniform(L),
    Fused(Fused),
}

fn fast_of(l: &L) -> Fast {
    if uniform(l) {
        return Fast::Uniform(l.clone());
    }
    fused_of(l).map_or(Fast::No, Fast::Fused)
}

impl TileProg {
    pub fn new(l: &Lowered) -> TileProg {
        let mut p = TileProg {
            prog: Prog::default(),
            inv_fs: l.inv_fs_word(),
            fast: Fast::No,
        };
        p.push(&l.body, l);
        p.fast = fast_of(&l.body);
        p
    }
    /// Its value when it is one value per record (a uniform program), else None.
    pub(crate) fn uniform_value(&self, w: &[u32], gain: f32) -> Option<f32> {
        let Fast::Uniform(l) = &self.fast else {
            return None;
        };
        // the common forms without the tree walk (called per order and tile): a word, a
        // number, the gain times a word (mesh's `gain * a_h{m}`); the same operations
        let word = |i: &usize| f32::from_bits(w[*i]);
        Some(match l {
            L::Word(i) => word(i),
            L::Num(v) => *v,
            L::Mul(a, b) => match (&**a, &**b) {
                (L::Gain, L::Word(i)) => gain * word(i),
                (L::Word(i), L::Gain) => word(i) * gain,
                _ => eval_uniform_l(l, w, gain),
            },
            _ => eval_uniform_l(l, w, gain),
        })
    }
    /// Its value as a plain record value (a number, a word, the gain times a word), the
    /// forms an order stage reads without evaluating the formula; word indices are the
    /// program's.
    pub(crate) fn simple(&self) -> Option<UVal> {
        let Fast::Uniform(l) = &self.fast else {
            return None;
        };
        match l {
            L::Word(i) => Some(UVal::Word(*i)),
            L::Num(v) => Some(UVal::Num(*v)),
            L::Mul(a, b) => match (&**a, &**b) {
                (L::Gain, L::Word(i)) | (L::Word(i), L::Gain) => Some(UVal::GainWord(*i)),
                _ => None,
            },
            _ => None,
        }
    }
    /// q of a line c + a·cos(qθ_rot + ψ) (sin too), q ≥ 1, with c, a, ψ record values.
    pub(crate) fn line_q(&self) -> Option<u32> {
        match &self.fast {
            Fast::Fused(Fused {
                core: Core::Poly { q, .. },
                outer: None,
                ..
            }) if *q >= 1 => Some(*q),
            Fast::Fused(Fused {
                core: Core::Rot1 { .. },
                outer: None,
                ..
            }) => Some(1),
            _ => None,
        }
    }
    /// A line ([`Self::line_q`]) as (C, A, B) of C + A cos qθ_rot + B sin qθ_rot over the
    /// local parameters, `words` the hoisted values of its lowered formula (None where it
    /// reads the record's gain, which is known only per sample).
    pub(crate) fn line_s(&self, words: &[S]) -> Option<(S, S, S)> {
        let Fast::Fused(f) = &self.fast else {
            return None;
        };
        let e = |l: &L| l_to_s(l, words);
        let (c, a) = (e(&f.inner.c)?, e(&f.inner.a)?);
        let trig = |cos: bool, psi: &S| {
            let p = Box::new(P {
                mult: 0,
                off: psi.clone(),
            });
            if cos {
                S::Cos(p)
            } else {
                S::Sin(p)
            }
        };
        let mul = |x: &S, y: S| S::Mul(Box::new(x.clone()), Box::new(y));
        Some(match &f.core {
            Core::Poly { psi, sin, .. } => {
                let psi = e(psi)?;
                if *sin {
                    (c, mul(&a, trig(false, &psi)), mul(&a, trig(true, &psi)))
                } else {
                    (
                        c,
                        mul(&a, trig(true, &psi)),
                        S::Neg(Box::new(mul(&a, trig(false, &psi)))),
                    )
                }
            }
            Core::Rot1 { a: ra, b: rb } => (c, mul(&a, e(ra)?), mul(&a, e(rb)?)),
        })
    }
    /// The register of `l` (the root is the last: a tree is never its own subtree).
    fn push(&mut self, l: &L, lw: &Lowered) -> usize {
        let clock = |ph: &Ph| ph.clock.map(|j| lw.clock_word(j));
        let op = match l {
            L::Num(v) => Ins::Num(*v as f64),
            L::Word(i) => Ins::Leaf(TLeaf::Word(*i)),
            L::T => Ins::Leaf(TLeaf::T),
            L::Neg(a) => Ins::Neg(self.push(a, lw)),
            L::Add(a, b) => Ins::Add(self.push(a, lw), self.push(b, lw)),
            L::Sub(a, b) => Ins::Sub(self.push(a, lw), self.push(b, lw)),
            L::Mul(a, b) => Ins::Mul(self.push(a, lw), self.push(b, lw)),
            L::Div(a, b) => Ins::Div(self.push(a, lw), self.push(b, lw)),
            L::Powi(a, n) => Ins::Powi(self.push(a, lw), *n),
            L::Exp(a) => Ins::Exp(self.push(a, lw)),
            L::Sqrt(a) => Ins::Sqrt(self.push(a, lw)),
            // a record value's cos/sin: the shared operation (the phase without a shaft or
            // clock part)
            L::Cos(m, a) if m.is_zero() => Ins::Cos(self.push(a, lw)),
            L::Sin(m, a) if m.is_zero() => Ins::Sin(self.push(a, lw)),
            L::Cos(m, a) => Ins::Leaf(TLeaf::Cos(m.mult, clock(m), self.push(a, lw))),
            L::Sin(m, a) => Ins::Leaf(TLeaf::Sin(m.mult, clock(m), self.push(a, lw))),
            L::Gain => Ins::Leaf(TLeaf::Gain),
            L::Rot1(a, b) => Ins::Leaf(TLeaf::Rot1(self.push(a, lw), self.push(b, lw))),
        };
        self.prog.push(op, &[])
    }
    /// add += term over one tile (record words `w`, scratch of prog.len()·T floats).
    pub fn run(&self, w: &[u32], tile: &mut Tile, scratch: &mut Vec<f32>) {
        let mut add = tile.add;
        self.run_into(w, tile, scratch, &mut add);
        tile.add = add;
    }
    /// out += term over one tile (an envelope or phase accumulator of a mesh order).
    pub fn run_into(&self, w: &[u32], tile: &Tile, scratch: &mut Vec<f32>, out: &mut [f32; T]) {
        match &self.fast {
            Fast::Uniform(l) => add_uniform(eval_uniform_l(l, w, tile.gain), out),
            Fast::Fused(f) => {
                let g = tile.gain;
                let v = |l: &L| eval_uniform_l(l, w, g);
                let (c, a) = (v(&f.inner.c), v(&f.inner.a));
                match &f.core {
                    Core::Poly { q, psi, sin } => {
                        // sin x = cos(x − π/2); π/2 is 2^30 in 2^-32 cycles
                        let off =
                            rad_to_u32(v(psi)).wrapping_sub(if *sin { 0x4000_0000 } else { 0 });
                        match &f.outer {
                            None => add_line(c, a, *q, off, tile, out),
                            Some(o) => add_pulse([c, a, v(&o.c), v(&o.a)], *q, off, tile, out),
                        }
                    }
                    Core::Rot1 { a: ra, b: rb } => {
                        let (ra, rb) = (v(ra), v(rb));
                        match &f.outer {
                            None => add_line1([c, a, ra, rb], tile, out),
                            Some(o) => add_pulse1([c, a, ra, rb, v(&o.c), v(&o.a)], tile, out),
                        }
                    }
                }
            }
            Fast::No => {
                scratch.resize(self.prog.len() * T, 0.0);
                run_tile(&self.prog.ins, self.inv_fs, w, tile, scratch, out);
            }
        }
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The batch part of an additive formula term; `idx[j]` is the model index of local
/// parameter j.
pub fn part<'a>(l: &'a Lowered, idx: &'a [usize]) -> BatchPart<'a> {
    let prog = TileProg::new(l);
    let mut p = BatchPart::new(
        l.n_words(),
        Box::new(move |x: &[f64], c: &PackCtx, w: &mut [u32]| {
            let local: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
            l.pack(&local, c.fs, &c.rev, w);
        }),
    );
    p.reads_rev = l.follows_rev();
    p.wgsl_sample = Some(Box::new(move |c| {
        let (f, u) = (|i: usize| c.f(i), |i: usize| c.u(i));
        format!("add += {};", wgsl::body(&wgsl::Words { f: &f, u: &u, l }))
    }));
    p.cpu_sample_dyn = Some(Box::new(move |w: &[u32], t: &mut Tile| {
        SCRATCH.with(|s| prog.run(w, t, &mut s.borrow_mut()));
    }));
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::expr::Expr;

    /// The fused forms (lines, cos θ, cos φ − cos θ, the pulses) and the uniform ones equal
    /// the per-operation interpreter of the same program, and are the ones taken.
    #[test]
    fn fast_forms_equal_the_interpreter() {
        let names: Vec<String> = ["a", "p", "k", "phi"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let x = [1.7, 0.4, 3.5, -0.8];
        let mut tile = Tile::boxed();
        for i in 0..T {
            tile.k[i] = i as u32;
            tile.rot[i] = (i as u32).wrapping_mul(0x9E37_79B9);
            // cos/sin θ_rot as the backends hold them (the θ_rot + ψ forms read them)
            let (s, c) = crate::model::kernel::tile::sincos_u32(tile.rot[i]);
            (tile.c1[i], tile.s1[i]) = (c, s);
        }
        tile.gain = 1.3;
        for (src, fused) in [
            ("a * cos(order(3) + p)", true),
            ("sin(order(2) - p) * a", true),
            ("cos(theta)", true),
            ("a * (cos(phi) - cos(theta))", true),
            ("a * pulse(theta_rot - p, k)", true),
            ("k * a^2 * pulse(theta - p, k)", true),
            ("a * k + p", true),
            ("a * cos(theta) * cos(order(2))", false),
        ] {
            let e = Expr::new(src, &names, 9).unwrap();
            let l = e.lower();
            let mut w = vec![0u32; l.n_words()];
            l.pack(&x, 20480.0, &[0.0, 17.5, 0.0], &mut w);
            let fast = TileProg::new(&l);
            assert_eq!(!matches!(fast.fast, Fast::No), fused, "{src}: {:?}", l.body);
            let slow = TileProg {
                fast: Fast::No,
                ..fast.clone()
            };
            let (mut a, mut b) = ([0f32; T], [0f32; T]);
            let mut sc = Vec::new();
            fast.run_into(&w, &tile, &mut sc, &mut a);
            slow.run_into(&w, &tile, &mut sc, &mut b);
            let d = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0f32, f32::max);
            let s = b.iter().fold(0f32, |m, v| m.max(v.abs()));
            assert!(s > 0.1 && d <= 2e-6 * s, "{src}: {d:e} of {s:e}");
        }
    }

    /// A cos/sin of a record value (the gain, not hoisted) is the shared Cos/Sin of the
    /// program, and the interpreter gives the per-record evaluation to the bit.
    #[test]
    fn record_cos_is_the_shared_operation() {
        let names: Vec<String> = ["a", "g"].iter().map(|s| s.to_string()).collect();
        let mut tile = Tile::boxed();
        tile.gain = 0.7;
        for (src, cos) in [("a * cos(g)", true), ("sin(g) / a", false)] {
            let e = Expr::new(src, &names, 9).unwrap();
            let l = e.lower_with_gain(Some(1));
            let mut w = vec![0u32; l.n_words()];
            l.pack(&[1.9, 0.0], 20480.0, &[0.0, 17.5, 0.0], &mut w);
            let fast = TileProg::new(&l);
            let shared = fast
                .prog
                .ins
                .iter()
                .filter(|o| matches!(o, Ins::Cos(_) | Ins::Sin(_)))
                .count();
            assert_eq!(shared, 1, "{src}: {:?}", fast.prog.ins);
            let want = fast.uniform_value(&w, tile.gain).unwrap();
            let trig = if cos { 0.7f32.cos() } else { 0.7f32.sin() };
            assert!((want - if cos { 1.9 * trig } else { trig / 1.9 }).abs() < 1e-5);
            let slow = TileProg {
                fast: Fast::No,
                ..fast.clone()
            };
            let mut out = [0f32; T];
            slow.run_into(&w, &tile, &mut Vec::new(), &mut out);
            assert!(out.iter().all(|v| v.to_bits() == want.to_bits()), "{src}");
        }
    }
}
