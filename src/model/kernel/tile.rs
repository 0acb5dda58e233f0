#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The CPU tile vocabulary the effects' kernels are written in: a tile of [`T`] samples in
//! structure-of-arrays form ([`Tile`], [`OrderAcc`]), the `cpu_kernel!` macro (AVX2 + FMA
//! or AVX-512 where present, chosen at run time by [`simd_level`]; PULSEFIT_SIMD forces one)
//! and the f32 polynomial sincos/exp on fixed-point u32 phases. The CPU backend
//! (`batch/cpu.rs`) runs kernels written in it.

/// Samples per tile.
pub const T: usize = 512;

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
    /// Per-sample buffers a generated effect's sample stage leaves to its order stage,
    /// one entry per effect (`kernel::described`), found by a short linear scan.
    pub gen: Vec<GenBufs>,
}

/// One generated effect's buffers of the current tile: its shared shapes (f32) and its
/// shared phase rate (u32 cycles), keyed by the effect.
#[derive(Default)]
pub struct GenBufs {
    pub key: usize,
    pub f: Vec<[f32; T]>,
    pub u: Vec<[u32; T]>,
}

/// Accumulators of one mesh order over a tile.
pub struct OrderAcc {
    pub env: [f32; T],
    pub phu: [u32; T],
    pub phf: [f32; T],
}

impl Tile {
    pub(crate) fn boxed() -> Box<Tile> {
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
            gen: Vec::new(),
        })
    }
}

/// Define a tile kernel compiled three times (baseline, AVX2+FMA, AVX-512 F/BW/DQ/VL + FMA),
/// the version run chosen by [`simd_level`] at each call.
#[macro_export]
macro_rules! cpu_kernel {
    (fn $name:ident($($a:ident : $t:ty),* $(,)?) $body:block) => {
        pub fn $name($($a: $t),*) {
            #[inline(always)]
            fn inner($($a: $t),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($a: $t),*) { inner($($a),*) }
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                unsafe fn avx512($($a: $t),*) { inner($($a),*) }
                match $crate::model::kernel::tile::simd_level() {
                    // SAFETY: simd_level never exceeds what the CPU supports (run-time check).
                    $crate::model::kernel::tile::SimdLevel::Avx512 => {
                        return unsafe { avx512($($a),*) }
                    }
                    $crate::model::kernel::tile::SimdLevel::Avx2 => {
                        return unsafe { avx2($($a),*) }
                    }
                    $crate::model::kernel::tile::SimdLevel::Scalar => {}
                }
            }
            inner($($a),*)
        }
    };
}

/// The instruction set the tile kernels run on. Every level computes the same IEEE
/// operations in the same order (FMA only where the kernels write `mul_add`, which the
/// baseline computes with a correctly rounded fma), so the levels agree to the bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Baseline x86-64 (SSE2), or any other architecture.
    Scalar = 1,
    /// AVX2 + FMA (8 f32 lanes).
    Avx2 = 2,
    /// AVX-512 F/BW/DQ/VL + FMA (16 f32 lanes).
    Avx512 = 3,
}

impl SimdLevel {
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Scalar => "scalar",
            SimdLevel::Avx2 => "avx2+fma",
            SimdLevel::Avx512 => "avx512",
        }
    }
    /// f32 lanes of one vector at this level.
    pub fn lanes(self) -> usize {
        match self {
            SimdLevel::Scalar => 4,
            SimdLevel::Avx2 => 8,
            SimdLevel::Avx512 => 16,
        }
    }
    /// `scalar`, `avx2`, `avx512` (PULSEFIT_SIMD's values).
    pub fn parse(s: &str) -> Option<SimdLevel> {
        match s.trim().to_ascii_lowercase().as_str() {
            "scalar" | "baseline" => Some(SimdLevel::Scalar),
            "avx2" => Some(SimdLevel::Avx2),
            "avx512" => Some(SimdLevel::Avx512),
            _ => None,
        }
    }
    fn from_u8(v: u8) -> SimdLevel {
        match v {
            3 => SimdLevel::Avx512,
            2 => SimdLevel::Avx2,
            _ => SimdLevel::Scalar,
        }
    }
}

/// The highest level this CPU supports.
pub fn detected_simd() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    {
        use std::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512bw") && has!("avx512dq") && has!("avx512vl") {
            return SimdLevel::Avx512;
        }
        if avx2 {
            return SimdLevel::Avx2;
        }
    }
    SimdLevel::Scalar
}

/// 0: not chosen yet; else a `SimdLevel as u8`.
static LEVEL: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// The level the kernels run on: the highest the CPU supports, or PULSEFIT_SIMD
/// (`scalar`, `avx2`, `avx512`; one above the CPU's is lowered to the CPU's; another value
/// is ignored), or [`force_simd`]'s. Chosen once per process (one relaxed load a call).
#[inline]
pub fn simd_level() -> SimdLevel {
    use std::sync::atomic::Ordering;
    match LEVEL.load(Ordering::Relaxed) {
        0 => {
            let want = std::env::var("PULSEFIT_SIMD")
                .ok()
                .and_then(|v| SimdLevel::parse(&v));
            let l = want.map_or(detected_simd(), |w| w.min(detected_simd()));
            LEVEL.store(l as u8, Ordering::Relaxed);
            l
        }
        v => SimdLevel::from_u8(v),
    }
}

/// Run the kernels on `level` from now on (lowered to the CPU's; None: back to the
/// default of [`simd_level`]); returns the level that runs. Process-wide: for tests and
/// benches that compare levels, one at a time.
pub fn force_simd(level: Option<SimdLevel>) -> SimdLevel {
    use std::sync::atomic::Ordering;
    match level {
        Some(l) => {
            let l = l.min(detected_simd());
            LEVEL.store(l as u8, Ordering::Relaxed);
            l
        }
        None => {
            LEVEL.store(0, Ordering::Relaxed);
            simd_level()
        }
    }
}

/// Whether the kernels run on AVX2 + FMA or wider.
#[inline]
pub fn has_avx2() -> bool {
    simd_level() >= SimdLevel::Avx2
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
