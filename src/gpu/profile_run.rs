//! Running the profiled evaluation ([`super::profile`]'s kernels) for one or several
//! requests at once: [`ProfileJob`] owns what one request needs, and
//! [`GpuBatch::profile_many`] takes the jobs' sub-batches in rounds, each round one
//! submission of every job's Gram passes and one of every job's residual passes, so that
//! several records' searches (the fits of a fleet worker, side by side) share the device's
//! round trips instead of paying two each per sub-batch.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use super::batch::GpuBatch;
use super::profile::{
    pack, packing, profile_wgsl, pulse_stride, scratch, solve_partials, storage, Packing, Params,
    MAX_COLS, PARTIAL_BYTES, PER_GROUP,
};
use crate::batch::part::f32w;
use crate::batch::profile::Profiled;
use crate::batch::BatchError;
use crate::model::basis::Basis;
use wgpu::util::DeviceExt;

/// One profiled evaluation: C candidates (row-major C × `n_params`) over the samples `ks`
/// of a record, owned (a caller on another thread may hand it to the one that runs it).
#[derive(Clone)]
pub struct ProfileJob {
    pub basis: Basis,
    pub candidates: Vec<f64>,
    pub n_params: usize,
    /// (sample index, f32 word of y there) of each sample used.
    samples: Vec<[u32; 2]>,
    pub fs: f64,
}

impl ProfileJob {
    /// The job of [`GpuBatch::profile`]'s arguments; refused for no sample or an index
    /// beyond 2^32 − 1, or more columns than the kernel holds.
    pub fn new(
        basis: &Basis,
        candidates: &[f64],
        n_params: usize,
        y: &[f64],
        fs: f64,
        ks: &[usize],
    ) -> Result<ProfileJob, BatchError> {
        if basis.n_cols > MAX_COLS {
            return Err(BatchError::Unsupported(format!(
                "profiled evaluation of {} basis columns on the GPU (at most {MAX_COLS})",
                basis.n_cols
            )));
        }
        if ks.iter().any(|&k| k >= u32::MAX as usize) || ks.is_empty() {
            return Err(BatchError::Input(
                "sample index beyond 2^32 − 1 or no sample".into(),
            ));
        }
        Ok(ProfileJob {
            basis: basis.clone(),
            candidates: candidates.to_vec(),
            n_params,
            samples: ks.iter().map(|&k| [k as u32, f32w(y[k])]).collect(),
            fs,
        })
    }

    fn n_candidates(&self) -> usize {
        self.candidates.len() / self.n_params.max(1)
    }
}

/// A job on the device: its buffers, packing, shader parameters and how far it has come.
struct Running<'a> {
    job: &'a ProfileJob,
    pk: Packing,
    sbuf: wgpu::Buffer,
    tbuf: wgpu::Buffer,
    prm: Params,
    /// Candidates per sub-batch (the Gram partials' memory).
    sub: usize,
    next: usize,
    out: Vec<Profiled>,
}

/// One round's sub-batch of a job between its two submissions.
struct InFlight {
    job: usize,
    nc: usize,
    cbuf: wgpu::Buffer,
    ubuf: wgpu::Buffer,
    tri: (wgpu::Buffer, u64),
}

impl GpuBatch {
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
        let job = ProfileJob::new(basis, candidates, n_params, y, fs, ks)?;
        self.profile_many(std::slice::from_ref(&job))?
            .pop()
            .ok_or_else(|| BatchError::Gpu("no result".into()))
    }

    /// Submissions the profiled evaluations have made so far.
    pub fn profile_submissions(&self) -> u64 {
        self.profile_submissions
    }

    /// Several jobs' profiled J at once, each job's result as [`GpuBatch::profile`] would
    /// give it alone (the same kernels on the same words): per round, one sub-batch of
    /// every unfinished job, their Gram passes in one submission, the host's solves, their
    /// residual passes in another. A device error fails every job (the caller finishes
    /// them on the CPU).
    pub fn profile_many(&mut self, jobs: &[ProfileJob]) -> Result<Vec<Vec<Profiled>>, BatchError> {
        let pipes = [
            self.pipeline_entry(profile_wgsl(), "gram")?,
            self.pipeline_entry(profile_wgsl(), "reduce")?,
            self.pipeline_entry(profile_wgsl(), "resid")?,
        ];
        let dev = self.device.clone();
        let scope = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let mut run: Vec<Running> = jobs
            .iter()
            .map(|job| {
                let pk = packing(&job.basis);
                let n = job.samples.len();
                let groups = n.div_ceil(PER_GROUP);
                let p1 = job.basis.n_cols + 1;
                let entries = p1 * (p1 + 1) / 2;
                Running {
                    job,
                    sbuf: storage(&dev, "profile samples", bytemuck::cast_slice(&job.samples)),
                    tbuf: storage(&dev, "profile terms", bytemuck::cast_slice(&pk.terms)),
                    prm: Params {
                        n_samples: n as u32,
                        per_group: PER_GROUP as u32,
                        n_terms: job.basis.terms.len() as u32,
                        n_cols: job.basis.n_cols as u32,
                        stride: pk.stride as u32,
                        n_entries: entries as u32,
                        n_groups: groups as u32,
                        pulse_stride: pulse_stride() as u32,
                    },
                    pk,
                    sub: (PARTIAL_BYTES / (groups * entries * 4)).clamp(1, 65535),
                    next: 0,
                    out: Vec::with_capacity(job.n_candidates()),
                }
            })
            .collect();
        while run.iter().any(|r| r.next < r.job.n_candidates()) {
            self.profile_round(&pipes, &mut run)?;
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BatchError::Gpu(e.to_string()));
        }
        Ok(run.into_iter().map(|r| r.out).collect())
    }

    /// One round: the next sub-batch of every unfinished job, their Gram passes in one
    /// submission, then [`Self::residual_round`].
    fn profile_round(
        &mut self,
        pipes: &[wgpu::ComputePipeline; 3],
        run: &mut [Running],
    ) -> Result<(), BatchError> {
        let dev = self.device.clone();
        let [gram_pipe, reduce_pipe, resid_pipe] = pipes;
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let mut flight: Vec<InFlight> = Vec::new();
        let mut gbufs = Vec::new();
        for (i, r) in run.iter().enumerate() {
            let left = r.job.n_candidates() - r.next;
            if left == 0 {
                continue;
            }
            let nc = left.min(r.sub);
            let np = r.job.n_params;
            let mut words = vec![0u32; nc * r.pk.stride];
            for (c, w) in words.chunks_exact_mut(r.pk.stride).enumerate() {
                let x = &r.job.candidates[(r.next + c) * np..(r.next + c + 1) * np];
                pack(&r.job.basis, &r.pk, x, r.job.fs, w);
            }
            let (groups, entries) = (r.prm.n_groups as usize, r.prm.n_entries as usize);
            let cbuf = storage(&dev, "profile candidates", bytemuck::cast_slice(&words));
            let ubuf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("profile params"),
                contents: bytemuck::bytes_of(&r.prm),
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
            self.record_pass(
                &mut enc,
                gram_pipe,
                &[
                    (0, &r.sbuf),
                    (1, &r.tbuf),
                    (2, &cbuf),
                    (3, &gbuf),
                    (4, &ubuf),
                ],
                (groups, nc),
            );
            self.record_pass(
                &mut enc,
                reduce_pipe,
                &[(3, &gbuf), (4, &ubuf), (6, &tri_buf)],
                (entries.div_ceil(64), nc),
            );
            gbufs.push(gbuf);
            flight.push(InFlight {
                job: i,
                nc,
                cbuf,
                ubuf,
                tri: (tri_buf, tsize),
            });
        }
        let reads: Vec<(&wgpu::Buffer, u64)> = flight.iter().map(|f| (&f.tri.0, f.tri.1)).collect();
        let tris = self.submit_read(enc, &reads)?;
        drop(gbufs);
        self.residual_round(resid_pipe, run, &flight, &tris)
    }

    /// The second half of a round: the host's solves of the Gram sums `tris` of the
    /// sub-batches in `flight`, then every job's residual pass in one submission, and each
    /// job's J.
    fn residual_round(
        &mut self,
        resid_pipe: &wgpu::ComputePipeline,
        run: &mut [Running],
        flight: &[InFlight],
        tris: &[Vec<f32>],
    ) -> Result<(), BatchError> {
        let dev = self.device.clone();
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let mut solved = Vec::with_capacity(flight.len());
        let mut rbufs = Vec::with_capacity(flight.len());
        for (f, tri) in flight.iter().zip(tris) {
            let r = &run[f.job];
            let (coefs, sols) = solve_partials(&r.job.basis, tri, f.nc);
            let kbuf = storage(&dev, "profile coefficients", bytemuck::cast_slice(&coefs));
            let groups = r.prm.n_groups as usize;
            let rsize = (f.nc * groups * 4) as u64;
            let rbuf = scratch(&dev, "residual partials", rsize, true);
            self.record_pass(
                &mut enc,
                resid_pipe,
                &[
                    (0, &r.sbuf),
                    (1, &r.tbuf),
                    (2, &f.cbuf),
                    (3, &rbuf),
                    (4, &f.ubuf),
                    (5, &kbuf),
                ],
                (groups, f.nc),
            );
            solved.push((sols, kbuf));
            rbufs.push((rbuf, rsize));
        }
        let reads: Vec<(&wgpu::Buffer, u64)> = rbufs.iter().map(|(b, s)| (b, *s)).collect();
        let parts = self.submit_read(enc, &reads)?;
        for ((f, (sols, _)), part) in flight.iter().zip(solved).zip(parts) {
            let r = &mut run[f.job];
            let groups = r.prm.n_groups as usize;
            r.out.extend(sols.into_iter().enumerate().map(|(c, coef)| {
                Profiled {
                    j: part[c * groups..(c + 1) * groups]
                        .iter()
                        .map(|&v| v as f64)
                        .sum(),
                    coef,
                }
            }));
            r.next += f.nc;
        }
        Ok(())
    }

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

    /// Submits `enc` (its passes) with a copy of each buffer to a staging buffer, one
    /// submission and one wait, and reads the copies back.
    fn submit_read(
        &mut self,
        mut enc: wgpu::CommandEncoder,
        bufs: &[(&wgpu::Buffer, u64)],
    ) -> Result<Vec<Vec<f32>>, BatchError> {
        let staging: Vec<wgpu::Buffer> = bufs
            .iter()
            .map(|&(buf, size)| {
                let st = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("profile staging"),
                    size,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(buf, 0, &st, 0, size);
                st
            })
            .collect();
        self.queue.submit([enc.finish()]);
        self.profile_submissions += 1;
        let slots: Vec<_> = staging
            .iter()
            .map(|st| {
                let slot = Arc::new(Mutex::new(None));
                let s2 = slot.clone();
                st.slice(..)
                    .map_async(wgpu::MapMode::Read, move |r| *s2.lock().unwrap() = Some(r));
                slot
            })
            .collect();
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| BatchError::Gpu(format!("poll: {e}")))?;
        let mut out = Vec::with_capacity(staging.len());
        for (st, slot) in staging.iter().zip(&slots) {
            match slot.lock().unwrap().take() {
                Some(Ok(())) => {}
                other => return Err(BatchError::Gpu(format!("readback failed: {other:?}"))),
            }
            let v = {
                let view = st
                    .slice(..)
                    .get_mapped_range()
                    .map_err(|e| BatchError::Gpu(format!("mapped range: {e:?}")))?;
                bytemuck::cast_slice::<u8, f32>(&view).to_vec()
            };
            st.unmap();
            out.push(v);
        }
        if self.lost.load(Ordering::SeqCst) {
            return Err(BatchError::Gpu("device lost".into()));
        }
        if let Some(e) = self.uncaptured.lock().unwrap().take() {
            return Err(BatchError::Gpu(e));
        }
        Ok(out)
    }
}
