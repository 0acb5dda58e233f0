#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! CPU backend of the batch evaluator: rayon over (candidate, sample chunk), tiles of
//! [`T`] samples in structure-of-arrays form, f32 arithmetic with the fixed-point phases of
//! [`super::part`] and polynomial sincos/exp (no libm, no per-sample dyn dispatch: the
//! effects' kernels are called once per tile). Squared residuals are summed in f64.

use rayon::prelude::*;

use super::part::{phase64, Layout};
use super::{BatchError, BatchEvaluator, PreparedRecord};
use crate::cpu_kernel;
use crate::model::Model;

pub use crate::model::kernel::tile::*;

/// Samples per rayon work item.
pub const CHUNK: usize = 64 * T;

cpu_kernel! {
fn base_tile(tile: &mut Tile, k0: u32, hi: u32, lo: u32) {
    for i in 0..T {
        let k = k0.wrapping_add(i as u32);
        tile.k[i] = k;
        tile.rot[i] = phase64(hi, lo, k);
    }
}
}

cpu_kernel! {
fn angle_tile(tile: &mut Tile, c0: f32) {
    let (cp, sp) = (tile.cphi, tile.sphi);
    for i in 0..T {
        let (s, c) = sincos_u32(tile.rot[i]);
        tile.c1[i] = c;
        tile.s1[i] = s;
        tile.cth[i] = c * cp - s * sp;
        tile.sth[i] = s * cp + c * sp;
        tile.add[i] = c0;
    }
}
}

cpu_kernel! {
fn order_reset(acc: &mut OrderAcc) {
    for i in 0..T {
        acc.env[i] = 0.0;
        acc.phu[i] = 0;
        acc.phf[i] = 0.0;
    }
}
}

cpu_kernel! {
fn order_finish(acc: &OrderAcc, add: &mut [f32; T]) {
    for i in 0..T {
        let c = cos_u32(acc.phu[i].wrapping_add(rad_to_u32(acc.phf[i])));
        add[i] = acc.env[i].mul_add(c, add[i]);
    }
}
}

cpu_kernel! {
fn residual_sum(y: &[f32], add: &[f32; T], out: &mut f64) {
    // 16 f32 lanes of ≤ 32 terms each (T = 512), then f64: relative error ≲ 32·2^-24.
    // Blocks of 16 as arrays (no bounds checks): one zmm, two ymm or four xmm a block.
    let n = y.len().min(T);
    let mut lanes = [0f32; 16];
    let (yb, ab) = (y[..n].chunks_exact(16), add[..n].chunks_exact(16));
    let (yr, ar) = (yb.remainder(), ab.remainder());
    for (yc, ac) in yb.zip(ab) {
        let (yc, ac): (&[f32; 16], &[f32; 16]) = (yc.try_into().unwrap(), ac.try_into().unwrap());
        for l in 0..16 {
            let r = yc[l] - ac[l];
            lanes[l] = r.mul_add(r, lanes[l]);
        }
    }
    let mut tail = 0f64;
    for (&yv, &av) in yr.iter().zip(ar) {
        let r = (yv - av) as f64;
        tail += r * r;
    }
    *out += lanes.iter().map(|&v| v as f64).sum::<f64>() + tail;
}
}

/// J of one candidate (packed record `w`) over samples [s0, s1) of the prepared record.
pub(crate) fn eval_span(
    layout: &Layout,
    w: &[u32],
    y: &[f32],
    s0: usize,
    s1: usize,
    tile: &mut Tile,
    acc: &mut OrderAcc,
) -> f64 {
    let c0 = f32::from_bits(w[0]);
    tile.cphi = f32::from_bits(w[3]);
    tile.sphi = f32::from_bits(w[4]);
    let mut j = 0.0;
    let mut s = s0;
    while s < s1 {
        let e = (s + T).min(s1);
        base_tile(tile, s as u32, w[1], w[2]);
        for (off, p) in &layout.parts {
            if let Some(f) = p.cpu_warp {
                f(&w[*off..*off + p.words], tile);
            }
        }
        angle_tile(tile, c0);
        tile.gain = 1.0;
        for (off, p) in &layout.parts {
            if let Some(f) = p.cpu_sample {
                f(&w[*off..*off + p.words], tile);
            }
            if let Some(f) = &p.cpu_sample_dyn {
                f(&w[*off..*off + p.words], tile);
            }
        }
        for &m in &layout.carriers {
            order_reset(acc);
            for (off, p) in &layout.parts {
                if let Some((lo, hi)) = p.orders {
                    if m >= lo && m <= hi {
                        let pw = &w[*off..*off + p.words];
                        if let Some(f) = p.cpu_order {
                            f(m, m - lo, pw, tile, acc);
                        }
                        if let Some(f) = &p.cpu_order_dyn {
                            f(m, m - lo, pw, tile, acc);
                        }
                    }
                }
            }
            order_finish(acc, &mut tile.add);
        }
        residual_sum(&y[s..e], &tile.add, &mut j);
        s = e;
    }
    j
}

/// The CPU batch evaluator (also the GPU path's fallback).
#[derive(Default)]
pub struct CpuBatch {
    prepared: Option<PreparedRecord>,
}

impl CpuBatch {
    pub fn new() -> Self {
        CpuBatch::default()
    }
}

/// Finish on the CPU the candidates a lost device left: those after the `done.len()` it
/// evaluated, appended to `done` in order.
pub(crate) fn finish_on_cpu(
    model: &Model,
    rec: &PreparedRecord,
    fs: f64,
    candidates: &[f64],
    done: &mut Vec<f64>,
) -> Result<(), BatchError> {
    let rest = &candidates[done.len() * model.n_params()..];
    done.extend(evaluate_prepared(model, rec, fs, rest)?);
    Ok(())
}

/// Evaluate candidates on the CPU against a prepared record.
pub(crate) fn evaluate_prepared(
    model: &Model,
    rec: &PreparedRecord,
    fs: f64,
    candidates: &[f64],
) -> Result<Vec<f64>, BatchError> {
    let layout = Layout::new(model)?;
    let packed = layout.pack(candidates, fs, rec.mean);
    let c = candidates.len() / model.n_params();
    let n = rec.y.len();
    let chunks = n.div_ceil(CHUNK).max(1);
    let stride = layout.stride;
    let partial: Vec<f64> = (0..c * chunks)
        .into_par_iter()
        .map_init(
            || {
                (
                    Tile::boxed(),
                    Box::new(OrderAcc {
                        env: [0.0; T],
                        phu: [0; T],
                        phf: [0.0; T],
                    }),
                )
            },
            |(tile, acc), item| {
                let (ci, ch) = (item / chunks, item % chunks);
                let s0 = ch * CHUNK;
                let s1 = (s0 + CHUNK).min(n);
                eval_span(
                    &layout,
                    &packed[ci * stride..(ci + 1) * stride],
                    &rec.y,
                    s0,
                    s1,
                    tile,
                    acc,
                )
            },
        )
        .collect();
    Ok(partial.chunks(chunks).map(|p| p.iter().sum()).collect())
}

impl BatchEvaluator for CpuBatch {
    fn name(&self) -> String {
        format!(
            "cpu (rayon, {} threads, {})",
            rayon::current_num_threads(),
            simd_level().name()
        )
    }
    fn evaluate(
        &mut self,
        model: &Model,
        record: &[f64],
        fs: f64,
        candidates: &[f64],
    ) -> Result<Vec<f64>, BatchError> {
        super::check_input(model, record, candidates)?;
        let rec = PreparedRecord::cached(&mut self.prepared, record);
        evaluate_prepared(model, rec, fs, candidates)
    }
}
