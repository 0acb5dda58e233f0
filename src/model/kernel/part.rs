//! What an effect contributes to the batch evaluator ([`BatchPart`]): its per-candidate
//! parameter record (host packing, shared by both backends), its WGSL snippets and its CPU
//! tile kernels; plus the candidate layout of a whole model and the fixed-point phase helpers.
//!
//! Variables every snippet may use (the generator defines them, the CPU tile mirrors them):
//! `k` (u32, global sample index), `rot` (u32 shaft phase, 2^-32 cycles, after warps),
//! `c1`, `s1` (cos/sin θ_rot), `cth`, `sth` (cos/sin θ = θ_rot + φ), `cphi`, `sphi`,
//! `add` (f32 additive sum, starts at c0 − record mean), `gain` (mesh gain, 1);
//! per mesh order m: `env` (f32 envelope E_m), `phu` (u32 carrier cycles, 2^-32),
//! `phf` (f32 extra phase, rad). p = add + Σ_m env·cos(2π phu/2^32 + phf) (Eq. 12).

use crate::model::ModelConfig;

use super::tile::{OrderAcc, Tile};

/// Names of one effect's record words in WGSL (`pu{n}` the u32 word, `pf{n}` it as f32),
/// and the mesh order being generated.
pub struct WgslCtx {
    pub base: usize,
    /// Mesh order m (order snippets only).
    pub m: usize,
    /// Index of m within the effect's order range (order snippets only).
    pub j: usize,
}

impl WgslCtx {
    /// The effect's word `i` read as f32.
    pub fn f(&self, i: usize) -> String {
        format!("pf{}", self.base + i)
    }
    /// The effect's word `i` as u32.
    pub fn u(&self, i: usize) -> String {
        format!("pu{}", self.base + i)
    }
}

pub type WgslFn<'a> = Box<dyn Fn(&WgslCtx) -> String + Send + Sync + 'a>;
pub type PackFn<'a> = Box<dyn Fn(&[f64], &PackCtx, &mut [u32]) + Send + Sync + 'a>;
/// CPU kernel for a tile: the effect's record words, the tile.
pub type CpuTileFn = fn(&[u32], &mut Tile);
/// CPU tile kernel with its own data (a formula's tile program).
pub type CpuTileDyn<'a> = Box<dyn Fn(&[u32], &mut Tile) + Send + Sync + 'a>;
/// CPU kernel for mesh order m (j its index in the effect's range).
pub type CpuOrderFn = fn(usize, usize, &[u32], &Tile, &mut OrderAcc);
/// CPU order kernel with its own data (a description's generated order program).
pub type CpuOrderDyn<'a> =
    Box<dyn Fn(usize, usize, &[u32], &Tile, &mut OrderAcc) + Send + Sync + 'a>;

/// Host-side context of packing.
pub struct PackCtx<'c> {
    pub fs: f64,
    pub cfg: &'c ModelConfig,
}

/// One effect's part of the batch evaluator (see the module doc for the variables).
pub struct BatchPart<'a> {
    /// u32 words this effect packs per candidate.
    pub words: usize,
    /// Fill `out` (len `words`) from the internal parameter vector; f32 values as bits.
    pub pack: PackFn<'a>,
    /// Mesh orders lo..=hi this effect's order snippet applies to (only orders that carry
    /// a line are generated); `creates` for the effect that creates the carriers.
    pub orders: Option<(usize, usize)>,
    pub creates: bool,
    /// WGSL: before θ is formed (may change `rot`), once per sample, once per order.
    pub wgsl_warp: Option<WgslFn<'a>>,
    pub wgsl_sample: Option<WgslFn<'a>>,
    pub wgsl_order: Option<WgslFn<'a>>,
    /// CPU mirrors of the three snippets.
    pub cpu_warp: Option<CpuTileFn>,
    pub cpu_sample: Option<CpuTileFn>,
    pub cpu_order: Option<CpuOrderFn>,
    /// A per-sample kernel that carries its own program (formula effects), after `cpu_sample`.
    pub cpu_sample_dyn: Option<CpuTileDyn<'a>>,
    /// An order kernel that carries its own program (generated descriptions), after `cpu_order`.
    pub cpu_order_dyn: Option<CpuOrderDyn<'a>>,
}

impl<'a> BatchPart<'a> {
    pub fn new(words: usize, pack: PackFn<'a>) -> Self {
        BatchPart {
            words,
            pack,
            orders: None,
            creates: false,
            wgsl_warp: None,
            wgsl_sample: None,
            wgsl_order: None,
            cpu_warp: None,
            cpu_sample: None,
            cpu_order: None,
            cpu_sample_dyn: None,
            cpu_order_dyn: None,
        }
    }
}

#[inline]
pub fn f32w(v: f64) -> u32 {
    (v as f32).to_bits()
}

/// 64-bit fixed-point phase increment of `cycles_per_sample` (wrapped to [0, 1)):
/// round(frac(c)·2^64) as (hi, lo). Phase of sample k: hi·k + mulhi(lo, k) (mod 2^32).
pub fn inc64(cycles_per_sample: f64) -> (u32, u32) {
    let c = cycles_per_sample.rem_euclid(1.0);
    // c·2^64 has ≤ 53 significant bits: the u128 product is exact up to one unit in 2^-64.
    let v = (c * 18446744073709551616.0).round() as u128 as u64; // saturates at 2^64-1
    ((v >> 32) as u32, v as u32)
}

#[inline(always)]
pub fn mulhi(a: u32, b: u32) -> u32 {
    ((a as u64 * b as u64) >> 32) as u32
}

/// Phase (2^-32 cycles) of sample k for an increment from [`inc64`].
#[inline(always)]
pub fn phase64(hi: u32, lo: u32, k: u32) -> u32 {
    hi.wrapping_mul(k).wrapping_add(mulhi(lo, k))
}

/// 96-bit fixed point of a quadratic phase coefficient D (cycles per sample²), wrapped:
/// (d2, d1, d0) with D·2^96 = d2·2^64 + d1·2^32 + d0 (mod 2^96).
pub fn quad96(d: f64) -> (u32, u32, u32) {
    let v = (d * 2f64.powi(96)).round() as i128; // exact integer of the f64 value
    let v = v as u128;
    ((v >> 64) as u32, (v >> 32) as u32, v as u32)
}

/// frac(D k²)·2^32 from [`quad96`] (error ≤ 3·2^-32 cycles); mirrored in WGSL `quad96`.
#[inline(always)]
pub fn quad_phase(d: (u32, u32, u32), k: u32) -> u32 {
    let k2 = k as u64 * k as u64;
    let (k1, k0) = ((k2 >> 32) as u32, k2 as u32);
    d.0.wrapping_mul(k0)
        .wrapping_add(d.1.wrapping_mul(k1))
        .wrapping_add(mulhi(d.1, k0))
        .wrapping_add(mulhi(d.2, k1))
}
