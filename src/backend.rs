//! The planner: which batch backend evaluates (the CPU path or the GPU), chosen from a
//! [`BackendKind`] with the reason, and [`SharedBatch`], one backend shared by fits running in
//! parallel that finishes a failed GPU's work on the CPU. It sits above both backends, so
//! `batch/` (the evaluator trait and the CPU path) and `gpu/` (which implements that trait)
//! do not import each other.

use crate::batch::cpu::{self, CpuBatch};
use crate::batch::profile;
use crate::batch::{BackendKind, BatchError, BatchEvaluator, PreparedRecord};
use crate::model::Model;

/// The backend a [`BackendKind`] resolves to, and why.
enum Chosen {
    Cpu,
    Gpu(crate::gpu::GpuBatch),
}

fn choose(kind: BackendKind) -> Result<(Chosen, String), BatchError> {
    let cpu_name = || CpuBatch::new().name();
    Ok(match kind {
        BackendKind::Cpu => (Chosen::Cpu, format!("backend {}: requested", cpu_name())),
        BackendKind::Gpu => {
            let g = crate::gpu::GpuBatch::new(true)?;
            let why = format!("backend {}: requested", g.name());
            (Chosen::Gpu(g), why)
        }
        BackendKind::Auto => match crate::gpu::GpuBatch::new(false) {
            Ok(g) => {
                let why = format!(
                    "backend {}: auto, a hardware GPU adapter was found",
                    g.name()
                );
                (Chosen::Gpu(g), why)
            }
            Err(e) => (Chosen::Cpu, format!("backend {}: auto, {e}", cpu_name())),
        },
    })
}

/// Build a backend; the string says which one was taken and why (the CLI prints it).
pub fn select_backend(kind: BackendKind) -> Result<(Box<dyn BatchEvaluator>, String), BatchError> {
    let (c, why) = choose(kind)?;
    let b: Box<dyn BatchEvaluator> = match c {
        Chosen::Cpu => Box::new(CpuBatch::new()),
        Chosen::Gpu(g) => Box::new(g),
    };
    Ok((b, why))
}

/// A backend shared by fits running in parallel (cloning shares it). The CPU backend
/// needs no lock (each call runs on the rayon pool); the GPU one is one device queue
/// behind a mutex, held only for GPU work: a lost device's remaining candidates are
/// finished on the CPU after the lock is released (rayon work under a lock could steal a
/// task that waits for the same lock).
#[derive(Clone)]
pub enum SharedBatch {
    Cpu,
    Gpu(std::sync::Arc<std::sync::Mutex<crate::gpu::GpuBatch>>),
}

impl std::fmt::Debug for SharedBatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SharedBatch({})", self.name())
    }
}

impl SharedBatch {
    /// Resolve `kind` to a shared backend; the string says which and why.
    pub fn select(kind: BackendKind) -> Result<(SharedBatch, String), BatchError> {
        let (c, why) = choose(kind)?;
        Ok((
            match c {
                Chosen::Cpu => SharedBatch::Cpu,
                Chosen::Gpu(g) => SharedBatch::Gpu(std::sync::Arc::new(std::sync::Mutex::new(g))),
            },
            why,
        ))
    }

    pub fn name(&self) -> String {
        match self {
            SharedBatch::Cpu => CpuBatch::new().name(),
            SharedBatch::Gpu(g) => g
                .lock()
                .map(|g| g.name())
                .unwrap_or_else(|_| "gpu (poisoned)".into()),
        }
    }

    /// J of each candidate, as [`BatchEvaluator::evaluate`].
    pub fn evaluate(
        &self,
        model: &Model,
        record: &[f64],
        fs: f64,
        candidates: &[f64],
    ) -> Result<Vec<f64>, BatchError> {
        match self {
            SharedBatch::Cpu => CpuBatch::new().evaluate(model, record, fs, candidates),
            SharedBatch::Gpu(g) => {
                // A device error or a lock poisoned by a panicking holder: this call's
                // candidates go to the CPU (the device's own loss is kept in its state).
                let device = match g.lock() {
                    Ok(mut g) => g.evaluate_on_device(model, record, fs, candidates),
                    Err(_) => Err(BatchError::Gpu("GPU backend lock poisoned".into())),
                };
                let (mut done, lost) = match device {
                    Ok(r) => r,
                    Err(BatchError::Gpu(e)) => (Vec::new(), Some(e)),
                    Err(e) => return Err(e),
                };
                if lost.is_some() {
                    let rec = PreparedRecord::new(record);
                    cpu::finish_on_cpu(model, &rec, fs, candidates, &mut done)?;
                }
                Ok(done)
            }
        }
    }
}

impl SharedBatch {
    /// Profiled J of each candidate over the samples `ks` of `y` ([`profile`]); a GPU error
    /// finishes the call on the CPU and is returned as the second value (a warning).
    pub fn profile(
        &self,
        basis: &crate::model::basis::Basis,
        candidates: &[f64],
        n_params: usize,
        y: &[f64],
        fs: f64,
        ks: &[usize],
    ) -> (Vec<profile::Profiled>, Option<String>) {
        let cpu = || profile::profile_cpu_at(basis, candidates, n_params, y, fs, ks);
        match self {
            SharedBatch::Cpu => (cpu(), None),
            SharedBatch::Gpu(g) => {
                let r = match g.lock() {
                    Ok(mut g) => g.profile(basis, candidates, n_params, y, fs, ks),
                    Err(_) => Err(BatchError::Gpu("GPU backend lock poisoned".into())),
                };
                match r {
                    Ok(v) => (v, None),
                    Err(e) => (
                        cpu(),
                        Some(format!("profiled evaluation on the CPU: GPU failed ({e})")),
                    ),
                }
            }
        }
    }
}
