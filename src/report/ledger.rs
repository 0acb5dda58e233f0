//! The error ledger of a record: one row per fit (model, parameter count, rel error, BIC,
//! time), kept beside the report as `ledger.json` (the source) and `ledger.csv`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ReportError;
use crate::fit::driver::FitResult;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LedgerEntry {
    /// 1, 2, … in order of appending.
    pub step: usize,
    pub record: String,
    /// The model spec (or effect list) of the fit.
    pub model: String,
    /// Free parameters.
    pub n_params: usize,
    pub rel_error: f64,
    pub j: f64,
    pub bic: f64,
    /// Fit time, s.
    pub seconds: f64,
    /// When the entry was appended (UTC, RFC 3339).
    pub time: String,
}

impl LedgerEntry {
    /// Entry of a fit (`step` and `time` are set by [`append_ledger`]).
    pub fn from_fit(record: &str, model: &str, fit: &FitResult) -> Self {
        LedgerEntry {
            step: 0,
            record: record.to_string(),
            model: model.to_string(),
            n_params: fit.n_free_params,
            rel_error: fit.rel_error,
            j: fit.j,
            bic: fit.bic,
            seconds: fit.seconds,
            time: String::new(),
        }
    }
}

/// The ledger in `dir` (empty when there is none yet).
pub fn read_ledger(dir: &Path) -> Result<Vec<LedgerEntry>, ReportError> {
    let p = dir.join("ledger.json");
    if !p.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&p)?;
    serde_json::from_str(&text).map_err(|e| ReportError::Ledger(format!("{}: {e}", p.display())))
}

/// Append an entry to `dir/ledger.json` and rewrite `dir/ledger.csv`; returns the ledger.
pub fn append_ledger(dir: &Path, mut entry: LedgerEntry) -> Result<Vec<LedgerEntry>, ReportError> {
    std::fs::create_dir_all(dir)?;
    let mut all = read_ledger(dir)?;
    entry.step = all.len() + 1;
    if entry.time.is_empty() {
        entry.time = now_rfc3339();
    }
    all.push(entry);
    let json =
        serde_json::to_string_pretty(&all).map_err(|e| ReportError::Ledger(e.to_string()))?;
    std::fs::write(dir.join("ledger.json"), json)?;
    let mut w = csv::Writer::from_path(dir.join("ledger.csv"))
        .map_err(|e| ReportError::Ledger(e.to_string()))?;
    for e in &all {
        w.serialize(e)
            .map_err(|e| ReportError::Ledger(e.to_string()))?;
    }
    w.flush()?;
    Ok(all)
}

/// Current UTC time as RFC 3339 (seconds).
pub fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let days = secs.div_euclid(86400);
    let rem = secs.rem_euclid(86400);
    // civil from days (H. Hinnant)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}
