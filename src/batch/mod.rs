//! Batch evaluator: the error J = Σ_k (y_k − p(t_k; x_c))² (Eq. 14) of C candidate
//! parameter sets at once, on the GPU (WGSL assembled from the effects' parts, see
//! `gpu/`) or on the CPU ([`cpu::CpuBatch`], rayon + SoA tiles). Both backends read
//! the same per-candidate records packed by the effects ([`part::BatchPart`]).

pub mod cpu;
pub mod lattice;
pub mod part;
pub mod profile;
pub mod psd;
pub mod testkit;
pub mod tied;
mod tied_tests;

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
    /// Effects that have parts, but whose combination the layout cannot represent exactly.
    #[error("the batch layout cannot represent {0}")]
    Unrepresentable(String),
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
