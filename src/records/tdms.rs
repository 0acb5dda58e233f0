//! NI TDMS records (LabVIEW, DAQmx loggers): a bounded reader of the file format over the
//! bytes in memory (so `.tdms.gz`, the input cap and fuzzing work as for the other
//! formats). Reads segments (lead-in, metadata, raw data), the object list carried from
//! segment to segment, raw data indices reused with index 0, contiguous and interleaved
//! chunks, both byte orders, and an unfinished last segment (next offset all ones: data to
//! the end of the file). Numeric channels only (integers, f32, f64); DAQmx raw data,
//! strings, timestamps and complex channels are refused by name. The sampling rate comes
//! from the channel's `wf_increment` property (s per sample) when present.
//!
//! The `tdms` crate (0.3) was tried first: it reads npTDMS's files, but only from a path
//! (reopened per channel: no bytes, no gzip), reads a channel of another type as f64
//! without a check, and sizes buffers from unchecked 32-bit lengths; every length here is
//! checked against the bytes present before anything is allocated.

use std::path::Path;

use super::validate::MAX_SAMPLES;
use super::RecordError;

const LEAD_IN: usize = 28;
const TOC_META: u32 = 1 << 1;
const TOC_NEW_OBJ_LIST: u32 = 1 << 2;
const TOC_RAW: u32 = 1 << 3;
const TOC_INTERLEAVED: u32 = 1 << 5;
const TOC_BIG_ENDIAN: u32 = 1 << 6;
const TOC_DAQMX: u32 = 1 << 7;
/// Objects per file and per segment, segments × objects pieces: far above any logger's,
/// low enough that a hostile header cannot make the bookkeeping large.
const MAX_OBJECTS: usize = 100_000;
const MAX_PIECES: usize = 10_000_000;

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

fn err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Invalid {
        path: path.to_path_buf(),
        what: "TDMS file",
        msg: msg.into(),
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    I16,
    I32,
    I64,
    U8,
    U16,
    U32,
    U64,
    F32,
    F64,
    /// Not a numeric channel: (TDMS type code, its name).
    Other(u32, &'static str),
}

impl Ty {
    fn of(code: u32) -> Ty {
        match code {
            1 => Ty::I8,
            2 => Ty::I16,
            3 => Ty::I32,
            4 => Ty::I64,
            5 => Ty::U8,
            6 => Ty::U16,
            7 => Ty::U32,
            8 => Ty::U64,
            9 | 0x19 => Ty::F32,
            10 | 0x1A => Ty::F64,
            0x20 => Ty::Other(code, "string"),
            0x21 => Ty::Other(code, "boolean"),
            0x44 => Ty::Other(code, "timestamp"),
            0x08000C => Ty::Other(code, "complex f32"),
            0x10000D => Ty::Other(code, "complex f64"),
            0xFFFF_FFFF => Ty::Other(code, "DAQmx raw"),
            _ => Ty::Other(code, "unknown"),
        }
    }
    /// Bytes per value (None: variable or unknown size).
    fn size(self) -> Option<usize> {
        Some(match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::I64 | Ty::U64 | Ty::F64 => 8,
            Ty::Other(0x21, _) => 1,
            Ty::Other(0x44, _) => 16,
            Ty::Other(0x08000C, _) => 8,
            Ty::Other(0x10000D, _) => 16,
            Ty::Other(..) => return None,
        })
    }
    fn value(self, b: &[u8], big: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().unwrap();
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Ty::I8 => b[0] as i8 as f64,
            Ty::U8 => b[0] as f64,
            Ty::I16 => rd!(i16, 2),
            Ty::U16 => rd!(u16, 2),
            Ty::I32 => rd!(i32, 4),
            Ty::U32 => rd!(u32, 4),
            Ty::I64 => rd!(i64, 8),
            Ty::U64 => rd!(u64, 8),
            Ty::F32 => rd!(f32, 4),
            Ty::F64 => rd!(f64, 8),
            Ty::Other(..) => f64::NAN,
        }
    }
}

/// A cursor over the bytes that never reads past the end.
struct Cur<'a> {
    b: &'a [u8],
    pos: usize,
    end: usize,
    big: bool,
}

impl<'a> Cur<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let e = self.pos.checked_add(n).filter(|&e| e <= self.end)?;
        let s = &self.b[self.pos..e];
        self.pos = e;
        Some(s)
    }
    fn u32(&mut self) -> Option<u32> {
        let a: [u8; 4] = self.take(4)?.try_into().ok()?;
        Some(if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }
    fn u64(&mut self) -> Option<u64> {
        let a: [u8; 8] = self.take(8)?.try_into().ok()?;
        Some(if self.big {
            u64::from_be_bytes(a)
        } else {
            u64::from_le_bytes(a)
        })
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        Some(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

/// One object's (channel's) state across segments.
struct Obj {
    path: String,
    /// The raw data index last given: type and values per chunk.
    index: Option<(Ty, u64)>,
    wf_increment: Option<f64>,
    unit: Option<String>,
    /// Whether any segment holds data for it.
    has_data: bool,
}

/// Where one segment holds values of one object.
struct Piece {
    obj: usize,
    ty: Ty,
    big: bool,
    /// Byte offset of the first value in the file.
    start: usize,
    /// Values per chunk, chunks, bytes from one chunk to the next, bytes from one value to
    /// the next within a chunk.
    per_chunk: u64,
    chunks: u64,
    chunk_stride: usize,
    value_stride: usize,
}

/// Parse a TDMS file and take the signal (and tachometer) channel.
pub(crate) fn parse(
    path: &Path,
    bytes: &[u8],
    signal: Option<&Pick>,
    tach: Option<&Pick>,
) -> Result<TdmsData, RecordError> {
    let mut warnings = Vec::new();
    let mut objs: Vec<Obj> = Vec::new();
    let mut pieces: Vec<Piece> = Vec::new();
    // the current object list (indices into objs), carried across segments
    let mut list: Vec<usize> = Vec::new();
    let mut pos = 0usize;
    let mut seg = 0usize;
    if bytes.len() < LEAD_IN || &bytes[..4] != b"TDSm" {
        return Err(err(
            path,
            if bytes.len() >= 4 && &bytes[..4] == b"TDSh" {
                "this is a TDMS index file (.tdms_index): give the .tdms file".to_string()
            } else {
                "not a TDMS file (no \"TDSm\" lead-in)".to_string()
            },
        ));
    }
    while pos < bytes.len() {
        seg += 1;
        let lead = bytes.get(pos..pos + LEAD_IN).ok_or_else(|| {
            err(
                path,
                format!(
                    "truncated: segment {seg} at byte {pos} has {} of the 28 lead-in bytes",
                    bytes.len() - pos
                ),
            )
        })?;
        if &lead[..4] != b"TDSm" {
            return Err(err(
                path,
                format!(
                    "segment {seg} at byte {pos}: no \"TDSm\" tag (a corrupt or truncated file)"
                ),
            ));
        }
        let toc = u32::from_le_bytes(lead[4..8].try_into().unwrap());
        let big = toc & TOC_BIG_ENDIAN != 0;
        let rd64 = |b: &[u8]| -> u64 {
            let a: [u8; 8] = b.try_into().unwrap();
            if big {
                u64::from_be_bytes(a)
            } else {
                u64::from_le_bytes(a)
            }
        };
        let next = rd64(&lead[12..20]);
        let raw_off = rd64(&lead[20..28]);
        let body = pos + LEAD_IN;
        let rest = (bytes.len() - body) as u64;
        // next offset all ones: a writer that stopped before finishing the segment
        let seg_len = if next == u64::MAX {
            warnings.push(format!(
                "{}: TDMS segment {seg} was not finished by its writer: read to the end of the file",
                path.display()
            ));
            rest
        } else if next > rest {
            return Err(err(
                path,
                format!(
                    "truncated: segment {seg} declares {next} bytes after its lead-in but the file holds {rest}"
                ),
            ));
        } else {
            next
        };
        if raw_off > seg_len {
            return Err(err(
                path,
                format!("segment {seg}: raw data offset {raw_off} is beyond its length {seg_len}"),
            ));
        }
        if toc & TOC_DAQMX != 0 {
            return Err(err(
                path,
                "DAQmx raw data (unscaled, with scalers) is not read: export the channels as scaled data",
            ));
        }
        let seg_end = body + seg_len as usize;
        let data_start = body + raw_off as usize;
        if toc & TOC_NEW_OBJ_LIST != 0 {
            list.clear();
        }
        if toc & TOC_META != 0 {
            let mut c = Cur {
                b: bytes,
                pos: body,
                end: data_start,
                big,
            };
            let short = || {
                err(
                    path,
                    format!("segment {seg}: metadata truncated or malformed"),
                )
            };
            let n = c.u32().ok_or_else(short)? as usize;
            if n > MAX_OBJECTS {
                return Err(err(
                    path,
                    format!("segment {seg}: {n} objects, above the limit of {MAX_OBJECTS}"),
                ));
            }
            for _ in 0..n {
                let opath = c.string().ok_or_else(short)?;
                let k = match objs.iter().position(|o| o.path == opath) {
                    Some(k) => k,
                    None => {
                        if objs.len() >= MAX_OBJECTS {
                            return Err(err(path, format!("more than {MAX_OBJECTS} objects")));
                        }
                        objs.push(Obj {
                            path: opath,
                            index: None,
                            wf_increment: None,
                            unit: None,
                            has_data: false,
                        });
                        objs.len() - 1
                    }
                };
                let ilen = c.u32().ok_or_else(short)?;
                match ilen {
                    // no data in this segment (nor in later ones that reuse its layout)
                    0xFFFF_FFFF => objs[k].index = None,
                    0 => {
                        if objs[k].index.is_none() {
                            return Err(err(
                                path,
                                format!(
                                    "segment {seg}: object {} reuses a raw data index it never had",
                                    display_name(&objs[k].path)
                                ),
                            ));
                        }
                    }
                    0x6912_0000 | 0x6913_0000 | 0x6912_0001 | 0x6913_0001 => {
                        return Err(err(
                            path,
                            format!(
                                "channel {}: DAQmx raw data is not read: export the channels as scaled data",
                                display_name(&objs[k].path)
                            ),
                        ))
                    }
                    _ => {
                        let ty = Ty::of(c.u32().ok_or_else(short)?);
                        let dim = c.u32().ok_or_else(short)?;
                        let count = c.u64().ok_or_else(short)?;
                        if dim != 1 {
                            return Err(err(
                                path,
                                format!("channel {}: array dimension {dim} (TDMS allows 1)", display_name(&objs[k].path)),
                            ));
                        }
                        if ilen >= 28 {
                            c.u64().ok_or_else(short)?; // total size of a string channel
                        }
                        objs[k].index = Some((ty, count));
                    }
                }
                let np = c.u32().ok_or_else(short)? as usize;
                if np > MAX_OBJECTS {
                    return Err(short());
                }
                for _ in 0..np {
                    let name = c.string().ok_or_else(short)?;
                    let code = c.u32().ok_or_else(short)?;
                    let ty = Ty::of(code);
                    let v = if code == 0x20 {
                        PropValue::Text(c.string().ok_or_else(short)?)
                    } else {
                        let sz = ty.size().ok_or_else(|| {
                            err(
                                path,
                                format!(
                                    "segment {seg}: property '{}' of {} has unknown type 0x{code:x}",
                                    clean(&name),
                                    display_name(&objs[k].path)
                                ),
                            )
                        })?;
                        let b = c.take(sz).ok_or_else(short)?;
                        PropValue::Num(ty.value(b, big))
                    };
                    match (name.as_str(), v) {
                        ("wf_increment", PropValue::Num(x)) => objs[k].wf_increment = Some(x),
                        ("unit_string", PropValue::Text(u)) => objs[k].unit = Some(u),
                        _ => {}
                    }
                }
                if !list.contains(&k) {
                    list.push(k);
                }
            }
        }
        if toc & TOC_RAW != 0 && data_start < seg_end {
            let chans: Vec<usize> = list
                .iter()
                .copied()
                .filter(|k| objs[*k].index.is_some_and(|i| i.1 > 0))
                .collect();
            // bytes of one chunk: every channel's values
            let mut chunk: u64 = 0;
            for &k in &chans {
                let (ty, count) = objs[k].index.unwrap();
                let sz = ty.size().ok_or_else(|| {
                    err(
                        path,
                        format!(
                            "channel {}: {} data cannot be read (only numeric channels)",
                            display_name(&objs[k].path),
                            ty_name(ty)
                        ),
                    )
                })?;
                chunk = count
                    .checked_mul(sz as u64)
                    .and_then(|b| chunk.checked_add(b))
                    .ok_or_else(|| err(path, format!("segment {seg}: chunk size overflows")))?;
            }
            let region = (seg_end - data_start) as u64;
            if chunk > 0 {
                let chunks = region / chunk;
                if chunks == 0 {
                    return Err(err(
                        path,
                        format!(
                            "truncated: segment {seg} holds {region} data bytes, less than one chunk of {chunk}"
                        ),
                    ));
                }
                if region % chunk != 0 {
                    warnings.push(format!(
                        "{}: TDMS segment {seg}: {} data bytes after the last whole chunk ignored",
                        path.display(),
                        region % chunk
                    ));
                }
                let interleaved = toc & TOC_INTERLEAVED != 0;
                let row: usize = chans
                    .iter()
                    .map(|&k| objs[k].index.unwrap().0.size().unwrap())
                    .sum();
                let mut off = 0usize; // within a chunk (contiguous) or a row (interleaved)
                for &k in &chans {
                    let (ty, count) = objs[k].index.unwrap();
                    let sz = ty.size().unwrap();
                    if interleaved && count != objs[chans[0]].index.unwrap().1 {
                        return Err(err(
                            path,
                            format!("segment {seg}: interleaved channels of different lengths"),
                        ));
                    }
                    if pieces.len() >= MAX_PIECES {
                        return Err(err(
                            path,
                            format!("more than {MAX_PIECES} segment × channel pieces"),
                        ));
                    }
                    pieces.push(Piece {
                        obj: k,
                        ty,
                        big,
                        start: data_start + off,
                        per_chunk: count,
                        chunks,
                        chunk_stride: chunk as usize,
                        value_stride: if interleaved { row } else { sz },
                    });
                    objs[k].has_data = true;
                    off += if interleaved { sz } else { count as usize * sz };
                }
            }
        }
        pos = seg_end;
        if next == u64::MAX {
            break;
        }
    }
    // channels: objects with data, in order of first appearance
    let chans: Vec<usize> = (0..objs.len()).filter(|&k| objs[k].has_data).collect();
    if chans.is_empty() {
        return Err(err(path, "no channel holds data"));
    }
    // matched against the raw names, shown cleaned
    let names: Vec<String> = chans.iter().map(|&k| raw_name(&objs[k].path)).collect();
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
                    .or_else(|| chans.iter().position(|&k| objs[k].path == *n))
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
    let read = |k: usize| -> Result<Vec<f64>, RecordError> {
        let mut total: u64 = 0;
        for p in pieces.iter().filter(|p| p.obj == k) {
            if let Ty::Other(_, n) = p.ty {
                return Err(err(
                    path,
                    format!(
                        "channel {}: {n} data, not a numeric channel",
                        display_name(&objs[k].path)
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
                    display_name(&objs[k].path)
                ),
            ));
        }
        let mut v = Vec::with_capacity(total as usize);
        for p in pieces.iter().filter(|p| p.obj == k) {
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
    };
    let signal_v = read(sig)?;
    let tach_v = tach_k.map(read).transpose()?;
    Ok(TdmsData {
        signal: signal_v,
        tach: tach_v,
        fs: objs[sig].wf_increment.map(|dt| 1.0 / dt),
        unit: objs[sig].unit.as_deref().map(clean),
        name: display_name(&objs[sig].path),
        warnings,
    })
}

enum PropValue {
    Num(f64),
    Text(String),
}

fn ty_name(t: Ty) -> &'static str {
    match t {
        Ty::Other(_, n) => n,
        _ => "numeric",
    }
}

/// A name from a file for a one-line message: control characters replaced, at most 64
/// characters (a hostile file's names must not break the message).
pub(crate) fn clean(s: &str) -> String {
    let mut out: String = s
        .chars()
        .take(64)
        .map(|c| if c.is_control() { '\u{fffd}' } else { c })
        .collect();
    if s.chars().count() > 64 {
        out.push('…');
    }
    out
}

/// `/'group'/'channel'` → `group/channel` (quotes doubled inside names undone), cleaned
/// for messages ([`clean`]).
fn display_name(p: &str) -> String {
    clean(&raw_name(p))
}

fn raw_name(p: &str) -> String {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut inq = false;
    let mut it = p.chars().peekable();
    while let Some(ch) = it.next() {
        match ch {
            '\'' if inq && it.peek() == Some(&'\'') => {
                cur.push('\'');
                it.next();
            }
            '\'' => {
                inq = !inq;
                if !inq {
                    out.push(std::mem::take(&mut cur));
                }
            }
            _ if inq => cur.push(ch),
            _ => {}
        }
    }
    out.join("/")
}

#[cfg(test)]
mod tests {
    #[test]
    fn names() {
        assert_eq!(super::display_name("/'rig'/'pressure'"), "rig/pressure");
        assert_eq!(super::display_name("/'a''b'/'c'"), "a'b/c");
        assert_eq!(super::display_name("/'a\nb'"), "a\u{fffd}b");
    }
}
