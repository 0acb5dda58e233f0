//! The checks every command makes before work: record length and orders against Nyquist,
//! tooth count and speed (read from the record when no nameplate gives them:
//! [`fill_nameplate`]), output paths against inputs, grid axes and profile sizes.

use std::path::{Path, PathBuf};

use crate::error::{bad_input, Result};
use crate::fail;
use crate::model::{Model, ModelConfig};
use crate::records::{self, LoadOptions, Record};
use crate::spectrum::nameplate::{FROM_GIVEN, FROM_RECORD, FROM_TACHOMETER, FROM_TRAIN};
use crate::spectrum::{detect_nameplate, Nameplate, NameplateSearch};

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
    effective_orders_z(rec, o, rec.teeth)
}

/// [`effective_orders`] with the tooth count `teeth` (a gear train's, or the record's).
fn effective_orders_z(
    rec: &Record,
    o: Orders,
    teeth: Option<u32>,
) -> Result<(Orders, Vec<String>)> {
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
    if let Some(z) = teeth {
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
///
/// A record without a speed (no `--rpm`, sidecar rpm or tachometer) or without a tooth
/// count gets them from the record first ([`fill_nameplate`]): the detection's line goes to
/// `rec.warnings`, an unsure detection without a speed is refused naming the candidates.
pub fn check_record(rec: &mut Record, o: Orders) -> Result<Orders> {
    fill_nameplate(rec)?;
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

/// The record's tooth count, or an error naming the missing value (and, when the record was
/// searched for one, why it was not sure and the candidates).
pub fn teeth_of(rec: &Record) -> Result<u32> {
    if let Some(z) = rec.teeth {
        return Ok(z);
    }
    let search = nameplate_search(rec);
    let det = detect_nameplate(&rec.samples, rec.fs, &search);
    Err(bad_input(nameplate_refusal(rec, &search, det.as_ref())))
}

/// Relative half-width of the speed range searched around a nominal `--rpm` (the range of
/// `estimate_speed`) and around a tachometer's mean speed.
const NAMEPLATE_RPM_REL: f64 = 0.03;
const NAMEPLATE_TACH_REL: f64 = 0.01;

/// Where [`fill_nameplate`] searches for a record: the default ranges
/// ([`crate::spectrum::nameplate::DEFAULT_F_R_RANGE`], `DEFAULT_Z_RANGE`), narrowed by what
/// the record knows (a nominal speed ± 3 %, a tachometer ± 1 %, a tooth count).
pub fn nameplate_search(rec: &Record) -> NameplateSearch {
    nameplate_search_within(rec, None)
}

/// [`nameplate_search`] starting from the ranges `within` (`--speed-range`,
/// `--teeth-range`; None: the defaults); what the record knows replaces them.
pub fn nameplate_search_within(rec: &Record, within: Option<&NameplateSearch>) -> NameplateSearch {
    let f = match (&rec.tach, rec.rpm) {
        (Some(t), _) => Some((t.f_r, NAMEPLATE_TACH_REL)),
        (None, Some(r)) if r > 0.0 => Some((r / 60.0, NAMEPLATE_RPM_REL)),
        _ => None,
    };
    let mut s = within.cloned().unwrap_or_default();
    let known = NameplateSearch::knowing(f, rec.teeth);
    if f.is_some() {
        s.f_r_range = known.f_r_range;
    }
    if rec.teeth.is_some() {
        s.z_range = known.z_range;
    }
    s
}

/// Check a user's search ranges: speeds finite, 0 < LO ≤ HI; tooth counts within the
/// record limits (`MIN_TEETH`..=`MAX_TEETH`), LO ≤ HI.
pub fn check_nameplate_search(s: &NameplateSearch) -> Result<()> {
    let (a, b) = s.f_r_range;
    if !(a.is_finite() && b.is_finite() && a > 0.0 && b >= a) {
        return Err(bad_input(format!(
            "--speed-range {a}:{b}: the shaft-speed range must be 0 < LO <= HI Hz"
        )));
    }
    let (lo, hi) = s.z_range;
    if lo < records::MIN_TEETH || hi > records::MAX_TEETH || lo > hi {
        return Err(bad_input(format!(
            "--teeth-range {lo}:{hi}: tooth counts must be {} <= LO <= HI <= {}",
            records::MIN_TEETH,
            records::MAX_TEETH
        )));
    }
    Ok(())
}

/// Complete the record's nameplate from its samples: with no speed (no `--rpm`, sidecar rpm
/// or tachometer) or no tooth count, run [`detect_nameplate`]; a sure detection sets
/// `rec.rpm` (when no speed was known) and `rec.teeth` (when none was known) and leaves its
/// one line (starting with [`NAMEPLATE_NOTE`]) in `rec.warnings`, where every command prints
/// it and the fit JSON carries it. What was given is kept as it is (a hint, as always).
/// Refused (an input error naming the candidates): no speed and no sure detection. With a
/// speed but no sure tooth count the record is left as it is: the command that needs the
/// count refuses in [`teeth_of`] (a gear-train model file may give it).
pub fn fill_nameplate(rec: &mut Record) -> Result<Option<Nameplate>> {
    fill_nameplate_within(rec, None)
}

/// [`fill_nameplate`] searching the ranges `within` (None: the defaults; see
/// [`nameplate_search_within`]).
pub fn fill_nameplate_within(
    rec: &mut Record,
    within: Option<&NameplateSearch>,
) -> Result<Option<Nameplate>> {
    fill_nameplate_for(rec, within, None)
}

/// [`fill_nameplate_within`] for a fit of the model `spec`: a model file with a gear train
/// (`[[mesh]]`) gives the tooth count (its first mesh's gear on the reference shaft), so the
/// record is searched for the speed alone, at that z (`rec.teeth` is set to it when none
/// was given): no tooth count is detected and none is refused.
pub fn fill_nameplate_for(
    rec: &mut Record,
    within: Option<&NameplateSearch>,
    spec: Option<&str>,
) -> Result<Option<Nameplate>> {
    let samples = std::mem::take(&mut rec.samples);
    let out = fill_nameplate_samples(rec, &samples, within, spec);
    rec.samples = samples;
    out
}

/// The tooth count a model spec's gear train sets (None: no train, or not a spec that
/// parses: the fit reports that itself).
pub fn train_teeth(spec: &str) -> Option<u32> {
    crate::model::spec::spec_parts(spec)
        .ok()
        .and_then(|p| p.train)
        .map(|t| t.teeth())
}

/// [`fill_nameplate_for`] of the samples `y` with `rec`'s metadata (`rec.samples` is not
/// read: the Python binding passes numpy's buffer).
pub fn fill_nameplate_samples(
    rec: &mut Record,
    y: &[f64],
    within: Option<&NameplateSearch>,
    spec: Option<&str>,
) -> Result<Option<Nameplate>> {
    let train_z = spec.and_then(train_teeth);
    let speed_known = speed_hint(rec).is_ok();
    if train_z.is_some() && rec.teeth.is_none() {
        rec.teeth = train_z;
    }
    if speed_known && rec.teeth.is_some() {
        return Ok(None);
    }
    if let Some(w) = within {
        check_nameplate_search(w)?;
    }
    let mut search = nameplate_search_within(rec, within);
    if let Some(z) = train_z {
        search.z_range = (z, z);
    }
    let teeth_from = match (train_z, rec.teeth) {
        (Some(_), _) => FROM_TRAIN,
        (None, Some(_)) => FROM_GIVEN,
        (None, None) => FROM_RECORD,
    };
    let f_r_from = match (&rec.tach, speed_known) {
        (Some(_), _) => FROM_TACHOMETER,
        (None, true) => FROM_GIVEN,
        (None, false) => FROM_RECORD,
    };
    let det = detect_nameplate(y, rec.fs, &search);
    // a tooth count whose mesh line and first sideband do not fit below Nyquist is no
    // answer the model could use (effective_orders would refuse it)
    let fits = |np: &Nameplate| (np.teeth as f64 + 1.0) * np.f_r < rec.fs / 2.0;
    match det {
        Some(np) if np.sure && fits(&np) => {
            if !speed_known {
                rec.rpm = Some(np.f_r * 60.0);
            }
            if rec.teeth.is_none() {
                rec.teeth = Some(np.teeth);
            }
            let line = np.line();
            if !rec.warnings.contains(&line) {
                rec.warnings.push(line);
            }
            rec.nameplate = Some(np.report(f_r_from, teeth_from));
            Ok(Some(np))
        }
        _ if speed_known => Ok(None),
        other => Err(bad_input(nameplate_refusal(rec, &search, other.as_ref()))),
    }
}

/// Start of the line a detected nameplate leaves in `Record::warnings`.
pub const NAMEPLATE_NOTE: &str = "no nameplate: ";

/// The detection line in a record's warnings, if its nameplate came from the record.
pub fn nameplate_note(rec: &Record) -> Option<&str> {
    rec.warnings
        .iter()
        .find(|w| w.starts_with(NAMEPLATE_NOTE))
        .map(String::as_str)
}

/// The refusal when the record does not tell its nameplate surely.
fn nameplate_refusal(rec: &Record, search: &NameplateSearch, det: Option<&Nameplate>) -> String {
    let name = rec.path.display();
    let side = records::sidecar_name(&rec.path);
    let missing = match (speed_hint(rec).is_ok(), rec.teeth.is_some()) {
        (false, false) => "shaft speed and tooth count unknown",
        (false, true) => "shaft speed unknown",
        _ => "tooth count unknown",
    };
    let ask = match (speed_hint(rec).is_ok(), rec.teeth.is_some()) {
        (false, false) => format!("pass --teeth and/or --rpm (or add teeth, rpm to {side})"),
        (false, true) => {
            format!("pass --rpm or add rpm to {side} (or give a tachometer with --tach-column)")
        }
        _ => format!("pass --teeth or add teeth to {side}"),
    };
    match det {
        None => format!(
            "{name}: {missing}, and the record does not show it: no line structure stands above the noise (searched {}): {ask}",
            search.describe()
        ),
        Some(np) => format!(
            "{name}: {missing}, and the record does not tell it surely: {}; candidates: {} (searched {}): {ask}",
            if np.doubt.is_empty() { "not sure".to_string() } else { np.doubt.clone() },
            np.candidates_text(),
            search.describe()
        ),
    }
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
/// [`config_for`] for the model `spec`: a model file with a gear train (`[[mesh]]`) gives
/// the tooth count (its first mesh's gear on the reference shaft) and no `--teeth` is needed.
pub fn config_for_spec(rec: &Record, o: Orders, spec: &str) -> Result<ModelConfig> {
    let parts = crate::model::spec::spec_parts(spec)
        .map_err(|e| bad_input(format!("model '{spec}': {e}")))?;
    let Some(train) = parts.train else {
        return config_for(rec, o);
    };
    let z = train.teeth();
    let (o, _) = effective_orders_z(rec, o, Some(z))?;
    Ok(ModelConfig {
        nl: o.nl,
        m: o.m,
        teeth: z,
        m_high: o.m_high.max(o.m),
    })
}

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

/// Write a whole file through a temporary file and a rename (nothing partial is ever seen
/// under `path`; on failure the old file stays).
pub fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    records::write_atomic(path, data).map_err(|e| fail!("{}: cannot write: {e}", path.display()))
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
