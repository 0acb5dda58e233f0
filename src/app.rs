//! App: the workflows the CLI runs (load → model → fit → outputs), kept in the library so
//! that the binary is only argument parsing and printing, and tests can drive them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use crate::fit::driver::{fit_samples, FitOptions, FitOutcome, FitResult};
use crate::model::{Model, ModelConfig};
use crate::records::{self, LoadOptions, Record, Sidecar, Truth, Unit};
use crate::synth::{self, Preset};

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

/// The record's tooth count, or an error naming the missing value.
pub fn teeth_of(rec: &Record) -> Result<u32> {
    rec.teeth.ok_or_else(|| {
        anyhow!(
            "{}: tooth count unknown: pass --teeth or add teeth to {}",
            rec.path.display(),
            records::sidecar_name(&rec.path)
        )
    })
}

/// Speed hint (Hz) and whether it is a measurement (tachometer).
pub fn speed_hint(rec: &Record) -> Result<(f64, bool)> {
    if let Some(t) = &rec.tach {
        return Ok((t.f_r, true));
    }
    match rec.rpm {
        Some(r) if r > 0.0 => Ok((r / 60.0, false)),
        _ => bail!("{}: shaft speed unknown: pass --rpm or add rpm to {} (or give a tachometer with --tach-column)", rec.path.display(), records::sidecar_name(&rec.path)),
    }
}

/// Build a model from a spec (comma list of effects; a model file when the spec is a path).
pub fn build_model(spec: &str, cfg: ModelConfig) -> Result<Model> {
    crate::model::spec::parse_spec(spec, &cfg).map_err(|e| anyhow!("model '{spec}': {e}"))
}

pub fn config_for(rec: &Record, o: Orders) -> Result<ModelConfig> {
    Ok(ModelConfig {
        nl: o.nl,
        m: o.m,
        teeth: teeth_of(rec)?,
        m_high: o.m_high.max(o.m),
    })
}

/// Read a fit JSON (one object, or the first of an array).
pub fn read_fit_json(path: &Path) -> Result<FitResult> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| anyhow!("{}: not a fit JSON: {e}", path.display()))?;
    let v = match v {
        serde_json::Value::Array(mut a) if !a.is_empty() => a.remove(0),
        v => v,
    };
    serde_json::from_value(v).map_err(|e| anyhow!("{}: not a fit JSON: {e}", path.display()))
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
    let cfg = config_for(rec, req.orders)?;
    let mut model = build_model(&req.spec, cfg)?;
    if model.has("clearance_gain")
        && req.reference.is_none()
        && !req.hold.keys().any(|k| k.starts_with("a_h"))
    {
        bail!(
            "{}: clearance_gain needs --reference HEALTHY_FIT.json (only g_d·A_mH is observable)",
            rec.path.display()
        );
    }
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
    Ok((model, out))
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
    if !(r.fs > 0.0 && r.duration > 0.0 && r.rpm > 0.0 && r.noise >= 0.0) {
        bail!("synth: --fs, --duration and --rpm must be positive and --noise ≥ 0");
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
        bail!("synth: mesh order {} at {top:.0} Hz is above Nyquist ({:.0} Hz): raise --fs or lower --m", cfg.m, r.fs / 2.0);
    }
    let n = (r.duration * r.fs).round() as usize;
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

/// One row per record: the summary table of a multi-record fit.
pub fn write_summary_csv(path: &Path, fits: &[FitResult]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for f in fits {
        for k in f.params.keys() {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let mut w = csv::Writer::from_path(path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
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
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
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
    let (mut backend, why) = select_backend(req.backend).map_err(|e| anyhow!("{e}"))?;
    eprintln!("grid: {why}");
    let total: usize = req.axes.iter().map(|a| a.count).product();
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
    crate::grid::write_csv(&req.csv, &g)?;
    let truth: Option<Vec<f64>> = rec.truth.as_ref().and_then(|t| {
        req.axes
            .iter()
            .map(|a| t.params.get(&a.name).copied())
            .collect()
    });
    crate::grid::plot(&req.plot, &g, truth.as_deref())?;
    // Refinement of the K best cells (multi-start LM, rayon).
    let (mut xr, jr, se, all) = crate::grid::refine(&model, &rec.samples, rec.fs, &g.best_x);
    model.canonicalize(&mut xr);
    let refined = FitResult {
        record: record_name(rec),
        backend: backend.name(),
        unit: rec.unit.label().into(),
        seconds: t0.elapsed().as_secs_f64(),
        start: format!("best {} grid cells", g.best_x.len()),
        warnings: rec.warnings.clone(),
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
                bail!("{}: no records in this directory", p.display());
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
        bail!("sensitivity: the model has no free fault parameter (give --params)");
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
    std::fs::write(
        out.join("sensitivity.json"),
        serde_json::to_string_pretty(&s)?,
    )?;
    let mut w = csv::Writer::from_path(out.join("profiles.csv"))?;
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
    w.flush()?;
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
pub fn walk(data: &Path, out: &Path, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = "rotation,mesh,mesh_am,mesh_fm";
    let opts = LoadOptions::default();
    let healthy = records::load(&data.join("healthy.npy"), &opts)?;
    let req = FitRequest {
        spec: nominal.into(),
        progress: false,
        ..Default::default()
    };
    std::fs::create_dir_all(out).map_err(|e| anyhow!("{}: {e}", out.display()))?;
    say(&format!(
        "1. fit the healthy record {} with the nominal model {nominal}",
        healthy.path.display()
    ));
    let (_, h) = fit_record(&healthy, &req)?;
    let hjson = out.join("healthy.fit.json");
    std::fs::write(&hjson, serde_json::to_string_pretty(&h.result)?)?;
    say(&format!(
        "   rel error {:.3} %, f_r {:.6} Hz, a_h1 {:.3} kPa -> {}",
        100.0 * h.result.rel_error,
        h.result.params["f_r"],
        h.result.params["a_h1"] / 1e3,
        hjson.display()
    ));
    let wear = records::load(&data.join("wear.npy"), &opts)?;
    let wreq = FitRequest {
        spec: format!("{nominal},clearance_gain"),
        reference: Some(h.result.clone()),
        ..Default::default()
    };
    let (_, w) = fit_record(&wear, &wreq)?;
    say(&format!("2. the worn record against the healthy reference: g_d = {:.4} ± {:.1e} (rel error {:.3} %)", w.result.params["g_d"], w.result.stderr["g_d"], 100.0 * w.result.rel_error));
    let brk = records::load(&data.join("breakage.npy"), &opts)?;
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
    std::fs::write(
        out.join("breakage.fit.json"),
        serde_json::to_string_pretty(&fit.result)?,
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
