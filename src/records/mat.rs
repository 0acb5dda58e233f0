//! MATLAB `.mat` records (level 5: MATLAB's `-v6`/`-v7` default, SciPy's `savemat`), read
//! with the `matfile` crate. Before it parses, the file's top-level elements are walked
//! here: each must fit in the file (a truncated file is refused instead of losing its last
//! variables silently), and compressed ones (`-v7`) are inflated under the input cap (a
//! zlib bomb stops at the cap). v7.3 files (HDF5) are refused with how to save a level-5
//! file. The signal is a numeric vector chosen by name or index (`--channel`), the sampling
//! rate a scalar variable `fs` (or `Fs`, `fs_hz`, `sample_rate`, `sampling_rate`) when the
//! file has one.

use std::io::Read;
use std::path::Path;

use super::tdms::{clean, Pick};
use super::validate::MAX_SAMPLES;
use super::RecordError;

const HEADER: usize = 128;
const MI_COMPRESSED: u32 = 15;
/// Names of a scalar variable holding the sampling rate, Hz.
pub(crate) const FS_NAMES: &[&str] = &["fs", "Fs", "FS", "fs_hz", "sample_rate", "sampling_rate"];

pub(crate) struct MatData {
    pub signal: Vec<f64>,
    pub tach: Option<Vec<f64>>,
    /// The rate from a scalar `fs` variable, and its name.
    pub fs: Option<(f64, String)>,
}

fn err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Invalid {
        path: path.to_path_buf(),
        what: "MATLAB file",
        msg: msg.into(),
    }
}

/// A u32 of the file's byte order.
fn read_u32(b: &[u8], big: bool) -> u32 {
    let a: [u8; 4] = b.try_into().unwrap();
    if big {
        u32::from_be_bytes(a)
    } else {
        u32::from_le_bytes(a)
    }
}

/// The level-5 header checked (v7.3 refused); whether the file is big-endian.
fn check_header(path: &Path, bytes: &[u8]) -> Result<bool, RecordError> {
    if bytes.len() < HEADER {
        return Err(err(
            path,
            format!(
                "truncated: {} bytes, less than the 128-byte header",
                bytes.len()
            ),
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    if !text.starts_with("MATLAB") {
        return Err(err(
            path,
            "not a MATLAB .mat file (no \"MATLAB\" header text)",
        ));
    }
    let big = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        _ => return Err(err(path, "not a level-5 MATLAB file (no endian indicator)")),
    };
    let version = if big {
        u16::from_be_bytes([bytes[124], bytes[125]])
    } else {
        u16::from_le_bytes([bytes[124], bytes[125]])
    };
    if version == 0x0200 || text.contains("7.3") {
        return Err(err(
            path,
            "MATLAB v7.3 (HDF5) files are not read: save with save(..., '-v7') or scipy.io.savemat",
        ));
    }
    Ok(big)
}

/// Compressed element k's `data` inflated under the `room` left of the cap; the inflated
/// element must itself fit.
fn inflate(
    path: &Path,
    data: &[u8],
    k: usize,
    (room, cap): (u64, u64),
    big: bool,
) -> Result<Vec<u8>, RecordError> {
    let mut inflated = Vec::new();
    flate2::read::ZlibDecoder::new(data)
        .take(room.saturating_add(1))
        .read_to_end(&mut inflated)
        .map_err(|e| err(path, format!("element {k}: zlib: {e}")))?;
    if inflated.len() as u64 > room {
        return Err(RecordError::TooLarge {
            path: path.to_path_buf(),
            msg: format!(
                "compressed variables expand beyond the input limit of {cap} bytes: raise it with --max-input-mib or {}",
                super::format::MAX_INPUT_ENV
            ),
        });
    }
    // an inflated element is itself a tagged element that must fit
    if inflated.len() >= 8 {
        let m = read_u32(&inflated[4..8], big) as usize;
        if m > inflated.len() - 8 {
            return Err(err(
                path,
                format!(
                    "truncated: compressed element {k} declares {m} bytes but inflates to {}",
                    inflated.len() - 8
                ),
            ));
        }
    }
    Ok(inflated)
}

/// The file with every top-level element checked and compressed ones inflated.
fn level5(path: &Path, bytes: &[u8], cap: u64) -> Result<Vec<u8>, RecordError> {
    let big = check_header(path, bytes)?;
    let rd = |b: &[u8]| -> u32 { read_u32(b, big) };
    let mut out = bytes[..HEADER].to_vec();
    let mut pos = HEADER;
    let mut k = 0;
    while pos < bytes.len() {
        k += 1;
        let tag = bytes.get(pos..pos + 8).ok_or_else(|| {
            err(
                path,
                format!(
                    "truncated: element {k} at byte {pos} has {} of its 8 tag bytes",
                    bytes.len() - pos
                ),
            )
        })?;
        let (ty, n) = (rd(&tag[..4]), rd(&tag[4..8]) as usize);
        let body = pos + 8;
        let have = bytes.len() - body;
        if n > have {
            return Err(err(
                path,
                format!("truncated: element {k} at byte {pos} declares {n} bytes but the file holds {have}"),
            ));
        }
        let data = &bytes[body..body + n];
        match ty {
            MI_COMPRESSED => {
                let room = cap.saturating_sub(out.len() as u64);
                let inflated = inflate(path, data, k, (room, cap), big)?;
                out.extend_from_slice(&inflated);
                while out.len() % 8 != 0 {
                    out.push(0);
                }
            }
            _ => {
                out.extend_from_slice(&bytes[pos..body + n]);
                while out.len() % 8 != 0 {
                    out.push(0);
                }
            }
        }
        // uncompressed elements are padded to 8 bytes in the file
        pos = body + n;
        if ty != MI_COMPRESSED {
            pos = pos.div_ceil(8) * 8;
        }
    }
    Ok(out)
}

/// A numeric array's values as f64 (None: complex).
fn values(a: &matfile::Array) -> Option<Vec<f64>> {
    use matfile::NumericData as N;
    macro_rules! conv {
        ($real:expr, $imag:expr) => {
            if $imag.is_some() {
                None
            } else {
                Some($real.iter().map(|&v| v as f64).collect())
            }
        };
    }
    match a.data() {
        N::Int8 { real, imag } => conv!(real, imag),
        N::UInt8 { real, imag } => conv!(real, imag),
        N::Int16 { real, imag } => conv!(real, imag),
        N::UInt16 { real, imag } => conv!(real, imag),
        N::Int32 { real, imag } => conv!(real, imag),
        N::UInt32 { real, imag } => conv!(real, imag),
        N::Int64 { real, imag } => conv!(real, imag),
        N::UInt64 { real, imag } => conv!(real, imag),
        N::Single { real, imag } => conv!(real, imag),
        N::Double { real, imag } => conv!(real, imag),
    }
}

fn numel(a: &matfile::Array) -> u64 {
    a.size()
        .iter()
        .try_fold(1u64, |t, &d| t.checked_mul(d as u64))
        .unwrap_or(u64::MAX)
}

/// A variable's values as a record's vector: refused when it is a matrix, too long or
/// complex.
fn vector_values(path: &Path, a: &matfile::Array) -> Result<Vec<f64>, RecordError> {
    let dims = a.size();
    let long = dims.iter().filter(|&&d| d > 1).count();
    if long > 1 {
        let d: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        return Err(RecordError::Column {
            path: path.to_path_buf(),
            msg: format!(
                "variable '{}' is a {} matrix: a record is a vector (save one column or row)",
                clean(a.name()),
                d.join("x")
            ),
        });
    }
    if numel(a) > MAX_SAMPLES as u64 {
        return Err(err(
            path,
            format!(
                "variable '{}': {} samples, above the limit of {MAX_SAMPLES} samples",
                clean(a.name()),
                numel(a)
            ),
        ));
    }
    values(a).ok_or_else(|| {
        err(
            path,
            format!(
                "variable '{}' is complex: a record is real",
                clean(a.name())
            ),
        )
    })
}

/// Parse a `.mat` file and take the signal (and tachometer) vector.
pub(crate) fn parse(
    path: &Path,
    bytes: &[u8],
    cap: u64,
    signal: Option<&Pick>,
    tach: Option<&Pick>,
) -> Result<MatData, RecordError> {
    let flat = level5(path, bytes, cap)?;
    // the crate is wrapped like the wav decoder: a malformed file is an error, never a panic
    let parsed = std::panic::catch_unwind(|| matfile::MatFile::parse(flat.as_slice()))
        .map_err(|_| err(path, "decoder failed on a malformed file"))?
        .map_err(|e| err(path, format!("{e}").replace('\n', " ")))?;
    let arrays = parsed.arrays();
    // candidates: numeric arrays with more than one element; scalars may be the rate
    let vectors: Vec<&matfile::Array> = arrays.iter().filter(|a| numel(a) > 1).collect();
    let listing = || {
        vectors
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let dims: Vec<String> = a.size().iter().map(|d| d.to_string()).collect();
                format!("{i}: {} ({})", clean(a.name()), dims.join("x"))
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let find = |p: &Pick, what: &str| -> Result<&matfile::Array, RecordError> {
        let a = match p {
            Pick::Index(i) => vectors.get(*i).copied(),
            Pick::Name(n) => arrays.iter().find(|a| a.name() == n),
        };
        a.ok_or_else(|| RecordError::Column {
            path: path.to_path_buf(),
            msg: format!(
                "no {what} variable {p} in this MATLAB file (numeric vectors: {})",
                if vectors.is_empty() {
                    "none".to_string()
                } else {
                    listing()
                }
            ),
        })
    };
    let sig = match signal {
        Some(p) => find(p, "signal")?,
        None => match vectors.as_slice() {
            [one] => *one,
            [] => return Err(err(path, "no numeric vector in this file (cell arrays, structs and sparse matrices are not read)")),
            _ => {
                return Err(RecordError::Column {
                    path: path.to_path_buf(),
                    msg: format!(
                        "{} numeric variables ({}): choose the signal with --channel NAME or INDEX",
                        vectors.len(),
                        listing()
                    ),
                })
            }
        },
    };
    let take = |a: &matfile::Array| vector_values(path, a);
    let signal_v = take(sig)?;
    let tach_v = tach.map(|p| find(p, "tach").and_then(&take)).transpose()?;
    let fs = arrays
        .iter()
        .filter(|a| numel(a) == 1 && FS_NAMES.contains(&a.name()))
        .find_map(|a| {
            values(a)
                .and_then(|v| v.first().copied())
                .map(|v| (v, a.name().to_string()))
        });
    Ok(MatData {
        signal: signal_v,
        tach: tach_v,
        fs,
    })
}
