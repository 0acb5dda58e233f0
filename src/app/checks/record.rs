//! The checks of a record before work: `--nl`, `--m`, `--m-high` against Nyquist, length
//! against the model's parameters and revolutions; the model configuration for a record.

use super::nameplate::{fill_nameplate, speed_hint, teeth_of};
use crate::error::{bad_input, Result};
use crate::model::{Model, ModelConfig};
use crate::records::Record;

/// Highest order accepted for `--nl`, `--m` and `--m-high` (each order adds parameters).
pub const MAX_ORDER: usize = 64;
/// A fit needs at least this many samples per free parameter.
pub const MIN_SAMPLES_PER_PARAM: usize = 4;
/// A record must cover at least this many shaft revolutions at the nominal speed.
pub const MIN_REVOLUTIONS: f64 = 2.0;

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
