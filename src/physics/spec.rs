//! Pump description: the serde struct [`PumpSpec`] read from `data/pumps/*.toml`, its
//! validation (one-line errors naming the field), and the derived gear geometry
//! ([`GearGeometry`]: pitch/base/tip/casing radii, base pitch, contact ratio, tooth
//! thicknesses) that the kinematics, leakage and simulator share. All values SI.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::PhysicsError;

/// Two identical spur gears (driving + driven), involute, no profile shift.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearSpec {
    /// Tooth count z (both gears).
    pub teeth: usize,
    /// Module m, m.
    pub module: f64,
    /// Standard pressure angle α, degrees.
    pub pressure_angle_deg: f64,
    /// Face width b, m.
    pub face_width: f64,
    /// Addendum coefficient h_a* (addendum = h_a* m).
    pub addendum_coeff: f64,
    /// Dedendum coefficient h_f* (dedendum = h_f* m), > h_a*.
    pub dedendum_coeff: f64,
    /// Centre distance a, m (standard: m z). Sets the working pitch radius r_w = a/2.
    pub centre_distance: f64,
}

/// Clearances and the end-face (side) leakage path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClearanceSpec {
    /// Side (end-face) clearance per face, m: the paper's d_gap; the healthy value is d_ref.
    pub d_gap: f64,
    /// Radial tip clearance between tooth tips and casing bore, m.
    pub tip: f64,
    /// Eq. 3 radial end-face path: equivalent width w of the high-pressure land, m.
    pub side_path_width: f64,
    /// Eq. 3 radial end-face path: equivalent length L (tooth root to drained shaft bore), m.
    pub side_path_length: f64,
    /// Number of end faces leaking through the Eq. 3 path (2 gears x 2 faces = 4).
    pub side_faces: usize,
}

/// Casing sealing arc, angles of a tooth measured from the pitch point in the direction of
/// rotation (0 = tooth at the mesh; it then passes the inlet, the sealing arc, the outlet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CasingSpec {
    /// Angle where the tooth tip enters the casing bore (inlet-side edge), degrees.
    pub seal_start_deg: f64,
    /// Angle where the tooth tip leaves the bore into the outlet chamber, degrees.
    pub seal_end_deg: f64,
}

/// Hydraulic oil.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OilSpec {
    /// Bulk modulus B, Pa.
    pub bulk_modulus: f64,
    /// Dynamic viscosity μ, Pa s.
    pub viscosity: f64,
    /// Density ρ, kg/m³.
    pub density: f64,
}

/// Outlet circuit and operating point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircuitSpec {
    /// Shaft speed, r/min.
    pub speed_rpm: f64,
    /// Inlet (suction) pressure, Pa gauge.
    pub inlet_pressure: f64,
    /// Tank pressure downstream of the load orifice, Pa gauge.
    pub tank_pressure: f64,
    /// Outlet control volume V_out (pump outlet chamber + line to the load valve), m³.
    pub outlet_volume: f64,
    /// Load orifice discharge coefficient C_d.
    pub orifice_cd: f64,
    /// Load orifice area A, m² (see [`super::kinematics::orifice_area_for_pressure`]).
    pub orifice_area: f64,
    /// The mean outlet pressure the orifice was sized for, Pa gauge (documentation + check).
    pub target_mean_pressure: f64,
}

/// A pump: what `data/pumps/*.toml` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PumpSpec {
    /// Free-text name.
    pub name: String,
    pub gear: GearSpec,
    pub clearance: ClearanceSpec,
    pub casing: CasingSpec,
    pub oil: OilSpec,
    pub circuit: CircuitSpec,
}

/// Geometry derived from [`GearSpec`] (+ tip clearance). Radii in m, angles in rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GearGeometry {
    pub z: usize,
    /// Reference pitch radius r = m z / 2.
    pub r: f64,
    /// Working pitch radius r_w = a / 2.
    pub r_w: f64,
    /// Base radius r_b = r cos α.
    pub r_b: f64,
    /// Tip radius r_a = r + h_a* m.
    pub r_a: f64,
    /// Root radius r_f = r − h_f* m.
    pub r_f: f64,
    /// Casing bore radius r_c = r_a + tip clearance.
    pub r_c: f64,
    /// Working pressure angle α_w (cos α_w = r_b / r_w).
    pub alpha_w: f64,
    /// Base pitch p_b = 2π r_b / z.
    pub p_b: f64,
    /// Contact ratio ε of the pair.
    pub contact_ratio: f64,
    /// Length of the path of contact on either side of the pitch point (identical gears):
    /// sqrt(r_a² − r_b²) − r_w sin α_w.
    pub half_path: f64,
    /// Tooth thickness (arc) at the tip circle, m: the tip land length l_t of Eq. 2.
    pub tip_land: f64,
    /// Tooth height r_a − r_f: the width b_f of the path across a tooth end face (Eq. 2, 5).
    pub tooth_height: f64,
    /// Mean radius r_m = (r_a + r_f)/2 of the tooth end face (Eq. 2, 5 Couette term).
    pub r_m: f64,
    /// Tooth thickness at r_m: the length l_f of the path across a tooth end face.
    pub flank_land: f64,
    /// Face width b.
    pub b: f64,
}

fn inv(a: f64) -> f64 {
    a.tan() - a
}

impl GearGeometry {
    /// Arc tooth thickness at radius `r_x` (involute, no profile shift); below the base circle
    /// the thickness at the base circle is returned (radial flank approximation).
    pub fn tooth_thickness_at(&self, r_x: f64) -> f64 {
        let alpha = (self.r_b / self.r).acos();
        let rx = r_x.max(self.r_b);
        let ax = (self.r_b / rx).min(1.0).acos();
        2.0 * rx * (std::f64::consts::PI / (2.0 * self.z as f64) + inv(alpha) - inv(ax))
    }
}

fn err(msg: String) -> PhysicsError {
    PhysicsError::Invalid(msg)
}

fn check_range(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), PhysicsError> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(err(format!(
            "{name} = {v} {unit} is out of range [{lo}, {hi}] {unit}"
        )));
    }
    Ok(())
}

impl PumpSpec {
    /// Read and validate a pump file.
    pub fn load(path: impl AsRef<Path>) -> Result<PumpSpec, PhysicsError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| PhysicsError::Io {
            path: path.display().to_string(),
            msg: e.to_string(),
        })?;
        let spec = Self::from_toml_str(&text).map_err(|e| match e {
            PhysicsError::Parse { msg, .. } => PhysicsError::Parse {
                path: path.display().to_string(),
                msg,
            },
            PhysicsError::Invalid(m) => PhysicsError::Invalid(format!("{}: {m}", path.display())),
            other => other,
        })?;
        Ok(spec)
    }

    /// Parse and validate from TOML text.
    pub fn from_toml_str(text: &str) -> Result<PumpSpec, PhysicsError> {
        let spec: PumpSpec = toml::from_str(text).map_err(|e| PhysicsError::Parse {
            path: "<string>".into(),
            msg: e.message().replace('\n', " "),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Check every field and the derived geometry; the first problem is returned as one line.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        self.validate_gear()?;
        self.validate_circuit()?;
        self.validate_geometry()
    }

    /// The gear's fields: tooth count, module, angles, coefficients, centre distance.
    fn validate_gear(&self) -> Result<(), PhysicsError> {
        let g = &self.gear;
        if !(6..=40).contains(&g.teeth) {
            return Err(err(format!(
                "gear.teeth = {} is out of range [6, 40]",
                g.teeth
            )));
        }
        check_range("gear.module", g.module, 0.2e-3, 20e-3, "m")?;
        check_range(
            "gear.pressure_angle_deg",
            g.pressure_angle_deg,
            10.0,
            35.0,
            "deg",
        )?;
        check_range("gear.face_width", g.face_width, 1e-3, 0.3, "m")?;
        check_range("gear.addendum_coeff", g.addendum_coeff, 0.5, 1.5, "")?;
        check_range("gear.dedendum_coeff", g.dedendum_coeff, 0.6, 2.0, "")?;
        if g.dedendum_coeff <= g.addendum_coeff {
            return Err(err(format!(
                "gear.dedendum_coeff = {} must exceed gear.addendum_coeff = {} (root clearance)",
                g.dedendum_coeff, g.addendum_coeff
            )));
        }
        let a_std = g.module * g.teeth as f64;
        if !g.centre_distance.is_finite() || (g.centre_distance / a_std - 1.0).abs() > 0.05 {
            return Err(err(format!(
                "gear.centre_distance = {} m is more than 5 % from the standard m z = {} m",
                g.centre_distance, a_std
            )));
        }
        Ok(())
    }

    /// The clearances, the oil and the circuit.
    fn validate_circuit(&self) -> Result<(), PhysicsError> {
        let c = &self.clearance;
        check_range("clearance.d_gap", c.d_gap, 0.1e-6, 1e-3, "m")?;
        check_range("clearance.tip", c.tip, 1e-6, 1e-3, "m")?;
        check_range(
            "clearance.side_path_width",
            c.side_path_width,
            1e-4,
            1.0,
            "m",
        )?;
        check_range(
            "clearance.side_path_length",
            c.side_path_length,
            1e-4,
            1.0,
            "m",
        )?;
        if c.side_faces > 8 {
            return Err(err(format!(
                "clearance.side_faces = {} is out of range [0, 8]",
                c.side_faces
            )));
        }
        let o = &self.oil;
        check_range("oil.bulk_modulus", o.bulk_modulus, 1e8, 5e9, "Pa")?;
        check_range("oil.viscosity", o.viscosity, 1e-4, 5.0, "Pa s")?;
        check_range("oil.density", o.density, 500.0, 1500.0, "kg/m3")?;
        let k = &self.circuit;
        check_range("circuit.speed_rpm", k.speed_rpm, 10.0, 20000.0, "r/min")?;
        check_range("circuit.inlet_pressure", k.inlet_pressure, -1e5, 5e6, "Pa")?;
        check_range("circuit.tank_pressure", k.tank_pressure, -1e5, 5e6, "Pa")?;
        check_range("circuit.outlet_volume", k.outlet_volume, 1e-7, 1.0, "m3")?;
        check_range("circuit.orifice_cd", k.orifice_cd, 0.05, 1.0, "")?;
        check_range("circuit.orifice_area", k.orifice_area, 1e-10, 1e-2, "m2")?;
        check_range(
            "circuit.target_mean_pressure",
            k.target_mean_pressure,
            1e3,
            50e6,
            "Pa",
        )?;
        if k.target_mean_pressure <= k.inlet_pressure.max(k.tank_pressure) {
            return Err(err(format!(
                "circuit.target_mean_pressure = {} Pa must exceed the inlet and tank pressures",
                k.target_mean_pressure
            )));
        }
        Ok(())
    }

    /// The derived geometry (root clearance, contact ratio, involute contact, tip land) and
    /// the casing's sealing arc against it.
    fn validate_geometry(&self) -> Result<(), PhysicsError> {
        let g = &self.gear;
        let geo = self.geometry_unchecked();
        if geo.r_a + geo.r_f >= g.centre_distance {
            // tip of one gear would touch the root of the other: need r_a + r_f < a
            return Err(err(format!(
                "tip radius {:.4e} m + root radius {:.4e} m >= centre distance {:.4e} m (no root clearance)",
                geo.r_a, geo.r_f, g.centre_distance
            )));
        }
        if !(geo.contact_ratio > 1.0 && geo.contact_ratio < 2.0) {
            return Err(err(format!(
                "contact ratio {:.3} must lie in (1, 2) for the Manring-Kasaragadda flow model",
                geo.contact_ratio
            )));
        }
        if geo.p_b / 2.0 >= geo.r_w * geo.alpha_w.sin() {
            return Err(err(format!(
                "half base pitch {:.4e} m >= r_w sin(alpha_w) {:.4e} m: the sealing contact would leave the involute",
                geo.p_b / 2.0,
                geo.r_w * geo.alpha_w.sin()
            )));
        }
        if geo.tip_land.is_nan() || geo.tip_land <= 0.0 {
            return Err(err(format!(
                "tip land thickness {:.3e} m <= 0: pointed teeth",
                geo.tip_land
            )));
        }
        let cs = &self.casing;
        if !(cs.seal_start_deg > 0.0
            && cs.seal_start_deg < cs.seal_end_deg
            && cs.seal_end_deg < 360.0)
        {
            return Err(err(format!(
                "casing: need 0 < seal_start_deg ({}) < seal_end_deg ({}) < 360",
                cs.seal_start_deg, cs.seal_end_deg
            )));
        }
        let land_deg = (geo.tip_land / geo.r_a).to_degrees();
        if cs.seal_start_deg <= land_deg || cs.seal_end_deg >= 360.0 - land_deg {
            return Err(err(format!(
                "casing: seal_start_deg ({}) and seal_end_deg ({}) must keep one tip land ({:.1} deg) away from the mesh",
                cs.seal_start_deg, cs.seal_end_deg, land_deg
            )));
        }
        let arc = (cs.seal_end_deg - cs.seal_start_deg).to_radians();
        let need = 2.0 * std::f64::consts::PI / g.teeth as f64 + geo.tip_land / geo.r_a;
        if arc < need {
            return Err(err(format!(
                "casing sealing arc {:.1} deg is shorter than one tooth pitch + tip land ({:.1} deg): the pump would not seal",
                arc.to_degrees(),
                need.to_degrees()
            )));
        }
        Ok(())
    }

    fn geometry_unchecked(&self) -> GearGeometry {
        let g = &self.gear;
        let z = g.teeth;
        let zf = z as f64;
        let alpha = g.pressure_angle_deg.to_radians();
        let r = g.module * zf / 2.0;
        let r_w = g.centre_distance / 2.0;
        let r_b = r * alpha.cos();
        let r_a = r + g.addendum_coeff * g.module;
        let r_f = r - g.dedendum_coeff * g.module;
        let alpha_w = (r_b / r_w).min(1.0).acos();
        let p_b = 2.0 * std::f64::consts::PI * r_b / zf;
        let half_path = (r_a * r_a - r_b * r_b).sqrt() - r_w * alpha_w.sin();
        let contact_ratio = 2.0 * half_path / p_b;
        let mut geo = GearGeometry {
            z,
            r,
            r_w,
            r_b,
            r_a,
            r_f,
            r_c: r_a + self.clearance.tip,
            alpha_w,
            p_b,
            contact_ratio,
            half_path,
            tip_land: 0.0,
            tooth_height: r_a - r_f,
            r_m: 0.5 * (r_a + r_f),
            flank_land: 0.0,
            b: g.face_width,
        };
        geo.tip_land = geo.tooth_thickness_at(r_a);
        geo.flank_land = geo.tooth_thickness_at(geo.r_m);
        geo
    }

    /// Derived gear geometry (the spec is assumed valid: [`PumpSpec::load`] validates).
    pub fn geometry(&self) -> GearGeometry {
        self.geometry_unchecked()
    }

    /// Shaft angular speed ω, rad/s.
    pub fn omega(&self) -> f64 {
        self.circuit.speed_rpm * 2.0 * std::f64::consts::PI / 60.0
    }

    /// Rotational frequency f_r, Hz.
    pub fn f_r(&self) -> f64 {
        self.circuit.speed_rpm / 60.0
    }

    /// Mesh (tooth) frequency f_z = z f_r, Hz.
    pub fn f_z(&self) -> f64 {
        self.gear.teeth as f64 * self.f_r()
    }

    /// Load-orifice coefficient K with Q_load = K sqrt(p − p_tank): K = C_d A sqrt(2/ρ).
    pub fn orifice_k(&self) -> f64 {
        self.circuit.orifice_cd * self.circuit.orifice_area * (2.0 / self.oil.density).sqrt()
    }
}
