//! The planner: which batch backend evaluates (the CPU path or the GPU), chosen from a
//! [`BackendKind`] with the reason, and [`SharedBatch`], one backend shared by fits running in
//! parallel that finishes a failed GPU's work on the CPU. It sits above both backends, so
//! `batch/` (the evaluator trait and the CPU path) and `gpu/` (which implements that trait)
//! do not import each other.

use std::sync::{Arc, Condvar, LockResult, Mutex, MutexGuard};

use crate::batch::cpu::{self, CpuBatch};
use crate::batch::profile;
use crate::batch::{BackendKind, BatchError, BatchEvaluator, PreparedRecord};
use crate::gpu::ProfileJob;
use crate::model::Model;

/// The backend a [`BackendKind`] resolves to, and why.
enum Chosen {
    Cpu,
    Gpu(Box<crate::gpu::GpuBatch>),
}

fn choose(kind: BackendKind) -> Result<(Chosen, String), BatchError> {
    let cpu_name = || CpuBatch::new().name();
    Ok(match kind {
        BackendKind::Cpu => (Chosen::Cpu, format!("backend {}: requested", cpu_name())),
        BackendKind::Gpu => {
            let g = crate::gpu::GpuBatch::new(true)?;
            let why = format!("backend {}: requested", g.name());
            (Chosen::Gpu(Box::new(g)), why)
        }
        BackendKind::Auto => match crate::gpu::GpuBatch::new(false) {
            Ok(g) => {
                let why = format!(
                    "backend {}: auto, a hardware GPU adapter was found",
                    g.name()
                );
                (Chosen::Gpu(Box::new(g)), why)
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
        Chosen::Gpu(g) => g,
    };
    Ok((b, why))
}

/// A backend shared by fits running in parallel (cloning shares it). The CPU backend
/// needs no lock (each call runs on the rayon pool); the GPU one is one device queue
/// ([`GpuShared`]), held only for GPU work: a lost device's remaining candidates are
/// finished on the CPU after the lock is released (rayon work under a lock could steal a
/// task that waits for the same lock).
#[derive(Clone)]
pub enum SharedBatch {
    Cpu,
    Gpu(std::sync::Arc<GpuShared>),
}

/// One GPU device shared by fits side by side, and the profiled evaluations waiting for it:
/// a caller that finds the device busy leaves its request here, and whoever runs the
/// device next takes every waiting request together ([`GpuBatch::profile_many`]: their
/// sub-batches in shared submissions), so several records' searches share the device's
/// round trips instead of queueing one record's call behind another's.
pub struct GpuShared {
    dev: Mutex<crate::gpu::GpuBatch>,
    waiting: Mutex<Vec<(ProfileJob, Arc<Slot>)>>,
}

/// Where a waiting request's result is put.
#[derive(Default)]
struct Slot {
    done: Mutex<Option<Result<Vec<profile::Profiled>, String>>>,
    ready: Condvar,
}

impl GpuShared {
    pub fn new(g: crate::gpu::GpuBatch) -> GpuShared {
        GpuShared {
            dev: Mutex::new(g),
            waiting: Mutex::new(Vec::new()),
        }
    }

    /// The device (for its name, warnings, tests' counters).
    pub fn lock(&self) -> LockResult<MutexGuard<'_, crate::gpu::GpuBatch>> {
        self.dev.lock()
    }

    /// Requests waiting for the device now.
    pub fn waiting(&self) -> usize {
        lock_any(&self.waiting).len()
    }

    /// `job`'s profiled J: left with the waiting requests, then run by this caller with
    /// every other one waiting when the device is free, or by whoever holds it.
    fn profile(&self, job: ProfileJob) -> Result<Vec<profile::Profiled>, String> {
        let slot = Arc::new(Slot::default());
        lock_any(&self.waiting).push((job, slot.clone()));
        loop {
            if let Some(r) = lock_any(&slot.done).take() {
                return r;
            }
            match self.dev.try_lock() {
                Ok(mut g) => {
                    let batch = std::mem::take(&mut *lock_any(&self.waiting));
                    if batch.is_empty() {
                        continue; // taken and run by the holder before: the result is in
                    }
                    let (jobs, slots): (Vec<ProfileJob>, Vec<Arc<Slot>>) =
                        batch.into_iter().unzip();
                    // on a thread of its own, not this (maybe rayon) thread: a worker that
                    // waits inside rayon may steal a task (another record's fit) that comes
                    // back here for the device this frame holds; the host's solves in it run
                    // on their own pool, since every global worker may be waiting here
                    let dev: &mut crate::gpu::GpuBatch = &mut g;
                    let mut r = std::thread::scope(|s| {
                        s.spawn(|| dev.profile_many(&jobs))
                            .join()
                            .unwrap_or_else(|_| Err(BatchError::Gpu("GPU worker panicked".into())))
                    })
                    .map_err(|e| e.to_string());
                    // the results before the device: a caller that takes the device next
                    // and finds nothing waiting then finds its result
                    for (i, s) in slots.iter().enumerate() {
                        *lock_any(&s.done) = Some(match &mut r {
                            Ok(v) => Ok(std::mem::take(&mut v[i])),
                            Err(e) => Err(e.clone()),
                        });
                        s.ready.notify_all();
                    }
                    drop(g);
                }
                Err(std::sync::TryLockError::Poisoned(_)) => {
                    return Err("GPU backend lock poisoned".into());
                }
                Err(std::sync::TryLockError::WouldBlock) => {
                    // the holder may take this request with its next round, or release
                    // the device first: look again within a millisecond
                    let g = lock_any(&slot.done);
                    if g.is_none() {
                        let _ = slot
                            .ready
                            .wait_timeout(g, std::time::Duration::from_millis(1));
                    }
                }
            }
        }
    }
}

/// A lock whether or not a holder panicked (the data here is whole between statements).
fn lock_any<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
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
                Chosen::Gpu(g) => SharedBatch::gpu(*g),
            },
            why,
        ))
    }

    /// A GPU device shared from here on.
    pub fn gpu(g: crate::gpu::GpuBatch) -> SharedBatch {
        SharedBatch::Gpu(Arc::new(GpuShared::new(g)))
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
    /// finishes the call on the CPU and is returned as the second value (a warning). On the
    /// GPU, calls from fits side by side are run together ([`GpuShared`]).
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
                let r = ProfileJob::new(basis, candidates, n_params, y, fs, ks)
                    .map_err(|e| e.to_string())
                    .and_then(|job| g.profile(job));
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
