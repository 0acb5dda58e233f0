//! Printing: stdout lines that end quietly on a closed pipe, JSON files, warnings, and the
//! units every printed number carries (SI inside; kPa/MPa/µm where users expect them).

use std::path::{Path, PathBuf};

use anyhow::Result;

/// `println!` that ends the program quietly when stdout is closed (`pulsefit spectrum F |
/// head`): a reader that has seen enough is not an error, and `println!` would panic.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($t)*) {
            $crate::cli::out::quiet_exit(e);
        }
    }};
}
pub(crate) use outln;

pub fn quiet_exit(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("error: cannot write to stdout: {e}");
    std::process::exit(1);
}

/// The output folder of a command's default outputs when the user names none (the walk's
/// `--out`, spectrum's plot): outputs never pile up in the working directory.
pub const DEFAULT_OUT: &str = "out";

/// Refuse to replace an earlier result: an output file that exists is an error naming it
/// and `--force`, unless `force`. Checked before any work.
pub fn no_overwrite(outs: &[(String, PathBuf)], force: bool) -> Result<()> {
    if force {
        return Ok(());
    }
    for (flag, p) in outs {
        if p.exists() {
            return Err(pulsefit::app::bad_input(format!(
                "{flag} {}: exists (an earlier result); name another file, or pass --force \
                 to replace it",
                p.display()
            ))
            .into());
        }
    }
    Ok(())
}

/// A report folder collects the fits of one record (each fit adds a step to its ledger and
/// redraws the page); a folder holding another record's report is refused unless `force`,
/// which starts its ledger afresh.
pub fn check_report_dir(flag: &str, dir: &Path, record: &Path, force: bool) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(pulsefit::app::bad_input(format!(
            "{flag} {}: is a file, expected a folder",
            dir.display()
        ))
        .into());
    }
    let name = record
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ledger = pulsefit::report::read_ledger(dir).unwrap_or_default();
    if let Some(other) = ledger.iter().find(|e| e.record != name) {
        if !force {
            return Err(pulsefit::app::bad_input(format!(
                "{flag} {}: holds the report of another record ({}); name another folder, \
                 or pass --force to replace it",
                dir.display(),
                other.record
            ))
            .into());
        }
        for f in ["ledger.json", "ledger.csv"] {
            let _ = std::fs::remove_file(dir.join(f));
        }
    }
    Ok(())
}

/// (what, path) for `app::check_outputs`.
pub fn named(what: &str, p: &Option<PathBuf>) -> Vec<(String, PathBuf)> {
    p.iter().map(|p| (what.to_string(), p.clone())).collect()
}

pub fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    Ok(pulsefit::app::write_file(
        path,
        serde_json::to_string_pretty(v)?.as_bytes(),
    )?)
}

pub fn warn(r: &pulsefit::records::Record) {
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
}

/// An amplitude in the record's unit: kPa for pressure records.
pub fn fmt_amp(v: f64, unit: &str) -> String {
    if unit == "Pa" {
        format!("{:.4} kPa", v / 1e3)
    } else {
        format!("{v:.4e} {unit}")
    }
}

/// The SI unit of a public parameter (`Pa` stands for the record's unit).
pub fn param_unit(k: &str) -> &'static str {
    if k == "f_r" {
        "Hz"
    } else if k == "k_m" {
        "Hz^2"
    } else if k.starts_with("psi")
        || k.starts_with("zeta")
        || k.starts_with("theta")
        || k == "phi"
        || k.starts_with("beta")
    {
        "rad"
    } else if k.starts_with("k_km") {
        "Pa/Hz^2"
    } else if k == "g_d" || k.starts_with("kappa") {
        "1"
    } else if k == "d_gap" {
        "m"
    } else {
        "Pa"
    }
}

/// A parameter's unit for a record in `record_unit` (pressures in the record's unit).
pub fn unit_for(k: &str, record_unit: &str) -> String {
    declared_unit(param_unit(k), record_unit)
}

/// The display unit of a parameter whose declared (SI) unit is known: "Pa" is the record's.
pub fn declared_unit(unit: &str, record_unit: &str) -> String {
    match unit {
        "Pa" => record_unit.to_string(),
        "Pa/Hz^2" if record_unit != "Pa" => format!("{record_unit}/Hz^2"),
        u => u.to_string(),
    }
}

/// The display scale of a unit: (factor, label), e.g. Pa → (1e-3, "kPa").
fn scale_of(unit: &str, typical: f64) -> (f64, String) {
    match unit {
        "Pa" if typical.abs() >= 1e5 => (1e-6, "MPa".into()),
        "Pa" => (1e-3, "kPa".into()),
        "Pa/Hz^2" => (1e-3, "kPa/Hz²".into()),
        "Hz^2" => (1.0, "Hz²".into()),
        "m" => (1e6, "µm".into()),
        u => (1.0, u.into()),
    }
}

/// A value in the unit users expect (kPa, MPa, µm …), always with the unit.
pub fn fmt_value(unit: &str, v: f64) -> String {
    let (f, u) = scale_of(unit, v);
    match unit {
        "rad" => format!("{v:.5} rad"),
        "Hz" => format!("{v:.6} Hz"),
        "Hz^2" => format!("{v:.6} Hz²"),
        "Pa" | "Pa/Hz^2" | "m" => format!("{:.4} {u}", v * f),
        _ => format!("{v:.6} {u}"),
    }
}

/// A standard error in the scale of its value (`a_h1 20.0017 kPa ± 1.805e-3 kPa`).
pub fn fmt_se(unit: &str, value: f64, se: f64) -> String {
    let (f, u) = scale_of(unit, value);
    format!("{:.3e} {u}", se * f)
}
