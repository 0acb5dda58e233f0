//! The sidecar TOML next to a record (`run1.npy` → `run1.toml`, `run1.txt.gz` → `run1.toml`):
//! its path, reading (serde into `Sidecar`) and writing. Unknown keys are not an error: they
//! are reported as warnings (so that other tools may add keys), and ignored.

use std::path::{Path, PathBuf};

use super::error::one_line;
use super::{RecordError, Sidecar};

const KEYS: &[&str] = &[
    "fs",
    "rpm",
    "teeth",
    "unit",
    "column",
    "tach_column",
    "channel",
    "tach_channel",
    "tach_ppr",
    "scale",
    "range_min",
    "range_max",
    "truth",
];
const TRUTH_KEYS: &[&str] = &["model", "nl", "m", "noise_pa", "seed", "params", "extra"];

/// Largest sidecar read, bytes.
pub const MAX_SIDECAR_BYTES: u64 = 1 << 20;

/// The sidecar's file name (for messages that tell the user where to add a key).
pub fn sidecar_name(record_path: &Path) -> String {
    sidecar_path(record_path)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The sidecar's path: the record's name with `.toml` in place of its extension (a trailing
/// `.gz` is dropped first), in the same directory.
pub fn sidecar_path(record_path: &Path) -> PathBuf {
    let name = record_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    let base = if lower.ends_with(".gz") {
        &name[..name.len() - 3]
    } else {
        &name[..]
    };
    let stem = match base.rfind('.') {
        Some(i) if i > 0 => &base[..i],
        _ => base,
    };
    record_path.with_file_name(format!("{stem}.toml"))
}

/// Read the record's sidecar: `Ok(None)` when there is none.
pub fn read_sidecar(record_path: &Path) -> Result<Option<Sidecar>, RecordError> {
    Ok(read_sidecar_with_warnings(record_path)?.map(|(s, _)| s))
}

/// As `read_sidecar`, also returning the warnings (unknown keys).
pub fn read_sidecar_with_warnings(
    record_path: &Path,
) -> Result<Option<(Sidecar, Vec<String>)>, RecordError> {
    let sp = sidecar_path(record_path);
    // metadata is a few lines; a larger file is a mistake, not something to parse
    if let Ok(m) = std::fs::metadata(&sp) {
        if m.len() > MAX_SIDECAR_BYTES {
            return Err(RecordError::TooLarge {
                path: sp,
                msg: format!(
                    "sidecar of {} bytes, above the limit of {MAX_SIDECAR_BYTES} bytes",
                    m.len()
                ),
            });
        }
    }
    let text = match std::fs::read(&sp) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(RecordError::io(&sp, "read sidecar", e)),
    };
    let text = String::from_utf8(text).map_err(|_| RecordError::Sidecar {
        path: sp.clone(),
        msg: "not UTF-8 text".into(),
    })?;
    parse_sidecar(&sp, &text).map(Some)
}

fn line_of(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    match span {
        Some(r) => format!(
            "line {}: ",
            text[..r.start.min(text.len())].matches('\n').count() + 1
        ),
        None => String::new(),
    }
}

/// Parse sidecar text (`sp` names the sidecar in messages).
pub fn parse_sidecar(sp: &Path, text: &str) -> Result<(Sidecar, Vec<String>), RecordError> {
    let table: toml::Table = toml::from_str(text).map_err(|e| RecordError::Sidecar {
        path: sp.to_path_buf(),
        msg: format!("{}{}", line_of(text, e.span()), one_line(e.message())),
    })?;
    let mut warnings = Vec::new();
    for k in table.keys() {
        if !KEYS.contains(&k.as_str()) {
            warnings.push(format!("{}: unknown key {k:?} ignored", sp.display()));
        }
    }
    if let Some(toml::Value::Table(t)) = table.get("truth") {
        for k in t.keys() {
            if !TRUTH_KEYS.contains(&k.as_str()) {
                warnings.push(format!(
                    "{}: unknown key \"truth.{k}\" ignored (put it under [truth.extra])",
                    sp.display()
                ));
            }
        }
    }
    let s: Sidecar = toml::from_str(text).map_err(|e| RecordError::Sidecar {
        path: sp.to_path_buf(),
        msg: format!("{}{}", line_of(text, e.span()), one_line(e.message())),
    })?;
    Ok((s, warnings))
}

/// Write the record's sidecar (replacing it through a temporary file and a rename).
pub fn write_sidecar(record_path: &Path, s: &Sidecar) -> Result<(), RecordError> {
    let sp = sidecar_path(record_path);
    let text = toml::to_string(s).map_err(|e| RecordError::Sidecar {
        path: sp.clone(),
        msg: format!("cannot serialise: {}", one_line(e)),
    })?;
    super::format::write_atomic(&sp, text.as_bytes()).map_err(|e| RecordError::io(&sp, "write", e))
}
