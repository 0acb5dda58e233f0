//! Fixed-point phases (2^-32 cycles in u32): the exact reduction of phases that grow with
//! the sample index k, shared by the formula lowering (`expr`) and the batch kernels
//! (`kernel`, mirrored in shaders/phase.wgsl).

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
