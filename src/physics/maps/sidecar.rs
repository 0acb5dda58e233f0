//! Simulated records: one record of the lumped-parameter pump and its sidecar with the
//! physical truth.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::Result;

use super::super::sim::{simulate, SimOptions, SimResult};
use super::super::spec::PumpSpec;
use crate::records::{self, Sidecar, Truth, Unit};

/// Simulate the pump of `spec_path` with `opts` and write the record (format by extension,
/// samples in Pa) and its sidecar: fs, rpm, teeth, unit, and `[truth]` with `f_r`, `f_z`,
/// `d_gap` (m) as parameters and the physical truth under `[truth.extra]` (pump file and
/// name, d_ref, d_gap_um, breakage, broken tooth and its mesh angle, seal arc, seed, noise,
/// quantisation, substeps, theta_start, mean pressure, mean flow and leakage, contact loss).
pub fn simulate_record(spec_path: &Path, opts: &SimOptions, out_path: &Path) -> Result<SimResult> {
    let spec = PumpSpec::load(spec_path)?;
    let r = simulate(&spec, opts)?;
    records::write_record(out_path, &r.pressure, r.fs, Unit::Pa)?;
    records::write_sidecar(out_path, &sim_sidecar(&spec, spec_path, opts, &r))?;
    Ok(r)
}

/// The sidecar of a simulated record (see [`simulate_record`]).
pub fn sim_sidecar(spec: &PumpSpec, spec_path: &Path, opts: &SimOptions, r: &SimResult) -> Sidecar {
    use toml::Value as V;
    let mut extra: BTreeMap<String, V> = BTreeMap::new();
    let mut put = |k: &str, v: V| {
        extra.insert(k.to_string(), v);
    };
    put(
        "generator",
        V::String("pulsefit physics simulator (lumped outlet volume, RK4)".into()),
    );
    put("pump_file", V::String(spec_path.display().to_string()));
    put("pump_name", V::String(spec.name.clone()));
    put("d_ref", V::Float(spec.clearance.d_gap));
    put("d_gap", V::Float(r.d_gap));
    put("d_gap_um", V::Float(r.d_gap * 1e6));
    put("breakage", V::Float(r.breakage));
    put("broken_tooth", V::Integer(opts.broken_tooth as i64));
    put(
        "broken_tooth_mesh_angle",
        V::Float(r.broken_tooth_mesh_angle),
    );
    put(
        "broken_tooth_seal_arc",
        V::Array(vec![
            V::Float(r.broken_tooth_seal_arc.0),
            V::Float(r.broken_tooth_seal_arc.1),
        ]),
    );
    put("theta_start", V::Float(r.theta_start));
    put("duration", V::Float(opts.duration));
    put("substeps", V::Integer(opts.substeps as i64));
    put("warmup", V::Float(opts.warmup));
    if let Some(q) = opts.quantization_pa {
        put("quantization_pa", V::Float(q));
    }
    put("mean_pressure", V::Float(r.mean_pressure));
    put("mean_flow", V::Float(r.mean_flow));
    put("leakage_mean", V::Float(r.leakage_mean));
    put("contact_loss", V::Boolean(r.contact_loss));
    let params = BTreeMap::from([
        ("f_r".to_string(), r.f_r),
        ("f_z".to_string(), r.f_z),
        ("d_gap".to_string(), r.d_gap),
    ]);
    Sidecar {
        fs: Some(r.fs),
        rpm: Some(spec.circuit.speed_rpm),
        teeth: Some(r.teeth as u32),
        unit: Some("Pa".into()),
        truth: Some(Truth {
            model: vec![],
            nl: None,
            m: None,
            noise_pa: Some(opts.noise_pa),
            seed: Some(opts.seed),
            params,
            extra,
        }),
        ..Default::default()
    }
}
