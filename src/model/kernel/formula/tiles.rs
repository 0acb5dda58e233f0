#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The CPU tile kernels of a formula's [`super::TileProg`]: the fused forms (a uniform, a
//! line c + a cos(qθ_rot + o), a pulse on a line's phase) and the interpreter of the lowered
//! operations, each a `cpu_kernel!` (AVX2 + FMA or AVX-512 where present).

use super::super::part::{phase64, quad_phase};
use super::super::tile::{cos_u32, exp_neg, rad_to_u32, Tile, T};
use super::{Ins, TLeaf, TOp};

crate::cpu_kernel! {
fn add_uniform(v: f32, out: &mut [f32; T]) {
    for o in out.iter_mut() {
        *o += v;
    }
}
}

crate::cpu_kernel! {
fn add_line(c: f32, a: f32, q: u32, off: u32, tile: &Tile, out: &mut [f32; T]) {
    for i in 0..T {
        out[i] += a.mul_add(cos_u32(tile.rot[i].wrapping_mul(q).wrapping_add(off)), c);
    }
}
}

crate::cpu_kernel! {
fn add_pulse(k: [f32; 4], q: u32, off: u32, tile: &Tile, out: &mut [f32; T]) {
    let [c, a, c2, a2] = k;
    for i in 0..T {
        let x = a.mul_add(cos_u32(tile.rot[i].wrapping_mul(q).wrapping_add(off)), c);
        out[i] += a2.mul_add(exp_neg(x), c2);
    }
}
}

crate::cpu_kernel! {
fn add_line1(k: [f32; 4], tile: &Tile, out: &mut [f32; T]) {
    let [c, a, ra, rb] = k;
    for i in 0..T {
        let x = tile.c1[i].mul_add(ra, tile.s1[i] * rb);
        out[i] += a.mul_add(x, c);
    }
}
}

crate::cpu_kernel! {
fn add_pulse1(k: [f32; 6], tile: &Tile, out: &mut [f32; T]) {
    let [c, a, ra, rb, c2, a2] = k;
    for i in 0..T {
        let x = a.mul_add(tile.c1[i].mul_add(ra, tile.s1[i] * rb), c);
        out[i] += a2.mul_add(exp_neg(x), c2);
    }
}
}

crate::cpu_kernel! {
fn run_tile(ops: &[TOp], inv_fs: usize, w: &[u32], tile: &Tile, reg: &mut [f32], sum: &mut [f32; T]) {
    for (k, op) in ops.iter().enumerate() {
        let (done, rest) = reg.split_at_mut(k * T);
        let out = &mut rest[..T];
        let r = |a: usize| &done[a * T..(a + 1) * T];
        match *op {
            // an f32 constant held in f64 (exact both ways)
            Ins::Num(v) => {
                let v = v as f32;
                out.iter_mut().for_each(|o| *o = v)
            }
            Ins::Leaf(l) => leaf_pass(l, inv_fs, w, tile, done, out),
            Ins::Neg(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = -a[i];
                }
            }
            Ins::Add(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] + b[i];
                }
            }
            Ins::Sub(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] - b[i];
                }
            }
            Ins::Mul(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] * b[i];
                }
            }
            Ins::Div(a, b) => {
                let (a, b) = (r(a), r(b));
                for i in 0..T {
                    out[i] = a[i] / b[i];
                }
            }
            Ins::Powi(a, n) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = a[i].powi(n);
                }
            }
            Ins::Exp(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = exp_neg(a[i]);
                }
            }
            Ins::Sqrt(a) => {
                let a = r(a);
                for i in 0..T {
                    out[i] = a[i].sqrt();
                }
            }
            Ins::Cos(a) | Ins::Sin(a) => {
                // a record value's cos/sin, in u32 cycles as the phase forms
                let a = r(a);
                let quarter = if matches!(*op, Ins::Sin(..)) { 0x4000_0000u32 } else { 0 };
                for i in 0..T {
                    out[i] = cos_u32(rad_to_u32(a[i]).wrapping_sub(quarter));
                }
            }
            // hoisted into the record words (a lowered formula has none)
            Ins::PulseMean(_) => out.iter_mut().for_each(|o| *o = f32::NAN),
        }
    }
    let last = &reg[(ops.len() - 1) * T..ops.len() * T];
    for i in 0..T {
        sum[i] += last[i];
    }
}
}

/// One pass of a tile program's leaf into `out` (`done`: the earlier registers, T each);
/// inlined into [`run_tile`]'s instruction-set versions.
#[inline(always)]
fn leaf_pass(l: TLeaf, inv_fs: usize, w: &[u32], tile: &Tile, done: &[f32], out: &mut [f32]) {
    let word = |i: usize| f32::from_bits(w[i]);
    let r = |a: usize| &done[a * T..(a + 1) * T];
    match l {
        TLeaf::Gain => {
            let g = tile.gain;
            out.iter_mut().for_each(|o| *o = g)
        }
        TLeaf::Word(i) => {
            let v = word(i);
            out.iter_mut().for_each(|o| *o = v)
        }
        TLeaf::T => {
            let s = word(inv_fs);
            for i in 0..T {
                out[i] = tile.k[i] as f32 * s;
            }
        }
        TLeaf::Rot1(a, b) => {
            let (a, b) = (r(a), r(b));
            for i in 0..T {
                out[i] = tile.c1[i].mul_add(a[i], tile.s1[i] * b[i]);
            }
        }
        TLeaf::Cos(m, c, a) | TLeaf::Sin(m, c, a) => {
            let a = r(a);
            // sin x = cos(x − π/2); π/2 is 2^30 in 2^-32 cycles
            let quarter = if matches!(l, TLeaf::Sin(..)) {
                0x4000_0000u32
            } else {
                0
            };
            match c {
                None => {
                    for i in 0..T {
                        let u = tile.rot[i].wrapping_mul(m).wrapping_add(rad_to_u32(a[i]));
                        out[i] = cos_u32(u.wrapping_sub(quarter));
                    }
                }
                Some(b) => {
                    // a clock: its constant, t and t² cycles (exact, fixed.rs)
                    let (c0, hi, lo) = (w[b], w[b + 1], w[b + 2]);
                    let d = (w[b + 3], w[b + 4], w[b + 5]);
                    for i in 0..T {
                        let k = tile.k[i];
                        let u = tile.rot[i]
                            .wrapping_mul(m)
                            .wrapping_add(c0)
                            .wrapping_add(phase64(hi, lo, k))
                            .wrapping_add(quad_phase(d, k))
                            .wrapping_add(rad_to_u32(a[i]));
                        out[i] = cos_u32(u.wrapping_sub(quarter));
                    }
                }
            }
        }
    }
}
