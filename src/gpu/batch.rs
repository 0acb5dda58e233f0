//! [`GpuBatch`], the GPU batch evaluator: the device and its error hooks, the compiled
//! pipelines, the record uploaded in segments, candidates in sub-batches, and the CPU
//! fallback that finishes a batch after a GPU failure.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::adapter::{find_adapters, is_software};
use super::shader;
use super::tiling::{Segment, GPU_TILE, GPU_TILE_MAX};
use crate::batch::{check_input, cpu, BatchError, BatchEvaluator, Layout, PreparedRecord};
use crate::model::Model;

/// Default candidates per sub-batch.
pub const DEFAULT_SUB_BATCH: usize = 4096;

/// The GPU batch evaluator.
pub struct GpuBatch {
    pub(super) info: wgpu::AdapterInfo,
    pub(super) device: wgpu::Device,
    pub(super) queue: wgpu::Queue,
    pub(super) limits: wgpu::Limits,
    pub(super) lost: Arc<AtomicBool>,
    pub(super) uncaptured: Arc<Mutex<Option<String>>>,
    pub(super) pipelines: HashMap<String, wgpu::ComputePipeline>,
    pub(super) record_key: Option<(usize, u64)>,
    pub(super) segments: Vec<Segment>,
    pub(super) prepared: Option<PreparedRecord>,
    pub(super) sub_batch: usize,
    pub(super) fail_after: Option<usize>,
    /// Sub-batches run so far (for `fail_after`).
    pub(super) sub_batches_done: usize,
    /// Set after a GPU failure: every later call runs on the CPU.
    pub(super) fallen_back: Option<String>,
    pub(super) warnings: Vec<String>,
    /// Submissions of the profiled evaluations so far.
    pub(super) profile_submissions: u64,
}

impl GpuBatch {
    /// Open the best adapter; `allow_software`: accept a CPU (software) adapter such as
    /// lavapipe, else only hardware GPUs.
    pub fn new(allow_software: bool) -> Result<GpuBatch, BatchError> {
        let all = find_adapters();
        let names: Vec<String> = all
            .iter()
            .map(|a| format!("{} ({:?})", a.info.name, a.info.device_type))
            .collect();
        let choice = all
            .into_iter()
            .find(|a| allow_software || !is_software(&a.info));
        let Some(choice) = choice else {
            return Err(BatchError::NoAdapter(if names.is_empty() {
                "wgpu found no adapter with compute shaders".into()
            } else {
                format!(
                    "only software adapters found ({}); the CPU path is faster",
                    names.join(", ")
                )
            }));
        };
        let limits = choice.adapter.limits();
        let (device, queue) =
            pollster::block_on(choice.adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("pulsefit batch"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::default(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            }))
            .map_err(|e| {
                BatchError::NoAdapter(format!("{}: request_device failed: {e}", choice.info.name))
            })?;
        let lost = Arc::new(AtomicBool::new(false));
        let l2 = lost.clone();
        device.set_device_lost_callback(move |_r, _m| l2.store(true, Ordering::SeqCst));
        let uncaptured = Arc::new(Mutex::new(None));
        let u2 = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            *u2.lock().unwrap() = Some(e.to_string());
        }));
        let fail_after = std::env::var("PULSEFIT_GPU_FAIL_AFTER")
            .ok()
            .and_then(|s| s.parse().ok());
        Ok(GpuBatch {
            info: choice.info,
            device,
            queue,
            limits,
            lost,
            uncaptured,
            pipelines: HashMap::new(),
            record_key: None,
            segments: Vec::new(),
            prepared: None,
            sub_batch: DEFAULT_SUB_BATCH,
            fail_after,
            sub_batches_done: 0,
            fallen_back: None,
            warnings: Vec::new(),
            profile_submissions: 0,
        })
    }

    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
    /// Candidates per sub-batch (also bounded by the device limits).
    pub fn set_sub_batch(&mut self, n: usize) {
        self.sub_batch = n.max(1);
    }
    /// Test hook: the GPU path errors after `n` sub-batches (None: never).
    pub fn inject_failure_after(&mut self, n: Option<usize>) {
        self.fail_after = n;
        self.sub_batches_done = 0;
    }
    /// Warnings of fallbacks so far.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// Whether the evaluator now runs on the CPU after a GPU failure.
    pub fn fallen_back(&self) -> Option<&str> {
        self.fallen_back.as_deref()
    }

    fn pipeline(&mut self, src: &str) -> Result<wgpu::ComputePipeline, BatchError> {
        self.pipeline_entry(src, "main")
    }

    /// The compute pipeline of `entry` in the WGSL `src` (created once, then cached).
    pub(super) fn pipeline_entry(
        &mut self,
        src: &str,
        entry: &str,
    ) -> Result<wgpu::ComputePipeline, BatchError> {
        let key = format!("{entry}\n{src}");
        if let Some(p) = self.pipelines.get(&key) {
            return Ok(p.clone());
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(entry),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
        let pipe = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BatchError::Gpu(format!(
                "shader/pipeline creation failed: {e}\n--- generated WGSL ---\n{src}"
            )));
        }
        self.pipelines.insert(key, pipe.clone());
        Ok(pipe)
    }

    fn upload_record(&mut self, rec: &PreparedRecord) {
        if self.record_key == Some(rec.key) {
            return;
        }
        self.segments.clear();
        let max_bind = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        // segment length: a multiple of the tile, within one binding
        let seg = (((max_bind / 4) as usize / GPU_TILE_MAX as usize) * GPU_TILE_MAX as usize)
            .max(GPU_TILE_MAX as usize);
        let mut k0 = 0;
        while k0 < rec.y.len() || (k0 == 0 && rec.y.is_empty()) {
            let n = (rec.y.len() - k0).min(seg);
            let data: &[f32] = if n == 0 { &[0.0] } else { &rec.y[k0..k0 + n] };
            let buf = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("record"),
                    contents: bytemuck::cast_slice(data),
                    usage: wgpu::BufferUsages::STORAGE,
                });
            self.segments.push(Segment { k0, n, buf });
            k0 += n.max(1);
        }
        self.record_key = Some(rec.key);
    }
}

impl BatchEvaluator for GpuBatch {
    fn name(&self) -> String {
        let base = format!(
            "gpu ({}, {:?}, {:?})",
            self.info.name, self.info.device_type, self.info.backend
        );
        match &self.fallen_back {
            Some(why) => format!("{base}, fell back to cpu after: {why}"),
            None => base,
        }
    }

    fn evaluate(
        &mut self,
        model: &Model,
        record: &[f64],
        fs: f64,
        candidates: &[f64],
    ) -> Result<Vec<f64>, BatchError> {
        let (mut j, lost) = self.evaluate_on_device(model, record, fs, candidates)?;
        if lost.is_some() {
            let rec = self
                .prepared
                .as_ref()
                .expect("prepared by evaluate_on_device");
            cpu::finish_on_cpu(model, rec, fs, candidates, &mut j)?;
        }
        Ok(j)
    }
}

impl GpuBatch {
    /// J of the candidates the device evaluated, in order, and why it stopped when it
    /// could not do them all (the device was lost: the warning is printed and kept, later
    /// calls return nothing from the device). The caller finishes the rest on the CPU.
    pub fn evaluate_on_device(
        &mut self,
        model: &Model,
        record: &[f64],
        fs: f64,
        candidates: &[f64],
    ) -> Result<(Vec<f64>, Option<String>), BatchError> {
        check_input(model, record, candidates)?;
        let np = model.n_params();
        let nc = candidates.len() / np;
        PreparedRecord::cached(&mut self.prepared, record);
        let rec = self.prepared.take().expect("prepared just now");
        let out = self.evaluate_gpu(model, &rec, fs, candidates, nc);
        self.prepared = Some(rec);
        out
    }
}

impl GpuBatch {
    fn evaluate_gpu(
        &mut self,
        model: &Model,
        rec: &PreparedRecord,
        fs: f64,
        candidates: &[f64],
        nc: usize,
    ) -> Result<(Vec<f64>, Option<String>), BatchError> {
        if let Some(why) = &self.fallen_back {
            return Ok((Vec::new(), Some(why.clone())));
        }
        let layout = Layout::new(model)?;
        let src = shader::assemble(&layout);
        let pipe = self.pipeline(&src)?;
        self.upload_record(rec);
        let words = layout.pack(candidates, fs, rec.mean);
        // sub-batch: dispatch y ≤ max workgroups; partials within one binding
        let max_tiles = self
            .segments
            .iter()
            .map(|s| s.n.div_ceil(GPU_TILE as usize))
            .max()
            .unwrap_or(1)
            .max(1);
        let bind = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
            .min(256 << 20);
        let by_partials = ((bind / 4) as usize / max_tiles).max(1);
        let sb = self
            .sub_batch
            .min(self.limits.max_compute_workgroups_per_dimension as usize)
            .min(by_partials)
            .max(1);
        let mut j = Vec::with_capacity(nc);
        // counted over the evaluator's life, so that an injected failure can land in the
        // middle of a run of many batches (a grid), not only in the first one
        let mut done_batches = self.sub_batches_done;
        let mut c = 0;
        while c < nc {
            let hi = (c + sb).min(nc);
            let r = if self.fail_after.is_some_and(|n| done_batches >= n) {
                Err(BatchError::Gpu(format!(
                    "injected failure after {done_batches} sub-batch(es)"
                )))
            } else {
                self.run_sub_batch(&pipe, &words, layout.stride, c, hi)
            };
            match r {
                Ok(v) => j.extend(v),
                Err(e) => {
                    // returned, not printed: the fit's and the grid's `warnings` carry it
                    // (app::fallback_warning) and the CLI prints those
                    let msg =
                        format!("GPU path failed ({e}); finishing candidates {c}..{nc} on the CPU");
                    self.warnings.push(msg);
                    self.fallen_back = Some(e.to_string());
                    return Ok((j, Some(e.to_string())));
                }
            }
            done_batches += 1;
            self.sub_batches_done = done_batches;
            c = hi;
        }
        Ok((j, None))
    }
}
