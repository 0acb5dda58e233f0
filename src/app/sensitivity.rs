//! `sensitivity`: profiles of J and of the mesh harmonics around a fit, and the parameter
//! correlations, the profile likelihood of each fault parameter; written as JSON, CSV and
//! figures.

use std::path::Path;

use crate::error::{bad_input, Result};
use crate::fail;
use crate::records::Record;

use super::{
    checks::{build_model, check_profile, config_for, validate_record, write_file},
    fitting::{fit_record, FitRequest},
};

/// Sensitivity study of one record around its fit (`--from`, or a fit now); writes
/// `sensitivity.json`, `profiles.csv`, `profiles.svg`, `correlation.svg` into `out`, and with
/// `likelihood` the profile likelihoods (`likelihood.csv`, `likelihood.svg`).
pub fn sensitivity_record(
    rec: &Record,
    fit: &FitRequest,
    params: Option<Vec<String>>,
    span: f64,
    points: usize,
    backend: crate::batch::BackendKind,
    likelihood: bool,
    out: &Path,
) -> Result<crate::sensitivity::Sensitivity> {
    check_profile(span, points)?;
    validate_record(rec, fit.orders)?;
    let cfg = config_for(rec, fit.orders)?;
    let (model, x) = match &fit.from {
        Some(prev) => {
            let spec = fit.model_spec();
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
    let params: Vec<String> = params.unwrap_or_else(|| crate::sensitivity::fault_params(&model));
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
    let (mut be, why) = crate::backend::select_backend(backend).map_err(|e| fail!("{e}"))?;
    fit.obs.message(&format!("sensitivity: {why}"));
    let mut s = crate::sensitivity::sensitivity(
        &model,
        &rec.samples,
        rec.fs,
        &x,
        &params,
        span,
        points,
        be.as_mut(),
    )?;
    if likelihood {
        fit.obs.begin(
            &format!(
                "sensitivity: profile likelihood of {} parameters (LM with each held)",
                params.len()
            ),
            0,
        );
        s.likelihood =
            crate::sensitivity::profile_likelihood(&model, &rec.samples, rec.fs, &x, &params)?;
        fit.obs.end();
    }
    write_outputs(&s, likelihood, out)?;
    Ok(s)
}

/// `sensitivity.json`, `profiles.csv`, `profiles.svg`, `correlation.svg` into `out`, and
/// with `likelihood` `likelihood.csv` and `likelihood.svg`.
fn write_outputs(s: &crate::sensitivity::Sensitivity, likelihood: bool, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| fail!("{}: {e}", out.display()))?;
    write_file(
        &out.join("sensitivity.json"),
        serde_json::to_string_pretty(s)?.as_bytes(),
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
    let bytes = w.into_inner().map_err(|e| fail!("profiles.csv: {e}"))?;
    write_file(&out.join("profiles.csv"), &bytes)?;
    crate::sensitivity::plot(s, &out.join("profiles.svg"), &out.join("correlation.svg"))?;
    if likelihood {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(["param", "value", "dj_sigma2"])?;
        for p in &s.likelihood {
            for (v, d) in p.values.iter().zip(&p.dj_sigma2) {
                w.write_record([p.name.clone(), v.to_string(), d.to_string()])?;
            }
        }
        let bytes = w.into_inner().map_err(|e| fail!("likelihood.csv: {e}"))?;
        write_file(&out.join("likelihood.csv"), &bytes)?;
        crate::sensitivity::plot_likelihood(&s.likelihood, &out.join("likelihood.svg"))?;
    }
    Ok(())
}
