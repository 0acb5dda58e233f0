//! A spec split into its parts ([`SpecParts`]): catalog names, model files read and parsed
//! (`effects`, `[[family]]`, `[[effect]]`, `[[mesh]]` tables), and `--add`.

use std::path::Path;

use super::effect_def::parse_effect_def;
use super::limits::{MAX_MODEL_FILE_BYTES, MAX_USER_EFFECTS};
use crate::model::defs::{EffectDef, FamilyDef};
use crate::model::train::Train;
use crate::model::ModelError;

/// A parsed spec: catalog effect names and custom families, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SpecParts {
    pub effects: Vec<String>,
    pub families: Vec<FamilyDef>,
    pub user_effects: Vec<EffectDef>,
    /// A gear train (`[[mesh]]` tables): its shafts' and meshes' effects are generated when
    /// the model is built ([`crate::model::train`]), and it sets the tooth count z.
    pub train: Option<Train>,
}

/// Is this comma-list item a model file (rather than an effect name)?
fn is_path(item: &str) -> bool {
    item.contains('.') || item.contains('/') || item.contains('\\') || Path::new(item).is_file()
}

/// `spec` with each model file's path made absolute (canonical where the file exists), so
/// that a fit JSON's spec rebuilds the model from another directory.
pub fn absolute_spec(spec: &str) -> String {
    spec.split(',')
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .map(|item| {
            if is_path(item) {
                std::fs::canonicalize(item)
                    .map(|p| p.display().to_string())
                    .unwrap_or_else(|_| item.to_string())
            } else {
                item.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Split a spec into its effects and families (reads model files).
pub fn spec_parts(spec: &str) -> Result<SpecParts, ModelError> {
    let mut out = SpecParts::default();
    let items: Vec<&str> = spec
        .split(',')
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .collect();
    if items.is_empty() {
        return Err(ModelError::Bad("empty model spec".into()));
    }
    for item in items {
        if is_path(item) {
            let bad = |e: String| ModelError::Bad(format!("model file {item}: {e}"));
            // a size cap before reading: a model file is a few lines
            let len = std::fs::metadata(item)
                .map_err(|e| bad(e.to_string()))?
                .len();
            if len > MAX_MODEL_FILE_BYTES {
                return Err(bad(format!(
                    "{len} bytes, above the limit of {MAX_MODEL_FILE_BYTES} bytes for a model file"
                )));
            }
            let text = std::fs::read_to_string(item).map_err(|e| bad(e.to_string()))?;
            let mut p = parse_model_file(&text).map_err(bad)?;
            for f in &mut p.families {
                f.file = item.to_string();
            }
            for d in &mut p.user_effects {
                d.file = item.to_string();
            }
            out.effects.extend(p.effects);
            out.families.extend(p.families);
            out.user_effects.extend(p.user_effects);
            if p.train.is_some() {
                if out.train.is_some() {
                    return Err(ModelError::Bad(format!(
                        "model file {item}: a second gear train ([[mesh]] tables in two files)"
                    )));
                }
                out.train = p.train;
            }
        } else {
            out.effects.push(item.to_string());
        }
    }
    Ok(out)
}

/// Parse the text of a model file.
pub fn parse_model_file(text: &str) -> Result<SpecParts, String> {
    // toml's messages span lines ("invalid inline table\nexpected `}`"): one line here
    let v: toml::Value = toml::from_str(text)
        .map_err(|e| format!("TOML: {}", e.message().trim().replace(['\n', '\r'], "; ")))?;
    let t = v.as_table().ok_or("not a TOML table")?;
    let mut out = SpecParts::default();
    for (k, _) in t {
        if k != "effects" && k != "family" && k != "effect" && k != "mesh" {
            return Err(format!(
                "unknown key '{k}' (expected 'effects', [[family]], [[effect]] and [[mesh]] tables)"
            ));
        }
    }
    if let Some(m) = t.get("mesh") {
        out.train = Some(Train::parse(m)?);
    }
    if let Some(e) = t.get("effects") {
        let arr = e
            .as_array()
            .ok_or("'effects' must be an array of effect names")?;
        for x in arr {
            out.effects.push(
                x.as_str()
                    .ok_or("'effects' must be an array of effect names")?
                    .to_string(),
            );
        }
    }
    if let Some(f) = t.get("family") {
        let arr = f
            .as_array()
            .ok_or("'family' must be an array of tables ([[family]])")?;
        if arr.len() > MAX_USER_EFFECTS {
            return Err(format!(
                "{} [[family]] tables, above the limit of {MAX_USER_EFFECTS}",
                arr.len()
            ));
        }
        for (i, fam) in arr.iter().enumerate() {
            out.families.push(parse_family(fam, i)?);
        }
    }
    if let Some(f) = t.get("effect") {
        let arr = f
            .as_array()
            .ok_or("'effect' must be an array of tables ([[effect]])")?;
        if arr.len() > MAX_USER_EFFECTS {
            return Err(format!(
                "{} [[effect]] tables, above the limit of {MAX_USER_EFFECTS}",
                arr.len()
            ));
        }
        for (i, e) in arr.iter().enumerate() {
            out.user_effects.push(parse_effect_def(e, i)?);
        }
    }
    Ok(out)
}

/// One `[[family]]` table: its name, its `freq` formula, and its index ranges.
fn parse_family(fam: &toml::Value, i: usize) -> Result<FamilyDef, String> {
    let ft = fam
        .as_table()
        .ok_or("'family' must be an array of tables ([[family]])")?;
    let name = ft
        .get("name")
        .and_then(|v| v.as_str())
        .ok_or(format!("family #{}: missing 'name'", i + 1))?
        .to_string();
    let freq = ft
        .get("freq")
        .and_then(|v| v.as_str())
        .ok_or(format!(
            "family '{name}': missing 'freq' (a formula in f_r, f_z and indices)"
        ))?
        .to_string();
    let mut ranges = Vec::new();
    for (k, v) in ft {
        if k == "name" || k == "freq" {
            continue;
        }
        let bad =
            || format!("family '{name}': index '{k}' must be [lo, hi] (integers) or one integer");
        let (lo, hi) = match v {
            toml::Value::Integer(n) => (*n, *n),
            toml::Value::Array(a) if a.len() == 2 => (
                a[0].as_integer().ok_or_else(bad)?,
                a[1].as_integer().ok_or_else(bad)?,
            ),
            _ => return Err(bad()),
        };
        if hi < lo {
            return Err(format!(
                "family '{name}': index '{k}' range [{lo}, {hi}] is empty"
            ));
        }
        // i128: lo = i64::MIN, hi = i64::MAX must not overflow
        if hi as i128 - lo as i128 > 10_000 {
            return Err(format!("family '{name}': index '{k}' range too large"));
        }
        ranges.push((k.clone(), lo, hi));
    }
    Ok(FamilyDef {
        name,
        freq,
        ranges,
        file: String::new(),
    })
}

/// `--add EFFECT`: the spec with one more effect (unchanged when already present).
pub fn add_effect(spec: &str, effect: &str) -> String {
    let effect = effect.trim();
    let spec = spec.trim().trim_end_matches(',');
    if effect.is_empty() {
        return spec.to_string();
    }
    if spec.is_empty() {
        return effect.to_string();
    }
    let present = match spec_parts(spec) {
        Ok(p) => {
            p.effects.iter().any(|e| e == effect)
                || p.families.iter().any(|f| f.name == effect)
                || p.user_effects.iter().any(|d| d.name == effect)
        }
        Err(_) => spec.split(',').any(|s| s.trim() == effect),
    };
    if present {
        spec.to_string()
    } else {
        format!("{spec},{effect}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_effect_specs() {
        assert_eq!(
            add_effect("rotation,mesh", "mesh_am"),
            "rotation,mesh,mesh_am"
        );
        assert_eq!(add_effect("rotation,mesh", "mesh"), "rotation,mesh");
        assert_eq!(add_effect("", "mesh"), "mesh");
    }
}
