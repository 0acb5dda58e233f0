//! Profiled evaluation on the GPU (`shaders/profile.wgsl`): the Gram matrix of the relaxed
//! basis per candidate in f32 partials over sample groups, summed on the GPU (compensated),
//! read back once per candidate; the solve in f64 on the host
//! ([`crate::batch::profile::solve_basis`]: relaxed or tied), then the residual Σ (y − Φc)²
//! on the GPU with the solved coefficients. Two submissions and two read-backs per
//! sub-batch of candidates, shared by every request run together ([`super::profile_run`]). J is stationary in c at the solution, so the f32 Gram's error
//! enters J only to second order: GPU and CPU profiled J agree to ~1e-6.

use wgpu::util::DeviceExt;

use crate::batch::part::{f32w, inc64, quad96};
use crate::batch::profile::solve_basis;
use crate::model::basis::{Basis, Term};
use crate::model::expr::{eval::eval_uniform, wgsl, Expr, Lowered};

/// The relaxed basis' pulse column, b(x; κ) of Eq. 8, as the formula language writes it
/// (the `pulse()` that `breakage_pulse` and user effects use): lowered once, its record
/// words packed per pulse after the exact angle, and its WGSL `pulse_at` generated
/// ([`profile_wgsl`]), so the kernel holds no pulse of its own.
const PULSE: &str = "pulse(theta_rot, kappa)";

fn pulse_lowered() -> &'static Lowered {
    static L: std::sync::OnceLock<Lowered> = std::sync::OnceLock::new();
    L.get_or_init(|| {
        let e = Expr::new(PULSE, &["kappa".to_string()], 1).expect("the pulse formula checks");
        let l = e.lower();
        assert!(
            !l.uses_t && l.clocks.is_empty() && l.gain.is_none(),
            "the pulse reads the shaft angle alone"
        );
        l
    })
}

/// Words per pulse in the candidate record: the angle θ_b (u32 cycles), then the pulse
/// formula's hoisted words (κ, its mean).
pub(super) fn pulse_stride() -> usize {
    1 + pulse_lowered().n_words()
}

/// `shaders/phase.wgsl`, the generated `pulse_at(rot, o)` (the pulse at the exact angle
/// `rot`, its words at `cand[o + 1 ..]`) and `shaders/profile.wgsl`.
pub fn profile_wgsl() -> &'static str {
    static S: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        let l = pulse_lowered();
        let f = |i: usize| format!("bitcast<f32>(cand[o + {}u])", i + 1);
        let u = |i: usize| format!("cand[o + {}u]", i + 1);
        let body = wgsl::body(&wgsl::Words { f: &f, u: &u, l });
        // the generator reads cos and sin θ_rot as c1, s1 (held per sample by the batch kernel)
        let mut held = String::new();
        for (name, fun) in [("c1", "cos"), ("s1", "sin")] {
            if body.contains(name) {
                held += &format!("    let {name} = {fun}(u2rad(rot));\n");
            }
        }
        format!(
            "{}\n// generated from `{PULSE}` (src/gpu/profile.rs)\nfn pulse_at(rot: u32, o: u32) -> f32 {{\n{held}    return {body};\n}}\n\n{}",
            include_str!("../../shaders/phase.wgsl"),
            include_str!("../../shaders/profile.wgsl")
        )
    })
}

/// Columns the shader holds per sample (workgroup memory: 32 samples × 128 f32).
pub const MAX_COLS: usize = 127;
/// Samples per workgroup (one f32 partial of each Gram entry). Small on purpose: on
/// lavapipe a workgroup that looped over 2048 samples with ~50+ columns silently skipped
/// tiles (measured: the constant column's Gram entry short by 20–60 %), 256 is exact.
pub(super) const PER_GROUP: usize = 256;
/// Bytes of Gram partials per sub-batch.
pub(super) const PARTIAL_BYTES: usize = 64 << 20;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct Params {
    pub(super) n_samples: u32,
    pub(super) per_group: u32,
    pub(super) n_terms: u32,
    pub(super) n_cols: u32,
    pub(super) stride: u32,
    pub(super) n_entries: u32,
    pub(super) n_groups: u32,
    pub(super) pulse_stride: u32,
}

/// The term table and per-candidate packing of a basis.
pub(super) struct Packing {
    pub(super) terms: Vec<[u32; 4]>,
    /// (term index, pulse slot) and (term index, word offset) of pulses and orders
    pulses: Vec<usize>,
    orders: Vec<(usize, usize)>,
    pub(super) stride: usize,
}

pub(super) fn packing(basis: &Basis) -> Packing {
    let mut terms = Vec::new();
    let mut pulses = Vec::new();
    let mut orders = Vec::new();
    let n_pulse = basis
        .terms
        .iter()
        .filter(|t| matches!(t, Term::PulseLine { .. } | Term::Pulse { .. }))
        .count();
    let order_base = 8 + pulse_stride() * n_pulse;
    for (j, t) in basis.terms.iter().enumerate() {
        let col = (basis.offset[j] as u32) << 16;
        let z = basis.teeth as i64;
        let row = match t {
            Term::Const => [0, 0, 0, col],
            Term::Line { m, n } => [1, (*m as i64 * z + *n as i64) as i32 as u32, *m, col],
            Term::Order { .. } | Term::Clock(_) => {
                let off = order_base + 5 * orders.len();
                orders.push((j, off));
                [2, 0, 0, col | off as u32]
            }
            Term::PulseLine { m, .. } => {
                pulses.push(j);
                [
                    3,
                    (*m as i64 * z) as u32,
                    *m,
                    col | (pulses.len() - 1) as u32,
                ]
            }
            Term::Pulse { .. } => {
                pulses.push(j);
                [4, 0, 0, col | (pulses.len() - 1) as u32]
            }
        };
        terms.push(row);
    }
    Packing {
        terms,
        pulses,
        orders,
        stride: order_base
            + 5 * basis
                .terms
                .iter()
                .filter(|t| matches!(t, Term::Order { .. } | Term::Clock(_)))
                .count(),
    }
}

pub(super) fn pack(basis: &Basis, pk: &Packing, x: &[f64], fs: f64, out: &mut [u32]) {
    let f_r = x[basis.i_fr];
    let s = basis.i_s.map(|i| x[i]).unwrap_or(0.0);
    let drift = basis.i_drift.map(|i| x[i]).unwrap_or(0.0);
    let phi = basis.i_phi.map(|i| x[i]).unwrap_or(0.0);
    let (h, l) = inc64(f_r / fs);
    out[0] = h;
    out[1] = l;
    let (h, l) = inc64(s / fs);
    out[2] = h;
    out[3] = l;
    // drift·t²/2 revolutions = D k², D = drift / (2 fs²)
    let (d2, d1, d0) = quad96(drift / (2.0 * fs * fs));
    out[4] = d2;
    out[5] = d1;
    out[6] = d0;
    for (slot, &j) in pk.pulses.iter().enumerate() {
        let (it, ik) = match basis.terms[j] {
            Term::PulseLine {
                i_theta, i_kappa, ..
            }
            | Term::Pulse { i_theta, i_kappa } => (i_theta, i_kappa),
            _ => unreachable!(),
        };
        let cyc = ((x[it] - phi) / std::f64::consts::TAU).rem_euclid(1.0);
        let o = 8 + pulse_stride() * slot;
        out[o] = (cyc * 4294967296.0) as u64 as u32;
        for (i, w) in pulse_lowered().words.iter().enumerate() {
            out[o + 1 + i] = f32w(eval_uniform(w, &[x[ik]]));
        }
    }
    for &(j, off) in &pk.orders {
        // a line family's order c, or a fitted clock's order and own frequency at x
        let (c, hz) = match &basis.terms[j] {
            Term::Order { c } => (*c, 0.0),
            Term::Clock(cl) => cl.at(x),
            _ => unreachable!(),
        };
        let (h, l) = inc64((c * f_r + hz) / fs);
        let (d2, d1, d0) = quad96(c * drift / (2.0 * fs * fs));
        out[off..off + 5].copy_from_slice(&[h, l, d2, d1, d0]);
    }
}

/// The Gram matrices of `nc` candidates from the GPU's f32 sums (each the upper triangle
/// of [Φ y]ᵀ[Φ y]) solved on the host in f64: the coefficients as f32 for the residual
/// pass, and as f64.
pub(super) fn solve_partials(basis: &Basis, sums: &[f32], nc: usize) -> (Vec<f32>, Vec<Vec<f64>>) {
    use rayon::prelude::*;
    let p = basis.n_cols;
    let p1 = p + 1;
    let entries = p1 * (p1 + 1) / 2;
    // one solve per candidate, side by side (on a real GPU the host's solves, not the
    // device, bound a search's stage), on a pool of their own: the fits that wait for the
    // device hold the global pool's workers, which would never run these
    let sols: Vec<Vec<f64>> = solve_pool().install(|| {
        sums[..nc * entries]
            .par_chunks(entries)
            .map(|tri| {
                let mut gm = vec![0.0; p * p];
                let mut b = vec![0.0; p];
                let mut e = 0;
                for i in 0..p1 {
                    for j in i..p1 {
                        if j < p {
                            gm[i * p + j] = tri[e] as f64;
                            gm[j * p + i] = tri[e] as f64;
                        } else if i < p {
                            b[i] = tri[e] as f64;
                        }
                        e += 1;
                    }
                }
                solve_basis(basis, &gm, &b)
            })
            .collect()
    });
    let coefs = sols.iter().flatten().map(|&v| v as f32).collect();
    (coefs, sols)
}

/// The host's solves' thread pool (one thread a core), apart from the global one.
fn solve_pool() -> &'static rayon::ThreadPool {
    static POOL: std::sync::OnceLock<rayon::ThreadPool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .thread_name(|i| format!("pulsefit-solve-{i}"))
            .build()
            .expect("the GPU host solves' thread pool")
    })
}

/// A storage buffer of `size` bytes a pass writes; `read_back`: copied to the host after.
pub(super) fn scratch(dev: &wgpu::Device, label: &str, size: u64, read_back: bool) -> wgpu::Buffer {
    let mut usage = wgpu::BufferUsages::STORAGE;
    if read_back {
        usage |= wgpu::BufferUsages::COPY_SRC;
    }
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

/// A storage buffer holding `contents`.
pub(super) fn storage(dev: &wgpu::Device, label: &str, contents: &[u8]) -> wgpu::Buffer {
    dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        usage: wgpu::BufferUsages::STORAGE,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel's pulse is the formula language's (generated), not written in the shader.
    #[test]
    fn the_profile_kernel_takes_its_pulse_from_the_formula() {
        let hand = include_str!("../../shaders/profile.wgsl");
        assert!(
            !hand.contains("exp("),
            "shaders/profile.wgsl writes a pulse of its own"
        );
        let src = profile_wgsl();
        let f = &src[src.find("fn pulse_at").expect("pulse_at generated")..];
        let f = &f[..f.find("\n}").unwrap()];
        assert!(
            f.contains("exp(") && f.contains("let c1 = cos(u2rad(rot))"),
            "{f}"
        );
        // θ_b, then κ and its mean (the words the lowering hoists)
        assert_eq!(pulse_stride(), 3);
    }
}
