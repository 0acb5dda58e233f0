//! The TDMS byte-level format: lead-in and ToC bits, the data types and their values in
//! either byte order, a cursor that never reads past the end, property values, and object
//! paths as names for messages.

use std::path::Path;

use crate::records::RecordError;

pub(super) const LEAD_IN: usize = 28;
pub(super) const TOC_META: u32 = 1 << 1;
pub(super) const TOC_NEW_OBJ_LIST: u32 = 1 << 2;
pub(super) const TOC_RAW: u32 = 1 << 3;
pub(super) const TOC_INTERLEAVED: u32 = 1 << 5;
pub(super) const TOC_BIG_ENDIAN: u32 = 1 << 6;
pub(super) const TOC_DAQMX: u32 = 1 << 7;
/// Objects per file and per segment, segments × objects pieces: far above any logger's,
/// low enough that a hostile header cannot make the bookkeeping large.
pub(super) const MAX_OBJECTS: usize = 100_000;
pub(super) const MAX_PIECES: usize = 10_000_000;

pub(super) fn err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Invalid {
        path: path.to_path_buf(),
        what: "TDMS file",
        msg: msg.into(),
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Ty {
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
    pub(super) fn of(code: u32) -> Ty {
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
    pub(super) fn size(self) -> Option<usize> {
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
    pub(super) fn value(self, b: &[u8], big: bool) -> f64 {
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
pub(super) struct Cur<'a> {
    pub(super) b: &'a [u8],
    pub(super) pos: usize,
    pub(super) end: usize,
    pub(super) big: bool,
}

impl<'a> Cur<'a> {
    pub(super) fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let e = self.pos.checked_add(n).filter(|&e| e <= self.end)?;
        let s = &self.b[self.pos..e];
        self.pos = e;
        Some(s)
    }
    pub(super) fn u32(&mut self) -> Option<u32> {
        let a: [u8; 4] = self.take(4)?.try_into().ok()?;
        Some(if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }
    pub(super) fn u64(&mut self) -> Option<u64> {
        let a: [u8; 8] = self.take(8)?.try_into().ok()?;
        Some(if self.big {
            u64::from_be_bytes(a)
        } else {
            u64::from_le_bytes(a)
        })
    }
    pub(super) fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        Some(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

pub(super) enum PropValue {
    Num(f64),
    Text(String),
}

pub(super) fn ty_name(t: Ty) -> &'static str {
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
pub(super) fn display_name(p: &str) -> String {
    clean(&raw_name(p))
}

/// `/'group'/'channel'` → `group/channel`, as in the file (for matching).
pub(super) fn raw_name(p: &str) -> String {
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
