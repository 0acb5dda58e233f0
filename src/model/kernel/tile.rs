#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The CPU tile vocabulary the effects' kernels are written in: a tile of [`T`] samples in
//! structure-of-arrays form ([`Tile`], [`OrderAcc`]), the `cpu_kernel!` macro (AVX2 + FMA
//! where present) and the f32 polynomial sincos/exp on fixed-point u32 phases. The CPU
//! backend (`batch/cpu.rs`) runs kernels written in it.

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
                if $crate::model::kernel::tile::has_avx2() {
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
