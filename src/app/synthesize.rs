//! `synth`: draw a record from Eq. 12 with noise and write it with its sidecar.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{bad_input, Result};
use crate::model::ModelConfig;
use crate::records::{self, Sidecar, Truth, Unit};

use super::checks::{Orders, MAX_ORDER};

use crate::synth::{self, Preset};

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
    /// Model files (or catalog names) added to the preset's model: a hidden effect.
    pub add: Vec<String>,
    /// Values of parameters (public units), the added effects' above all.
    pub set: Vec<(String, f64)>,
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
    let (mut model, mut x) = synth::preset_model(r.preset, f_r, cfg.clone())?;
    if !r.add.is_empty() || !r.set.is_empty() {
        let mut spec = model.effect_names().join(",");
        for a in &r.add {
            spec = crate::model::spec::add_effect(&spec, a);
        }
        let m2 = super::checks::build_model(&spec, cfg.clone())?;
        let mut v = model.params.to_public_map(&x);
        for (k, val) in &r.set {
            if m2.params.index(k).is_none() {
                return Err(bad_input(format!(
                    "synth: --set {k}: no such parameter in {spec}"
                )));
            }
            v.insert(k.clone(), *val);
        }
        let mut x2 = m2.defaults();
        m2.params.set_from_public(&mut x2, &v);
        model = m2;
        x = x2;
    }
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
