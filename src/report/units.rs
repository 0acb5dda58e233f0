//! Display units of the report: SI inside, kPa/MPa (or the record's own unit) on axes and in
//! tables, always printed with the unit.

/// A display scale: shown value = SI value / `factor`, in `unit`.
#[derive(Debug, Clone)]
pub(crate) struct Scale {
    pub factor: f64,
    pub unit: String,
}

impl Scale {
    pub fn show(&self, v: f64) -> f64 {
        v / self.factor
    }
}

/// The scale for signal values of magnitude up to `max_abs` in the record's unit `unit`:
/// pressures in kPa or MPa (Pa below 1 kPa), other units as they are.
pub(crate) fn signal_scale(unit: &str, max_abs: f64) -> Scale {
    let (factor, unit) = match unit {
        "Pa" if max_abs >= 1e6 => (1e6, "MPa".to_string()),
        "Pa" if max_abs >= 1e3 => (1e3, "kPa".to_string()),
        u => (1.0, u.to_string()),
    };
    Scale { factor, unit }
}

/// The display scale of a parameter in SI unit `unit` (MODEL.md spelling: "Pa", "Pa/Hz^2",
/// "Hz^2", "rad", …) with value `v`: pressures in kPa/MPa, powers written as superscripts.
pub(crate) fn param_scale(unit: &str, v: f64) -> Scale {
    let nice = |u: &str| u.replace("^2", "²").replace("^-1", "⁻¹");
    if let Some(rest) = unit.strip_prefix("Pa") {
        let (f, p) = if v.abs() >= 1e5 {
            (1e6, "MPa")
        } else {
            (1e3, "kPa")
        };
        return Scale {
            factor: f,
            unit: nice(&format!("{p}{rest}")),
        };
    }
    Scale {
        factor: 1.0,
        unit: if unit.is_empty() {
            "1".into()
        } else {
            nice(unit)
        },
    }
}

/// `v` to `digits` significant digits, plain for moderate magnitudes, else scientific.
pub(crate) fn sig(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().floor() as i32;
    if (-3..6).contains(&e) {
        let dec = (digits as i32 - 1 - e).max(0) as usize;
        format!("{v:.dec$}")
    } else {
        format!("{:.*e}", digits.saturating_sub(1), v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales() {
        let s = param_scale("Pa/Hz^2", 50281.0);
        assert_eq!((s.factor, s.unit.as_str()), (1e3, "kPa/Hz²"));
        assert!((s.show(1945.0) - 1.945).abs() < 1e-12);
        assert_eq!(param_scale("Pa", 5.3e5).unit, "MPa");
        assert_eq!(signal_scale("Pa", 530000.0).unit, "kPa");
        assert_eq!(signal_scale("V", 3.0).unit, "V");
        assert_eq!(sig(1.80512, 3), "1.81");
        assert_eq!(sig(20001.7, 6), "20001.7");
        assert_eq!(sig(1.2e-5, 3), "1.20e-5");
    }
}
