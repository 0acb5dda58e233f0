//! Which format a path names (by extension, after dropping a trailing `.gz`), and the raw
//! bytes in and out: whole-file reads, in-memory gzip decompression and compression.

use std::io::{Read, Write};
use std::path::Path;

use super::error::one_line;
use super::RecordError;

/// A record's file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Npy,
    Csv,
    Wav,
    /// `.txt` or `.dat`
    Text,
    /// NI TDMS (`.tdms`)
    Tdms,
    /// MATLAB level 5 (`.mat`)
    Mat,
}

/// Format and gzip flag from the file name (case-insensitive).
pub fn detect(path: &Path) -> Result<(Format, bool), RecordError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let (base, gz) = match name.strip_suffix(".gz") {
        Some(b) => (b, true),
        None => (name.as_str(), false),
    };
    let ext = match base.rfind('.') {
        Some(i) if i > 0 => &base[i + 1..],
        _ => "",
    };
    let f = match ext {
        "npy" => Format::Npy,
        "csv" => Format::Csv,
        "wav" => Format::Wav,
        "txt" | "dat" => Format::Text,
        "tdms" => Format::Tdms,
        "mat" => Format::Mat,
        _ => {
            let shown = if ext.is_empty() {
                String::new()
            } else {
                format!(".{ext}{}", if gz { ".gz" } else { "" })
            };
            return Err(RecordError::UnknownFormat {
                path: path.to_path_buf(),
                ext: shown,
            });
        }
    };
    Ok((f, gz))
}

/// Default cap on the bytes of one input: the file itself, or what a `.gz` expands to.
/// Records are tens of MB; this only stops a hostile or mistaken file before it exhausts
/// memory. Raised or lowered with `LoadOptions::max_bytes` (`--max-input-mib`) or the
/// environment variable [`MAX_INPUT_ENV`] (MiB).
pub const DEFAULT_MAX_INPUT_BYTES: u64 = 1 << 30;
/// Environment variable with the input cap in MiB (the flag wins).
pub const MAX_INPUT_ENV: &str = "PULSEFIT_MAX_INPUT_MIB";

/// The input cap in bytes: the given one, else the environment's, else the default.
pub fn max_input_bytes(given: Option<u64>) -> u64 {
    given
        .or_else(|| {
            std::env::var(MAX_INPUT_ENV)
                .ok()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .map(|mib| mib.saturating_mul(1 << 20))
        })
        .unwrap_or(DEFAULT_MAX_INPUT_BYTES)
        .max(1)
}

fn too_large(path: &Path, what: &str, cap: u64) -> RecordError {
    RecordError::TooLarge {
        path: path.to_path_buf(),
        msg: format!(
            "{what} exceeds the input limit of {} MiB ({cap} bytes): raise it with --max-input-mib or {MAX_INPUT_ENV}",
            cap as f64 / (1u64 << 20) as f64
        ),
    }
}

/// The file's bytes, decompressed when `gz`; at most `cap` bytes (file and expanded size;
/// the size on disk is checked before anything is read).
pub fn read_bytes(path: &Path, gz: bool, cap: u64) -> Result<Vec<u8>, RecordError> {
    let meta = std::fs::metadata(path).map_err(|e| RecordError::io(path, "read", e))?;
    if meta.len() > cap {
        return Err(too_large(
            path,
            &format!("file of {} bytes", meta.len()),
            cap,
        ));
    }
    let raw = std::fs::read(path).map_err(|e| RecordError::io(path, "read", e))?;
    if !gz {
        return Ok(raw);
    }
    decompress(path, &raw, cap)
}

/// Decompress a gzip stream (several members allowed) without trusting any declared size:
/// streamed, and stopped with an error once the output passes `cap` bytes.
pub fn decompress(path: &Path, raw: &[u8], cap: u64) -> Result<Vec<u8>, RecordError> {
    if raw.len() < 2 || raw[0] != 0x1f || raw[1] != 0x8b {
        return Err(RecordError::Gzip {
            path: path.to_path_buf(),
            msg: "not a gzip file (bad magic)".into(),
        });
    }
    // the reservation is a guess from the compressed size, never above the cap
    let guess = (raw.len() as u64).saturating_mul(4).min(cap).min(1 << 28);
    let mut out = Vec::with_capacity(guess as usize);
    flate2::read::MultiGzDecoder::new(raw)
        .take(cap.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| RecordError::Gzip {
            path: path.to_path_buf(),
            msg: one_line(e),
        })?;
    if out.len() as u64 > cap {
        return Err(too_large(path, "gzip stream expanded", cap));
    }
    Ok(out)
}

/// Write bytes, gzip-compressed when `gz`, through a temporary file and a rename.
pub fn write_bytes(path: &Path, bytes: Vec<u8>, gz: bool) -> Result<(), RecordError> {
    let data = if gz {
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(&bytes)
            .map_err(|e| RecordError::io(path, "compress", e))?;
        enc.finish()
            .map_err(|e| RecordError::io(path, "compress", e))?
    } else {
        bytes
    };
    write_atomic(path, &data).map_err(|e| RecordError::io(path, "write", e))
}

/// A temporary name next to `path` (same directory, so that the rename is atomic) that keeps
/// its extension (plot backends choose the format by it).
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let k = N.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}-{k}.tmp{ext}", std::process::id()))
}

/// Write a whole file through a temporary file in the same directory and a rename: readers
/// (and an interrupted run) see the old file or the new one, never a partial one.
pub fn write_atomic(path: &Path, data: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let r = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(data)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_by_extension() {
        let d = |s: &str| detect(Path::new(s)).ok();
        assert_eq!(d("a/run1.npy"), Some((Format::Npy, false)));
        assert_eq!(d("run1.NPY.GZ"), Some((Format::Npy, true)));
        assert_eq!(d("x.csv.gz"), Some((Format::Csv, true)));
        assert_eq!(d("x.wav"), Some((Format::Wav, false)));
        assert_eq!(d("x.dat.gz"), Some((Format::Text, true)));
        assert_eq!(
            d("phm09_spur1_30hz_High_1.txt.gz"),
            Some((Format::Text, true))
        );
        assert_eq!(d("x.gz"), None);
        assert_eq!(d(".npy"), None);
        assert_eq!(d("x.json"), None);
    }
}
