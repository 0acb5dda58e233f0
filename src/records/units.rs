//! `Unit`: parsing of unit names, their labels and their factors to SI (Pa). Only pressure
//! units have a factor other than 1; the others are carried as they are.

use std::path::PathBuf;

use super::{RecordError, Unit};

/// Pa per psi (exact from the definition: 1 lbf/in² = 4.4482216152605 N / 0.0254² m²).
pub const PA_PER_PSI: f64 = 4.4482216152605 / (0.0254 * 0.0254);

impl Unit {
    /// All units, in label order.
    pub const ALL: [Unit; 9] = [
        Unit::Pa,
        Unit::KPa,
        Unit::MPa,
        Unit::Bar,
        Unit::Psi,
        Unit::Raw,
        Unit::V,
        Unit::G,
        Unit::MPerS2,
    ];

    /// Parse a unit name. Exact labels (`Pa`, `kPa`, `MPa`, `bar`, `psi`, `raw`, `V`, `g`,
    /// `m/s2`) always work; other spellings are accepted case-insensitively except where the
    /// case carries meaning: `mpa`/`mPa` are refused (milli- or mega-pascal?), `MPA` is MPa.
    /// Also accepted: `m/s^2`, `m/s²`, `volt`, `volts`.
    pub fn parse(s: &str) -> Result<Unit, RecordError> {
        let t = s.trim();
        for u in Unit::ALL {
            if t == u.label() {
                return Ok(u);
            }
        }
        if t == "MPA" {
            return Ok(Unit::MPa);
        }
        let l = t.to_ascii_lowercase();
        let u = match l.as_str() {
            "pa" | "pascal" => Some(Unit::Pa),
            "kpa" => Some(Unit::KPa),
            "bar" => Some(Unit::Bar),
            "psi" => Some(Unit::Psi),
            "raw" => Some(Unit::Raw),
            "v" | "volt" | "volts" => Some(Unit::V),
            "g" => Some(Unit::G),
            "m/s2" | "m/s^2" | "m/s²" | "m s-2" => Some(Unit::MPerS2),
            _ => None,
        };
        if let Some(u) = u {
            return Ok(u);
        }
        let hint = if l == "mpa" {
            " (write MPa for megapascal; millipascal is not supported)".to_string()
        } else {
            String::new()
        };
        Err(RecordError::UnknownUnit {
            path: PathBuf::new(),
            name: t.to_string(),
            hint,
        })
    }

    /// Factor that takes a value in this unit to SI: Pa for pressure units, 1 otherwise.
    pub fn to_si_factor(&self) -> f64 {
        match self {
            Unit::Pa => 1.0,
            Unit::KPa => 1e3,
            Unit::MPa => 1e6,
            Unit::Bar => 1e5,
            Unit::Psi => PA_PER_PSI,
            Unit::Raw | Unit::V | Unit::G | Unit::MPerS2 => 1.0,
        }
    }

    /// Canonical label (what `parse` accepts exactly, and what outputs print).
    pub fn label(&self) -> &'static str {
        match self {
            Unit::Pa => "Pa",
            Unit::KPa => "kPa",
            Unit::MPa => "MPa",
            Unit::Bar => "bar",
            Unit::Psi => "psi",
            Unit::Raw => "raw",
            Unit::V => "V",
            Unit::G => "g",
            Unit::MPerS2 => "m/s2",
        }
    }

    /// Whether this is a pressure unit (converted to Pa on load).
    pub fn is_pressure(&self) -> bool {
        matches!(
            self,
            Unit::Pa | Unit::KPa | Unit::MPa | Unit::Bar | Unit::Psi
        )
    }

    /// The unit samples carry after loading: Pa for pressure units, else itself.
    pub fn si(&self) -> Unit {
        if self.is_pressure() {
            Unit::Pa
        } else {
            *self
        }
    }
}

impl std::fmt::Display for Unit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}
