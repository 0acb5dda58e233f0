//! What several test binaries share: the backends a test runs on. The library prints
//! nothing; a test that skips the GPU says so here, on its own stderr.
#![allow(dead_code)] // each test binary uses part of it

use pulsefit::backend::SharedBatch;
use pulsefit::gpu::GpuBatch;

/// The GPU backend for tests: None without an adapter (said on stderr, never silently),
/// unless `PULSEFIT_REQUIRE_GPU=1` (CI), which turns a missing adapter into a failure.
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

/// The backends a test runs on: the CPU, and the GPU where there is an adapter
/// ([`test_gpu`]: a missing one fails under `PULSEFIT_REQUIRE_GPU=1`).
pub fn test_backends() -> Vec<(&'static str, SharedBatch)> {
    let mut b = vec![("cpu", SharedBatch::Cpu)];
    if let Some(g) = test_gpu() {
        b.push(("gpu", SharedBatch::gpu(g)));
    }
    b
}
