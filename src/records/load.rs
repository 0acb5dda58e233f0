//! `load`: one record from any supported file, with its sidecar merged under the flags;
//! unit resolution and conversion to SI, f_s resolution, validation, clipping warnings and the
//! tachometer speed. Also the writers `write_record` and `write_npy_f64`.

use std::path::Path;

use super::format::{self, Format};
use super::sidecar::{read_sidecar_with_warnings, sidecar_name, sidecar_path};
use super::{mat, npy, tach, tdms, text, validate, wav};
use super::{Record, RecordError, Sidecar, Unit};

/// Flags given for a record; each wins over the sidecar's value. `Default` is all unset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadOptions {
    /// Sampling rate, Hz.
    pub fs: Option<f64>,
    /// Nominal shaft speed, rev/min.
    pub rpm: Option<f64>,
    pub teeth: Option<u32>,
    /// Unit name (see `Unit::parse`).
    pub unit: Option<String>,
    /// 0-based signal column (text formats) or channel (wav).
    pub column: Option<usize>,
    /// 0-based tachometer column (text) or channel (wav).
    pub tach_column: Option<usize>,
    /// TDMS/mat: the signal channel (TDMS `group/channel` or `channel`; a mat variable)
    /// by name, or a 0-based index among the channels holding data (the numeric vectors).
    /// `column` is taken as the index when this is unset.
    pub channel: Option<String>,
    /// TDMS/mat: the tachometer channel, as `channel` (`tach_column` as its index).
    pub tach_channel: Option<String>,
    pub tach_ppr: Option<u32>,
    /// wav: the record's unit per wav unit (integer formats: full scale = 1.0). Required for
    /// integer wav in a pressure unit; 1 otherwise.
    pub scale: Option<f64>,
    /// Cap on the bytes of the file and on what a `.gz` expands to (None: the
    /// `PULSEFIT_MAX_INPUT_MIB` environment variable, else 1 GiB).
    pub max_bytes: Option<u64>,
}

fn missing(path: &Path, what: &'static str, flag: &str, key: &str) -> RecordError {
    RecordError::Missing {
        path: path.to_path_buf(),
        what,
        hint: format!("pass {flag} or add {key} to {}", sidecar_name(path)),
    }
}

/// Load a record. See the module docs of `records` for the rules.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Record, RecordError> {
    if !path.exists() {
        return Err(RecordError::NotFound {
            path: path.to_path_buf(),
        });
    }
    format::detect(path)?;
    let mut warnings = Vec::new();
    let sc: Sidecar = match read_sidecar_with_warnings(path)? {
        Some((s, w)) => {
            warnings.extend(w);
            s
        }
        None => Sidecar::default(),
    };
    let cap = format::max_input_bytes(opts.max_bytes);
    if path.is_dir() {
        return Err(RecordError::Invalid {
            path: path.to_path_buf(),
            what: "record",
            msg: "is a directory".into(),
        });
    }
    // the compressed bytes as they are: `decode` decompresses under the same cap
    let raw = format::read_bytes(path, false, cap)?;
    decode(path, &raw, opts, sc, warnings)
}

/// Decode a record from the bytes of its file as they are on disk (compressed when the name
/// ends in `.gz`), with `sidecar` in place of the file next to it. `path` only names the
/// format and the messages. This is all of `load` but the file reads (tests, fuzzing).
pub fn load_bytes(
    path: &Path,
    raw: &[u8],
    opts: &LoadOptions,
    sidecar: Option<Sidecar>,
) -> Result<Record, RecordError> {
    decode(path, raw, opts, sidecar.unwrap_or_default(), Vec::new())
}

/// The flags over the sidecar: what picks the signal and tachometer, their scale and unit.
struct Picks {
    column: Option<usize>,
    tach_column: Option<usize>,
    /// TDMS/mat: the channels by name or index (the column flags give an index).
    signal_pick: Option<tdms::Pick>,
    tach_pick: Option<tdms::Pick>,
    tach_ppr: Option<u32>,
    scale: Option<f64>,
    unit_given: Option<Unit>,
}

impl Picks {
    /// Each flag over the sidecar's value; refuses channel names outside TDMS/mat and a
    /// tachometer without its pulses per revolution.
    fn resolve(
        path: &Path,
        fmt: Format,
        opts: &LoadOptions,
        sc: &Sidecar,
    ) -> Result<Picks, RecordError> {
        let column = opts.column.or(sc.column);
        let tach_column = opts.tach_column.or(sc.tach_column);
        let channel = opts.channel.clone().or(sc.channel.clone());
        let tach_channel = opts.tach_channel.clone().or(sc.tach_channel.clone());
        if (channel.is_some() || tach_channel.is_some())
            && !matches!(fmt, Format::Tdms | Format::Mat)
        {
            return Err(RecordError::Column {
                path: path.to_path_buf(),
                msg: "--channel/--tach-channel (sidecar channel, tach_channel) are for .tdms and .mat records: use --column/--tach-column".into(),
            });
        }
        // a channel by name or index; the column flags give an index
        let pick = |name: &Option<String>, col: Option<usize>| {
            name.as_deref()
                .map(tdms::Pick::parse)
                .or(col.map(tdms::Pick::Index))
        };
        let signal_pick = pick(&channel, column);
        let tach_pick = pick(&tach_channel, tach_column);
        let tach_ppr = opts.tach_ppr.or(sc.tach_ppr);
        let scale = opts.scale.or(sc.scale);
        let unit_given: Option<Unit> = match (&opts.unit, &sc.unit) {
            (Some(u), _) => Some(Unit::parse(u).map_err(|e| e.with_path(path))?),
            (None, Some(u)) => Some(Unit::parse(u).map_err(|e| e.with_path(&sidecar_path(path)))?),
            (None, None) => None,
        };
        if (tach_column.is_some() || tach_channel.is_some()) && tach_ppr.is_none() {
            return Err(missing(
                path,
                "tach pulses per revolution",
                "--tach-ppr",
                "tach_ppr",
            ));
        }
        Ok(Picks {
            column,
            tach_column,
            signal_pick,
            tach_pick,
            tach_ppr,
            scale,
            unit_given,
        })
    }
}

/// What a format gives: the signal (in `unit`), the tach channel, an f_s the file itself
/// gives (with where it comes from), the unit.
struct Decoded {
    signal: Vec<f64>,
    tach_sig: Option<Vec<f64>>,
    fs_file: Option<(f64, &'static str)>,
    unit: Unit,
}

fn decode(
    path: &Path,
    raw: &[u8],
    opts: &LoadOptions,
    sc: Sidecar,
    mut warnings: Vec<String>,
) -> Result<Record, RecordError> {
    let (fmt, gz) = format::detect(path)?;
    let cap = format::max_input_bytes(opts.max_bytes);
    if raw.len() as u64 > cap {
        return Err(RecordError::TooLarge {
            path: path.to_path_buf(),
            msg: format!(
                "file of {} bytes exceeds the input limit of {cap} bytes: raise it with --max-input-mib or {}",
                raw.len(),
                format::MAX_INPUT_ENV
            ),
        });
    }
    // Flags over sidecar.
    let picks = Picks::resolve(path, fmt, opts, &sc)?;
    let fs_given = opts.fs.or(sc.fs);

    let unzipped;
    let bytes: &[u8] = if gz {
        unzipped = format::decompress(path, raw, cap)?;
        &unzipped
    } else {
        raw
    };

    // Per format: the signal, the tach channel, an f_s the file itself gives, a default unit.
    let Decoded {
        mut signal,
        tach_sig,
        fs_file,
        unit,
    } = match fmt {
        Format::Npy => decode_npy(path, bytes, &picks, &mut warnings)?,
        Format::Csv | Format::Text => decode_text(path, bytes, &picks, &mut warnings)?,
        Format::Tdms => decode_tdms(path, bytes, &picks, &mut warnings)?,
        Format::Mat => decode_mat(path, bytes, cap, &picks)?,
        Format::Wav => decode_wav(path, bytes, &picks, &mut warnings)?,
    };

    validate::check_len(path, signal.len())?;
    validate::check_finite(path, &signal, None)?;
    if let Some(t) = &tach_sig {
        validate::check_finite(path, t, Some("tach column"))?;
    }

    let fs = resolve_fs(path, opts.fs, fs_file, sc.fs, fs_given, &mut warnings)?;
    validate::check_fs(path, fs)?;
    let tach_ppr = picks.tach_ppr;
    let rpm = opts.rpm.or(sc.rpm);
    let teeth = opts.teeth.or(sc.teeth);
    validate::check_metadata(path, rpm, teeth, tach_ppr)?;
    for (what, v) in [("range_min", sc.range_min), ("range_max", sc.range_max)] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(RecordError::Invalid {
                path: sidecar_path(path),
                what,
                msg: format!("{} (must be finite)", v.unwrap()),
            });
        }
    }

    warnings.extend(validate::clipping_warnings(
        path,
        &signal,
        unit,
        sc.range_min,
        sc.range_max,
    ));

    let k = unit.to_si_factor();
    if k != 1.0 {
        signal.iter_mut().for_each(|x| *x *= k);
    }

    let tach = match (tach_sig, tach_ppr) {
        (Some(t), Some(ppr)) => Some(tach::tach_speed(&t, fs, ppr).map_err(|e| e.with_path(path))?),
        _ => None,
    };

    Ok(Record {
        path: path.to_path_buf(),
        samples: signal,
        fs,
        unit: unit.si(),
        rpm,
        teeth,
        tach,
        truth: sc.truth,
        warnings,
        nameplate: None,
    })
}

/// f_s: flag > file > sidecar, with warnings where they disagree.
fn resolve_fs(
    path: &Path,
    flag: Option<f64>,
    fs_file: Option<(f64, &'static str)>,
    sidecar: Option<f64>,
    fs_given: Option<f64>,
    warnings: &mut Vec<String>,
) -> Result<f64, RecordError> {
    Ok(match (flag, fs_file, sidecar) {
        (Some(f), Some((ff, src)), _) => {
            if (f - ff).abs() > 1e-6 * ff {
                warnings.push(format!(
                    "{}: --fs {f} overrides {ff} Hz from {src}",
                    path.display()
                ));
            }
            f
        }
        (Some(f), None, _) => f,
        (None, Some((ff, src)), Some(s)) => {
            if (s - ff).abs() > 1e-6 * ff {
                warnings.push(format!(
                    "{}: fs {s} in {} ignored: {src} gives {ff} Hz",
                    path.display(),
                    sidecar_name(path)
                ));
            }
            ff
        }
        (None, Some((ff, _)), None) => ff,
        (None, None, _) => fs_given.ok_or_else(|| missing(path, "sampling rate", "--fs", "fs"))?,
    })
}

/// An npy record: one column, unit Pa unless given.
fn decode_npy(
    path: &Path,
    bytes: &[u8],
    p: &Picks,
    warnings: &mut Vec<String>,
) -> Result<Decoded, RecordError> {
    if let Some(c) = p.column.filter(|&c| c != 0) {
        return Err(RecordError::Column {
            path: path.to_path_buf(),
            msg: format!("column {c} requested but an npy record holds one column"),
        });
    }
    if let Some(c) = p.tach_column {
        return Err(RecordError::Column {
            path: path.to_path_buf(),
            msg: format!("tach column {c} requested but an npy record holds one column"),
        });
    }
    Ok(Decoded {
        signal: npy::parse(path, bytes, warnings)?,
        tach_sig: None,
        fs_file: None,
        unit: p.unit_given.unwrap_or(Unit::Pa),
    })
}

/// A csv or text record: f_s from a time column, the unit from the column's name or given.
fn decode_text(
    path: &Path,
    bytes: &[u8],
    p: &Picks,
    warnings: &mut Vec<String>,
) -> Result<Decoded, RecordError> {
    let d = text::parse(
        path,
        bytes,
        &text::TextSpec {
            column: p.column,
            tach_column: p.tach_column,
        },
    )?;
    let mut fs_file = None;
    if let Some(t) = &d.time {
        fs_file = Some((
            validate::fs_from_time_rounded(path, t, d.time_quantum)?,
            "the time_s column",
        ));
    }
    let unit = match (d.signal_name.as_deref(), p.unit_given) {
        (Some("pressure"), None) => {
            return Err(RecordError::Missing {
                path: path.to_path_buf(),
                what: "unit",
                hint: format!(
                    "column \"pressure\" has no unit: pass --unit (Pa, kPa, MPa, bar, psi, …) or add unit to {}",
                    sidecar_name(path)
                ),
            })
        }
        (Some("pressure_pa"), Some(u)) if u != Unit::Pa => {
            warnings.push(format!(
                "{}: column is pressure_pa but the unit given is {u}: using {u}",
                path.display()
            ));
            u
        }
        (_, Some(u)) => u,
        (_, None) => Unit::Pa,
    };
    Ok(Decoded {
        signal: d.signal,
        tach_sig: d.tach,
        fs_file,
        unit,
    })
}

/// A TDMS record: f_s from the channel's wf_increment, the unit from its unit_string.
fn decode_tdms(
    path: &Path,
    bytes: &[u8],
    p: &Picks,
    warnings: &mut Vec<String>,
) -> Result<Decoded, RecordError> {
    let d = tdms::parse(path, bytes, p.signal_pick.as_ref(), p.tach_pick.as_ref())?;
    warnings.extend(d.warnings);
    let fs_file = d.fs.map(|f| (f, "the channel's wf_increment"));
    let from_file = d.unit.as_deref().filter(|u| !u.trim().is_empty());
    let unit = match (p.unit_given, from_file) {
        (Some(u), _) => u,
        (None, Some(u)) => match Unit::parse(u) {
            Ok(u) => u,
            Err(_) => {
                warnings.push(format!(
                    "{}: channel {}: unit_string \"{u}\" is not a unit pulsefit knows: taken as Pa (pass --unit)",
                    path.display(),
                    d.name
                ));
                Unit::Pa
            }
        },
        (None, None) => Unit::Pa,
    };
    Ok(Decoded {
        signal: d.signal,
        tach_sig: d.tach,
        fs_file,
        unit,
    })
}

/// A mat record: f_s from a variable of the file, unit Pa unless given.
fn decode_mat(path: &Path, bytes: &[u8], cap: u64, p: &Picks) -> Result<Decoded, RecordError> {
    let d = mat::parse(
        path,
        bytes,
        cap,
        p.signal_pick.as_ref(),
        p.tach_pick.as_ref(),
    )?;
    let fs_file = d.fs.map(|(f, name)| {
        (
            f,
            match name.as_str() {
                "fs" => "the variable fs",
                "Fs" => "the variable Fs",
                "FS" => "the variable FS",
                "fs_hz" => "the variable fs_hz",
                "sample_rate" => "the variable sample_rate",
                _ => "the variable sampling_rate",
            },
        )
    });
    Ok(Decoded {
        signal: d.signal,
        tach_sig: d.tach,
        fs_file,
        unit: p.unit_given.unwrap_or(Unit::Pa),
    })
}

/// A wav record: f_s from the header; integer samples in a pressure unit need a scale.
fn decode_wav(
    path: &Path,
    bytes: &[u8],
    p: &Picks,
    warnings: &mut Vec<String>,
) -> Result<Decoded, RecordError> {
    let w = wav::parse(path, bytes, p.column, p.tach_column)?;
    warnings.extend(w.warnings.iter().cloned());
    let mut signal = w.signal;
    let unit = p.unit_given.unwrap_or(Unit::Pa);
    let s = match p.scale {
        Some(s) => s,
        None if w.is_float => 1.0,
        None if unit.is_pressure() => {
            return Err(RecordError::Missing {
                path: path.to_path_buf(),
                what: "scale",
                hint: format!(
                    "{}-bit integer wav in {unit}: pass --scale ({unit} at full scale) or add scale to {}",
                    w.bits,
                    sidecar_name(path)
                ),
            })
        }
        None => {
            if unit != Unit::Raw {
                warnings.push(format!(
                    "{}: integer wav without --scale: full scale taken as 1 {unit}",
                    path.display()
                ));
            }
            1.0
        }
    };
    if !(s.is_finite() && s != 0.0) {
        return Err(RecordError::Invalid {
            path: path.to_path_buf(),
            what: "scale",
            msg: format!("{s} (must be finite and non-zero)"),
        });
    }
    if s != 1.0 {
        signal.iter_mut().for_each(|x| *x *= s);
    }
    Ok(Decoded {
        signal,
        tach_sig: w.tach,
        fs_file: Some((w.fs, "the wav header")),
        unit,
    })
}

fn check_write(path: &Path, samples: &[f64], fs: f64) -> Result<(), RecordError> {
    validate::check_finite(path, samples, None)?;
    if !(fs.is_finite() && fs > 0.0) {
        return Err(RecordError::Invalid {
            path: path.to_path_buf(),
            what: "sampling rate",
            msg: format!("{fs} Hz (must be positive)"),
        });
    }
    Ok(())
}

/// Write a record, format by extension (a trailing `.gz` compresses it):
/// `.npy` float32; `.csv` `time_s,pressure_pa` (unit Pa) or `time_s,pressure` (other units);
/// `.wav` mono 32-bit float, values in `unit` (fs must be a whole number of Hz);
/// `.txt`/`.dat` one value per line (fs and unit then belong in the sidecar).
/// `samples` are in `unit`; nothing is converted. No sidecar is written.
pub fn write_record(path: &Path, samples: &[f64], fs: f64, unit: Unit) -> Result<(), RecordError> {
    let (fmt, gz) = format::detect(path)?;
    check_write(path, samples, fs)?;
    let bytes =
        match fmt {
            Format::Npy => npy::encode_f32(samples),
            Format::Csv => text::encode_csv(samples, fs, unit == Unit::Pa),
            Format::Wav => wav::encode_f32(path, samples, fs)?,
            Format::Text => {
                let mut s = String::with_capacity(samples.len() * 24);
                for x in samples {
                    s.push_str(&x.to_string());
                    s.push('\n');
                }
                s.into_bytes()
            }
            // read-only formats: written by their own tools (LabVIEW, MATLAB)
            Format::Tdms | Format::Mat => return Err(RecordError::Invalid {
                path: path.to_path_buf(),
                what: "output format",
                msg: "TDMS and .mat records are read, not written: write .npy, .csv, .wav or .txt"
                    .into(),
            }),
        };
    format::write_bytes(path, bytes, gz)
}

/// Write a float64 `.npy` (`.npy.gz` compresses it).
pub fn write_npy_f64(path: &Path, samples: &[f64]) -> Result<(), RecordError> {
    let (fmt, gz) = format::detect(path)?;
    if fmt != Format::Npy {
        return Err(RecordError::Invalid {
            path: path.to_path_buf(),
            what: "file name",
            msg: "write_npy_f64 writes .npy or .npy.gz".into(),
        });
    }
    validate::check_finite(path, samples, None)?;
    format::write_bytes(path, npy::encode_f64(samples), gz)
}
