#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! Batch part of a formula effect ([`crate::model::expr`]): its record (the hoisted
//! parameter-only values, packed in f64 on the host), its WGSL term, and a CPU tile
//! interpreter of the same lowered expression (one loop over the tile per operation, f32
//! like the GPU, phases in u32 fixed point, compiled for AVX2+FMA where present).

use super::part::{BatchPart, PackCtx};
use super::tile::{cos_u32, exp_neg, rad_to_u32, Tile, T};
use crate::model::expr::{wgsl, Lowered, L};

/// One operation of the tile program; operands are earlier registers.
#[derive(Debug, Clone, Copy)]
pub enum TOp {
    Num(f32),
    Word(usize),
    T,
    Neg(usize),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Powi(usize, i32),
    Exp(usize),
    Sqrt(usize),
    Cos(u32, usize),
    Sin(u32, usize),
    Gain,
}

/// A lowered formula as tile operations (register k = result of op k; the last is the term).
#[derive(Debug, Clone)]
pub struct TileProg {
    pub ops: Vec<TOp>,
    pub inv_fs: usize,
    fast: Fast,
}

/// A record value: a constant or a record word.
#[derive(Debug, Clone, Copy)]
enum Operand {
    Num(f32),
    Word(usize),
}

impl Operand {
    fn of(l: &L) -> Option<Operand> {
        match l {
            L::Num(v) => Some(Operand::Num(*v)),
            L::Word(i) => Some(Operand::Word(*i)),
            _ => None,
        }
    }
    fn get(self, w: &[u32]) -> f32 {
        match self {
            Operand::Num(v) => v,
            Operand::Word(i) => f32::from_bits(w[i]),
        }
    }
}

/// Programs run without the per-operation passes: one value per record (evaluated once
/// per tile), or a line a·cos(qθ_rot + ψ) (one fused loop; sin: ψ − π/2).
#[derive(Debug, Clone, Copy)]
enum Fast {
    No,
    Uniform,
    Line {
        a: Operand,
        q: u32,
        psi: Operand,
        sin: bool,
    },
}

fn fast_of(l: &L, ops: &[TOp]) -> Fast {
    if !ops
        .iter()
        .any(|o| matches!(o, TOp::T | TOp::Cos(..) | TOp::Sin(..)))
    {
        return Fast::Uniform;
    }
    let line = |a: &L, c: &L| match (Operand::of(a), c) {
        (Some(a), L::Cos(q, psi) | L::Sin(q, psi)) => Operand::of(psi).map(|psi| Fast::Line {
            a,
            q: *q,
            psi,
            sin: matches!(c, L::Sin(..)),
        }),
        _ => None,
    };
    match l {
        L::Mul(a, c) => line(a, c).or_else(|| line(c, a)).unwrap_or(Fast::No),
        _ => Fast::No,
    }
}

impl TileProg {
    pub fn new(l: &Lowered) -> TileProg {
        let mut p = TileProg {
            ops: Vec::new(),
            inv_fs: l.inv_fs_word(),
            fast: Fast::No,
        };
        p.push(&l.body);
        p.fast = fast_of(&l.body, &p.ops);
        p
    }
    fn push(&mut self, l: &L) -> usize {
        let op = match l {
            L::Num(v) => TOp::Num(*v),
            L::Word(i) => TOp::Word(*i),
            L::T => TOp::T,
            L::Neg(a) => TOp::Neg(self.push(a)),
            L::Add(a, b) => TOp::Add(self.push(a), self.push(b)),
            L::Sub(a, b) => TOp::Sub(self.push(a), self.push(b)),
            L::Mul(a, b) => TOp::Mul(self.push(a), self.push(b)),
            L::Div(a, b) => TOp::Div(self.push(a), self.push(b)),
            L::Powi(a, n) => TOp::Powi(self.push(a), *n),
            L::Exp(a) => TOp::Exp(self.push(a)),
            L::Sqrt(a) => TOp::Sqrt(self.push(a)),
            L::Cos(m, a) => TOp::Cos(*m, self.push(a)),
            L::Sin(m, a) => TOp::Sin(*m, self.push(a)),
            L::Gain => TOp::Gain,
        };
        self.ops.push(op);
        self.ops.len() - 1
    }
    /// add += term over one tile (record words `w`, scratch of ops.len()·T floats).
    pub fn run(&self, w: &[u32], tile: &mut Tile, scratch: &mut Vec<f32>) {
        let mut add = tile.add;
        self.run_into(w, tile, scratch, &mut add);
        tile.add = add;
    }
    /// out += term over one tile (an envelope or phase accumulator of a mesh order).
    pub fn run_into(&self, w: &[u32], tile: &Tile, scratch: &mut Vec<f32>, out: &mut [f32; T]) {
        match self.fast {
            Fast::Uniform => add_uniform(self.scalar(w, tile.gain), out),
            Fast::Line { a, q, psi, sin } => {
                // sin x = cos(x − π/2); π/2 is 2^30 in 2^-32 cycles
                let off = rad_to_u32(psi.get(w)).wrapping_sub(if sin { 0x4000_0000 } else { 0 });
                add_line(a.get(w), q, off, tile, out)
            }
            Fast::No => {
                scratch.resize(self.ops.len() * T, 0.0);
                run_tile(&self.ops, self.inv_fs, w, tile, scratch, out);
            }
        }
    }
    /// The value of a program without per-sample operations (f32, as the tile loop).
    fn scalar(&self, w: &[u32], gain: f32) -> f32 {
        let mut r: Vec<f32> = Vec::with_capacity(self.ops.len());
        for op in &self.ops {
            let v = match *op {
                TOp::Num(v) => v,
                TOp::Word(i) => f32::from_bits(w[i]),
                TOp::Gain => gain,
                TOp::Neg(a) => -r[a],
                TOp::Add(a, b) => r[a] + r[b],
                TOp::Sub(a, b) => r[a] - r[b],
                TOp::Mul(a, b) => r[a] * r[b],
                TOp::Div(a, b) => r[a] / r[b],
                TOp::Powi(a, n) => r[a].powi(n),
                TOp::Exp(a) => exp_neg(r[a]),
                TOp::Sqrt(a) => r[a].sqrt(),
                TOp::T | TOp::Cos(..) | TOp::Sin(..) => f32::NAN, // not Fast::Uniform
            };
            r.push(v);
        }
        r.last().copied().unwrap_or(0.0)
    }
}

crate::cpu_kernel! {
fn add_uniform(v: f32, out: &mut [f32; T]) {
    for o in out.iter_mut() {
        *o += v;
    }
}
}

crate::cpu_kernel! {
fn add_line(a: f32, q: u32, off: u32, tile: &Tile, out: &mut [f32; T]) {
    for i in 0..T {
        out[i] = a.mul_add(cos_u32(tile.rot[i].wrapping_mul(q).wrapping_add(off)), out[i]);
    }
}
}

crate::cpu_kernel! {
fn run_tile(ops: &[TOp], inv_fs: usize, w: &[u32], tile: &Tile, reg: &mut [f32], sum: &mut [f32; T]) {
    let word = |i: usize| f32::from_bits(w[i]);
    for (k, op) in ops.iter().enumerate() {
        let (done, rest) = reg.split_at_mut(k * T);
        let out = &mut rest[..T];
        let r = |a: usize| &done[a * T..(a + 1) * T];
        match *op {
            TOp::Num(v) => out.iter_mut().for_each(|o| *o = v),
            TOp::Gain => {
                let g = tile.gain;
                out.iter_mut().for_each(|o| *o = g)
            }
            TOp::Word(i) => {
                let v = word(i);
                out.iter_mut().for_each(|o| *o = v)
            }
            TOp::T => {
                let s = word(inv_fs);
                for i in 0..T {
                    out[i] = tile.k[i] as f32 * s;
                }
            }
            TOp::Neg(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = -a[i];
                }
            }
            TOp::Add(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] + b[i];
                }
            }
            TOp::Sub(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] - b[i];
                }
            }
            TOp::Mul(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] * b[i];
                }
            }
            TOp::Div(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] / b[i];
                }
            }
            TOp::Powi(a, n) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = a[i].powi(n);
                }
            }
            TOp::Exp(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = exp_neg(a[i]);
                }
            }
            TOp::Sqrt(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = a[i].sqrt();
                }
            }
            TOp::Cos(m, a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = cos_u32(tile.rot[i].wrapping_mul(m).wrapping_add(rad_to_u32(a[i])));
                }
            }
            TOp::Sin(m, a) => {
                let a = r(a);
                for i in 0..T {
                    // sin x = cos(x − π/2); π/2 is 2^30 in 2^-32 cycles
                    let u = tile.rot[i].wrapping_mul(m).wrapping_add(rad_to_u32(a[i]));
                    out[i] = cos_u32(u.wrapping_sub(0x4000_0000));
                }
            }
        }
    }
    let last = &reg[(ops.len() - 1) * T..ops.len() * T];
    for i in 0..T {
        sum[i] += last[i];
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
            l.pack(&local, c.fs, w);
        }),
    );
    p.wgsl_sample = Some(Box::new(move |c| {
        let word = |i: usize| c.f(i);
        format!(
            "add += {};",
            wgsl::expr(&l.body, &word, &c.f(l.inv_fs_word()))
        )
    }));
    p.cpu_sample_dyn = Some(Box::new(move |w: &[u32], t: &mut Tile| {
        SCRATCH.with(|s| prog.run(w, t, &mut s.borrow_mut()));
    }));
    p
}
