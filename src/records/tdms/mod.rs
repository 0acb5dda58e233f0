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
//!
//! Files: `format` (the byte-level format: ToC bits, data types, a bounded cursor, names),
//! `segments` (segment by segment: lead-in, object list and properties, raw data pieces),
//! `channels` (the signal and tachometer channels picked and their values read).

mod channels;
mod format;
mod segments;

pub(crate) use channels::{parse, Pick};
pub(crate) use format::clean;
