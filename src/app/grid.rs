//! `grid`: the start fit (or `--from`), batch evaluation of every grid cell, LM refinement
//! of the best cells, the error surface as CSV and picture.

use std::path::PathBuf;

use crate::error::Result;
use crate::fail;
use crate::fit::driver::FitResult;
use crate::grid::GridResult;
use crate::model::{Model, ModelConfig};
use crate::records::{self, Record};

use super::{
    checks::{build_model, check_axes, config_for, speed_hint, validate_record},
    fitting::{fallback_warning, fit_record, record_name, FitRequest},
};

/// Options of `grid`.
pub struct GridRequest {
    pub fit: FitRequest,
    pub axes: Vec<crate::grid::Axis>,
    pub refine: usize,
    /// Profile (linear parameters re-solved per cell) or slice.
    pub surface: crate::grid::Surface,
    pub backend: crate::batch::BackendKind,
    /// Samples per profiled cell (the basis engine; `Auto`: a budget over the grid).
    pub samples: crate::grid::engine::Samples,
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
    let t0 = std::time::Instant::now();
    validate_record(rec, req.fit.orders)?;
    check_axes(&req.axes, None)?;
    let cfg = config_for(rec, req.fit.orders)?;
    let (model, base) = grid_start(rec, req, cfg)?;
    let total = check_axes(&req.axes, Some(&model))?;
    let obs = &req.fit.obs;
    let keep = req.refine.max(1);
    let g = score_cells(rec, req, &model, &base, total, keep)?;
    obs.end();
    write_surface(rec, req, &g, &model)?;
    let truth = truth_at_axes(rec, &req.axes);
    // Refinement of the K best cells (multi-start LM, rayon).
    obs.begin(
        &format!("grid: LM refinement of the {} best cells", g.best_x.len()),
        0,
    );
    let (mut xr, jr, se, all) = crate::grid::refine(&model, &rec.samples, rec.fs, &g.best_x);
    obs.end();
    model.canonicalize(&mut xr);
    let mut warnings = rec.warnings.clone();
    // what scored the cells (the profile and LM are the CPU's, in f64)
    let detail = g.adapter.clone();
    warnings.extend(fallback_warning(&detail));
    warnings.extend(g.warnings.iter().cloned());
    let refined = FitResult {
        record: record_name(rec),
        backend: if detail.starts_with("gpu") && !detail.contains("fell back") {
            "gpu".into()
        } else {
            "cpu".into()
        },
        backend_detail: detail,
        unit: rec.unit.label().into(),
        seconds: t0.elapsed().as_secs_f64(),
        start: format!("best {} grid cells", g.best_x.len()),
        warnings,
        model_spec: Some(crate::model::spec::absolute_spec(&req.fit.model_spec())),
        ..FitResult::from_model(&model, &xr, &se, &rec.samples, rec.fs, jr)
    };
    let mut best_params = model.params.to_public_map(&g.best_x[0]);
    best_params.retain(|k, _| req.axes.iter().any(|a| &a.name == k));
    let summary = summary(
        rec,
        req,
        &model,
        &g,
        &refined,
        truth.as_deref(),
        all.len(),
        total,
    );
    let mut json = serde_json::to_value(&refined)?;
    json["candidates"] = serde_json::json!(total);
    json["best"] = serde_json::json!({ "params": best_params, "j": g.j[g.best_index], "rel_error": g.rel_error[g.best_index] });
    json["refined"] = serde_json::to_value(&refined)?;
    json["seconds"] = serde_json::json!(t0.elapsed().as_secs_f64());
    json["seconds_eval"] = serde_json::json!(g.seconds_eval);
    json["adapter"] = serde_json::json!(g.adapter);
    json["axes"] = serde_json::to_value(&g.axes)?;
    json["surface"] = serde_json::json!(g.surface.name());
    json["engine"] = serde_json::json!(g.engine);
    json["samples_per_cell"] = serde_json::json!(g.samples);
    json["resolved"] = serde_json::json!(g.resolved);
    json["held_products"] = serde_json::json!(g.held_products);
    json["surface_csv"] = serde_json::json!(req.csv.display().to_string());
    Ok(GridOutcome { json, summary })
}

/// The grid's starting point: a previous fit (`--from`, its reference's a_h held), or a
/// fit now.
fn grid_start(rec: &Record, req: &GridRequest, cfg: ModelConfig) -> Result<(Model, Vec<f64>)> {
    Ok(match &req.fit.from {
        Some(prev) => {
            let mut model = build_model(&req.fit.model_spec(), cfg)?;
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
            req.fit.obs.message(&format!(
                "grid: no --from given: fitting {} first",
                rec.path.display()
            ));
            let (model, out) = fit_record(rec, &req.fit)?;
            (model, out.x)
        }
    })
}

/// Every cell of the grid scored on the surface asked for (the basis engine, the model's
/// own profile where an axis is not a basis quantity, or a slice); the observer's last
/// window left open.
fn score_cells(
    rec: &Record,
    req: &GridRequest,
    model: &Model,
    base: &[f64],
    total: usize,
    keep: usize,
) -> Result<GridResult> {
    use crate::backend::select_backend;
    let obs = &req.fit.obs;
    let model_profile = |obs: &crate::observe::Obs| {
        obs.begin(
            "grid: profiled cells (the model's linear parameters re-solved, f64)",
            total as u64,
        );
        crate::grid::profile_grid(
            model,
            &rec.samples,
            rec.fs,
            base,
            &req.axes,
            keep,
            &|d, _| obs.progress(d as u64),
        )
    };
    Ok(match req.surface {
        crate::grid::Surface::Profile => {
            let (shared, why) =
                crate::backend::SharedBatch::select(req.backend).map_err(|e| fail!("{e}"))?;
            obs.message(&format!("grid: {why}"));
            obs.begin("grid: profiled cells (basis engine)", total as u64);
            let g = crate::grid::engine::basis_grid(
                model,
                &rec.samples,
                rec.fs,
                base,
                &req.axes,
                &shared,
                req.samples,
                keep,
                &|d, _| obs.progress(d as u64),
            )?;
            match g {
                Some(g) => g,
                None => {
                    obs.end();
                    obs.message(
                        "grid: an axis is neither a nonlinear parameter nor a coefficient of the \
                         profiled basis (c0, a_l{n}, a_h{m}, k_km{m}, a_rp): the model's own \
                         profile scores the cells (f64 on the CPU, phases held at the start's)",
                    );
                    model_profile(obs)?
                }
            }
        }
        crate::grid::Surface::Model => model_profile(obs)?,
        crate::grid::Surface::Slice => {
            let (mut backend, why) = select_backend(req.backend).map_err(|e| fail!("{e}"))?;
            obs.message(&format!("grid: {why}"));
            obs.begin("grid: candidates", total as u64);
            crate::grid::evaluate_grid(
                model,
                &rec.samples,
                rec.fs,
                base,
                &req.axes,
                backend.as_mut(),
                keep,
                &|d, _| obs.progress(d as u64),
            )?
        }
    })
}

/// The record's true values of the axes' parameters, where its sidecar gives them all.
fn truth_at_axes(rec: &Record, axes: &[crate::grid::Axis]) -> Option<Vec<f64>> {
    rec.truth.as_ref().and_then(|t| {
        axes.iter()
            .map(|a| t.params.get(&a.name).copied())
            .collect()
    })
}

/// The surface's CSV and picture: both files whole or not at all (written to temporary
/// names, renamed at the end).
fn write_surface(rec: &Record, req: &GridRequest, g: &GridResult, model: &Model) -> Result<()> {
    let (csv_tmp, plot_tmp) = (records::temp_path(&req.csv), records::temp_path(&req.plot));
    let files = (|| -> Result<()> {
        crate::grid::write_csv(&csv_tmp, g)?;
        let truth = truth_at_axes(rec, &req.axes);
        crate::report::grid::plot(&plot_tmp, g, truth.as_deref(), model)?;
        std::fs::rename(&csv_tmp, &req.csv)
            .map_err(|e| fail!("{}: cannot write: {e}", req.csv.display()))?;
        std::fs::rename(&plot_tmp, &req.plot)
            .map_err(|e| fail!("{}: cannot write: {e}", req.plot.display()))?;
        Ok(())
    })();
    if files.is_err() {
        let _ = std::fs::remove_file(&csv_tmp);
        let _ = std::fs::remove_file(&plot_tmp);
    }
    files
}

/// The human summary: the evaluation's rate, the surface, the best cell, the refined
/// values (with the truth where known), the files.
#[allow(clippy::too_many_arguments)]
fn summary(
    rec: &Record,
    req: &GridRequest,
    model: &Model,
    g: &GridResult,
    refined: &FitResult,
    truth: Option<&[f64]>,
    n_starts: usize,
    total: usize,
) -> Vec<String> {
    let best_vals = &g.values[g.best_index];
    let rate = total as f64 * g.samples as f64 / g.seconds_eval;
    let mut summary = vec![format!(
        "grid: {total} candidates × {} samples in {:.2} s on {} ({:.3e} candidate-samples/s)",
        g.samples, g.seconds_eval, g.adapter, rate
    )];
    // each axis value in the unit `fit` prints it in (and `--vary ...:UNIT` accepts)
    let spec_unit = |name: &str| -> &str {
        model
            .params
            .specs
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.unit)
            .unwrap_or("")
    };
    let show = |name: &str, v: f64, typical: f64| -> String {
        let (f, u) = crate::grid::display_unit(spec_unit(name), typical);
        let u = if u.is_empty() {
            String::new()
        } else {
            format!(" {u}")
        };
        format!("{:.6}{u}", v / f)
    };
    let show_se = |name: &str, e: f64, typical: f64| -> String {
        let (f, u) = crate::grid::display_unit(spec_unit(name), typical);
        let u = if u.is_empty() {
            String::new()
        } else {
            format!(" {u}")
        };
        format!("{:.2e}{u}", e / f)
    };
    summary.push(surface_line(rec, g));
    let cell: Vec<String> = req
        .axes
        .iter()
        .zip(best_vals)
        .map(|(a, v)| format!("{} = {}", a.name, show(&a.name, *v, a.hi)))
        .collect();
    summary.push(format!(
        "best cell: {} (rel error {:.4} %)",
        cell.join(", "),
        100.0 * g.rel_error[g.best_index]
    ));
    let mut line = Vec::new();
    for a in &req.axes {
        let v = refined.params[&a.name];
        let e = refined.stderr.get(&a.name).copied().unwrap_or(f64::NAN);
        let t = truth
            .map(|t| {
                format!(
                    " (truth {})",
                    show(
                        &a.name,
                        t[req.axes.iter().position(|b| b.name == a.name).unwrap()],
                        a.hi
                    )
                )
            })
            .unwrap_or_default();
        line.push(format!(
            "{} = {} ± {}{t}",
            a.name,
            show(&a.name, v, a.hi),
            show_se(&a.name, e, a.hi)
        ));
    }
    summary.push(format!(
        "refined ({} starts, best rel error {:.4} %): {}",
        n_starts,
        100.0 * refined.rel_error,
        line.join(", ")
    ));
    summary.push(format!(
        "surface: {} and {}",
        req.csv.display(),
        req.plot.display()
    ));
    summary
}

/// The summary's line on what the surface is (basis engine, model profile or slice).
fn surface_line(rec: &Record, g: &GridResult) -> String {
    if g.engine == "basis" {
        format!(
            "surface: profile on the profiled basis (its coefficients solved per cell, ties restored; re-solved: {}); J over {} of {} samples ({:.2} s window{}), j in the CSV scaled to the record",
            g.resolved.join(", "),
            g.samples,
            rec.samples.len(),
            g.window_s,
            if g.samples < rec.samples.len() { ", --samples all for every sample" } else { "" }
        )
    } else if g.surface == crate::grid::Surface::Profile {
        format!(
            "surface: profile, {} linear parameters re-solved per cell ({}){}",
            g.resolved.len(),
            g.resolved.join(", "),
            if g.held_products.is_empty() {
                String::new()
            } else {
                format!("; held as products: {}", g.held_products.join(", "))
            }
        )
    } else {
        "surface: slice (every other parameter at the start's value)".into()
    }
}
