//! Building a pump's maps (simulate, fit, tabulate) and writing them: the map JSON, the
//! healthy reference fit, the tables and their figures.

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::physics::maps::*;
use crate::physics::maps::{plot_breakage_map, plot_clearance_map};
use crate::physics::PumpSpec;

/// Build both maps for the pump file `spec_path` and write `<out_stem>.map.json`,
/// `<out_stem>.clearance.csv/.svg`, `<out_stem>.breakage.csv/.svg`, and the healthy
/// reference fit `<out_stem>.reference.json` (a `--reference` for fits of this pump).
pub fn build_and_write_maps(
    spec_path: &Path,
    d_values: &[f64],
    severities: &[f64],
    clearance_opts: &MapOptions,
    breakage_opts: &MapOptions,
    out_stem: &Path,
) -> Result<PumpMap> {
    let spec = PumpSpec::load(spec_path)?;
    let clearance = clearance_map(&spec, d_values, clearance_opts)?;
    let breakage = if severities.is_empty() {
        None
    } else {
        Some(breakage_map(&spec, severities, breakage_opts)?)
    };
    let map = PumpMap {
        format: MAP_FORMAT,
        pump_file: spec_path.display().to_string(),
        pump_name: spec.name.clone(),
        teeth: spec.gear.teeth,
        rpm: spec.circuit.speed_rpm,
        clearance,
        breakage,
    };
    let with = |suffix: &str| -> PathBuf {
        let mut s = out_stem.as_os_str().to_owned();
        s.push(suffix);
        PathBuf::from(s)
    };
    save_map(&with(".map.json"), &map)?;
    std::fs::write(
        with(".reference.json"),
        serde_json::to_string_pretty(&map.clearance.reference)?,
    )?;
    write_clearance_csv(&with(".clearance.csv"), &map.clearance)?;
    plot_clearance_map(
        &with(".clearance.svg"),
        &map.clearance,
        &format!("{}: g_d vs side clearance", spec.name),
    )?;
    if let Some(b) = &map.breakage {
        write_breakage_csv(&with(".breakage.csv"), b)?;
        plot_breakage_map(
            &with(".breakage.svg"),
            b,
            &format!("{}: breakage pulse vs severity", spec.name),
        )?;
    }
    Ok(map)
}
