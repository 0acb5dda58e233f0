//! `RecordError`: every failure of reading, checking or writing a record. Each variant's
//! `Display` is one line that starts with the file it concerns (`run1.npy: …`) and names the
//! problem; messages from other libraries are flattened to one line.

use std::path::{Path, PathBuf};

/// Why a record (or its sidecar) could not be read, checked or written.
#[derive(thiserror::Error, Debug)]
pub enum RecordError {
    /// The file does not exist.
    #[error("{}: file not found", .path.display())]
    NotFound { path: PathBuf },

    /// Reading or writing failed at the operating-system level.
    #[error("{}: cannot {op}: {msg}", .path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        msg: String,
    },

    /// The extension names no known format.
    #[error("{}: unknown extension {ext:?}: expected .npy, .csv, .wav, .txt or .dat (optionally .gz)", .path.display())]
    UnknownFormat { path: PathBuf, ext: String },

    /// The gzip stream is corrupt or truncated.
    #[error("{}: gzip decompression failed: {msg}", .path.display())]
    Gzip { path: PathBuf, msg: String },

    /// Columns missing, ragged, out of range, or not chosen.
    #[error("{}: column problem: {msg}", .path.display())]
    Column { path: PathBuf, msg: String },

    /// A cell that is not a number.
    #[error("{}: line {line}: non-numeric cell {cell:?} in column {column}", .path.display())]
    NonNumeric {
        path: PathBuf,
        line: usize,
        column: usize,
        cell: String,
    },

    /// The `time_s` column is not strictly increasing or not uniform.
    #[error("{}: time column {msg}", .path.display())]
    Time { path: PathBuf, msg: String },

    /// A NaN or infinite sample.
    #[error("{}: non-finite sample {value} at index {index}{}", .path.display(), channel_suffix(.channel))]
    NonFinite {
        path: PathBuf,
        index: usize,
        value: f64,
        channel: Option<&'static str>,
    },

    /// Fewer than two samples.
    #[error("{}: record too short: {n} sample(s), need at least 2", .path.display())]
    TooShort { path: PathBuf, n: usize },

    /// A malformed, truncated or unsupported `.npy`.
    #[error("{}: npy {msg}", .path.display())]
    Npy { path: PathBuf, msg: String },

    /// A malformed or unsupported `.wav`.
    #[error("{}: wav {msg}", .path.display())]
    Wav { path: PathBuf, msg: String },

    /// A unit name that is not known (path empty when not tied to a file).
    #[error("{}unknown unit {name:?}: expected one of Pa, kPa, MPa, bar, psi, raw, V, g, m/s2{hint}", prefix(.path))]
    UnknownUnit {
        path: PathBuf,
        name: String,
        hint: String,
    },

    /// A value the record needs that neither a flag nor the sidecar gives.
    #[error("{}: {what} unknown: {hint}", .path.display())]
    Missing {
        path: PathBuf,
        what: &'static str,
        hint: String,
    },

    /// A value that is given but unusable (fs ≤ 0, scale NaN, tach without pulses, …); path
    /// empty when not tied to a file (`tach_speed` on a bare slice).
    #[error("{}invalid {what}: {msg}", prefix(.path))]
    Invalid {
        path: PathBuf,
        what: &'static str,
        msg: String,
    },

    /// Input beyond a stated limit (file or expanded size, sample count); `msg` names the
    /// size, the limit and how to raise it.
    #[error("{}: too large: {msg}", .path.display())]
    TooLarge { path: PathBuf, msg: String },

    /// The sidecar TOML does not parse or has wrongly typed values.
    #[error("{}: invalid sidecar: {msg}", .path.display())]
    Sidecar { path: PathBuf, msg: String },
}

fn prefix(p: &Path) -> String {
    if p.as_os_str().is_empty() {
        String::new()
    } else {
        format!("{}: ", p.display())
    }
}

fn channel_suffix(c: &Option<&'static str>) -> String {
    match c {
        Some(c) => format!(" of the {c}"),
        None => String::new(),
    }
}

/// Flatten a foreign message to one line.
pub(crate) fn one_line(s: impl std::fmt::Display) -> String {
    let s = s.to_string();
    s.split(['\n', '\r'])
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

impl RecordError {
    pub(crate) fn io(path: &Path, op: &'static str, e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::NotFound && op == "read" {
            RecordError::NotFound {
                path: path.to_path_buf(),
            }
        } else {
            RecordError::Io {
                path: path.to_path_buf(),
                op,
                msg: one_line(e),
            }
        }
    }

    /// Attach a file to an error raised without one (`UnknownUnit`, `Invalid` can lack it).
    pub fn with_path(self, path: &Path) -> Self {
        match self {
            RecordError::UnknownUnit {
                path: p,
                name,
                hint,
            } if p.as_os_str().is_empty() => RecordError::UnknownUnit {
                path: path.to_path_buf(),
                name,
                hint,
            },
            RecordError::Invalid { path: p, what, msg } if p.as_os_str().is_empty() => {
                RecordError::Invalid {
                    path: path.to_path_buf(),
                    what,
                    msg,
                }
            }
            other => other,
        }
    }
}
