//! Progress and messages of long jobs, reported to an observer the caller passes (the
//! library prints nothing). The CLI's observer draws indicatif bars on stderr; the default
//! [`Silent`] drops everything (tests, the Python binding).

use std::sync::Arc;

/// What a long job reports while it runs. Every method has a no-op default.
pub trait Observer: Send + Sync {
    /// A note for the user (what is being done, which backend runs it).
    fn message(&self, _text: &str) {}
    /// A job of `total` steps starts (`total` 0: a job of unknown length).
    fn begin(&self, _job: &str, _total: u64) {}
    /// `done` steps of the current job are finished.
    fn progress(&self, _done: u64) {}
    /// The current job is over (its bar goes away).
    fn end(&self) {}
    /// Whether trace lines of `level` are wanted (their text is only built then).
    fn tracing(&self, _level: Trace) -> bool {
        false
    }
    /// One line of a job's trace: what a stage decided and why, for whoever debugs a fit.
    fn trace(&self, _level: Trace, _line: &str) {}
}

/// How fine a trace line is ([`Observer::trace`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trace {
    /// A diagnosis: its candidates' refits and the evidence they were chosen on.
    Diagnosis,
    /// A fit's stages: the search's basins, each window's starts, screens and LM runs.
    Fit,
}

/// The observer that drops everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Observer for Silent {}

/// A shared observer, cheap to clone into options structs (`FitOptions`, `FitRequest`).
#[derive(Clone)]
pub struct Obs(pub Arc<dyn Observer>);

impl Obs {
    pub fn new(o: impl Observer + 'static) -> Obs {
        Obs(Arc::new(o))
    }
}

impl Default for Obs {
    fn default() -> Obs {
        Obs(Arc::new(Silent))
    }
}

impl std::fmt::Debug for Obs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Obs")
    }
}

impl Obs {
    /// Sends the line `line()` builds to [`Observer::trace`] when `level` is wanted.
    pub fn trace_with(&self, level: Trace, line: impl FnOnce() -> String) {
        if self.0.tracing(level) {
            self.0.trace(level, &line());
        }
    }
}

impl std::ops::Deref for Obs {
    type Target = dyn Observer;
    fn deref(&self) -> &(dyn Observer + 'static) {
        &*self.0
    }
}
