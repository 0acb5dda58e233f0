//! A TDMS file read segment by segment ([`Segments::read`]): each lead-in checked, the
//! object list carried from segment to segment with each object's raw data index and
//! properties, and where each segment holds each channel's values ([`Piece`]).

use std::path::Path;

use super::format::{
    clean, display_name, err, ty_name, Cur, PropValue, Ty, LEAD_IN, MAX_OBJECTS, MAX_PIECES,
    TOC_BIG_ENDIAN, TOC_DAQMX, TOC_INTERLEAVED, TOC_META, TOC_NEW_OBJ_LIST, TOC_RAW,
};
use crate::records::RecordError;

/// One object's (channel's) state across segments.
pub(super) struct Obj {
    pub(super) path: String,
    /// The raw data index last given: type and values per chunk.
    pub(super) index: Option<(Ty, u64)>,
    pub(super) wf_increment: Option<f64>,
    pub(super) unit: Option<String>,
    /// Whether any segment holds data for it.
    pub(super) has_data: bool,
}

/// Where one segment holds values of one object.
pub(super) struct Piece {
    pub(super) obj: usize,
    pub(super) ty: Ty,
    pub(super) big: bool,
    /// Byte offset of the first value in the file.
    pub(super) start: usize,
    /// Values per chunk, chunks, bytes from one chunk to the next, bytes from one value to
    /// the next within a chunk.
    pub(super) per_chunk: u64,
    pub(super) chunks: u64,
    pub(super) chunk_stride: usize,
    pub(super) value_stride: usize,
}

/// The objects of a TDMS file and the pieces of their values, read segment by segment.
pub(super) struct Segments {
    pub(super) objs: Vec<Obj>,
    pub(super) pieces: Vec<Piece>,
    pub(super) warnings: Vec<String>,
    /// The current object list (indices into objs), carried across segments.
    list: Vec<usize>,
}

/// A segment's lead-in: ToC, byte order, next-segment offset, where its metadata, raw data
/// and end are.
struct Lead {
    toc: u32,
    big: bool,
    next: u64,
    body: usize,
    seg_end: usize,
    data_start: usize,
}

/// The error of truncated or malformed metadata in segment `seg`.
fn short(path: &Path, seg: usize) -> RecordError {
    err(
        path,
        format!("segment {seg}: metadata truncated or malformed"),
    )
}

impl Segments {
    /// Read every segment of the file.
    pub(super) fn read(path: &Path, bytes: &[u8]) -> Result<Segments, RecordError> {
        let mut s = Segments {
            objs: Vec::new(),
            pieces: Vec::new(),
            warnings: Vec::new(),
            list: Vec::new(),
        };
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
            let lead = s.lead_in(path, bytes, pos, seg)?;
            if lead.toc & TOC_NEW_OBJ_LIST != 0 {
                s.list.clear();
            }
            if lead.toc & TOC_META != 0 {
                s.read_meta(path, bytes, &lead, seg)?;
            }
            if lead.toc & TOC_RAW != 0 && lead.data_start < lead.seg_end {
                s.read_raw(path, &lead, seg)?;
            }
            pos = lead.seg_end;
            if lead.next == u64::MAX {
                break;
            }
        }
        Ok(s)
    }

    /// Segment `seg`'s lead-in at `pos`: its ToC, byte order, lengths and offsets, checked
    /// against the bytes present.
    fn lead_in(
        &mut self,
        path: &Path,
        bytes: &[u8],
        pos: usize,
        seg: usize,
    ) -> Result<Lead, RecordError> {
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
            self.warnings.push(format!(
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
        Ok(Lead {
            toc,
            big,
            next,
            body,
            seg_end: body + seg_len as usize,
            data_start: body + raw_off as usize,
        })
    }

    /// Segment `seg`'s metadata: its objects (added to the object list), each one's raw
    /// data index and properties.
    fn read_meta(
        &mut self,
        path: &Path,
        bytes: &[u8],
        lead: &Lead,
        seg: usize,
    ) -> Result<(), RecordError> {
        let mut c = Cur {
            b: bytes,
            pos: lead.body,
            end: lead.data_start,
            big: lead.big,
        };
        let n = c.u32().ok_or_else(|| short(path, seg))? as usize;
        if n > MAX_OBJECTS {
            return Err(err(
                path,
                format!("segment {seg}: {n} objects, above the limit of {MAX_OBJECTS}"),
            ));
        }
        for _ in 0..n {
            let opath = c.string().ok_or_else(|| short(path, seg))?;
            let k = self.object(path, opath)?;
            self.read_index(path, &mut c, k, seg)?;
            self.read_props(path, &mut c, k, seg)?;
            if !self.list.contains(&k) {
                self.list.push(k);
            }
        }
        Ok(())
    }

    /// The object at `opath` (a new one appended).
    fn object(&mut self, path: &Path, opath: String) -> Result<usize, RecordError> {
        Ok(match self.objs.iter().position(|o| o.path == opath) {
            Some(k) => k,
            None => {
                if self.objs.len() >= MAX_OBJECTS {
                    return Err(err(path, format!("more than {MAX_OBJECTS} objects")));
                }
                self.objs.push(Obj {
                    path: opath,
                    index: None,
                    wf_increment: None,
                    unit: None,
                    has_data: false,
                });
                self.objs.len() - 1
            }
        })
    }

    /// An object's raw data index: none, reused (index 0), or type and count.
    fn read_index(
        &mut self,
        path: &Path,
        c: &mut Cur,
        k: usize,
        seg: usize,
    ) -> Result<(), RecordError> {
        let ilen = c.u32().ok_or_else(|| short(path, seg))?;
        match ilen {
            // no data in this segment (nor in later ones that reuse its layout)
            0xFFFF_FFFF => self.objs[k].index = None,
            0 => {
                if self.objs[k].index.is_none() {
                    return Err(err(
                        path,
                        format!(
                            "segment {seg}: object {} reuses a raw data index it never had",
                            display_name(&self.objs[k].path)
                        ),
                    ));
                }
            }
            0x6912_0000 | 0x6913_0000 | 0x6912_0001 | 0x6913_0001 => {
                return Err(err(
                    path,
                    format!(
                    "channel {}: DAQmx raw data is not read: export the channels as scaled data",
                    display_name(&self.objs[k].path)
                ),
                ))
            }
            _ => {
                let ty = Ty::of(c.u32().ok_or_else(|| short(path, seg))?);
                let dim = c.u32().ok_or_else(|| short(path, seg))?;
                let count = c.u64().ok_or_else(|| short(path, seg))?;
                if dim != 1 {
                    return Err(err(
                        path,
                        format!(
                            "channel {}: array dimension {dim} (TDMS allows 1)",
                            display_name(&self.objs[k].path)
                        ),
                    ));
                }
                if ilen >= 28 {
                    c.u64().ok_or_else(|| short(path, seg))?; // total size of a string channel
                }
                self.objs[k].index = Some((ty, count));
            }
        }
        Ok(())
    }

    /// An object's properties: `wf_increment` and `unit_string` kept, the others skipped.
    fn read_props(
        &mut self,
        path: &Path,
        c: &mut Cur,
        k: usize,
        seg: usize,
    ) -> Result<(), RecordError> {
        let big = c.big;
        let np = c.u32().ok_or_else(|| short(path, seg))? as usize;
        if np > MAX_OBJECTS {
            return Err(short(path, seg));
        }
        for _ in 0..np {
            let name = c.string().ok_or_else(|| short(path, seg))?;
            let code = c.u32().ok_or_else(|| short(path, seg))?;
            let ty = Ty::of(code);
            let v = if code == 0x20 {
                PropValue::Text(c.string().ok_or_else(|| short(path, seg))?)
            } else {
                let sz = ty.size().ok_or_else(|| {
                    err(
                        path,
                        format!(
                            "segment {seg}: property '{}' of {} has unknown type 0x{code:x}",
                            clean(&name),
                            display_name(&self.objs[k].path)
                        ),
                    )
                })?;
                let b = c.take(sz).ok_or_else(|| short(path, seg))?;
                PropValue::Num(ty.value(b, big))
            };
            match (name.as_str(), v) {
                ("wf_increment", PropValue::Num(x)) => self.objs[k].wf_increment = Some(x),
                ("unit_string", PropValue::Text(u)) => self.objs[k].unit = Some(u),
                _ => {}
            }
        }
        Ok(())
    }

    /// Segment `seg`'s raw data: the chunk layout of the listed channels with data, one
    /// piece per channel.
    fn read_raw(&mut self, path: &Path, lead: &Lead, seg: usize) -> Result<(), RecordError> {
        let (toc, big, seg_end, data_start) = (lead.toc, lead.big, lead.seg_end, lead.data_start);
        let chans: Vec<usize> = self
            .list
            .iter()
            .copied()
            .filter(|k| self.objs[*k].index.is_some_and(|i| i.1 > 0))
            .collect();
        // bytes of one chunk: every channel's values
        let mut chunk: u64 = 0;
        for &k in &chans {
            let (ty, count) = self.objs[k].index.unwrap();
            let sz = ty.size().ok_or_else(|| {
                err(
                    path,
                    format!(
                        "channel {}: {} data cannot be read (only numeric channels)",
                        display_name(&self.objs[k].path),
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
                self.warnings.push(format!(
                    "{}: TDMS segment {seg}: {} data bytes after the last whole chunk ignored",
                    path.display(),
                    region % chunk
                ));
            }
            let interleaved = toc & TOC_INTERLEAVED != 0;
            let row: usize = chans
                .iter()
                .map(|&k| self.objs[k].index.unwrap().0.size().unwrap())
                .sum();
            let mut off = 0usize; // within a chunk (contiguous) or a row (interleaved)
            for &k in &chans {
                let (ty, count) = self.objs[k].index.unwrap();
                let sz = ty.size().unwrap();
                if interleaved && count != self.objs[chans[0]].index.unwrap().1 {
                    return Err(err(
                        path,
                        format!("segment {seg}: interleaved channels of different lengths"),
                    ));
                }
                if self.pieces.len() >= MAX_PIECES {
                    return Err(err(
                        path,
                        format!("more than {MAX_PIECES} segment × channel pieces"),
                    ));
                }
                self.pieces.push(Piece {
                    obj: k,
                    ty,
                    big,
                    start: data_start + off,
                    per_chunk: count,
                    chunks,
                    chunk_stride: chunk as usize,
                    value_stride: if interleaved { row } else { sz },
                });
                self.objs[k].has_data = true;
                off += if interleaved { sz } else { count as usize * sz };
            }
        }
        Ok(())
    }
}
