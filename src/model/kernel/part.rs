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

/// Host-side context of packing (one candidate).
pub struct PackCtx<'c> {
    pub fs: f64,
    pub cfg: &'c ModelConfig,
    /// The candidate's shaft revolutions r0 + r1 t + r2 t² ([`crate::model::Model::rev_poly`]).
    pub rev: [f64; 3],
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
    /// Whether its packing reads the shaft's revolutions as the polynomial
    /// [`PackCtx::rev`] (a clock at a real ratio to the shaft): a speed profile is no such
    /// polynomial, and the layout refuses the pair.
    pub reads_rev: bool,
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
            reads_rev: false,
        }
    }
}

#[inline]
pub fn f32w(v: f64) -> u32 {
    (v as f32).to_bits()
}

pub use crate::model::fixed::{inc64, mulhi, phase64, quad96, quad_phase};
