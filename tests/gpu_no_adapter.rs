//! `gpu` fails clearly without an adapter; `auto` then takes the CPU and says why.
//! (No adapter is simulated by restricting wgpu to a backend this platform lacks.)

use pulsefit::backend::select_backend;
use pulsefit::batch::{BackendKind, BatchError};

#[test]
fn gpu_without_adapter_fails_clearly_auto_falls_back() {
    #[cfg(target_os = "linux")]
    std::env::set_var("WGPU_BACKEND", "metal");
    #[cfg(not(target_os = "linux"))]
    return;
    match select_backend(BackendKind::Gpu) {
        Err(BatchError::NoAdapter(msg)) => assert!(!msg.is_empty()),
        Err(e) => panic!("wrong error: {e}"),
        Ok((b, _)) => panic!("got a backend without adapters: {}", b.name()),
    }
    let (b, why) = select_backend(BackendKind::Auto).unwrap();
    assert!(b.name().starts_with("cpu"));
    assert!(why.contains("no GPU adapter"), "{why}");
}
