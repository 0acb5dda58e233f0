//! The library's one error type: every workflow (`app`, `grid`, `sensitivity`, the pump
//! maps) returns [`Error`]. A refusal of what the user gave is [`Error::Input`] (the CLI
//! exits 2); anything else is a failure of the work (exit 1). The CLI may wrap it in
//! `anyhow`; the library does not depend on it.

use crate::records::RecordError;

/// An error of the library's workflows.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A refusal of a value, a file or a combination of options (exit 2).
    #[error("{0}")]
    Input(String),
    /// Loading, validating or writing a record.
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
    #[error(transparent)]
    Physics(#[from] crate::physics::PhysicsError),
    #[error(transparent)]
    Spectrum(#[from] crate::spectrum::SpectrumError),
    #[error(transparent)]
    Batch(#[from] crate::batch::BatchError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("CSV: {0}")]
    Csv(#[from] csv::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Any other failure of the work, with its message.
    #[error("{0}")]
    Failed(String),
}

/// `Result` with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Whether this is a refusal of the input (exit 2) rather than a failure of the work:
    /// `Input`, a record error other than a failed write, or a model error (a model spec or
    /// file is what the user wrote).
    pub fn is_input(&self) -> bool {
        match self {
            Error::Input(_) | Error::Model(_) => true,
            Error::Report(crate::report::ReportError::Model(_)) => true,
            Error::Record(r) => record_is_input(r),
            _ => false,
        }
    }

    /// The message on one line (for a table cell or a JSON `error`).
    pub fn one_line(&self) -> String {
        self.to_string().replace(['\n', '\r'], " ")
    }

    /// The same error with `what: ` before its message (kind kept).
    pub fn context(self, what: impl std::fmt::Display) -> Error {
        match self {
            Error::Input(m) => Error::Input(format!("{what}: {m}")),
            e if e.is_input() => Error::Input(format!("{what}: {e}")),
            e => Error::Failed(format!("{what}: {e}")),
        }
    }
}

/// Whether a record error is a refusal of the input: all but a failed write.
pub fn record_is_input(r: &RecordError) -> bool {
    !matches!(r, RecordError::Io { op, .. } if *op != "read" && *op != "read sidecar")
}

/// A refusal of the input ([`Error::Input`]).
pub fn bad_input(msg: impl Into<String>) -> Error {
    Error::Input(msg.into())
}

/// `fail!("…", args)`: an [`Error::Failed`] with a formatted message.
#[macro_export]
macro_rules! fail {
    ($($t:tt)*) => { $crate::error::Error::Failed(format!($($t)*)) };
}

/// `bail!("…", args)`: return an [`Error::Failed`] with a formatted message.
#[macro_export]
macro_rules! bail {
    ($($t:tt)*) => { return Err($crate::fail!($($t)*).into()) };
}
