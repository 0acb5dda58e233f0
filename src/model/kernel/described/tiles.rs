#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The CPU tile kernels of a generated effect's batch part ([`super::Generated::part`]): an
//! order's record values and shape added in the passes it has, a shared t rate, the additive
//! lines by the angle-sum recurrence, exact u32 phases, the warps; each a `cpu_kernel!`
//! (AVX2 + FMA or AVX-512 where present).

use crate::model::kernel::part::{phase64, quad_phase};
use crate::model::kernel::tile::{OrderAcc, Tile, T};

crate::cpu_kernel! {
fn order_tile(k: [f32; 2], sh: Option<(f32, &[f32; T])>, ph: [u32; 3], rate: Option<&[u32; T]>, t: &Tile, acc: &mut OrderAcc) {
    // the order's record values summed once: env += E (+ k·shape), phu += q·rot + c0
    // (+ m·rate phase), phf += F
    let ([env_c, phf_c], [mult, c0, qm]) = (k, ph);
    if sh.is_none() && rate.is_none() && env_c != 0.0 && phf_c != 0.0 && (mult != 0 || c0 != 0) {
        // a carrier (mesh): the three accumulators in one pass
        for i in 0..T {
            acc.env[i] += env_c;
            acc.phu[i] = acc.phu[i].wrapping_add(t.rot[i].wrapping_mul(mult)).wrapping_add(c0);
            acc.phf[i] += phf_c;
        }
        return;
    }
    match sh {
        // (no `+ 0.0` pass where the order has no constant part: mesh_am's k·cos θ)
        Some((ks, s)) if env_c == 0.0 => {
            for i in 0..T {
                acc.env[i] = ks.mul_add(s[i], acc.env[i]);
            }
        }
        Some((ks, s)) => {
            for i in 0..T {
                acc.env[i] = ks.mul_add(s[i], acc.env[i] + env_c);
            }
        }
        None if env_c != 0.0 => {
            for i in 0..T {
                acc.env[i] += env_c;
            }
        }
        None => {}
    }
    match rate {
        // (a t rate alone, breakage_shift's m·√K_m t: no θ_rot pass)
        Some(r) if mult == 0 && c0 == 0 => {
            for i in 0..T {
                acc.phu[i] = acc.phu[i].wrapping_add(qm.wrapping_mul(r[i]));
            }
        }
        Some(r) => {
            for i in 0..T {
                acc.phu[i] = acc.phu[i]
                    .wrapping_add(t.rot[i].wrapping_mul(mult))
                    .wrapping_add(c0)
                    .wrapping_add(qm.wrapping_mul(r[i]));
            }
        }
        None if mult != 0 || c0 != 0 => {
            for i in 0..T {
                acc.phu[i] = acc.phu[i].wrapping_add(t.rot[i].wrapping_mul(mult)).wrapping_add(c0);
            }
        }
        None => {}
    }
    if phf_c != 0.0 {
        for i in 0..T {
            acc.phf[i] += phf_c;
        }
    }
}
}

crate::cpu_kernel! {
fn rate_tile(hi: u32, lo: u32, t: &Tile, out: &mut [u32; T]) {
    for i in 0..T {
        out[i] = phase64(hi, lo, t.k[i]);
    }
}
}

crate::cpu_kernel! {
fn lines_tile(ls: &[(u32, f32, f32)], c: f32, t: &mut Tile) {
    // add += A cos qθ_rot + B sin qθ_rot per line, cos/sin qθ_rot by the angle-sum
    // recurrence from cos/sin θ_rot (lines sorted by q)
    let (mut cn, mut sn) = (t.c1, t.s1);
    let mut n = 1;
    for &(q, a, b) in ls {
        while n < q {
            for i in 0..T {
                let c = cn[i] * t.c1[i] - sn[i] * t.s1[i];
                sn[i] = sn[i] * t.c1[i] + cn[i] * t.s1[i];
                cn[i] = c;
            }
            n += 1;
        }
        for i in 0..T {
            t.add[i] = a.mul_add(cn[i], b.mul_add(sn[i], t.add[i]));
        }
    }
    if c != 0.0 {
        for i in 0..T {
            t.add[i] += c;
        }
    }
}
}

crate::cpu_kernel! {
fn shaped_tile(k: f32, shape: &[f32; T], out: &mut [f32; T]) {
    for i in 0..T {
        out[i] = k.mul_add(shape[i], out[i]);
    }
}
}

crate::cpu_kernel! {
fn exact_phase_tile(mult: u32, c0: u32, inc: Option<(u32, u32)>, quad: Option<(u32, u32, u32)>, t: &Tile, phu: &mut [u32; T]) {
    // q·θ_rot, c0, c1 t and c2 t² in u32 cycles, all wrapping (exact reduction, fixed.rs)
    for i in 0..T {
        phu[i] = phu[i].wrapping_add(t.rot[i].wrapping_mul(mult)).wrapping_add(c0);
    }
    if let Some((hi, lo)) = inc {
        for i in 0..T {
            phu[i] = phu[i].wrapping_add(phase64(hi, lo, t.k[i]));
        }
    }
    if let Some(d) = quad {
        for i in 0..T {
            phu[i] = phu[i].wrapping_add(quad_phase(d, t.k[i]));
        }
    }
}
}

crate::cpu_kernel! {
fn warp_quad_tile(w: &[u32], t: &mut Tile) {
    let d = (w[3], w[4], w[5]);
    for i in 0..T {
        t.rot[i] = t.rot[i].wrapping_add(quad_phase(d, t.k[i]));
    }
}
}

crate::cpu_kernel! {
fn warp_tile(w: &[u32], t: &mut Tile) {
    let (c0, hi, lo, d) = (w[0], w[1], w[2], (w[3], w[4], w[5]));
    for i in 0..T {
        let k = t.k[i];
        t.rot[i] = t.rot[i]
            .wrapping_add(c0)
            .wrapping_add(phase64(hi, lo, k))
            .wrapping_add(quad_phase(d, k));
    }
}
}
