//! One sub-batch of candidates on the device ([`GpuBatch::run_sub_batch`]): the tile length,
//! per record segment a dispatch writing partial sums of r², read back and summed in f64;
//! validation, memory, internal and device-lost errors reported.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::batch::GpuBatch;
use super::tiling::{tile_for, Segment};
use crate::batch::BatchError;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Dispatch {
    k0: u32,
    n: u32,
    tile: u32,
    n_tiles: u32,
    stride: u32,
    cand0: u32,
    n_cand: u32,
    pad: u32,
}

impl GpuBatch {
    /// J of candidates [c_lo, c_hi) (packed words) on the GPU.
    pub(super) fn run_sub_batch(
        &mut self,
        pipe: &wgpu::ComputePipeline,
        words: &[u32],
        stride: usize,
        c_lo: usize,
        c_hi: usize,
    ) -> Result<Vec<f64>, BatchError> {
        let nc = c_hi - c_lo;
        let mut j = vec![0.0f64; nc];
        let dev = &self.device;
        let scope_v = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let scope_m = dev.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let scope_i = dev.push_error_scope(wgpu::ErrorFilter::Internal);
        let total: usize = self.segments.iter().map(|s| s.n).sum();
        let tile = tile_for(nc, total);
        let cand = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("candidates"),
            contents: bytemuck::cast_slice(&words[c_lo * stride..c_hi * stride]),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let mut result: Result<(), BatchError> = Ok(());
        for seg in &self.segments {
            if seg.n == 0 {
                continue;
            }
            if let Err(e) = self.run_segment(pipe, &cand, seg, nc, stride, tile, &mut j) {
                result = Err(e);
                break;
            }
        }
        let errs = [
            pollster::block_on(scope_i.pop()),
            pollster::block_on(scope_m.pop()),
            pollster::block_on(scope_v.pop()),
        ];
        result?;
        if let Some(e) = errs.into_iter().flatten().next() {
            return Err(BatchError::Gpu(e.to_string()));
        }
        if self.lost.load(Ordering::SeqCst) {
            return Err(BatchError::Gpu("device lost".into()));
        }
        if let Some(e) = self.uncaptured.lock().unwrap().take() {
            return Err(BatchError::Gpu(e));
        }
        Ok(j)
    }

    /// One segment of the record for the `nc` candidates in `cand`: a dispatch of its
    /// tiles, the partials read back and added to `j` in f64.
    #[allow(clippy::too_many_arguments)]
    fn run_segment(
        &self,
        pipe: &wgpu::ComputePipeline,
        cand: &wgpu::Buffer,
        seg: &Segment,
        nc: usize,
        stride: usize,
        tile: u32,
        j: &mut [f64],
    ) -> Result<(), BatchError> {
        let n_tiles = seg.n.div_ceil(tile as usize);
        let size = (nc * n_tiles * 4) as u64;
        let partial = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("partials"),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("staging"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let d = Dispatch {
            k0: seg.k0 as u32,
            n: seg.n as u32,
            tile,
            n_tiles: n_tiles as u32,
            stride: stride as u32,
            cand0: 0,
            n_cand: nc as u32,
            pad: 0,
        };
        let ubuf = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("dispatch"),
                contents: bytemuck::bytes_of(&d),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("batch"),
            layout: &pipe.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: seg.buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: cand.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: partial.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: ubuf.as_entire_binding(),
                },
            ],
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_pipeline(pipe);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups((n_tiles as u32).div_ceil(64), nc as u32, 1);
        }
        enc.copy_buffer_to_buffer(&partial, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        self.add_readback(&staging, n_tiles, j)
    }

    /// The staging buffer mapped once the queue is done, each candidate's `n_tiles` f32
    /// partials added to its `j` in f64.
    fn add_readback(
        &self,
        staging: &wgpu::Buffer,
        n_tiles: usize,
        j: &mut [f64],
    ) -> Result<(), BatchError> {
        let slot = Arc::new(Mutex::new(None));
        let s2 = slot.clone();
        staging
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| *s2.lock().unwrap() = Some(r));
        if let Err(e) = self.device.poll(wgpu::PollType::wait_indefinitely()) {
            return Err(BatchError::Gpu(format!("poll: {e}")));
        }
        match slot.lock().unwrap().take() {
            Some(Ok(())) => {}
            other => {
                return Err(BatchError::Gpu(format!("readback failed: {other:?}")));
            }
        }
        {
            let view = match staging.slice(..).get_mapped_range() {
                Ok(v) => v,
                Err(e) => {
                    return Err(BatchError::Gpu(format!("mapped range: {e:?}")));
                }
            };
            let p: &[f32] = bytemuck::cast_slice(&view);
            for (c, jc) in j.iter_mut().enumerate() {
                *jc += p[c * n_tiles..(c + 1) * n_tiles]
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>();
            }
        }
        staging.unmap();
        Ok(())
    }
}
