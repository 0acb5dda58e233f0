// Fixed-point phase helpers shared by batch.wgsl and profile.wgsl (prepended to each):
// phases are u32 cycles (2^-32), advanced from 64-bit increments computed on the host.

const U2RAD: f32 = 1.4629180792671596e-9; // 2π / 2^32

// High word of the 32×32→64 product, from 16-bit halves.
fn mulhi(a: u32, b: u32) -> u32 {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    return a1 * b1 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
}

// Phase of sample k for the 64-bit increment (hi, lo): top word of inc·k mod 2^64.
fn phase64(hi: u32, lo: u32, k: u32) -> u32 {
    return hi * k + mulhi(lo, k);
}

// frac(D k²)·2^32 for D·2^96 = (d2, d1, d0).
fn quad96(d2: u32, d1: u32, d0: u32, k: u32) -> u32 {
    let k0 = k * k;
    let k1 = mulhi(k, k);
    return d2 * k0 + d1 * k1 + mulhi(d1, k0) + mulhi(d0, k1);
}

// u32 cycles → radians in [−π, π).
fn u2rad(u: u32) -> f32 {
    return f32(bitcast<i32>(u)) * U2RAD;
}

