//! GPU backend of the batch evaluator (wgpu compute, WGSL assembled at run time from the
//! effects' parts into `shaders/batch.wgsl`; naga validates it at pipeline creation).
//!
//! One invocation sums r² over a tile of [`GPU_TILE`] samples of one candidate (Kahan, f32)
//! and writes a partial; the host sums partials in f64. Candidates are processed in
//! sub-batches; a GPU error or a lost device finishes the remaining candidates on the CPU
//! with a warning (no candidate is lost). `PULSEFIT_GPU_FAIL_AFTER=n` (or
//! [`GpuBatch::inject_failure_after`]) makes the GPU path fail after n sub-batches (tests),
//! counted over all the evaluator's calls.
//!
//! Files: `adapter` (finding adapters, quietly), `batch` ([`GpuBatch`]: device, pipelines,
//! the record on the device, sub-batches and the CPU fallback), `dispatch` (one sub-batch:
//! its dispatches and read-back), `tiling` (tile length, record segments), `profile` (the profiled-J kernels and their packing), `profile_run` (running one or several
//! callers' profiled evaluations, their sub-batches in shared submissions), `shader` (WGSL
//! assembly).

mod adapter;
mod batch;
mod dispatch;
pub mod profile;
mod profile_run;
pub mod shader;
mod tiling;

pub use adapter::{find_adapters, is_software, verbose_probe, with_runtime_dir, AdapterChoice};
pub use batch::{GpuBatch, DEFAULT_SUB_BATCH};
pub use profile_run::ProfileJob;
pub use tiling::{tile_for, GPU_TILE, GPU_TILE_MAX};
