#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! CPU backend of the batch evaluator: rayon over (candidate, sample chunk), tiles of
//! [`T`] samples in structure-of-arrays form, f32 arithmetic with the fixed-point phases of
//! [`super::part`] and polynomial sincos/exp (no libm, no per-sample dyn dispatch: the
//! effects' kernels are called once per tile). Squared residuals are summed in f64.

use rayon::prelude::*;

use super::part::{phase64, Layout};
use super::{BatchError, BatchEvaluator, PreparedRecord};
use crate::model::Model;

/// Samples per tile.
pub const T: usize = 512;
/// Samples per rayon work item.
pub const CHUNK: usize = 64 * T;

/// Per-sample variables of one tile (names as in the WGSL generator).
pub struct Tile {
    pub k: [u32; T],
    pub rot: [u32; T],
    pub c1: [f32; T],
    pub s1: [f32; T],
    pub cth: [f32; T],
    pub sth: [f32; T],
    pub add: [f32; T],
    pub cphi: f32,
    pub sphi: f32,
    pub gain: f32,
    /// Scratch of `breakage_pulse` (the pulse b(θ − θ_b)) and `breakage_shift` (its phase).
    pub pulse: [f32; T],
    pub shift: [u32; T],
}

/// Accumulators of one mesh order over a tile.
pub struct OrderAcc {
    pub env: [f32; T],
    pub phu: [u32; T],
    pub phf: [f32; T],
}

impl Tile {
    fn boxed() -> Box<Tile> {
        Box::new(Tile {
            k: [0; T],
            rot: [0; T],
            c1: [0.0; T],
            s1: [0.0; T],
            cth: [0.0; T],
            sth: [0.0; T],
            add: [0.0; T],
            cphi: 1.0,
            sphi: 0.0,
            gain: 1.0,
            pulse: [0.0; T],
            shift: [0; T],
        })
    }
}

/// Define a tile kernel compiled twice (baseline and AVX2+FMA, chosen at run time).
#[macro_export]
macro_rules! cpu_kernel {
    (fn $name:ident($($a:ident : $t:ty),* $(,)?) $body:block) => {
        pub fn $name($($a: $t),*) {
            #[inline(always)]
            fn inner($($a: $t),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn fast($($a: $t),*) { inner($($a),*) }
                if $crate::batch::cpu::has_avx2() {
                    // SAFETY: the CPU supports avx2 and fma (checked at run time).
                    return unsafe { fast($($a),*) };
                }
            }
            inner($($a),*)
        }
    };
}

#[inline]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

const MAGIC: f32 = 12582912.0; // 1.5·2^23: x + MAGIC − MAGIC rounds to nearest integer

/// (sin, cos) of 2π u/2^32: exact quadrant reduction in u32, minimax polynomials on
/// [−π/4, π/4] (|error| < 2e-7).
#[inline(always)]
pub fn sincos_u32(u: u32) -> (f32, f32) {
    let v = u.wrapping_add(0x2000_0000);
    let q = v >> 30;
    let r = (v & 0x3FFF_FFFF) as i32 - 0x2000_0000;
    let x = r as f32 * 1.462_918_1e-9_f32; // 2π/2^32
    let x2 = x * x;
    let sp = x + x * x2 * (-1.666_665_5e-1 + x2 * (8.332_161e-3 + x2 * -1.951_529_6e-4));
    let cp =
        1.0 - 0.5 * x2 + x2 * x2 * (4.166_664_6e-2 + x2 * (-1.388_731_6e-3 + x2 * 2.443_315_7e-5));
    let swap = q & 1 == 1;
    let (s, c) = if swap { (cp, sp) } else { (sp, cp) };
    let ns = (q >> 1) & 1;
    let nc = ((q + 1) >> 1) & 1;
    (
        f32::from_bits(s.to_bits() ^ (ns << 31)),
        f32::from_bits(c.to_bits() ^ (nc << 31)),
    )
}

/// cos(2π u/2^32) alone: fold to sin(π/2 − |θ|) on [−π/2, π/2], Taylor to x¹¹
/// (|error| < 6e-8 + f32 rounding).
#[inline(always)]
pub fn cos_u32(u: u32) -> f32 {
    let a = (u as i32).unsigned_abs() as i32; // [0, 2^31] ↔ [0, π] (i32::MIN → 2^31 wraps below)
    let z = 0x4000_0000i32.wrapping_sub(a);
    let x = z as f32 * 1.462_918_1e-9_f32;
    let x2 = x * x;
    let p = -2.505_210_8e-8_f32;
    let p = p.mul_add(x2, 2.755_731_9e-6);
    let p = p.mul_add(x2, -1.984_127e-4);
    let p = p.mul_add(x2, 8.333_333e-3);
    let p = p.mul_add(x2, -1.666_666_7e-1);
    let p = p.mul_add(x2, 1.0);
    p * x
}

/// Radians → 2^-32 cycles (wrapped), for the f32 extra phase.
#[inline(always)]
pub fn rad_to_u32(p: f32) -> u32 {
    let c = p * 0.159_154_94_f32;
    let c = (c - ((c + MAGIC) - MAGIC)).clamp(-0.5, 0.499_999_97);
    // SAFETY: |c·2^32| < 2^31 after the clamp (NaN clamps to NaN: guarded below).
    let c = if c.is_nan() { 0.0 } else { c };
    unsafe { (c * 4294967296.0).to_int_unchecked::<i32>() as u32 }
}

/// exp(x) for x ≤ ~0 (pulse shapes): 2^n·2^f, degree-6 polynomial (rel. error < 2e-7).
#[inline(always)]
pub fn exp_neg(x: f32) -> f32 {
    let t = (x * std::f32::consts::LOG2_E).max(-125.0);
    let m = t + MAGIC;
    let n = m.to_bits() as i32 - 0x4B40_0000;
    let f = t - (m - MAGIC);
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11 + f * (0.009_618_13 + f * (0.001_333_36 + f * 1.540_35e-4)))));
    p * f32::from_bits(((n + 127) as u32) << 23)
}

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
    let n = y.len().min(T);
    let mut lanes = [0f32; 16];
    let (yc, ac) = (&y[..n], &add[..n]);
    let mut i = 0;
    while i + 16 <= n {
        for l in 0..16 {
            let r = yc[i + l] - ac[i + l];
            lanes[l] = r.mul_add(r, lanes[l]);
        }
        i += 16;
    }
    let mut tail = 0f64;
    while i < n {
        let r = (yc[i] - ac[i]) as f64;
        tail += r * r;
        i += 1;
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
                if let (Some(f), Some((lo, hi))) = (p.cpu_order, p.orders) {
                    if m >= lo && m <= hi {
                        f(m, m - lo, &w[*off..*off + p.words], tile, acc);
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
            if has_avx2() {
                "avx2+fma"
            } else {
                "baseline simd"
            }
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
