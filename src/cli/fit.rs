//! `pulsefit fit`: one record (its table, optionally its report) or several in parallel
//! (one row each, a summary CSV); the pump map turns g_d into d_gap.

use std::path::PathBuf;

use anyhow::{anyhow, Result};

use super::flags::{ModelFlags, RecordFlags, NOMINAL};
use super::open;
use super::out::{
    check_report_dir, declared_unit, fmt_amp, fmt_se, fmt_value, named, no_overwrite, outln,
    unit_for, write_json,
};
use pulsefit::app::{self, bad_input};
use pulsefit::fit::driver::FitResult;
use pulsefit::observe::Obs;
use pulsefit::physics::maps::PumpMap;

/// Fit the model; several files fit in parallel, one row per file
#[derive(clap::Args)]
pub struct Args {
    /// Records (files, or directories of records)
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Fit JSON to write (an array for several records)
    #[arg(long)]
    json: Option<PathBuf>,
    /// Summary table of a multi-record fit (CSV)
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Report directory: figures, index.html and the error ledger (single record)
    #[arg(long)]
    report: Option<PathBuf>,
    /// Pump map (JSON, from the simulator): report d_gap in µm from g_d
    #[arg(long)]
    map: Option<PathBuf>,
    /// Replace outputs of an earlier run (otherwise an existing --json or --summary, or a
    /// --report folder of another record, is refused)
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let files = app::expand_inputs(&a.files)?;
    let mut ins: Vec<(String, PathBuf)> =
        files.iter().flat_map(|f| app::record_inputs(f)).collect();
    ins.extend(named("--from", &a.model.from));
    ins.extend(named("--reference", &a.model.reference));
    ins.extend(named("--map", &a.map));
    let mut outs = named("--json", &a.json);
    outs.extend(named("--summary", &a.summary));
    app::check_outputs(&ins, &outs)?;
    no_overwrite(&outs, a.force)?;
    if let Some(dir) = &a.report {
        if files.len() != 1 {
            return Err(
                bad_input(format!("--report takes one record (got {})", files.len())).into(),
            );
        }
        check_report_dir("--report", dir, &files[0], a.force)?;
    }
    let map = a
        .map
        .as_deref()
        .map(pulsefit::physics::maps::load_map)
        .transpose()?;
    let mut req = a.model.request("fit", NOMINAL, obs)?;
    req.nameplate = a.rec.nameplate_search()?;
    if let Some(dir) = &a.report {
        let (r, _) = open(&files[0], &a.rec, &a.model)?;
        let (m, mut o) = app::fit_record(&r, &req)?;
        add_d_gap(&mut o.result, map.as_ref());
        for w in o.result.warnings.iter().filter(|w| !r.warnings.contains(w)) {
            eprintln!("warning: {w}");
        }
        print_fit(&o.result);
        let s = app::report_fit(&r, &req.spec, &m, &o, dir, true, None, None)?;
        if let Some(j) = &a.json {
            write_json(j, &o.result)?;
        }
        outln!(
            "report: {} (ledger: {} steps)",
            s.index.display(),
            s.ledger_steps
        );
        return Ok(());
    }
    let many = files.len() > 1;
    let results = if many {
        app::fit_many(&files, &a.rec.opts(), &req, &|r| add_d_gap(r, map.as_ref()))
    } else {
        // an error returns here: its kind (input or internal) sets the exit code
        let mut rec = app::load_record(&files[0], &a.rec.opts())?;
        app::fill_nameplate_for(&mut rec, req.nameplate.as_ref(), Some(&req.spec))?;
        app::check_record(&mut rec, req.orders)?;
        let mut r = app::fit_record(&rec, &req)?.1.result;
        add_d_gap(&mut r, map.as_ref());
        vec![(files[0].clone(), Ok(r))]
    };
    // the record's warnings and the fit's own, once
    for (_, r) in &results {
        if let Ok(r) = r {
            for w in &r.warnings {
                if many {
                    eprintln!("warning: {}: {w}", r.record);
                } else {
                    eprintln!("warning: {w}");
                }
            }
        }
    }
    report_many(results, a.json, a.summary, many)
}

/// Print and write the outcomes; a failed record is reported, listed, and fails the run.
fn report_many(
    results: Vec<app::RecordFit>,
    json: Option<PathBuf>,
    summary: Option<PathBuf>,
    many: bool,
) -> Result<()> {
    let mut ok = Vec::new();
    let mut failed: Vec<(String, String)> = Vec::new();
    let mut all_input = true;
    for (f, r) in &results {
        match r {
            Ok(res) => ok.push(res.clone()),
            Err(e) => {
                all_input &= e.is_input();
                let msg = e.one_line();
                let name = f.display().to_string();
                if msg.contains(&name) {
                    eprintln!("error: {msg}")
                } else {
                    eprintln!("error: {name}: {msg}")
                }
                failed.push((name, msg));
            }
        }
    }
    if !many {
        if let Some(res) = ok.first() {
            print_fit(res);
        }
    } else {
        print_rows(&ok, &failed);
    }
    let fail = |msg: String| -> anyhow::Error {
        if all_input {
            bad_input(msg).into()
        } else {
            anyhow!(msg)
        }
    };
    // nothing is written when no record could be fitted (earlier results stay)
    if ok.is_empty() {
        return Err(fail(format!(
            "no record could be fitted ({} failed)",
            failed.len()
        )));
    }
    if let Some(j) = json {
        if many {
            // input order; a failed record is {"record", "error"} in its place
            let arr = results
                .iter()
                .map(|(f, r)| match r {
                    Ok(res) => serde_json::to_value(res),
                    Err(e) => Ok(serde_json::json!({
                        "record": f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                        "path": f.display().to_string(),
                        "error": e.one_line(),
                    })),
                })
                .collect::<Result<Vec<_>, _>>()?;
            write_json(&j, &arr)?;
        } else {
            write_json(&j, &ok[0])?;
        }
    }
    if let Some(s) = summary {
        app::write_summary_csv(&s, &ok, &failed)?;
    }
    if !failed.is_empty() {
        let names: Vec<&str> = failed.iter().map(|f| f.0.as_str()).collect();
        return Err(fail(format!(
            "{} of {} records failed: {}",
            failed.len(),
            results.len(),
            names.join(", ")
        )));
    }
    Ok(())
}

/// One row per record of a multi-record fit.
fn print_rows(ok: &[FitResult], failed: &[(String, String)]) {
    outln!(
        "{:<32} {:>12} {:>11} {:>12} {:>10} {:>10}",
        "record",
        "f_r Hz",
        "rel error",
        "a_h1",
        "g_d",
        "k_m Hz²"
    );
    for res in ok {
        let g = |k: &str| {
            res.params
                .get(k)
                .map(|v| format!("{v:.5}"))
                .unwrap_or_else(|| "-".into())
        };
        outln!(
            "{:<32} {:>12.6} {:>10.4}% {:>12} {:>10} {:>10}",
            res.record,
            res.params["f_r"],
            100.0 * res.rel_error,
            fmt_amp(*res.params.get("a_h1").unwrap_or(&0.0), &res.unit),
            g("g_d"),
            g("k_m")
        );
    }
    for (name, _) in failed {
        outln!("{name:<32} failed (see stderr)");
    }
}

/// With a pump map, add the side clearance d_gap (m) inverted from g_d to the fit's
/// parameters (and its standard error).
fn add_d_gap(res: &mut FitResult, map: Option<&PumpMap>) {
    if let Some(m) = map {
        match pulsefit::physics::maps::d_gap_from_fit(&m.clearance, res) {
            Some((d, se)) => {
                res.params.insert("d_gap".into(), d);
                res.stderr.insert("d_gap".into(), se);
            }
            None if res.params.contains_key("g_d") => res.warnings.push(format!(
                "g_d = {:.5} is outside the pump map of {}: no d_gap",
                res.params["g_d"], m.pump_name
            )),
            None => {}
        }
    }
}

/// One fit's table: header, search summary, each parameter with its standard error in the
/// value's unit and scale.
pub fn print_fit(res: &FitResult) {
    outln!(
        "{}: model {} ({} free parameters), {} samples at {} Hz",
        res.record,
        res.model.join(","),
        res.n_free_params,
        res.n_samples,
        res.fs
    );
    outln!(
        "J = {:.6e} {}², rel error = {:.4} %, BIC = {:.1}, {} LM iterations in {:.1} s{}",
        res.j,
        res.unit,
        res.rel_error * 100.0,
        res.bic,
        res.iterations,
        res.seconds,
        if res.decimation > 1 {
            format!(
                " (windows from {} s on at f_s/{})",
                pulsefit::fit::decimate::MIN_WINDOW_S,
                res.decimation
            )
        } else {
            String::new()
        }
    );
    if res.screened > 0 {
        outln!(
            "batch screen: {} candidates in {:.2} s on {}; it changed the fit in {} window(s)",
            res.screened,
            res.screen_seconds,
            res.backend_detail,
            res.screen_moves
        );
    }
    if let Some(g) = &res.global_search {
        outln!(
            "global search: {} profiled candidates over f_r {:.4}–{:.4} Hz in {:.2} s ({} stages, last window {:.2} s, {} basin(s) to LM){}",
            g.candidates,
            g.f_r_range.0,
            g.f_r_range.1,
            g.seconds,
            g.stages,
            g.window_s,
            g.basins,
            match (g.better_basin, g.new_params.is_empty()) {
                (true, true) => "; it found a better basin than the spectral start",
                (true, false) => "; it found a better basin than the previous fit",
                _ => "",
            }
        );
    }
    outln!("{:<10} {:>22} {:>18}", "parameter", "value", "std. error");
    for (k, v) in &res.params {
        // the unit the effect declares (a user effect's from its model file), else by name
        let u = match res.units.get(k) {
            Some(d) => declared_unit(d, &res.unit),
            None => unit_for(k, &res.unit),
        };
        let note = if k == "d_gap" {
            "  (from g_d through the pump map)"
        } else if res.fixed.contains(k) {
            " (held)"
        } else if res.nonlinear_se.contains_key(k) {
            "  (≈: the model curves over ±2 SE, see warnings)"
        } else {
            ""
        };
        let se = if res.at_bound.contains(k) {
            "at bound".to_string()
        } else {
            fmt_se(&u, *v, res.stderr.get(k).copied().unwrap_or(f64::NAN))
        };
        outln!("{:<10} {:>22} {:>18}{note}", k, fmt_value(&u, *v), se);
    }
}
