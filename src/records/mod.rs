//! Records: the only place that knows file formats. Readers and writers for `.npy`, `.csv`,
//! `.wav`, headerless `.txt`/`.dat` columns, readers for NI `.tdms` and MATLAB `.mat`
//! (any of them `.gz`), the sidecar `.toml`, unit conversion to SI, validation of the
//! samples and the tachometer channel.
//!
//! Loading rules (`load`):
//! - flags (`LoadOptions`) win over the sidecar (`run1.npy` → `run1.toml`); unknown sidecar
//!   keys are warnings in `Record.warnings`, not errors;
//! - unit: flag, else sidecar, else the csv header (`pressure_pa` → Pa; `pressure` needs a
//!   unit, else error), else Pa. Pressure units are converted to Pa, others are kept;
//! - f_s: flag, else what the file gives (`time_s` column, wav header), else the sidecar;
//!   none → error naming the missing value;
//! - tdms, mat: the signal channel (variable) by name or index (`--channel`, sidecar
//!   `channel`; the only one when there is one), the tachometer by `--tach-channel`; f_s
//!   from the channel's `wf_increment` (TDMS) or a scalar variable `fs` (mat); TDMS's
//!   `unit_string` gives the unit when none is given and it is one `Unit` knows;
//! - wav: float samples are taken as they are; integer samples are normalised to full
//!   scale 1.0 and multiplied by `scale` (in the record's unit), which is required when the
//!   unit is a pressure unit (error otherwise); for other units it defaults to 1;
//! - every failure is a `RecordError` whose `Display` is one line starting with the file.
//!
//! Files: `error.rs` (errors), `units.rs` (`Unit`), `format.rs` (extension, gzip),
//! `npy.rs`, `text.rs`, `wav.rs`, `tdms/`, `mat.rs` (formats), `sidecar.rs`, `validate.rs`, `tach.rs`,
//! `load.rs` (`load`, writers).

mod error;
mod format;
mod load;
mod mat;
mod npy;
mod sidecar;
mod tach;
mod tdms;
mod text;
mod units;
mod validate;
mod wav;

pub use error::RecordError;
pub use format::{
    decompress, detect as detect_format, max_input_bytes, temp_path, write_atomic, Format,
    DEFAULT_MAX_INPUT_BYTES, MAX_INPUT_ENV,
};
pub use load::{load, load_bytes, write_npy_f64, write_record, LoadOptions};
pub use sidecar::{
    parse_sidecar, read_sidecar, read_sidecar_with_warnings, sidecar_name, sidecar_path,
    write_sidecar,
};
pub use tach::{rising_edges, tach_levels, tach_speed};
pub use units::PA_PER_PSI;
pub use validate::{
    check_finite, check_fs, check_len, check_metadata, clipping_warnings, fs_from_time,
    fs_from_time_rounded, CLIP_FRACTION, CLIP_MIN_COUNT, CLIP_RUN, MAX_FS_HZ, MAX_RPM, MAX_SAMPLES,
    MAX_TACH_PPR, MAX_TEETH, MIN_TEETH, TIME_TOL,
};

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Unit of a record's samples. Pressure units are converted to Pa on load; the others are
/// kept as they are and carried to the outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unit {
    Pa,
    KPa,
    MPa,
    Bar,
    Psi,
    Raw,
    V,
    G,
    MPerS2,
}

/// The true parameters a synthetic or simulated record was made with (sidecar `[truth]`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Truth {
    /// Effects of the generating model, in MODEL.md spelling.
    #[serde(default)]
    pub model: Vec<String>,
    #[serde(default)]
    pub nl: Option<usize>,
    #[serde(default)]
    pub m: Option<usize>,
    /// Noise standard deviation, Pa.
    #[serde(default)]
    pub noise_pa: Option<f64>,
    #[serde(default)]
    pub seed: Option<u64>,
    /// Parameter values by MODEL.md name (SI).
    #[serde(default)]
    pub params: BTreeMap<String, f64>,
    /// Anything else the generator wants to keep (physical truth of the simulator, …).
    #[serde(default)]
    pub extra: BTreeMap<String, toml::Value>,
}

/// Sidecar metadata (`run1.npy` → `run1.toml`). Flags win over the sidecar.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Sidecar {
    pub fs: Option<f64>,
    pub rpm: Option<f64>,
    pub teeth: Option<u32>,
    pub unit: Option<String>,
    pub column: Option<usize>,
    pub tach_column: Option<usize>,
    /// TDMS/mat: the signal channel (variable), by name or 0-based index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    /// TDMS/mat: the tachometer channel (variable), by name or 0-based index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tach_channel: Option<String>,
    pub tach_ppr: Option<u32>,
    pub scale: Option<f64>,
    /// Sensor range (in the record's unit), for the clipping check.
    pub range_min: Option<f64>,
    pub range_max: Option<f64>,
    pub truth: Option<Truth>,
}

/// Shaft speed measured from a tachometer channel.
#[derive(Debug, Clone, PartialEq)]
pub struct TachSpeed {
    /// Mean shaft frequency over the record, Hz.
    pub f_r: f64,
    /// Linear drift of the shaft frequency, Hz/s (least squares over per-revolution speeds).
    pub drift_hz_per_s: f64,
    /// Times (s) of the revolution starts (every `ppr`-th rising edge).
    pub rev_times: Vec<f64>,
    /// Per-revolution speeds, Hz.
    pub rev_speeds: Vec<f64>,
}

/// A loaded record: samples in SI (Pa) for pressure units, else in `unit`.
#[derive(Debug, Clone)]
pub struct Record {
    pub path: PathBuf,
    pub samples: Vec<f64>,
    pub fs: f64,
    pub unit: Unit,
    /// Nominal speed, rev/min (a hint: the engine refines it).
    pub rpm: Option<f64>,
    pub teeth: Option<u32>,
    pub tach: Option<TachSpeed>,
    pub truth: Option<Truth>,
    /// Non-fatal findings (clipping, …), also printed on stderr by the CLI.
    pub warnings: Vec<String>,
    /// The nameplate read from the samples (`app::fill_nameplate`) when the speed or the
    /// tooth count was not given; None when everything was given. Fit and diagnosis JSONs
    /// carry it as `nameplate`.
    pub nameplate: Option<crate::spectrum::NameplateReport>,
}
