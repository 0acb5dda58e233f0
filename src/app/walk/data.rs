//! `walk` on the shipped data directory: the healthy fit, the worn record against it, and
//! the breakage record from the nominal model until nothing more pays.

use std::path::Path;

use crate::error::{bad_input, Error, Result};
use crate::fail;
use crate::fit::driver::FitResult;
use crate::records::{self, LoadOptions, Record};

use super::super::{
    checks::{check_record, write_file, Orders},
    fitting::{fit_record, record_name, FitRequest},
    report::{diagnose_observed, report_fit},
};
use super::flat;

/// The main job on a data directory: fit the healthy record, fit the breakage record with
/// the nominal model, diagnose, add what it names, refit (until nothing more pays for its
/// parameters), and the wear record against the healthy reference. Each line goes to `say` as it is known (the CLI prints it);
/// progress goes to `obs`.
/// Each record's step goes on when another fails (the wear step needs the healthy fit);
/// other record files in the directory are named as not used; any failure makes the
/// walk an error at the end that lists the failed steps.
pub fn walk(data: &Path, out: &Path, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    if !data.is_dir() {
        return Err(bad_input(format!("{}: not a directory", data.display())));
    }
    const USED: [&str; 3] = ["healthy.npy", "wear.npy", "breakage.npy"];
    let mut others: Vec<String> = std::fs::read_dir(data)
        .map_err(|e| fail!("{}: {e}", data.display()))?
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
    std::fs::create_dir_all(out).map_err(|e| fail!("{}: {e}", out.display()))?;
    let mut failed: Vec<(String, Error)> = Vec::new();
    let healthy = walk_healthy(data, out, base, say);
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
            if let Err(e) = walk_wear(data, h, base, say) {
                say(&format!("   error: {}", flat(&e)));
                failed.push(("wear.npy".into(), e));
            }
        }
        None => say("2. the worn record: skipped (it needs the healthy fit as its reference)"),
    }
    if let Err(e) = walk_breakage(data, out, base, say) {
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
    if failed.iter().all(|f| f.1.is_input()) {
        Err(bad_input(msg))
    } else {
        Err(Error::Failed(msg))
    }
}

fn walk_load(path: &Path) -> Result<Record> {
    let mut r = records::load(path, &LoadOptions::default())?;
    check_record(&mut r, Orders::default())?;
    Ok(r)
}

fn walk_healthy(
    data: &Path,
    out: &Path,
    base: &FitRequest,
    say: &dyn Fn(&str),
) -> Result<FitResult> {
    let nominal = crate::model::NOMINAL;
    let healthy = walk_load(&data.join("healthy.npy"))?;
    let req = FitRequest {
        spec: nominal.into(),
        ..base.clone()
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

fn walk_wear(data: &Path, h: &FitResult, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = crate::model::NOMINAL;
    let wear = walk_load(&data.join("wear.npy"))?;
    let wreq = FitRequest {
        spec: format!("{nominal},clearance_gain"),
        reference: Some(h.clone()),
        ..base.clone()
    };
    let (_, w) = fit_record(&wear, &wreq)?;
    say(&format!("2. the worn record against the healthy reference: g_d = {:.4} ± {:.1e} (rel error {:.3} %)", w.result.params["g_d"], w.result.stderr["g_d"], 100.0 * w.result.rel_error));
    Ok(())
}

fn walk_breakage(data: &Path, out: &Path, base: &FitRequest, say: &dyn Fn(&str)) -> Result<()> {
    let nominal = crate::model::NOMINAL;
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
            ..base.clone()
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
        let d = diagnose_observed(&brk, &spec, &model, &fit, None, &base.obs)?;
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
        // from the diagnosis' whole-record refit of model + effect, else the current fit
        let start = d
            .full_refit(&best.effect)
            .cloned()
            .unwrap_or_else(|| fit.result.clone());
        let (m2, f2) = fit_record(
            &brk,
            &FitRequest {
                spec: spec.clone(),
                from: Some(start),
                ..base.clone()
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
