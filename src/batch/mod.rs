//! Batch evaluator: the error J = Σ_k (y_k − p(t_k; x_c))² (Eq. 14) of C candidate
//! parameter sets at once, on the GPU (WGSL assembled from the effects' parts, see
//! [`crate::gpu`]) or on the CPU ([`cpu::CpuBatch`], rayon + SoA tiles). Both backends read
//! the same per-candidate records packed by the effects ([`part::BatchPart`]).

pub mod cpu;
pub mod formula;
pub mod part;
pub mod profile;
pub mod testkit;

use thiserror::Error;

use crate::model::Model;

pub use cpu::CpuBatch;
pub use part::{BatchPart, Layout, WgslCtx};

#[derive(Debug, Error)]
pub enum BatchError {
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    #[error("GPU error: {0}")]
    Gpu(String),
    #[error("effect '{0}' has no batch evaluator part")]
    Unsupported(String),
    #[error("bad batch input: {0}")]
    Input(String),
}

/// One batch interface, two backends.
pub trait BatchEvaluator: Send {
    /// Backend and device, for logs.
    fn name(&self) -> String;
    /// J (Eq. 14) of each candidate. `candidates` is C × n_params, row-major, in the
    /// internal representation of `model.params`; `record` the samples y_k, k = 0..N.
    fn evaluate(
        &mut self,
        model: &Model,
        record: &[f64],
        fs: f64,
        candidates: &[f64],
    ) -> Result<Vec<f64>, BatchError>;

    /// J summed over several records (each with its sampling rate) for each candidate: one
    /// parameter set against segments or repeated runs of one operating point. The records
    /// are evaluated one after the other, each in one batch.
    fn evaluate_records(
        &mut self,
        model: &Model,
        records: &[(&[f64], f64)],
        candidates: &[f64],
    ) -> Result<Vec<f64>, BatchError> {
        let mut total: Option<Vec<f64>> = None;
        for &(y, fs) in records {
            let j = self.evaluate(model, y, fs, candidates)?;
            match &mut total {
                Some(t) => t.iter_mut().zip(&j).for_each(|(t, j)| *t += j),
                None => total = Some(j),
            }
        }
        total.ok_or_else(|| BatchError::Input("no record given".into()))
    }
}

/// Which backend [`select_backend`] builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendKind {
    /// A hardware GPU adapter when there is one, else the CPU.
    Auto,
    /// A GPU adapter (any, software ones included), an error without one.
    Gpu,
    Cpu,
}

impl BackendKind {
    pub fn parse(s: &str) -> Option<BackendKind> {
        match s {
            "auto" => Some(BackendKind::Auto),
            "gpu" => Some(BackendKind::Gpu),
            "cpu" => Some(BackendKind::Cpu),
            _ => None,
        }
    }
}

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

pub(crate) fn check_input(
    model: &Model,
    record: &[f64],
    candidates: &[f64],
) -> Result<(), BatchError> {
    let np = model.n_params();
    if np == 0 || !candidates.len().is_multiple_of(np) {
        return Err(BatchError::Input(format!(
            "{} candidate values are not a multiple of n_params = {np}",
            candidates.len()
        )));
    }
    if record.len() >= u32::MAX as usize {
        return Err(BatchError::Input(
            "record longer than 2^32 − 1 samples".into(),
        ));
    }
    Ok(())
}

/// The record as the backends store it: f32 (y − mean), the mean kept in f64.
pub struct PreparedRecord {
    pub y: Vec<f32>,
    pub mean: f64,
    /// Fingerprint of the f64 record (length and a hash of all samples).
    pub key: (usize, u64),
}

impl PreparedRecord {
    pub fn key_of(record: &[f64]) -> (usize, u64) {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for v in record {
            h = (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3);
        }
        (record.len(), h)
    }
    pub fn new(record: &[f64]) -> Self {
        let mean = record.iter().sum::<f64>() / record.len().max(1) as f64;
        PreparedRecord {
            y: record.iter().map(|v| (v - mean) as f32).collect(),
            mean,
            key: Self::key_of(record),
        }
    }
    /// Reuse the cached preparation when the record is the same.
    pub fn cached<'a>(slot: &'a mut Option<PreparedRecord>, record: &[f64]) -> &'a PreparedRecord {
        let key = Self::key_of(record);
        if slot.as_ref().map(|p| p.key) != Some(key) {
            *slot = Some(PreparedRecord::new(record));
        }
        slot.as_ref().unwrap()
    }
}

/// The f64 reference: J of each candidate via `Model::eval_range` (single thread per
/// candidate, rayon over candidates when `parallel`).
pub fn reference_j(
    model: &Model,
    record: &[f64],
    fs: f64,
    candidates: &[f64],
    parallel: bool,
) -> Vec<f64> {
    use rayon::prelude::*;
    let np = model.n_params();
    let one = |x: &[f64]| -> f64 {
        let mut out = vec![0.0; 8192];
        let mut j = 0.0;
        let mut k = 0;
        while k < record.len() {
            let n = (record.len() - k).min(out.len());
            model.eval_range(x, fs, k, &mut out[..n]);
            for i in 0..n {
                let r = record[k + i] - out[i];
                j += r * r;
            }
            k += n;
        }
        j
    };
    if parallel {
        candidates.par_chunks_exact(np).map(one).collect()
    } else {
        candidates.chunks_exact(np).map(one).collect()
    }
}
