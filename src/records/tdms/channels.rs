//! The channels of a TDMS file: the signal (by name, path or index; the only one when one
//! channel holds data) and the tachometer picked, and their values read from the pieces.

use std::path::Path;

use super::format::{clean, display_name, err, raw_name, Ty};
use super::segments::Segments;
use crate::records::validate::MAX_SAMPLES;
use crate::records::RecordError;

/// What a TDMS file gives for a record.
pub(crate) struct TdmsData {
    pub signal: Vec<f64>,
    pub tach: Option<Vec<f64>>,
    /// Sampling rate from the signal channel's `wf_increment`.
    pub fs: Option<f64>,
    /// The signal channel's `unit_string` property.
    pub unit: Option<String>,
    /// Group/channel name of the signal.
    pub name: String,
    pub warnings: Vec<String>,
}

/// A channel choice: by name (`channel`, `group/channel` or the TDMS path
/// `/'group'/'channel'`) or by 0-based index among the channels holding data.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Pick {
    Index(usize),
    Name(String),
}

impl Pick {
    pub fn parse(s: &str) -> Pick {
        match s.trim().parse::<usize>() {
            Ok(i) => Pick::Index(i),
            Err(_) => Pick::Name(s.trim().to_string()),
        }
    }
}

impl std::fmt::Display for Pick {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Pick::Index(i) => write!(f, "{i}"),
            Pick::Name(n) => write!(f, "'{}'", clean(n)),
        }
    }
}

/// Parse a TDMS file and take the signal (and tachometer) channel.
pub(crate) fn parse(
    path: &Path,
    bytes: &[u8],
    signal: Option<&Pick>,
    tach: Option<&Pick>,
) -> Result<TdmsData, RecordError> {
    let s = Segments::read(path, bytes)?;
    // channels: objects with data, in order of first appearance
    let chans: Vec<usize> = (0..s.objs.len()).filter(|&k| s.objs[k].has_data).collect();
    if chans.is_empty() {
        return Err(err(path, "no channel holds data"));
    }
    // matched against the raw names, shown cleaned
    let names: Vec<String> = chans.iter().map(|&k| raw_name(&s.objs[k].path)).collect();
    let list_names = || {
        names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{i}: {}", clean(n)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let find = |p: &Pick, what: &str| -> Result<usize, RecordError> {
        let i = match p {
            Pick::Index(i) => (*i < chans.len()).then_some(*i),
            Pick::Name(n) => {
                let want = n.trim_matches('/');
                names
                    .iter()
                    .position(|c| c == want)
                    .or_else(|| {
                        // the channel's own name, when one group has it
                        let hits: Vec<usize> = names
                            .iter()
                            .enumerate()
                            .filter(|(_, c)| c.rsplit('/').next() == Some(want))
                            .map(|(i, _)| i)
                            .collect();
                        (hits.len() == 1).then(|| hits[0])
                    })
                    .or_else(|| chans.iter().position(|&k| s.objs[k].path == *n))
            }
        };
        i.map(|i| chans[i]).ok_or_else(|| RecordError::Column {
            path: path.to_path_buf(),
            msg: format!(
                "no {what} channel {p} in this TDMS file (channels: {})",
                list_names()
            ),
        })
    };
    let sig = match signal {
        Some(p) => find(p, "signal")?,
        None if chans.len() == 1 => chans[0],
        None => {
            return Err(RecordError::Column {
                path: path.to_path_buf(),
                msg: format!(
                    "{} channels hold data ({}): choose the signal with --channel NAME or INDEX",
                    chans.len(),
                    list_names()
                ),
            })
        }
    };
    let tach_k = tach.map(|p| find(p, "tach")).transpose()?;
    let signal_v = read_channel(path, bytes, &s, sig)?;
    let tach_v = tach_k
        .map(|k| read_channel(path, bytes, &s, k))
        .transpose()?;
    let sig_obj = &s.objs[sig];
    Ok(TdmsData {
        signal: signal_v,
        tach: tach_v,
        fs: sig_obj.wf_increment.map(|dt| 1.0 / dt),
        unit: sig_obj.unit.as_deref().map(clean),
        name: display_name(&sig_obj.path),
        warnings: s.warnings,
    })
}

/// The values of object `k`, piece by piece (numeric channels only, at most MAX_SAMPLES).
fn read_channel(
    path: &Path,
    bytes: &[u8],
    s: &Segments,
    k: usize,
) -> Result<Vec<f64>, RecordError> {
    let mut total: u64 = 0;
    for p in s.pieces.iter().filter(|p| p.obj == k) {
        if let Ty::Other(_, n) = p.ty {
            return Err(err(
                path,
                format!(
                    "channel {}: {n} data, not a numeric channel",
                    display_name(&s.objs[k].path)
                ),
            ));
        }
        total = p
            .per_chunk
            .checked_mul(p.chunks)
            .and_then(|n| total.checked_add(n))
            .unwrap_or(u64::MAX);
    }
    if total > MAX_SAMPLES as u64 {
        return Err(err(
            path,
            format!(
                "channel {}: {total} samples, above the limit of {MAX_SAMPLES} samples",
                display_name(&s.objs[k].path)
            ),
        ));
    }
    let mut v = Vec::with_capacity(total as usize);
    for p in s.pieces.iter().filter(|p| p.obj == k) {
        let sz = p.ty.size().unwrap();
        for c in 0..p.chunks as usize {
            let base = p.start + c * p.chunk_stride;
            for i in 0..p.per_chunk as usize {
                let at = base + i * p.value_stride;
                // in bounds by construction (chunks fit the segment); checked anyway
                let b = bytes
                    .get(at..at + sz)
                    .ok_or_else(|| err(path, "truncated data"))?;
                v.push(p.ty.value(b, p.big));
            }
        }
    }
    Ok(v)
}
