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

/// The file's bytes, decompressed when `gz`.
pub fn read_bytes(path: &Path, gz: bool) -> Result<Vec<u8>, RecordError> {
    let raw = std::fs::read(path).map_err(|e| RecordError::io(path, "read", e))?;
    if !gz {
        return Ok(raw);
    }
    if raw.len() < 2 || raw[0] != 0x1f || raw[1] != 0x8b {
        return Err(RecordError::Gzip {
            path: path.to_path_buf(),
            msg: "not a gzip file (bad magic)".into(),
        });
    }
    let mut out = Vec::with_capacity(raw.len() * 4);
    flate2::read::MultiGzDecoder::new(&raw[..])
        .read_to_end(&mut out)
        .map_err(|e| RecordError::Gzip {
            path: path.to_path_buf(),
            msg: one_line(e),
        })?;
    Ok(out)
}

/// Write bytes, gzip-compressed when `gz`.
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
    std::fs::write(path, data).map_err(|e| RecordError::io(path, "write", e))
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
