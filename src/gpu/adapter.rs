//! The adapters wgpu finds, best first, probed quietly (a private `XDG_RUNTIME_DIR` so
//! that Mesa's Wayland probe prints nothing on headless machines).

use std::sync::atomic::Ordering;
use std::sync::Mutex;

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
