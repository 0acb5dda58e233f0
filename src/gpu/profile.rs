//! Profiled evaluation on the GPU (`shaders/profile.wgsl`): the Gram matrix of the relaxed
//! basis per candidate in f32 partials over sample groups, summed on the GPU (compensated),
//! read back once per candidate; the solve in f64 on the host
//! ([`crate::batch::profile::solve_basis`]: relaxed or tied), then the residual Σ (y − Φc)²
//! on the GPU with the solved coefficients. Two submissions and two read-backs per
//! sub-batch of candidates. J is stationary in c at the solution, so the f32 Gram's error
//! enters J only to second order: GPU and CPU profiled J agree to ~1e-6.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::batch::GpuBatch;
use crate::batch::part::{f32w, inc64, quad96};
use crate::batch::profile::{solve_basis, Profiled};
use crate::batch::BatchError;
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
fn pulse_stride() -> usize {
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
const PER_GROUP: usize = 256;
/// Bytes of Gram partials per sub-batch.
const PARTIAL_BYTES: usize = 64 << 20;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n_samples: u32,
    per_group: u32,
    n_terms: u32,
    n_cols: u32,
    stride: u32,
    n_entries: u32,
    n_groups: u32,
    pulse_stride: u32,
}

/// The term table and per-candidate packing of a basis.
struct Packing {
    terms: Vec<[u32; 4]>,
    /// (term index, pulse slot) and (term index, word offset) of pulses and orders
    pulses: Vec<usize>,
    orders: Vec<(usize, usize)>,
    stride: usize,
}

fn packing(basis: &Basis) -> Packing {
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

fn pack(basis: &Basis, pk: &Packing, x: &[f64], fs: f64, out: &mut [u32]) {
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

impl GpuBatch {
    /// Records a dispatch of `pipe` over `size` workgroups (x, y) into `enc`, with each
    /// buffer at its binding.
    fn record_pass(
        &self,
        enc: &mut wgpu::CommandEncoder,
        pipe: &wgpu::ComputePipeline,
        buffers: &[(u32, &wgpu::Buffer)],
        size: (usize, usize),
    ) {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .map(|&(i, b)| wgpu::BindGroupEntry {
                binding: i,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("profile"),
            layout: &pipe.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(size.0 as u32, size.1 as u32, 1);
    }

    /// Submits `enc` (its passes) with a copy of `buf` to a staging buffer, one submission,
    /// and reads the copy back.
    fn submit_read(
        &self,
        mut enc: wgpu::CommandEncoder,
        buf: &wgpu::Buffer,
        size: u64,
    ) -> Result<Vec<f32>, BatchError> {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile staging"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        enc.copy_buffer_to_buffer(buf, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slot = Arc::new(Mutex::new(None));
        let s2 = slot.clone();
        staging
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| *s2.lock().unwrap() = Some(r));
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| BatchError::Gpu(format!("poll: {e}")))?;
        match slot.lock().unwrap().take() {
            Some(Ok(())) => {}
            other => return Err(BatchError::Gpu(format!("readback failed: {other:?}"))),
        }
        let v = {
            let view = staging
                .slice(..)
                .get_mapped_range()
                .map_err(|e| BatchError::Gpu(format!("mapped range: {e:?}")))?;
            bytemuck::cast_slice::<u8, f32>(&view).to_vec()
        };
        staging.unmap();
        if self.lost.load(Ordering::SeqCst) {
            return Err(BatchError::Gpu("device lost".into()));
        }
        if let Some(e) = self.uncaptured.lock().unwrap().take() {
            return Err(BatchError::Gpu(e));
        }
        Ok(v)
    }

    /// Profiled J (and coefficients) of C candidates (row-major C × `n_params`) over the
    /// samples `ks` of `y` (as [`crate::batch::profile::profile_cpu_at`]).
    pub fn profile(
        &mut self,
        basis: &Basis,
        candidates: &[f64],
        n_params: usize,
        y: &[f64],
        fs: f64,
        ks: &[usize],
    ) -> Result<Vec<Profiled>, BatchError> {
        let p = basis.n_cols;
        if p > MAX_COLS {
            return Err(BatchError::Unsupported(format!(
                "profiled evaluation of {p} basis columns on the GPU (at most {MAX_COLS})"
            )));
        }
        if ks.iter().any(|&k| k >= u32::MAX as usize) || ks.is_empty() {
            return Err(BatchError::Input(
                "sample index beyond 2^32 − 1 or no sample".into(),
            ));
        }
        let pk = packing(basis);
        let pipes = [
            self.pipeline_entry(profile_wgsl(), "gram")?,
            self.pipeline_entry(profile_wgsl(), "reduce")?,
            self.pipeline_entry(profile_wgsl(), "resid")?,
        ];
        let dev = self.device.clone();
        let scope = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let samples: Vec<[u32; 2]> = ks.iter().map(|&k| [k as u32, f32w(y[k])]).collect();
        let sbuf = storage(&dev, "profile samples", bytemuck::cast_slice(&samples));
        let tbuf = storage(&dev, "profile terms", bytemuck::cast_slice(&pk.terms));
        let n = ks.len();
        let groups = n.div_ceil(PER_GROUP);
        let p1 = p + 1;
        let entries = p1 * (p1 + 1) / 2;
        let c_all = candidates.len() / n_params;
        let sub = (PARTIAL_BYTES / (groups * entries * 4)).clamp(1, 65535);
        let run = SubBatchRun {
            basis,
            pipes,
            sbuf,
            tbuf,
            prm: Params {
                n_samples: n as u32,
                per_group: PER_GROUP as u32,
                n_terms: basis.terms.len() as u32,
                n_cols: p as u32,
                stride: pk.stride as u32,
                n_entries: entries as u32,
                n_groups: groups as u32,
                pulse_stride: pulse_stride() as u32,
            },
        };
        let mut out = Vec::with_capacity(c_all);
        let mut c0 = 0;
        while c0 < c_all {
            let nc = (c_all - c0).min(sub);
            let mut words = vec![0u32; nc * pk.stride];
            for (i, w) in words.chunks_exact_mut(pk.stride).enumerate() {
                let x = &candidates[(c0 + i) * n_params..(c0 + i + 1) * n_params];
                pack(basis, &pk, x, fs, w);
            }
            out.extend(self.profile_sub_batch(&run, &words, nc)?);
            c0 += nc;
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BatchError::Gpu(e.to_string()));
        }
        Ok(out)
    }
}

/// What every sub-batch of one [`GpuBatch::profile`] call shares: the basis, the gram,
/// reduce and resid pipelines, the samples' and terms' buffers, the shader's parameters.
struct SubBatchRun<'a> {
    basis: &'a Basis,
    pipes: [wgpu::ComputePipeline; 3],
    sbuf: wgpu::Buffer,
    tbuf: wgpu::Buffer,
    prm: Params,
}

impl GpuBatch {
    /// One sub-batch of `nc` packed candidates (`words`): the Gram partials of every sample
    /// group, summed on the GPU (one triangle per candidate comes back), solved on the host
    /// in f64, then the residual pass at those coefficients.
    fn profile_sub_batch(
        &mut self,
        run: &SubBatchRun,
        words: &[u32],
        nc: usize,
    ) -> Result<Vec<Profiled>, BatchError> {
        let dev = self.device.clone();
        let (groups, entries) = (run.prm.n_groups as usize, run.prm.n_entries as usize);
        let [gram_pipe, reduce_pipe, resid_pipe] = &run.pipes;
        let (sbuf, tbuf) = (&run.sbuf, &run.tbuf);
        let cbuf = storage(&dev, "profile candidates", bytemuck::cast_slice(words));
        let ubuf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("profile params"),
            contents: bytemuck::bytes_of(&run.prm),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let gbuf = scratch(
            &dev,
            "gram partials",
            (nc * groups * entries * 4) as u64,
            false,
        );
        let tsize = (nc * entries * 4) as u64;
        let tri_buf = scratch(&dev, "gram sums", tsize, true);
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        self.record_pass(
            &mut enc,
            gram_pipe,
            &[(0, sbuf), (1, tbuf), (2, &cbuf), (3, &gbuf), (4, &ubuf)],
            (groups, nc),
        );
        self.record_pass(
            &mut enc,
            reduce_pipe,
            &[(3, &gbuf), (4, &ubuf), (6, &tri_buf)],
            (entries.div_ceil(64), nc),
        );
        let tri = self.submit_read(enc, &tri_buf, tsize)?;
        let (coefs, sols) = solve_partials(run.basis, &tri, nc);
        let kbuf = storage(&dev, "profile coefficients", bytemuck::cast_slice(&coefs));
        let rsize = (nc * groups * 4) as u64;
        let rbuf = scratch(&dev, "residual partials", rsize, true);
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        self.record_pass(
            &mut enc,
            resid_pipe,
            &[
                (0, sbuf),
                (1, tbuf),
                (2, &cbuf),
                (3, &rbuf),
                (4, &ubuf),
                (5, &kbuf),
            ],
            (groups, nc),
        );
        let r = self.submit_read(enc, &rbuf, rsize)?;
        Ok(sols
            .into_iter()
            .enumerate()
            .map(|(c, coef)| Profiled {
                j: r[c * groups..(c + 1) * groups]
                    .iter()
                    .map(|&v| v as f64)
                    .sum(),
                coef,
            })
            .collect())
    }
}

/// The Gram matrices of `nc` candidates from the GPU's f32 sums (each the upper triangle
/// of [Φ y]ᵀ[Φ y]) solved on the host in f64: the coefficients as f32 for the residual
/// pass, and as f64.
fn solve_partials(basis: &Basis, sums: &[f32], nc: usize) -> (Vec<f32>, Vec<Vec<f64>>) {
    use rayon::prelude::*;
    let p = basis.n_cols;
    let p1 = p + 1;
    let entries = p1 * (p1 + 1) / 2;
    // one solve per candidate, side by side (on a real GPU the host's solves, not the
    // device, bound a search's stage)
    let sols: Vec<Vec<f64>> = sums[..nc * entries]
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
        .collect();
    let coefs = sols.iter().flatten().map(|&v| v as f32).collect();
    (coefs, sols)
}

/// A storage buffer of `size` bytes a pass writes; `read_back`: copied to the host after.
fn scratch(dev: &wgpu::Device, label: &str, size: u64, read_back: bool) -> wgpu::Buffer {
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
fn storage(dev: &wgpu::Device, label: &str, contents: &[u8]) -> wgpu::Buffer {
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
