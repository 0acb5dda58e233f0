//! Paths of a command: output files checked against the inputs (never overwritten), written
//! atomically, default output names from the record, and the record loaded.

use std::path::{Path, PathBuf};

use crate::error::{bad_input, Result};
use crate::fail;
use crate::records::{self, LoadOptions, Record};

pub fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    records::write_atomic(path, data).map_err(|e| fail!("{}: cannot write: {e}", path.display()))
}

/// The canonical form of a path that may not exist yet (its directory canonicalized, the
/// name kept), for comparing outputs with inputs.
fn canonical(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    };
    match (abs.parent(), abs.file_name()) {
        (Some(d), Some(n)) => d.canonicalize().map(|d| d.join(n)).unwrap_or(abs.clone()),
        _ => abs,
    }
}

/// Refuse an output that is one of the inputs (or another output): `inputs` and `outputs`
/// are (what, path) pairs, e.g. ("the record", r.npy), ("--json", out.json). Paths are
/// compared canonicalized (links, `..`, relative and absolute spellings). A record's sidecar
/// is an input too: pass it (see [`record_inputs`]).
pub fn check_outputs(inputs: &[(String, PathBuf)], outputs: &[(String, PathBuf)]) -> Result<()> {
    let ins: Vec<(&String, PathBuf)> = inputs.iter().map(|(w, p)| (w, canonical(p))).collect();
    let mut seen: Vec<(&String, PathBuf)> = Vec::new();
    for (flag, p) in outputs {
        let c = canonical(p);
        if c.is_dir() {
            return Err(bad_input(format!(
                "{flag} {}: is a directory, expected a file",
                p.display()
            )));
        }
        if let Some((what, _)) = ins.iter().find(|(_, q)| *q == c) {
            return Err(bad_input(format!(
                "{flag} {}: is also an input ({what}): refusing to overwrite it",
                p.display()
            )));
        }
        if let Some((other, _)) = seen.iter().find(|(_, q)| *q == c) {
            return Err(bad_input(format!(
                "{flag} {}: is also the output of {other}: refusing to write it twice",
                p.display()
            )));
        }
        seen.push((flag, c));
    }
    Ok(())
}

/// A record and its sidecar as inputs for [`check_outputs`].
pub fn record_inputs(rec: &Path) -> Vec<(String, PathBuf)> {
    vec![
        (format!("the record {}", rec.display()), rec.to_path_buf()),
        (
            format!("the sidecar of {}", rec.display()),
            records::sidecar_path(rec),
        ),
    ]
}

/// A record's name without its extensions (`run1.npy.gz` → `run1`), for default outputs.
pub fn record_stem(rec: &Path) -> String {
    let side = records::sidecar_path(rec);
    side.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "record".into())
}

/// Where a default output goes: next to `--json` when given, else in the current directory
/// (never silently into the data directory), named `STEM.SUFFIX`.
pub fn default_output(rec: &Path, json: Option<&Path>, suffix: &str) -> PathBuf {
    let name = format!("{}.{suffix}", record_stem(rec));
    match json.and_then(|j| j.parent()) {
        Some(d) if !d.as_os_str().is_empty() => d.join(name),
        _ => PathBuf::from(name),
    }
}

/// A plot path must end in .svg or .png (checked before the work that draws it).
pub fn check_plot_path(flag: &str, p: &Path) -> Result<()> {
    match crate::plotting::extension(p).as_str() {
        "svg" | "png" => Ok(()),
        _ => Err(bad_input(format!(
            "{flag} {}: a plot must be .svg or .png",
            p.display()
        ))),
    }
}

/// Load a record (thin wrapper so the CLI has one entry point).
pub fn load_record(path: &Path, opts: &LoadOptions) -> Result<Record> {
    Ok(records::load(path, opts)?)
}
