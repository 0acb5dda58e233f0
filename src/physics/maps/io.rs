//! The map file of one pump (JSON) and the map tables (CSV).

use std::path::Path;

use crate::error::Result;
use crate::{bail, fail};
use serde::{Deserialize, Serialize};

use super::*;

/// The map file of one pump (`data/pumps/<pump>.map.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PumpMap {
    pub format: u32,
    /// Pump file the map was built from (as given) and its name.
    pub pump_file: String,
    pub pump_name: String,
    pub teeth: usize,
    pub rpm: f64,
    pub clearance: ClearanceMap,
    #[serde(default)]
    pub breakage: Option<BreakageMap>,
}

pub fn save_map(path: &Path, map: &PumpMap) -> Result<()> {
    let text = serde_json::to_string_pretty(map)?;
    std::fs::write(path, text).map_err(|e| fail!("{}: cannot write: {e}", path.display()))
}

/// Read a map file written by [`save_map`].
pub fn load_map(path: &Path) -> Result<PumpMap> {
    let text =
        std::fs::read_to_string(path).map_err(|e| fail!("{}: cannot read: {e}", path.display()))?;
    let m: PumpMap = serde_json::from_str(&text)
        .map_err(|e| fail!("{}: not a pump map: {e}", path.display()))?;
    if m.format != MAP_FORMAT {
        bail!(
            "{}: map format {} (this build reads {MAP_FORMAT})",
            path.display(),
            m.format
        );
    }
    Ok(m)
}

/// CSV of the clearance map: d_gap_um, g_d, g_d_stderr, cubic-form g_d, rel_error, c0, mean p.
pub fn write_clearance_csv(path: &Path, map: &ClearanceMap) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).map_err(|e| fail!("{}: cannot write: {e}", path.display()))?;
    w.write_record([
        "d_gap_um",
        "g_d",
        "g_d_stderr",
        "g_d_cubic_form",
        "rel_error",
        "c0_pa",
        "mean_pressure_pa",
    ])?;
    for p in &map.points {
        let gc = 1.0 + map.kappa * ((p.d_gap / map.kappa_d_ref).powi(3) - 1.0);
        w.write_record([
            format!("{:.3}", p.d_gap * 1e6),
            format!("{:.7}", p.g_d),
            format!("{:.3e}", p.g_d_stderr),
            format!("{gc:.7}"),
            format!("{:.4e}", p.rel_error),
            format!("{:.1}", p.c0),
            format!("{:.1}", p.mean_pressure),
        ])?;
    }
    w.flush()?;
    Ok(())
}

/// CSV of the breakage map.
pub fn write_breakage_csv(path: &Path, map: &BreakageMap) -> Result<()> {
    let mut w =
        csv::Writer::from_path(path).map_err(|e| fail!("{}: cannot write: {e}", path.display()))?;
    let m = map.options.m;
    let mut head: Vec<String> = vec!["severity".into(), "pulse_norm_pa".into()];
    head.extend((1..=m).map(|i| format!("k_km{i}_K_m_pa")));
    head.extend((1..=m).map(|i| format!("k_km{i}_K_m_stderr_pa")));
    head.push("pulse_rev1_norm_pa".into());
    head.extend((1..=m).map(|i| format!("pulse_rev1_{i}_pa")));
    head.extend(
        [
            "theta_b",
            "kappa_b",
            "phi",
            "pulse_shaft_angle",
            "broken_tooth_mesh_angle",
            "am1_pa",
            "beta1",
            "a_l1_pa",
            "rel_error",
            "rel_error_no_pulse",
            "k_m_hz2",
            "k_m_stderr_hz2",
            "rel_error_shift",
            "contact_loss",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    w.write_record(&head)?;
    for p in &map.points {
        let mut row = vec![format!("{:.3}", p.severity), format!("{:.2}", p.pulse_norm)];
        row.extend(p.pulse.iter().map(|v| format!("{v:.2}")));
        row.extend(p.pulse_stderr.iter().map(|v| format!("{v:.3}")));
        row.push(format!("{:.2}", p.pulse_rev1_norm));
        row.extend(p.pulse_rev1.iter().map(|v| format!("{v:.2}")));
        row.extend([
            format!("{:.4}", p.theta_b),
            format!("{:.3}", p.kappa_b),
            format!("{:.4}", p.phi),
            format!("{:.4}", p.pulse_shaft_angle),
            format!("{:.4}", p.broken_tooth_mesh_angle),
            format!("{:.2}", p.am1),
            format!("{:.5}", p.beta1),
            format!("{:.2}", p.a_l1),
            format!("{:.4e}", p.rel_error),
            format!("{:.4e}", p.rel_error_no_pulse),
            format!("{:.3e}", p.k_m),
            format!("{:.3e}", p.k_m_stderr),
            format!("{:.4e}", p.rel_error_shift),
            p.contact_loss.to_string(),
        ]);
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}
