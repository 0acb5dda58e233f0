//! App: the workflows the CLI runs (load → model → fit → outputs), kept in the library so
//! that the binary is only argument parsing and printing, and tests can drive them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};

use crate::fit::driver::{fit_samples, FitOptions, FitOutcome, FitResult};
use crate::model::{Model, ModelConfig};
use crate::records::{self, LoadOptions, Record, RecordError, Sidecar, Truth, Unit};
use crate::synth::{self, Preset};

/// A refusal of what the user gave (a value, a file, a combination of flags): the CLI exits
/// with 2 and prints the message; any other error is an internal failure (exit 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// An `InputError` as an `anyhow::Error`.
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    InputError(msg.into()).into()
}

/// Whether an error is a refusal of the input (exit 2) rather than an internal failure:
/// an `InputError` or a `RecordError` anywhere in its chain, except a failed write.
pub fn is_input_error(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.is::<InputError>()
            || c.downcast_ref::<RecordError>().is_some_and(|r| {
                !matches!(r, RecordError::Io { op, .. } if *op != "read" && *op != "read sidecar")
            })
    })
}

/// Highest order accepted for `--nl`, `--m` and `--m-high` (each order adds parameters).
pub const MAX_ORDER: usize = 64;
/// A fit needs at least this many samples per free parameter.
pub const MIN_SAMPLES_PER_PARAM: usize = 4;
/// A record must cover at least this many shaft revolutions at the nominal speed.
pub const MIN_REVOLUTIONS: f64 = 2.0;
/// Most grid cells (`--vary` counts multiplied).
pub const MAX_GRID_CELLS: usize = 10_000_000;
/// Most points of a sensitivity profile.
pub const MAX_PROFILE_POINTS: usize = 1001;
/// Most grid axes.
pub const MAX_GRID_AXES: usize = 8;

/// Model orders chosen on the command line.
#[derive(Debug, Clone, Copy)]
pub struct Orders {
    pub nl: usize,
    pub m: usize,
    pub m_high: usize,
}

impl Default for Orders {
    fn default() -> Self {
        Orders {
            nl: 6,
            m: 6,
            m_high: 10,
        }
    }
}

/// The orders a record can carry: each of `--nl`, `--m`, `--m-high` in 1..=`MAX_ORDER`
/// (refused otherwise); then, with the nominal speed f_r and the tooth count z known,
/// rotation harmonics n f_r and mesh orders m z f_r (with their first sidebands, + f_r) at or
/// above Nyquist (f_s/2) are dropped with a warning. A shaft line or mesh fundamental at or
/// above Nyquist is refused: the record cannot show it.
pub fn effective_orders(rec: &Record, o: Orders) -> Result<(Orders, Vec<String>)> {
    let name = rec.path.display();
    for (flag, v) in [("--nl", o.nl), ("--m", o.m), ("--m-high", o.m_high)] {
        if v == 0 || v > MAX_ORDER {
            return Err(bad_input(format!(
                "{flag} {v}: orders must be 1 to {MAX_ORDER}"
            )));
        }
    }
    let mut warnings = Vec::new();
    let Ok((f_r, _)) = speed_hint(rec) else {
        return Ok((o, warnings));
    };
    let nyq = rec.fs / 2.0;
    if !(f_r.is_finite() && f_r > 0.0) || f_r >= nyq {
        return Err(bad_input(format!(
            "{name}: shaft frequency f_r = {} Hz is not below Nyquist (f_s/2 = {} Hz)",
            num(f_r),
            num(nyq)
        )));
    }
    let below =
        |step: f64, margin: f64| (((nyq - margin) / step).ceil() as usize).saturating_sub(1);
    let mut out = o;
    let nl_max = below(f_r, 0.0).max(1);
    if o.nl > nl_max {
        warnings.push(format!(
            "{name}: rotation harmonics above Nyquist ({nyq} Hz) dropped: NL {} -> {nl_max}",
            o.nl
        ));
        out.nl = nl_max;
    }
    if let Some(z) = rec.teeth {
        let f_z = z as f64 * f_r;
        if f_z + f_r >= nyq {
            return Err(bad_input(format!(
                "{name}: mesh line z f_r = {z} x {f_r:.4} Hz = {f_z:.2} Hz (and its sideband at +f_r) is not below Nyquist (f_s/2 = {} Hz): check --fs, --rpm and --teeth",
                num(nyq)
            )));
        }
        let m_max = below(f_z, f_r).max(1);
        if o.m > m_max {
            warnings.push(format!(
                "{name}: mesh orders above Nyquist ({nyq} Hz) dropped: M {} -> {m_max}",
                o.m
            ));
            out.m = m_max;
        }
        // mesh_high is reported only when that effect is in the model: no warning here
        out.m_high = o.m_high.min(m_max);
    }
    Ok((out, warnings))
}

/// A number for a message: plain in the usual range, else in exponent form (1e-300, not 300
/// zeros).
fn num(v: f64) -> String {
    if v == 0.0 || (1e-4..1e9).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// The checks every command makes on a loaded record before any work: not constant, long
/// enough for a few revolutions at the nominal speed, orders within Nyquist (see
/// [`effective_orders`]; its warnings are added to `rec.warnings`). Returns the orders used.
pub fn check_record(rec: &mut Record, o: Orders) -> Result<Orders> {
    let (eff, w) = validate_record(rec, o)?;
    for w in w {
        if !rec.warnings.contains(&w) {
            rec.warnings.push(w);
        }
    }
    Ok(eff)
}

/// [`check_record`] without touching the record: the orders and the warnings.
pub fn validate_record(rec: &Record, o: Orders) -> Result<(Orders, Vec<String>)> {
    validate_samples(rec, &rec.samples, o)
}

/// [`validate_record`] of the samples `y` with `rec`'s metadata.
pub fn validate_samples(rec: &Record, y: &[f64], o: Orders) -> Result<(Orders, Vec<String>)> {
    let name = rec.path.display().to_string();
    let (lo, hi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if lo == hi {
        return Err(bad_input(format!(
            "{name}: all {} samples equal {lo} {}: a constant record has nothing to fit",
            y.len(),
            rec.unit.label()
        )));
    }
    if let Ok((f_r, _)) = speed_hint(rec) {
        let revs = y.len() as f64 / rec.fs * f_r;
        if revs < MIN_REVOLUTIONS {
            return Err(bad_input(format!(
                "{name}: {} samples at {} Hz cover {revs:.3} revolutions at f_r = {f_r:.4} Hz: need at least {MIN_REVOLUTIONS}",
                y.len(),
                rec.fs
            )));
        }
    }
    effective_orders(rec, o)
}

/// Enough samples for the model's free parameters (`MIN_SAMPLES_PER_PARAM` each).
pub fn check_samples_for(rec: &Record, model: &Model, held: &[&str]) -> Result<()> {
    check_n_samples(rec, rec.samples.len(), model, held)
}

/// [`check_samples_for`] with the sample count given (samples passed apart from `rec`).
pub fn check_n_samples(rec: &Record, n: usize, model: &Model, held: &[&str]) -> Result<()> {
    let free = model
        .params
        .specs
        .iter()
        .filter(|s| !s.fixed && !held.contains(&s.name.as_str()))
        .count();
    let need = free.saturating_mul(MIN_SAMPLES_PER_PARAM);
    if n < need {
        return Err(bad_input(format!(
            "{}: {} samples for {free} free parameters: need at least {need} ({MIN_SAMPLES_PER_PARAM} per parameter); use a longer record or a smaller model",
            rec.path.display(),
            n
        )));
    }
    Ok(())
}

/// The record's tooth count, or an error naming the missing value.
pub fn teeth_of(rec: &Record) -> Result<u32> {
    rec.teeth.ok_or_else(|| {
        bad_input(format!(
            "{}: tooth count unknown: pass --teeth or add teeth to {}",
            rec.path.display(),
            records::sidecar_name(&rec.path)
        ))
    })
}

/// Speed hint (Hz) and whether it is a measurement (tachometer).
pub fn speed_hint(rec: &Record) -> Result<(f64, bool)> {
    if let Some(t) = &rec.tach {
        return Ok((t.f_r, true));
    }
    match rec.rpm {
        Some(r) if r > 0.0 => Ok((r / 60.0, false)),
        _ => Err(bad_input(format!("{}: shaft speed unknown: pass --rpm or add rpm to {} (or give a tachometer with --tach-column)", rec.path.display(), records::sidecar_name(&rec.path)))),
    }
}

/// Build a model from a spec (comma list of effects; a model file when the spec is a path).
pub fn build_model(spec: &str, cfg: ModelConfig) -> Result<Model> {
    crate::model::spec::parse_spec(spec, &cfg)
        .map_err(|e| bad_input(format!("model '{spec}': {e}")))
}

/// The model configuration for a record: its tooth count and the orders of
/// [`effective_orders`] (those above Nyquist dropped).
pub fn config_for(rec: &Record, o: Orders) -> Result<ModelConfig> {
    let (o, _) = effective_orders(rec, o)?;
    Ok(ModelConfig {
        nl: o.nl,
        m: o.m,
        teeth: teeth_of(rec)?,
        m_high: o.m_high.max(o.m),
    })
}

/// Read a fit JSON (one object, or the first of an array).
/// Largest fit JSON read (`--from`, `--reference`), bytes.
pub const MAX_FIT_JSON_BYTES: u64 = 64 << 20;

/// Read a fit JSON (one object, or the first fitted one of an array: entries of records that
/// failed carry an `error` and are skipped). Refused: not a fit, or a non-finite rel_error.
pub fn read_fit_json(path: &Path) -> Result<FitResult> {
    let name = path.display();
    let meta =
        std::fs::metadata(path).map_err(|e| bad_input(format!("{name}: cannot read: {e}")))?;
    if meta.len() > MAX_FIT_JSON_BYTES {
        return Err(bad_input(format!(
            "{name}: fit JSON of {} bytes, above the limit of {MAX_FIT_JSON_BYTES} bytes",
            meta.len()
        )));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{name}: cannot read: {e}")))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| bad_input(format!("{name}: not a fit JSON: {e}")))?;
    let v = match v {
        serde_json::Value::Array(a) => a
            .into_iter()
            .find(|e| e.get("error").is_none())
            .ok_or_else(|| bad_input(format!("{name}: no fitted record in this JSON array")))?,
        v => v,
    };
    let r: FitResult =
        serde_json::from_value(v).map_err(|e| bad_input(format!("{name}: not a fit JSON: {e}")))?;
    if let Some((k, v)) = r.params.iter().find(|(_, v)| !v.is_finite()) {
        return Err(bad_input(format!(
            "{name}: parameter {k} = {v} is not finite"
        )));
    }
    Ok(r)
}

/// Everything a fit of one record needs besides the record.
#[derive(Debug, Clone, Default)]
pub struct FitRequest {
    pub spec: String,
    pub orders: Orders,
    pub reference: Option<FitResult>,
    pub from: Option<FitResult>,
    pub hold: BTreeMap<String, f64>,
    pub progress: bool,
    /// Backend of the fit's batch screen (`fit --backend`); None: no screen.
    pub screen: Option<crate::batch::SharedBatch>,
}

/// Fit one record.
pub fn fit_record(rec: &Record, req: &FitRequest) -> Result<(Model, FitOutcome)> {
    fit_record_samples(rec, &rec.samples, req)
}

/// Fit the samples `y` with `rec`'s metadata (fs, speed hint, teeth, unit, name, warnings;
/// `rec.samples` is not read): the Python binding passes numpy's buffer without a copy.
pub fn fit_record_samples(
    rec: &Record,
    y: &[f64],
    req: &FitRequest,
) -> Result<(Model, FitOutcome)> {
    validate_samples(rec, y, req.orders)?;
    let cfg = config_for(rec, req.orders)?;
    let mut model = build_model(&req.spec, cfg)?;
    if model.has("clearance_gain")
        && req.reference.is_none()
        && !req.hold.keys().any(|k| k.starts_with("a_h"))
    {
        return Err(bad_input(format!(
            "{}: clearance_gain needs --reference HEALTHY_FIT.json (only g_d·A_mH is observable)",
            rec.path.display()
        )));
    }
    // held parameters do not count against the samples
    let held: Vec<&str> = req.hold.keys().map(String::as_str).collect();
    check_n_samples(rec, y.len(), &model, &held)?;
    let (hint, tach) = speed_hint(rec)?;
    let opts = FitOptions {
        f_r_hint: hint,
        tach,
        reference: req.reference.as_ref().map(|r| r.params.clone()),
        hold: req.hold.clone(),
        from: req.from.as_ref().map(|r| r.params.clone()),
        progress: req.progress,
        screen: req.screen.clone(),
        ..Default::default()
    };
    let mut out = fit_samples(&mut model, y, rec.fs, &opts);
    out.result.record = rec
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.result.unit = rec.unit.label().to_string();
    out.result.warnings.extend(rec.warnings.iter().cloned());
    if let Some(w) = fallback_warning(&out.result.backend) {
        out.result.warnings.push(w);
    }
    Ok((model, out))
}

/// The warning a batch backend's name carries after a GPU failure finished on the CPU (the
/// name then reads "…, fell back to cpu after: WHY"), for the JSON `warnings`.
pub fn fallback_warning(backend: &str) -> Option<String> {
    backend
        .split_once("fell back to cpu after: ")
        .map(|(_, why)| {
            format!("GPU path failed ({why}); the batch evaluation finished on the CPU")
        })
}

/// Options of `synth`.
#[derive(Debug, Clone)]
pub struct SynthRequest {
    pub preset: Preset,
    pub out: PathBuf,
    pub seed: u64,
    pub duration: f64,
    pub fs: f64,
    pub rpm: f64,
    pub teeth: u32,
    pub noise: f64,
    pub orders: Orders,
}

/// Draw a record from Eq. 12 and write it with its sidecar (true parameters in `[truth]`).
pub fn synth_record(r: &SynthRequest) -> Result<usize> {
    let n = check_synth_size("synth", r.duration, r.fs)?;
    if !(r.noise.is_finite() && r.noise >= 0.0) {
        return Err(bad_input(format!(
            "synth: --noise {} Pa must be finite and ≥ 0",
            r.noise
        )));
    }
    records::check_metadata(Path::new(""), Some(r.rpm), Some(r.teeth), None)
        .map_err(|e| bad_input(format!("synth: {}", e.to_string().trim_start_matches(": "))))?;
    for (flag, v) in [
        ("--nl", r.orders.nl),
        ("--m", r.orders.m),
        ("--m-high", r.orders.m_high),
    ] {
        if v == 0 || v > MAX_ORDER {
            return Err(bad_input(format!(
                "synth: {flag} {v}: orders must be 1 to {MAX_ORDER}"
            )));
        }
    }
    let f_r = r.rpm / 60.0;
    let cfg = ModelConfig {
        nl: r.orders.nl,
        m: r.orders.m,
        teeth: r.teeth,
        m_high: r.orders.m_high.max(r.orders.m),
    };
    let (model, mut x) = synth::preset_model(r.preset, f_r, cfg.clone())?;
    let top = cfg.m as f64 * cfg.teeth as f64 * f_r;
    if top + 3.0 * f_r >= r.fs / 2.0 {
        return Err(bad_input(format!("synth: mesh order {} at {top:.0} Hz is above Nyquist ({:.0} Hz): raise --fs or lower --m", cfg.m, r.fs / 2.0)));
    }
    if cfg.nl as f64 * f_r >= r.fs / 2.0 {
        return Err(bad_input(format!("synth: rotation harmonic {} at {:.0} Hz is above Nyquist ({:.0} Hz): raise --fs or lower --nl", cfg.nl, cfg.nl as f64 * f_r, r.fs / 2.0)));
    }
    let y = synth::synthesize(&model, &x, r.fs, n, r.noise, r.seed);
    records::write_record(&r.out, &y, r.fs, Unit::Pa)?;
    model.canonicalize(&mut x);
    let truth = Truth {
        model: model.effect_names(),
        nl: Some(cfg.nl),
        m: Some(cfg.m),
        noise_pa: Some(r.noise),
        seed: Some(r.seed),
        params: model.params.to_public_map(&x),
        extra: BTreeMap::from([(
            "preset".to_string(),
            toml::Value::String(r.preset.name().into()),
        )]),
    };
    let sc = Sidecar {
        fs: Some(r.fs),
        rpm: Some(r.rpm),
        teeth: Some(r.teeth),
        unit: Some("Pa".into()),
        truth: Some(truth),
        ..Default::default()
    };
    records::write_sidecar(&r.out, &sc)?;
    Ok(n)
}

/// Samples of a generated record of `duration` s at `fs` Hz: both finite and positive, fs
/// at most `MAX_FS_HZ`, the count at most `records::MAX_SAMPLES` (checked before anything
/// is allocated).
pub fn check_synth_size(cmd: &str, duration: f64, fs: f64) -> Result<usize> {
    if !(duration.is_finite() && duration > 0.0) {
        return Err(bad_input(format!(
            "{cmd}: --duration {duration} s must be positive and finite"
        )));
    }
    if !(fs.is_finite() && fs > 0.0 && fs <= records::MAX_FS_HZ) {
        return Err(bad_input(format!(
            "{cmd}: --fs {fs} Hz must be positive and at most {:e} Hz",
            records::MAX_FS_HZ
        )));
    }
    let n = (duration * fs).round();
    if n > records::MAX_SAMPLES as f64 {
        return Err(bad_input(format!(
            "{cmd}: --duration {duration} s at {fs} Hz is {n:e} samples, above the limit of {} samples ({:.0} s at this rate)",
            records::MAX_SAMPLES,
            records::MAX_SAMPLES as f64 / fs
        )));
    }
    if n < 2.0 {
        return Err(bad_input(format!(
            "{cmd}: --duration {duration} s at {fs} Hz gives {n} samples: need at least 2"
        )));
    }
    Ok(n as usize)
}

/// Write a whole file through a temporary file and a rename (nothing partial is ever seen
/// under `path`; on failure the old file stays).
pub fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    records::write_atomic(path, data).map_err(|e| anyhow!("{}: cannot write: {e}", path.display()))
}

/// The canonical form of a path that may not exist yet (its directory canonicalized, the
/// name kept), for comparing outputs with inputs.
fn canonical(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    };
    match (abs.parent(), abs.file_name()) {
        (Some(d), Some(n)) => d.canonicalize().map(|d| d.join(n)).unwrap_or(abs.clone()),
        _ => abs,
    }
}

/// Refuse an output that is one of the inputs (or another output): `inputs` and `outputs`
/// are (what, path) pairs, e.g. ("the record", r.npy), ("--json", out.json). Paths are
/// compared canonicalized (links, `..`, relative and absolute spellings). A record's sidecar
/// is an input too: pass it (see [`record_inputs`]).
pub fn check_outputs(inputs: &[(String, PathBuf)], outputs: &[(String, PathBuf)]) -> Result<()> {
    let ins: Vec<(&String, PathBuf)> = inputs.iter().map(|(w, p)| (w, canonical(p))).collect();
    let mut seen: Vec<(&String, PathBuf)> = Vec::new();
    for (flag, p) in outputs {
        let c = canonical(p);
        if c.is_dir() {
            return Err(bad_input(format!(
                "{flag} {}: is a directory, expected a file",
                p.display()
            )));
        }
        if let Some((what, _)) = ins.iter().find(|(_, q)| *q == c) {
            return Err(bad_input(format!(
                "{flag} {}: is also an input ({what}): refusing to overwrite it",
                p.display()
            )));
        }
        if let Some((other, _)) = seen.iter().find(|(_, q)| *q == c) {
            return Err(bad_input(format!(
                "{flag} {}: is also the output of {other}: refusing to write it twice",
                p.display()
            )));
        }
        seen.push((flag, c));
    }
    Ok(())
}

/// A record and its sidecar as inputs for [`check_outputs`].
pub fn record_inputs(rec: &Path) -> Vec<(String, PathBuf)> {
    vec![
        (format!("the record {}", rec.display()), rec.to_path_buf()),
        (
            format!("the sidecar of {}", rec.display()),
            records::sidecar_path(rec),
        ),
    ]
}

/// A record's name without its extensions (`run1.npy.gz` → `run1`), for default outputs.
pub fn record_stem(rec: &Path) -> String {
    let side = records::sidecar_path(rec);
    side.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "record".into())
}

/// Where a default output goes: next to `--json` when given, else in the current directory
/// (never silently into the data directory), named `STEM.SUFFIX`.
pub fn default_output(rec: &Path, json: Option<&Path>, suffix: &str) -> PathBuf {
    let name = format!("{}.{suffix}", record_stem(rec));
    match json.and_then(|j| j.parent()) {
        Some(d) if !d.as_os_str().is_empty() => d.join(name),
        _ => PathBuf::from(name),
    }
}

/// A plot path must end in .svg or .png (checked before the work that draws it).
pub fn check_plot_path(flag: &str, p: &Path) -> Result<()> {
    match crate::plotting::extension(p).as_str() {
        "svg" | "png" => Ok(()),
        _ => Err(bad_input(format!(
            "{flag} {}: a plot must be .svg or .png",
            p.display()
        ))),
    }
}

/// Parse `--time-range START:END` (seconds, 0 ≤ START < END, finite).
pub fn parse_time_range(s: &str) -> Result<(f64, f64)> {
    let bad = || {
        bad_input(format!(
            "--time-range '{s}': expected START:END in seconds (0 ≤ START < END)"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && b > a && a >= 0.0) {
        return Err(bad());
    }
    Ok((a, b))
}

/// Check `--vary` axes against a model before any work: known, free, each once, at most
/// `MAX_GRID_AXES`, and the cell count (checked product) at most `MAX_GRID_CELLS`.
pub fn check_axes(axes: &[crate::grid::Axis], model: Option<&Model>) -> Result<usize> {
    if axes.is_empty() {
        return Err(bad_input("grid: give at least one --vary NAME=LO:HI:COUNT"));
    }
    if axes.len() > MAX_GRID_AXES {
        return Err(bad_input(format!(
            "grid: {} axes, at most {MAX_GRID_AXES}",
            axes.len()
        )));
    }
    let mut total: usize = 1;
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.name == a.name) {
            return Err(bad_input(format!(
                "--vary {}: the same parameter is given twice",
                a.name
            )));
        }
        if let Some(m) = model {
            match m.params.index(&a.name) {
                None => {
                    return Err(bad_input(format!(
                        "--vary {}: not a parameter of this model ({})",
                        a.name,
                        m.params
                            .specs
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )))
                }
                Some(k) if m.params.specs[k].fixed => {
                    return Err(bad_input(format!(
                        "--vary {}: this parameter is held in this model",
                        a.name
                    )))
                }
                _ => {}
            }
        }
        total =
            total
                .checked_mul(a.count)
                .filter(|&t| t <= MAX_GRID_CELLS)
                .ok_or_else(|| {
                    bad_input(format!(
                "grid: {} cells, above the limit of {MAX_GRID_CELLS}: lower the --vary counts",
                axes.iter().map(|a| a.count.to_string()).collect::<Vec<_>>().join(" x ")
            ))
                })?;
    }
    Ok(total)
}

/// Check `sensitivity --span` (relative half-width, in (0, 1]) and `--points` (3 to
/// `MAX_PROFILE_POINTS`).
pub fn check_profile(span: f64, points: usize) -> Result<()> {
    if !(span.is_finite() && span > 0.0 && span <= 1.0) {
        return Err(bad_input(format!(
            "--span {span}: the relative half-width must be in (0, 1]"
        )));
    }
    if !(3..=MAX_PROFILE_POINTS).contains(&points) {
        return Err(bad_input(format!(
            "--points {points}: must be 3 to {MAX_PROFILE_POINTS}"
        )));
    }
    Ok(())
}

/// Load a record (thin wrapper so the CLI has one entry point).
pub fn load_record(path: &Path, opts: &LoadOptions) -> Result<Record> {
    Ok(records::load(path, opts)?)
}

/// Format a value in the unit users expect: pressures in kPa, others as they are.
pub fn fmt_value(unit: &str, v: f64) -> String {
    match unit {
        "Pa" if v.abs() >= 1e5 => format!("{:.4} MPa", v / 1e6),
        "Pa" => format!("{:.4} kPa", v / 1e3),
        "Pa/Hz^2" => format!("{:.4} kPa/Hz²", v / 1e3),
        "rad" => format!("{v:.5} rad"),
        "Hz" => format!("{v:.6} Hz"),
        "Hz^2" => format!("{v:.6} Hz²"),
        _ => format!("{v:.6} {unit}"),
    }
}

/// One row per record: the summary table of a multi-record fit. Records that failed get a
/// row with their name and the cause in the last column, `error` (empty for fitted ones).
pub fn write_summary_csv(
    path: &Path,
    fits: &[FitResult],
    failed: &[(String, String)],
) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for f in fits {
        for k in f.params.keys() {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head = vec![
        "record".to_string(),
        "model".into(),
        "n_samples".into(),
        "fs".into(),
        "j".into(),
        "rel_error".into(),
        "bic".into(),
        "converged".into(),
        "screened".into(),
        "backend".into(),
    ];
    head.extend(names.iter().cloned());
    head.push("error".into());
    let width = head.len();
    w.write_record(&head)?;
    for f in fits {
        let mut row = vec![
            f.record.clone(),
            f.model.join("+"),
            f.n_samples.to_string(),
            f.fs.to_string(),
            f.j.to_string(),
            f.rel_error.to_string(),
            f.bic.to_string(),
            f.converged.to_string(),
            f.screened.to_string(),
            f.backend.clone(),
        ];
        row.extend(
            names
                .iter()
                .map(|k| f.params.get(k).map(|v| v.to_string()).unwrap_or_default()),
        );
        row.push(String::new());
        w.write_record(&row)?;
    }
    for (record, err) in failed {
        let mut row = vec![String::new(); width];
        row[0] = record.clone();
        row[width - 1] = err.clone();
        w.write_record(&row)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    write_file(path, &bytes)
}

/// Options of `grid`.
pub struct GridRequest {
    pub fit: FitRequest,
    pub axes: Vec<crate::grid::Axis>,
    pub refine: usize,
    pub backend: crate::batch::BackendKind,
    pub csv: PathBuf,
    pub plot: PathBuf,
}

/// Outcome of `grid`: the INTERFACE.md JSON and a human summary.
pub struct GridOutcome {
    pub json: serde_json::Value,
    pub summary: Vec<String>,
}

/// Grid search on one record: start fit (or --from), batch evaluation of the grid, LM
/// refinement of the best cells, CSV + picture of the error surface.
pub fn grid_record(rec: &Record, req: &GridRequest) -> Result<GridOutcome> {
    use crate::batch::select_backend;
    let t0 = std::time::Instant::now();
    validate_record(rec, req.fit.orders)?;
    check_axes(&req.axes, None)?;
    let cfg = config_for(rec, req.fit.orders)?;
    // Starting point: a previous fit, or a fit now.
    let (model, base) = match &req.fit.from {
        Some(prev) => {
            let mut model = build_model(&req.fit.spec, cfg)?;
            let mut x = model.defaults();
            let (hint, _) =
                speed_hint(rec).unwrap_or((prev.params.get("f_r").copied().unwrap_or(17.5), true));
            crate::fit::start::start_values(&model, &rec.samples, rec.fs, hint, true, &mut x);
            model.params.set_from_public(&mut x, &prev.params);
            if let Some(r) = &req.fit.reference {
                for (k, v) in &r.params {
                    if let (true, Some(i)) = (k.starts_with("a_h"), model.params.index(k)) {
                        model.params.specs[i].fixed = true;
                        x[i] = *v;
                    }
                }
            }
            (model, x)
        }
        None => {
            eprintln!(
                "grid: no --from given: fitting {} first",
                rec.path.display()
            );
            let (model, out) = fit_record(rec, &req.fit)?;
            (model, out.x)
        }
    };
    let total = check_axes(&req.axes, Some(&model))?;
    let (mut backend, why) = select_backend(req.backend).map_err(|e| anyhow!("{e}"))?;
    eprintln!("grid: {why}");
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "grid: {bar:40} {pos}/{len} candidates, {per_sec}, eta {eta}",
        )
        .unwrap(),
    );
    let g = crate::grid::evaluate_grid(
        &model,
        &rec.samples,
        rec.fs,
        &base,
        &req.axes,
        backend.as_mut(),
        req.refine.max(1),
        &|d, _| bar.set_position(d as u64),
    )?;
    bar.finish_and_clear();
    // both files whole or not at all: written to temporary names, renamed at the end
    let (csv_tmp, plot_tmp) = (records::temp_path(&req.csv), records::temp_path(&req.plot));
    let files = (|| -> Result<()> {
        crate::grid::write_csv(&csv_tmp, &g)?;
        let truth: Option<Vec<f64>> = rec.truth.as_ref().and_then(|t| {
            req.axes
                .iter()
                .map(|a| t.params.get(&a.name).copied())
                .collect()
        });
        crate::report::grid::plot(&plot_tmp, &g, truth.as_deref(), &model)?;
        std::fs::rename(&csv_tmp, &req.csv)
            .map_err(|e| anyhow!("{}: cannot write: {e}", req.csv.display()))?;
        std::fs::rename(&plot_tmp, &req.plot)
            .map_err(|e| anyhow!("{}: cannot write: {e}", req.plot.display()))?;
        Ok(())
    })();
    if files.is_err() {
        let _ = std::fs::remove_file(&csv_tmp);
        let _ = std::fs::remove_file(&plot_tmp);
    }
    files?;
    let truth: Option<Vec<f64>> = rec.truth.as_ref().and_then(|t| {
        req.axes
            .iter()
            .map(|a| t.params.get(&a.name).copied())
            .collect()
    });
    // Refinement of the K best cells (multi-start LM, rayon).
    let (mut xr, jr, se, all) = crate::grid::refine(&model, &rec.samples, rec.fs, &g.best_x);
    model.canonicalize(&mut xr);
    let mut warnings = rec.warnings.clone();
    warnings.extend(fallback_warning(&backend.name()));
    let refined = FitResult {
        record: record_name(rec),
        backend: backend.name(),
        unit: rec.unit.label().into(),
        seconds: t0.elapsed().as_secs_f64(),
        start: format!("best {} grid cells", g.best_x.len()),
        warnings,
        ..FitResult::from_model(&model, &xr, &se, &rec.samples, rec.fs, jr)
    };
    let best_vals = &g.values[g.best_index];
    let mut best_params = model.params.to_public_map(&g.best_x[0]);
    best_params.retain(|k, _| req.axes.iter().any(|a| &a.name == k));
    let rate = total as f64 * rec.samples.len() as f64 / g.seconds_eval;
    let mut summary = vec![format!(
        "grid: {total} candidates × {} samples in {:.2} s on {} ({:.3e} candidate-samples/s)",
        rec.samples.len(),
        g.seconds_eval,
        g.adapter,
        rate
    )];
    let cell: Vec<String> = req
        .axes
        .iter()
        .zip(best_vals)
        .map(|(a, v)| format!("{} = {v:.6}", a.name))
        .collect();
    summary.push(format!(
        "best cell: {} (rel error {:.4e})",
        cell.join(", "),
        g.rel_error[g.best_index]
    ));
    let mut line = Vec::new();
    for a in &req.axes {
        let v = refined.params[&a.name];
        let e = refined.stderr.get(&a.name).copied().unwrap_or(f64::NAN);
        let t = truth
            .as_ref()
            .map(|t| {
                format!(
                    " (truth {:.6})",
                    t[req.axes.iter().position(|b| b.name == a.name).unwrap()]
                )
            })
            .unwrap_or_default();
        line.push(format!("{} = {v:.6} ± {e:.2e}{t}", a.name));
    }
    summary.push(format!(
        "refined ({} starts, best rel error {:.4e}): {}",
        all.len(),
        refined.rel_error,
        line.join(", ")
    ));
    summary.push(format!(
        "surface: {} and {}",
        req.csv.display(),
        req.plot.display()
    ));
    let mut json = serde_json::to_value(&refined)?;
    json["candidates"] = serde_json::json!(total);
    json["best"] = serde_json::json!({ "params": best_params, "j": g.j[g.best_index], "rel_error": g.rel_error[g.best_index] });
    json["refined"] = serde_json::to_value(&refined)?;
    json["seconds"] = serde_json::json!(t0.elapsed().as_secs_f64());
    json["seconds_eval"] = serde_json::json!(g.seconds_eval);
    json["adapter"] = serde_json::json!(g.adapter);
    json["axes"] = serde_json::to_value(&g.axes)?;
    json["surface_csv"] = serde_json::json!(req.csv.display().to_string());
    Ok(GridOutcome { json, summary })
}

/// Expand directories into the record files they hold (sorted); files pass through.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    records::detect_format(f).is_ok() && !f.to_string_lossy().ends_with(".toml")
                })
                .collect();
            v.sort();
            if v.is_empty() {
                return Err(bad_input(format!(
                    "{}: no records in this directory",
                    p.display()
                )));
            }
            out.extend(v);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// Sensitivity study of one record around its fit (`--from`, or a fit now); writes
/// `sensitivity.json`, `profiles.csv`, `profiles.svg`, `correlation.svg` into `out`.
pub fn sensitivity_record(
    rec: &Record,
    fit: &FitRequest,
    params: Option<Vec<String>>,
    span: f64,
    points: usize,
    backend: crate::batch::BackendKind,
    out: &Path,
) -> Result<Vec<String>> {
    check_profile(span, points)?;
    validate_record(rec, fit.orders)?;
    let cfg = config_for(rec, fit.orders)?;
    let (model, x) = match &fit.from {
        Some(prev) => {
            let spec = if fit.spec.is_empty() {
                prev.model.join(",")
            } else {
                fit.spec.clone()
            };
            let mut model = build_model(&spec, cfg)?;
            let mut x = model.defaults();
            model.params.set_from_public(&mut x, &prev.params);
            for k in &prev.fixed {
                if let Some(i) = model.params.index(k) {
                    model.params.specs[i].fixed = true;
                }
            }
            (model, x)
        }
        None => {
            let (m, o) = fit_record(rec, fit)?;
            (m, o.x)
        }
    };
    let params: Vec<String> = params.unwrap_or_else(|| {
        crate::sensitivity::FAULT_PARAMS
            .iter()
            .filter(|n| {
                model
                    .params
                    .index(n)
                    .is_some_and(|i| !model.params.specs[i].fixed)
            })
            .map(|s| s.to_string())
            .collect()
    });
    if params.is_empty() {
        return Err(bad_input(
            "sensitivity: the model has no free fault parameter (give --params)",
        ));
    }
    for name in &params {
        match model.params.index(name) {
            None => {
                return Err(bad_input(format!(
                    "sensitivity: the model has no parameter '{name}'"
                )))
            }
            Some(i) if model.params.specs[i].fixed => {
                return Err(bad_input(format!(
                    "sensitivity: '{name}' is held in this fit"
                )))
            }
            _ => {}
        }
    }
    let (mut be, why) = crate::batch::select_backend(backend).map_err(|e| anyhow!("{e}"))?;
    eprintln!("sensitivity: {why}");
    let s = crate::sensitivity::sensitivity(
        &model,
        &rec.samples,
        rec.fs,
        &x,
        &params,
        span,
        points,
        be.as_mut(),
    )?;
    std::fs::create_dir_all(out).map_err(|e| anyhow!("{}: {e}", out.display()))?;
    write_file(
        &out.join("sensitivity.json"),
        serde_json::to_string_pretty(&s)?.as_bytes(),
    )?;
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["param", "value", "rel_dJ", "mesh_amplitudes"])?;
    for p in &s.profiles {
        for (k, v) in p.values.iter().enumerate() {
            let amps: Vec<String> = p.mesh_amp[k].iter().map(|a| format!("{a:.6}")).collect();
            w.write_record([
                p.name.clone(),
                v.to_string(),
                p.rel_dj[k].to_string(),
                amps.join(" "),
            ])?;
        }
    }
    let bytes = w.into_inner().map_err(|e| anyhow!("profiles.csv: {e}"))?;
    write_file(&out.join("profiles.csv"), &bytes)?;
    crate::sensitivity::plot(&s, &out.join("profiles.svg"), &out.join("correlation.svg"))?;
    let mut lines = vec![format!(
        "{:<10} {:>14} {:>12} {:>16} {:>22}",
        "param", "value", "std. error", "ΔJ/J at ±span", "ΔA_1/A_1 at ±span"
    )];
    for p in &s.profiles {
        let mid = p.values.len() / 2;
        let last = p.values.len() - 1;
        let se = s
            .names
            .iter()
            .position(|n| n == &p.name)
            .map(|i| s.stderr[i])
            .unwrap_or(f64::NAN);
        let a = |k: usize| {
            p.mesh_amp[k].first().copied().unwrap_or(0.0)
                / p.mesh_amp[mid].first().copied().unwrap_or(1.0).max(1e-300)
                - 1.0
        };
        lines.push(format!(
            "{:<10} {:>14.6} {:>12.3e} {:>7.3e}/{:<8.3e} {:>+10.3e}/{:<+10.3e}",
            p.name,
            p.values[mid],
            se,
            p.rel_dj[0],
            p.rel_dj[last],
            a(0),
            a(last)
        ));
    }
    // strongest correlations
    let mut pairs = Vec::new();
    for i in 0..s.names.len() {
        for j in i + 1..s.names.len() {
            pairs.push((s.correlation[i][j].abs(), i, j));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    lines.push("strongest correlations:".into());
    for (_, i, j) in pairs.iter().take(5) {
        lines.push(format!(
            "  {:<10} {:<10} {:+.4}",
            s.names[*i], s.names[*j], s.correlation[*i][*j]
        ));
    }
    lines.push(format!(
        "written: {}/{{sensitivity.json, profiles.csv, profiles.svg, correlation.svg}}",
        out.display()
    ));
    Ok(lines)
}

/// A fit outcome from a fit JSON (public parameters onto the model's defaults).
pub fn outcome_from_result(model: &Model, res: &FitResult) -> crate::fit::driver::FitOutcome {
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &res.params);
    crate::fit::driver::FitOutcome {
        result: res.clone(),
        x,
    }
}

/// Fit now, or take `--from`; returns the model, the outcome and whether it was fitted now.
pub fn fit_or_from(
    rec: &Record,
    req: &FitRequest,
) -> Result<(Model, crate::fit::driver::FitOutcome, bool)> {
    match &req.from {
        Some(prev) => {
            validate_record(rec, req.orders)?;
            let spec = if req.spec.is_empty() {
                prev.model.join(",")
            } else {
                req.spec.clone()
            };
            let model = build_model(&spec, config_for(rec, req.orders)?)?;
            let o = outcome_from_result(&model, prev);
            Ok((model, o, false))
        }
        None => {
            let (m, o) = fit_record(rec, req)?;
            Ok((m, o, true))
        }
    }
}

fn record_name(rec: &Record) -> String {
    rec.path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Append a fit to the error ledger of `dir` and write the report (figures + index.html).
pub fn report_fit(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    dir: &Path,
    append: bool,
    diagnosis: Option<&crate::diagnose::Diagnosis>,
    time_range: Option<(f64, f64)>,
) -> Result<crate::report::ReportSummary> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let name = record_name(rec);
    if append {
        crate::report::append_ledger(
            dir,
            crate::report::LedgerEntry::from_fit(&name, spec, &fit.result),
        )?;
    }
    let inp = crate::report::ReportInput {
        record: &name,
        y: &rec.samples,
        fs: rec.fs,
        spec,
        cfg: &model.config,
        fit,
        unit: rec.unit.label(),
        time_range,
        fmax: None,
        diagnosis,
    };
    Ok(crate::report::write_report(dir, &inp)?)
}

/// Diagnose a fitted record.
pub fn diagnose_fit(
    rec: &Record,
    spec: &str,
    model: &Model,
    fit: &crate::fit::driver::FitOutcome,
    reference: Option<&FitResult>,
) -> Result<crate::diagnose::Diagnosis> {
    let mut opts = crate::diagnose::DiagnoseOptions {
        record: record_name(rec),
        ..Default::default()
    };
    opts.fit.reference = reference.map(|r| r.params.clone());
    let (hint, tach) =
        speed_hint(rec).unwrap_or((fit.result.params.get("f_r").copied().unwrap_or(17.5), true));
    opts.fit.f_r_hint = hint;
    opts.fit.tach = tach;
    Ok(crate::diagnose::diagnose(
        &rec.samples,
        rec.fs,
        spec,
        &model.config,
        fit,
        &opts,
    )?)
}

/// The main job on a data directory: fit the healthy record, fit the breakage record with
/// the nominal model, diagnose, add what it names, refit (until nothing more pays for its
/// parameters), and the wear record against the healthy reference. Prints as it goes.
/// Each record's step goes on when another fails (the wear step needs the healthy fit);
/// other record files in the directory are named as not used; any failure makes the
/// walk an error at the end that lists the failed steps.
pub fn walk(data: &Path, out: &Path, say: &dyn Fn(&str)) -> Result<()> {
    if !data.is_dir() {
        return Err(bad_input(format!("{}: not a directory", data.display())));
    }
    const USED: [&str; 3] = ["healthy.npy", "wear.npy", "breakage.npy"];
    let mut others: Vec<String> = std::fs::read_dir(data)
        .map_err(|e| anyhow!("{}: {e}", data.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| f.is_file() && records::detect_format(f).is_ok())
        .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
        .filter(|n| !USED.contains(&n.as_str()))
        .collect();
    others.sort();
    if !others.is_empty() {
        say(&format!(
            "note: walk uses {} only; not used: {}",
            USED.join(", "),
            others.join(", ")
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| anyhow!("{}: {e}", out.display()))?;
    let mut failed: Vec<(String, anyhow::Error)> = Vec::new();
    let healthy = walk_healthy(data, out, say);
    let healthy = match healthy {
        Ok(h) => Some(h),
        Err(e) => {
            say(&format!("   error: {}", flat(&e)));
            failed.push(("healthy.npy".into(), e));
            None
        }
    };
    match &healthy {
        Some(h) => {
            if let Err(e) = walk_wear(data, h, say) {
                say(&format!("   error: {}", flat(&e)));
                failed.push(("wear.npy".into(), e));
            }
        }
        None => say("2. the worn record: skipped (it needs the healthy fit as its reference)"),
    }
    if let Err(e) = walk_breakage(data, out, say) {
        say(&format!("   error: {}", flat(&e)));
        failed.push(("breakage.npy".into(), e));
    }
    if failed.is_empty() {
        return Ok(());
    }
    let names: Vec<&str> = failed.iter().map(|f| f.0.as_str()).collect();
    let msg = format!(
        "walk: {} of 3 steps failed ({})",
        failed.len(),
        names.join(", ")
    );
    if failed.iter().all(|f| is_input_error(&f.1)) {
        Err(bad_input(msg))
    } else {
        Err(anyhow!(msg))
    }
}

/// An error's message and first cause on one line.
pub fn flat(e: &anyhow::Error) -> String {
    let mut s = e.to_string();
    if let Some(c) = e.chain().nth(1) {
        let c = c.to_string();
        if !s.contains(&c) {
            s = format!("{s}: {c}");
        }
    }
    s.replace(['\n', '\r'], " ")
}

fn walk_load(path: &Path) -> Result<Record> {
    let mut r = records::load(path, &LoadOptions::default())?;
    check_record(&mut r, Orders::default())?;
    Ok(r)
}

fn walk_healthy(data: &Path, out: &Path, say: &dyn Fn(&str)) -> Result<FitResult> {
    let nominal = "rotation,mesh,mesh_am,mesh_fm";
    let healthy = walk_load(&data.join("healthy.npy"))?;
    let req = FitRequest {
        spec: nominal.into(),
        progress: false,
        ..Default::default()
    };
    say(&format!(
        "1. fit the healthy record {} with the nominal model {nominal}",
        healthy.path.display()
    ));
    let (_, h) = fit_record(&healthy, &req)?;
    let hjson = out.join("healthy.fit.json");
    write_file(&hjson, serde_json::to_string_pretty(&h.result)?.as_bytes())?;
    say(&format!(
        "   rel error {:.3} %, f_r {:.6} Hz, a_h1 {:.3} kPa -> {}",
        100.0 * h.result.rel_error,
        h.result.params["f_r"],
        h.result.params["a_h1"] / 1e3,
        hjson.display()
    ));
    Ok(h.result)
}

fn walk_wear(data: &Path, h: &FitResult, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = "rotation,mesh,mesh_am,mesh_fm";
    let wear = walk_load(&data.join("wear.npy"))?;
    let wreq = FitRequest {
        spec: format!("{nominal},clearance_gain"),
        reference: Some(h.clone()),
        ..Default::default()
    };
    let (_, w) = fit_record(&wear, &wreq)?;
    say(&format!("2. the worn record against the healthy reference: g_d = {:.4} ± {:.1e} (rel error {:.3} %)", w.result.params["g_d"], w.result.stderr["g_d"], 100.0 * w.result.rel_error));
    Ok(())
}

fn walk_breakage(data: &Path, out: &Path, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = "rotation,mesh,mesh_am,mesh_fm";
    let brk = walk_load(&data.join("breakage.npy"))?;
    let rdir = out.join("breakage-report");
    let _ = std::fs::remove_file(rdir.join("ledger.json"));
    let _ = std::fs::remove_file(rdir.join("ledger.csv"));
    let mut spec = nominal.to_string();
    say(&format!(
        "3. fit the breakage record {} with the nominal model",
        brk.path.display()
    ));
    let (mut model, mut fit) = fit_record(
        &brk,
        &FitRequest {
            spec: spec.clone(),
            ..Default::default()
        },
    )?;
    for step in 0..4 {
        crate::report::append_ledger(
            &rdir,
            crate::report::LedgerEntry::from_fit(&record_name(&brk), &spec, &fit.result),
        )?;
        say(&format!(
            "   model {spec}: rel error {:.3} %",
            100.0 * fit.result.rel_error
        ));
        let d = diagnose_fit(&brk, &spec, &model, &fit, None)?;
        say(&format!("   diagnose: {}", d.summary));
        let Some(best) = d.suggestions.first() else {
            report_fit(&brk, &spec, &model, &fit, &rdir, false, Some(&d), None)?;
            break;
        };
        say(&format!(
            "{}. add {} and refit from the current fit",
            4 + step,
            best.effect
        ));
        spec = crate::model::spec::add_effect(&spec, &best.effect);
        // start from the diagnosis's own whole-record refit of model + effect (its f_r is
        // the one that separates speed from the shift), else from the current fit
        let start = d
            .tried
            .iter()
            .position(|t| t.effect == best.effect && t.full_refit)
            .and_then(|i| d.refits.get(i).cloned())
            .unwrap_or_else(|| fit.result.clone());
        let (m2, f2) = fit_record(
            &brk,
            &FitRequest {
                spec: spec.clone(),
                from: Some(start),
                ..Default::default()
            },
        )?;
        model = m2;
        fit = f2;
        if step == 3 {
            report_fit(&brk, &spec, &model, &fit, &rdir, true, None, None)?;
        }
    }
    write_file(
        &out.join("breakage.fit.json"),
        serde_json::to_string_pretty(&fit.result)?.as_bytes(),
    )?;
    let ledger = crate::report::read_ledger(&rdir)?;
    say("error ledger (breakage record):");
    say(&format!(
        "   {:>4} {:<64} {:>7} {:>11} {:>16}",
        "step", "model", "params", "rel error", "BIC"
    ));
    for e in &ledger {
        say(&format!(
            "   {:>4} {:<64} {:>7} {:>10.4}% {:>16.1}",
            e.step,
            e.model,
            e.n_params,
            100.0 * e.rel_error,
            e.bic
        ));
    }
    let p = &fit.result.params;
    let get = |k: &str| p.get(k).copied().unwrap_or(f64::NAN);
    say(&format!(
        "identified: k_m = {:.5} Hz², θ_b = {:.3} rad, κ_b = {:.2}, k_km1·K_m = {:.3} kPa",
        get("k_m"),
        get("theta_b"),
        get("kappa_b"),
        get("k_km1") * get("k_m") / 1e3
    ));
    say(&format!("report: {}", rdir.join("index.html").display()));
    Ok(())
}
