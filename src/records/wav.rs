//! `.wav` (through hound): PCM 8/16/24/32-bit integer or 32-bit float, any channel count
//! (`column` picks the signal channel, `tach_column` the tachometer channel). Integer samples
//! are normalised so that full scale is 1.0 (divided by 2^(bits−1)); float samples are taken
//! as they are. The caller applies `--scale`. Also the 32-bit float writer.

use std::io::Cursor;
use std::path::Path;

use super::RecordError;

fn err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Wav {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

pub(crate) struct WavData {
    pub signal: Vec<f64>,
    pub tach: Option<Vec<f64>>,
    pub fs: f64,
    pub is_float: bool,
    pub bits: u16,
    /// Findings such as a data chunk shorter than its header declares.
    pub warnings: Vec<String>,
}

/// Decode an in-memory wav. hound is wrapped in `catch_unwind`, so a malformed file gives
/// an error even if the decoder were to panic.
pub(crate) fn parse(
    path: &Path,
    bytes: &[u8],
    column: Option<usize>,
    tach_column: Option<usize>,
) -> Result<WavData, RecordError> {
    let r = std::panic::catch_unwind(|| parse_inner(path, bytes, column, tach_column));
    match r {
        Ok(r) => r,
        Err(_) => Err(err(path, "decoder failed on a malformed file")),
    }
}

/// Every sample of `reader` to `push(index, sample)` until the data ends; the index at which
/// the bytes ran out, if they did before the last sample.
fn read_samples<S: hound::Sample>(
    mut reader: hound::WavReader<Cursor<&[u8]>>,
    path: &Path,
    mut push: impl FnMut(usize, S),
) -> Result<Option<usize>, RecordError> {
    for (i, s) in reader.samples::<S>().enumerate() {
        let s = match s {
            Ok(s) => s,
            // reading from memory, an I/O error can only be the end of the bytes
            // (hound reports it as "Failed to read enough bytes.")
            Err(hound::Error::IoError(_)) => {
                return Ok(Some(i));
            }
            Err(e) => {
                return Err(err(
                    path,
                    format!("sample {i} unreadable: {}", super::error::one_line(e)),
                ))
            }
        };
        push(i, s);
    }
    Ok(None)
}

/// The signal channel `ch` and the tachometer's among the wav's `nch`.
fn check_channels(
    path: &Path,
    nch: usize,
    ch: usize,
    tach_column: Option<usize>,
) -> Result<(), RecordError> {
    for (what, c) in [("signal", Some(ch)), ("tach", tach_column)] {
        if let Some(c) = c {
            if c >= nch {
                return Err(RecordError::Column {
                    path: path.to_path_buf(),
                    msg: format!(
                        "{what} channel {c} requested but the wav has {nch} channel(s) (0-based)"
                    ),
                });
            }
        }
    }
    Ok(())
}

fn parse_inner(
    path: &Path,
    bytes: &[u8],
    column: Option<usize>,
    tach_column: Option<usize>,
) -> Result<WavData, RecordError> {
    let reader = hound::WavReader::new(Cursor::new(bytes)).map_err(|e| {
        err(
            path,
            format!("header unreadable: {}", super::error::one_line(e)),
        )
    })?;
    let spec = reader.spec();
    let nch = spec.channels as usize;
    if nch == 0 {
        return Err(err(path, "has zero channels"));
    }
    let ch = column.unwrap_or(0);
    check_channels(path, nch, ch, tach_column)?;
    if spec.sample_rate == 0 {
        return Err(err(path, "header gives a sampling rate of 0"));
    }
    // The header's frame count is a claim (streaming writers put 0xFFFFFFFF there): reserve
    // no more than the bytes present can hold, and read until the data ends.
    let declared = reader.duration() as usize;
    let bytes_per_frame = (spec.bits_per_sample as usize).div_ceil(8).max(1) * nch;
    let frames = declared.min(bytes.len() / bytes_per_frame);
    if frames > super::validate::MAX_SAMPLES {
        return Err(RecordError::TooLarge {
            path: path.to_path_buf(),
            msg: format!(
                "{frames} frames exceed the limit of {} samples per record",
                super::validate::MAX_SAMPLES
            ),
        });
    }
    let mut signal = Vec::with_capacity(frames);
    let mut tach = tach_column.map(|_| Vec::with_capacity(frames));
    let mut push = |i: usize, v: f64| {
        let c = i % nch;
        if c == ch {
            signal.push(v);
        }
        if Some(c) == tach_column {
            tach.as_mut().unwrap().push(v);
        }
    };
    let (is_float, short_at) = match spec.sample_format {
        hound::SampleFormat::Float => {
            if spec.bits_per_sample != 32 {
                return Err(err(
                    path,
                    format!(
                        "{}-bit float is not supported (32-bit only)",
                        spec.bits_per_sample
                    ),
                ));
            }
            let short_at = read_samples(reader, path, |i, s: f32| push(i, s as f64))?;
            (true, short_at)
        }
        hound::SampleFormat::Int => {
            let bits = spec.bits_per_sample;
            if !matches!(bits, 8 | 16 | 24 | 32) {
                return Err(err(
                    path,
                    format!("{bits}-bit integer samples are not supported"),
                ));
            }
            let full = 2f64.powi(bits as i32 - 1);
            let short_at = read_samples(reader, path, |i, s: i32| push(i, s as f64 / full))?;
            (false, short_at)
        }
    };
    let mut warnings = Vec::new();
    if let Some(at) = short_at {
        // keep whole frames only: every channel the same length
        let whole = at / nch;
        signal.truncate(whole);
        if let Some(t) = tach.as_mut() {
            t.truncate(whole);
        }
        warnings.push(format!(
            "{}: wav data chunk declares {declared} frames but the file holds {whole}: read {whole}",
            path.display()
        ));
    }
    Ok(WavData {
        signal,
        tach,
        fs: spec.sample_rate as f64,
        is_float,
        bits: spec.bits_per_sample,
        warnings,
    })
}

/// Encode mono 32-bit float wav; `fs` must be a whole number of Hz (the header holds a u32).
pub(crate) fn encode_f32(path: &Path, samples: &[f64], fs: f64) -> Result<Vec<u8>, RecordError> {
    let rate = fs.round();
    if !(rate >= 1.0 && rate <= u32::MAX as f64) || (fs - rate).abs() > 1e-9 * fs {
        return Err(RecordError::Invalid {
            path: path.to_path_buf(),
            what: "sampling rate",
            msg: format!(
                "{fs} Hz: a wav header holds a whole number of Hz; write .npy or .csv instead"
            ),
        });
    }
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate as u32,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let mut cur = Cursor::new(Vec::with_capacity(samples.len() * 4 + 64));
    {
        let mut w = hound::WavWriter::new(&mut cur, spec)
            .map_err(|e| err(path, format!("writer: {}", super::error::one_line(e))))?;
        for &x in samples {
            w.write_sample(x as f32)
                .map_err(|e| err(path, format!("writer: {}", super::error::one_line(e))))?;
        }
        w.finalize()
            .map_err(|e| err(path, format!("writer: {}", super::error::one_line(e))))?;
    }
    Ok(cur.into_inner())
}
