//! GPU backend of the batch evaluator (wgpu compute, WGSL assembled at run time from the
//! effects' parts into `shaders/batch.wgsl`; naga validates it at pipeline creation).
//!
//! One invocation sums r² over a tile of [`GPU_TILE`] samples of one candidate (Kahan, f32)
//! and writes a partial; the host sums partials in f64. Candidates are processed in
//! sub-batches; a GPU error or a lost device finishes the remaining candidates on the CPU
//! with a warning (no candidate is lost). `PULSEFIT_GPU_FAIL_AFTER=n` (or
//! [`GpuBatch::inject_failure_after`]) makes the GPU path fail after n sub-batches (tests),
//! counted over all the evaluator's calls.

pub mod profile;
pub mod shader;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use crate::batch::{check_input, cpu, BatchError, BatchEvaluator, Layout, PreparedRecord};
use crate::model::Model;

/// Samples per GPU invocation (smallest tile; larger batches use up to [`GPU_TILE_MAX`]
/// so that partials stay few while ≥ ~1M invocations keep a large GPU busy).
pub const GPU_TILE: u32 = 256;
pub const GPU_TILE_MAX: u32 = 2048;

/// Tile length for a sub-batch of `nc` candidates over `n` samples.
pub fn tile_for(nc: usize, n: usize) -> u32 {
    let mut t = GPU_TILE;
    while t < GPU_TILE_MAX && (nc as u64) * (n as u64 / (2 * t as u64)) >= (1 << 20) {
        t *= 2;
    }
    t
}
/// Default candidates per sub-batch.
pub const DEFAULT_SUB_BATCH: usize = 4096;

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

struct Segment {
    k0: usize,
    n: usize,
    buf: wgpu::Buffer,
}

/// Adapter search result.
pub struct AdapterChoice {
    pub adapter: wgpu::Adapter,
    pub info: wgpu::AdapterInfo,
}

/// All adapters wgpu finds (Vulkan/Metal/DX12/GL as built), best first. Quiet: Mesa's
/// Vulkan device-select layer (and EGL) call `wl_display_connect`, whose libwayland prints
/// "error: XDG_RUNTIME_DIR is invalid or not set in the environment" when that variable is
/// unset or names no directory (headless machines, a Python process); the probe then runs
/// with it pointing at a private empty directory ([`with_runtime_dir`]).
pub fn find_adapters() -> Vec<AdapterChoice> {
    with_runtime_dir(probe_adapters)
}

/// Whether the user asked for the drivers' own diagnostics (`PULSEFIT_VERBOSE=1`, or
/// `PULSEFIT_TRACE`): the probe then leaves `XDG_RUNTIME_DIR` alone.
pub fn verbose_probe() -> bool {
    std::env::var_os("PULSEFIT_TRACE").is_some()
        || std::env::var("PULSEFIT_VERBOSE").is_ok_and(|v| v != "0" && !v.is_empty())
}

/// Run `f` (the adapter probe) with `XDG_RUNTIME_DIR` naming a private, empty, 0700
/// directory when it is unset or names no directory, then restore it and remove the
/// directory. A Wayland connection then fails quietly (no socket there) instead of
/// printing. Chosen over redirecting fd 2 around the probe (dup2): that would also swallow
/// whatever other threads print meanwhile (the CLI's progress, a Python host's output) and
/// real driver errors; this touches one variable that only Wayland clients read, for the
/// probe's duration, under a lock (no two probes race on it). Not done with
/// `PULSEFIT_VERBOSE`/`PULSEFIT_TRACE` (the drivers' diagnostics wanted).
pub fn with_runtime_dir<T>(f: impl FnOnce() -> T) -> T {
    static LOCK: Mutex<()> = Mutex::new(());
    const VAR: &str = "XDG_RUNTIME_DIR";
    if cfg!(not(unix)) || verbose_probe() {
        return f();
    }
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let before = std::env::var_os(VAR);
    let usable = before
        .as_ref()
        .map(std::path::Path::new)
        .is_some_and(|p| p.is_absolute() && p.is_dir());
    if usable {
        return f();
    }
    let Some(dir) = private_dir() else {
        return f();
    };
    std::env::set_var(VAR, &dir);
    let out = f();
    match &before {
        Some(v) => std::env::set_var(VAR, v),
        None => std::env::remove_var(VAR),
    }
    let _ = std::fs::remove_dir(&dir);
    out
}

/// A new empty directory only this user can enter, under the temp directory.
fn private_dir() -> Option<std::path::PathBuf> {
    use std::sync::atomic::AtomicU64;
    static N: AtomicU64 = AtomicU64::new(0);
    for _ in 0..8 {
        let d = std::env::temp_dir().join(format!(
            "pulsefit-probe-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let mut b = std::fs::DirBuilder::new();
        #[cfg(unix)]
        {
            use std::os::unix::fs::DirBuilderExt;
            b.mode(0o700);
        }
        if b.create(&d).is_ok() {
            return Some(d);
        }
    }
    None
}

fn probe_adapters() -> Vec<AdapterChoice> {
    // Vulkan/Metal/DX12 unless WGPU_BACKEND asks otherwise: the GL backend finds the same
    // llvmpipe through EGL and prints XDG_RUNTIME_DIR errors on headless machines.
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    if std::env::var_os("WGPU_BACKEND").is_none() {
        desc.backends = wgpu::Backends::PRIMARY;
    }
    let backends = desc.backends;
    let instance = wgpu::Instance::new(desc);
    let mut v: Vec<AdapterChoice> = pollster::block_on(instance.enumerate_adapters(backends))
        .into_iter()
        .map(|a| {
            let info = a.get_info();
            AdapterChoice { adapter: a, info }
        })
        .filter(|a| {
            // compute needs storage buffers in compute shaders
            a.adapter
                .get_downlevel_capabilities()
                .flags
                .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
        })
        .collect();
    let rank = |t: wgpu::DeviceType| match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    v.sort_by_key(|a| {
        (
            rank(a.info.device_type),
            a.info.backend != wgpu::Backend::Vulkan,
        )
    });
    v
}

pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

/// The GPU batch evaluator.
pub struct GpuBatch {
    info: wgpu::AdapterInfo,
    device: wgpu::Device,
    queue: wgpu::Queue,
    limits: wgpu::Limits,
    lost: Arc<AtomicBool>,
    uncaptured: Arc<Mutex<Option<String>>>,
    pipelines: HashMap<String, wgpu::ComputePipeline>,
    record_key: Option<(usize, u64)>,
    segments: Vec<Segment>,
    prepared: Option<PreparedRecord>,
    sub_batch: usize,
    fail_after: Option<usize>,
    /// Sub-batches run so far (for `fail_after`).
    sub_batches_done: usize,
    /// Set after a GPU failure: every later call runs on the CPU.
    fallen_back: Option<String>,
    warnings: Vec<String>,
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
    fn pipeline_entry(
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

    /// J of candidates [c_lo, c_hi) (packed words) on the GPU.
    fn run_sub_batch(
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
            let n_tiles = seg.n.div_ceil(tile as usize);
            let size = (nc * n_tiles * 4) as u64;
            let partial = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("partials"),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let staging = dev.create_buffer(&wgpu::BufferDescriptor {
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
            let ubuf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("dispatch"),
                contents: bytemuck::bytes_of(&d),
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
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
            let mut enc =
                dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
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
            let slot = Arc::new(Mutex::new(None));
            let s2 = slot.clone();
            staging
                .slice(..)
                .map_async(wgpu::MapMode::Read, move |r| *s2.lock().unwrap() = Some(r));
            if let Err(e) = dev.poll(wgpu::PollType::wait_indefinitely()) {
                result = Err(BatchError::Gpu(format!("poll: {e}")));
                break;
            }
            match slot.lock().unwrap().take() {
                Some(Ok(())) => {}
                other => {
                    result = Err(BatchError::Gpu(format!("readback failed: {other:?}")));
                    break;
                }
            }
            {
                let view = match staging.slice(..).get_mapped_range() {
                    Ok(v) => v,
                    Err(e) => {
                        result = Err(BatchError::Gpu(format!("mapped range: {e:?}")));
                        break;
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

/// The GPU backend for tests: None (skip) without an adapter, unless
/// `PULSEFIT_REQUIRE_GPU=1`, which turns a missing adapter into a failure.
pub fn test_gpu() -> Option<GpuBatch> {
    match GpuBatch::new(true) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("PULSEFIT_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("PULSEFIT_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}
