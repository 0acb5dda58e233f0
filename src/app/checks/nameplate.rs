//! The nameplate of a record (tooth count and speed) when no `--rpm`, `--teeth`, sidecar
//! or tachometer gives it: where the detector searches, the record filled from a sure
//! detection, and the refusal naming the candidates otherwise.

use crate::error::{bad_input, Result};
use crate::records::{self, Record};
use crate::spectrum::nameplate::{FROM_GIVEN, FROM_RECORD, FROM_TACHOMETER, FROM_TRAIN};
use crate::spectrum::{detect_nameplate, Nameplate, NameplateSearch};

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
