//! Model specs (INTERFACE.md `--model SPEC`): a comma list of effect names
//! (`rotation,mesh,mesh_am`), a path to a model file (TOML) that lists effects and may define
//! custom line families, or a mix (`pump.toml,mesh_am`: the file's model plus effects, which
//! is what `--add` produces for a model file).
//!
//! Model file:
//! ```toml
//! effects = ["rotation", "mesh"]
//! [[family]]
//! name = "mesh2"
//! freq = "m*16*f_r + k*f_r/3"   # linear in f_r, f_z; integer indices with ranges below
//! m = [1, 3]
//! k = [-2, 2]
//! ```
//! ```toml
//! [[effect]]                    # a user effect: one additive term as a formula
//! name = "burst2"
//! term = "a_b * pulse(theta_rot - theta_0, kappa_b) * cos(mesh_phase(2) + psi_b)"
//! params = [
//!   { name = "a_b", unit = "Pa", lower = -1e9, upper = 1e9, default = 0.0 },
//!   { name = "theta_0", unit = "rad", default = 0.0 },
//!   { name = "kappa_b", unit = "1", lower = 1.0, upper = 400.0, default = 20.0 },
//!   { name = "psi_b", unit = "rad", default = 0.0, linear = false },
//! ]
//! ```
//! ```toml
//! [[effect]]                    # a user effect on the carriers: contributions with targets
//! name = "twice_mod"
//! terms = [
//!   { target = "envelope", orders = [1, 2], formula = "e{m} * cos(2*theta_rot + chi)" },
//!   { target = "phase", orders = [1, 2], formula = "b{m} * sin(2*theta_rot + chi)" },
//! ]
//! params = [
//!   { name = "e{m}", orders = [1, 2], unit = "Pa" },
//!   { name = "b{m}", orders = [1, 2], unit = "rad", lower = -1.0, upper = 1.0 },
//!   { name = "chi", unit = "rad" },
//! ]
//! ```
//! An `[[effect]]` with `term` is a [`FormulaEffect`] (formula language:
//! [`crate::model::expr`]); `linear` (optional) overrides the detection of linear
//! parameters, and may only remove. With `terms` it is a [`DescribedEffect`] (targets
//! additive, envelope, phase, gain, warp; envelope and phase need the carrier `orders`).
//! A parameter name with `{m}` is expanded over its own `orders`.
//! A family is the `line_family` effect: members at every combination of its index values
//! (inclusive ranges), frequency c·f_r with c from the formula (f_z = z f_r); members at
//! zero frequency are dropped, a negative frequency is the same line as its opposite, and
//! coinciding members are kept once.

use std::path::Path;

use super::effects::{
    effect_by_name, Contribution, DescribedEffect, Description, FamilyMember, FormulaEffect,
    LineFamily, Target,
};
use super::{Effect, Model, ModelConfig, ModelError, ParamSpec};

pub use super::family_formula::{parse_formula, Formula};

/// A user effect as written in a model file (`[[effect]]`).
#[derive(Debug, Clone, PartialEq)]
pub struct EffectDef {
    pub name: String,
    /// The one additive formula (`term = "..."`); empty when `terms` is given.
    pub term: String,
    /// Contributions with their targets (`terms = [{ target, orders, formula }]`): the effect
    /// is then a [`DescribedEffect`] (envelopes and phases of the carriers, a gain, a warp).
    pub terms: Vec<Contribution>,
    /// Parameters in declaration order (a name with `{m}` expanded over its `orders`), with
    /// an optional `linear` override (the `term` form only).
    pub params: Vec<(ParamSpec, Option<bool>)>,
}

/// A custom line family as written in a model file.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyDef {
    pub name: String,
    pub freq: String,
    /// Index name → inclusive range.
    pub ranges: Vec<(String, i64, i64)>,
}

/// A parsed spec: catalog effect names and custom families, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SpecParts {
    pub effects: Vec<String>,
    pub families: Vec<FamilyDef>,
    pub user_effects: Vec<EffectDef>,
    /// A gear train (`[[mesh]]` tables): its shafts' and meshes' effects are generated when
    /// the model is built ([`super::train`]), and it sets the tooth count z.
    pub train: Option<super::train::Train>,
}

/// Is this comma-list item a model file (rather than an effect name)?
fn is_path(item: &str) -> bool {
    item.contains('.') || item.contains('/') || item.contains('\\') || Path::new(item).is_file()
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
            let text = std::fs::read_to_string(item)
                .map_err(|e| ModelError::Bad(format!("model file {item}: {e}")))?;
            let p = parse_model_file(&text)
                .map_err(|e| ModelError::Bad(format!("model file {item}: {e}")))?;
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
    let v: toml::Value = toml::from_str(text).map_err(|e| format!("TOML: {}", e.message()))?;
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
        out.train = Some(super::train::Train::parse(m)?);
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
        for (i, fam) in arr.iter().enumerate() {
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
                let bad = || {
                    format!(
                        "family '{name}': index '{k}' must be [lo, hi] (integers) or one integer"
                    )
                };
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
            out.families.push(FamilyDef { name, freq, ranges });
        }
    }
    if let Some(f) = t.get("effect") {
        let arr = f
            .as_array()
            .ok_or("'effect' must be an array of tables ([[effect]])")?;
        for (i, e) in arr.iter().enumerate() {
            out.user_effects.push(parse_effect_def(e, i)?);
        }
    }
    Ok(out)
}

/// Units of user parameters as `&'static str` (the catalog's; others are leaked once per
/// model file, which is read once per run).
fn static_unit(u: &str) -> &'static str {
    match u {
        "Pa" => "Pa",
        "rad" => "rad",
        "1" | "" => "1",
        "Hz" => "Hz",
        "s" => "s",
        "Hz^2" => "Hz^2",
        other => Box::leak(other.to_string().into_boxed_str()),
    }
}

fn parse_effect_def(e: &toml::Value, i: usize) -> Result<EffectDef, String> {
    let et = e
        .as_table()
        .ok_or("'effect' must be an array of tables ([[effect]])")?;
    let name = et
        .get("name")
        .and_then(|v| v.as_str())
        .ok_or(format!("effect #{}: missing 'name'", i + 1))?
        .to_string();
    for k in et.keys() {
        if !["name", "term", "terms", "params"].contains(&k.as_str()) {
            return Err(format!(
                "effect '{name}': unknown key '{k}' (expected name, term or terms, params)"
            ));
        }
    }
    let (term, terms) = match (et.get("term"), et.get("terms")) {
        (Some(v), None) => (
            v.as_str()
                .ok_or(format!("effect '{name}': 'term' must be a formula (a string)"))?
                .to_string(),
            Vec::new(),
        ),
        (None, Some(v)) => (String::new(), parse_terms(&name, v)?),
        (Some(_), Some(_)) => {
            return Err(format!(
                "effect '{name}': give either 'term' (one additive formula) or 'terms', not both"
            ))
        }
        (None, None) => {
            return Err(format!(
                "effect '{name}': missing 'term' (a formula) or 'terms' (a list of {{ target, orders, formula }})"
            ))
        }
    };
    let arr = et.get("params").and_then(|v| v.as_array()).ok_or(format!(
        "effect '{name}': missing 'params' (an array of {{ name, unit, lower, upper, default }})"
    ))?;
    let mut params = Vec::new();
    for p in arr {
        let pt = p
            .as_table()
            .ok_or(format!("effect '{name}': each of 'params' must be a table"))?;
        let pname = pt
            .get("name")
            .and_then(|v| v.as_str())
            .ok_or(format!("effect '{name}': a parameter without 'name'"))?;
        let num = |k: &str| -> Result<Option<f64>, String> {
            match pt.get(k) {
                None => Ok(None),
                Some(toml::Value::Float(v)) => Ok(Some(*v)),
                Some(toml::Value::Integer(v)) => Ok(Some(*v as f64)),
                Some(_) => Err(format!(
                    "effect '{name}': parameter '{pname}': '{k}' must be a number"
                )),
            }
        };
        for k in pt.keys() {
            if ![
                "name", "unit", "lower", "upper", "default", "linear", "orders",
            ]
            .contains(&k.as_str())
            {
                return Err(format!(
                    "effect '{name}': parameter '{pname}': unknown key '{k}'"
                ));
            }
        }
        let unit = static_unit(pt.get("unit").and_then(|v| v.as_str()).unwrap_or("1"));
        let (dl, du) = if unit == "rad" {
            (-1e3, 1e3)
        } else {
            (-1e12, 1e12)
        };
        let lower = num("lower")?.unwrap_or(dl);
        let upper = num("upper")?.unwrap_or(du);
        let default = num("default")?.unwrap_or(0.0_f64.clamp(lower, upper));
        if !(lower <= default && default <= upper) || !lower.is_finite() || !upper.is_finite() {
            return Err(format!(
                "effect '{name}': parameter '{pname}': need finite lower ≤ default ≤ upper"
            ));
        }
        let linear = match pt.get("linear") {
            None => None,
            Some(v) => Some(v.as_bool().ok_or(format!(
                "effect '{name}': parameter '{pname}': 'linear' must be true or false"
            ))?),
        };
        if linear.is_some() && !terms.is_empty() {
            return Err(format!(
                "effect '{name}': parameter '{pname}': 'linear' is for the 'term' form (with 'terms' the linear parameters are derived from the contributions)"
            ));
        }
        let orders = match pt.get("orders") {
            None => None,
            Some(v) => Some(order_range(v).ok_or(format!(
                "effect '{name}': parameter '{pname}': 'orders' must be [lo, hi] with 1 ≤ lo ≤ hi ≤ 64"
            ))?),
        };
        match (pname.contains("{m}"), orders) {
            (true, Some((lo, hi))) => {
                for m in lo..=hi {
                    let n = pname.replace("{m}", &m.to_string());
                    params.push((ParamSpec::new(&n, unit, lower, upper, default), linear));
                }
            }
            (false, None) => {
                params.push((ParamSpec::new(pname, unit, lower, upper, default), linear))
            }
            (true, None) => {
                return Err(format!(
                "effect '{name}': parameter '{pname}': a name with {{m}} needs 'orders = [lo, hi]'"
            ))
            }
            (false, Some(_)) => {
                return Err(format!(
                    "effect '{name}': parameter '{pname}': 'orders' needs {{m}} in the name"
                ))
            }
        }
    }
    Ok(EffectDef {
        name,
        term,
        terms,
        params,
    })
}

/// An inclusive order range `[lo, hi]`, 1 ≤ lo ≤ hi ≤ 64.
fn order_range(v: &toml::Value) -> Option<(usize, usize)> {
    let a = v.as_array()?;
    let (lo, hi) = match a.as_slice() {
        [l, h] => (l.as_integer()?, h.as_integer()?),
        _ => return None,
    };
    (1 <= lo && lo <= hi && hi <= 64).then_some((lo as usize, hi as usize))
}

/// The `terms` of a user effect: each `{ target, orders, formula }`.
fn parse_terms(name: &str, v: &toml::Value) -> Result<Vec<Contribution>, String> {
    let arr = v.as_array().ok_or(format!(
        "effect '{name}': 'terms' must be a list of {{ target, orders, formula }}"
    ))?;
    if arr.is_empty() {
        return Err(format!("effect '{name}': 'terms' is empty"));
    }
    let mut out = Vec::new();
    for (i, t) in arr.iter().enumerate() {
        let tt = t
            .as_table()
            .ok_or(format!("effect '{name}': term #{}: must be a table", i + 1))?;
        for k in tt.keys() {
            if !["target", "orders", "formula"].contains(&k.as_str()) {
                return Err(format!(
                    "effect '{name}': term #{}: unknown key '{k}' (expected target, orders, formula)",
                    i + 1
                ));
            }
        }
        let target = match tt.get("target").and_then(|v| v.as_str()) {
            Some("additive") => Target::Additive,
            Some("envelope") => Target::Envelope,
            Some("phase") => Target::Phase,
            Some("gain") => Target::Gain,
            Some("warp") => Target::Warp,
            other => {
                return Err(format!(
                    "effect '{name}': term #{}: 'target' must be additive, envelope, phase, gain or warp (got {})",
                    i + 1,
                    other.map_or("nothing".to_string(), |o| format!("'{o}'"))
                ))
            }
        };
        let orders = match tt.get("orders") {
            None => None,
            Some(v) => Some(order_range(v).ok_or(format!(
                "effect '{name}': term #{}: 'orders' must be [lo, hi] with 1 ≤ lo ≤ hi ≤ 64",
                i + 1
            ))?),
        };
        if matches!(target, Target::Envelope | Target::Phase) != orders.is_some() {
            return Err(format!(
                "effect '{name}': term #{}: envelope and phase terms need 'orders' (the carriers they modulate), the others take none",
                i + 1
            ));
        }
        let formula = tt
            .get("formula")
            .and_then(|v| v.as_str())
            .ok_or(format!(
                "effect '{name}': term #{}: missing 'formula' (a string)",
                i + 1
            ))?
            .to_string();
        out.push(Contribution {
            target,
            orders,
            formula,
        });
    }
    Ok(out)
}

/// Build the effect of a user effect definition: a [`FormulaEffect`] (one additive term) or,
/// with `terms`, a [`DescribedEffect`].
pub fn build_user_effect(d: &EffectDef, cfg: &ModelConfig) -> Result<Box<dyn Effect>, ModelError> {
    if !valid_name(&d.name) {
        return Err(ModelError::Bad(format!(
            "effect '{}': name must be letters, digits and '_', starting with a letter",
            d.name
        )));
    }
    if super::CATALOG.contains(&d.name.as_str()) {
        return Err(ModelError::Bad(format!(
            "effect '{}': name is a catalog effect",
            d.name
        )));
    }
    let specs: Vec<ParamSpec> = d.params.iter().map(|p| p.0.clone()).collect();
    let lin: Vec<(String, bool)> = d
        .params
        .iter()
        .filter_map(|(p, l)| l.map(|l| (p.name.clone(), l)))
        .collect();
    if !d.terms.is_empty() {
        let desc = Description {
            params: specs,
            terms: d.terms.clone(),
            carrier: false,
        };
        return Ok(Box::new(
            DescribedEffect::new(&d.name, desc, cfg).map_err(ModelError::Bad)?,
        ));
    }
    Ok(Box::new(
        FormulaEffect::new(&d.name, &d.term, specs, &lin, cfg).map_err(ModelError::Bad)?,
    ))
}

fn valid_name(n: &str) -> bool {
    n.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Build the model a spec describes.
pub fn parse_spec(spec: &str, cfg: &ModelConfig) -> Result<Model, ModelError> {
    let parts = spec_parts(spec)?;
    build_model(&parts, cfg)
}

/// Build a model from parsed spec parts.
pub fn build_model(parts: &SpecParts, cfg: &ModelConfig) -> Result<Model, ModelError> {
    if let Some(train) = &parts.train {
        // the train's catalog effects first, its generated ones after the file's own
        let mut cfg = cfg.clone();
        cfg.teeth = train.teeth();
        let (catalog, generated) = train.parts(cfg.nl, cfg.m);
        let mut p = parts.clone();
        p.train = None;
        let mut names = catalog;
        names.retain(|n| !parts.effects.contains(n));
        names.extend(parts.effects.iter().cloned());
        p.effects = names;
        p.user_effects.extend(generated);
        let mut model = build_model(&p, &cfg)?;
        model.train = Some(train.clone());
        return Ok(model);
    }
    let mut effects: Vec<Box<dyn Effect>> = Vec::new();
    let mut seen: Vec<String> = Vec::new();
    for n in &parts.effects {
        if seen.contains(n) {
            return Err(ModelError::Duplicate(n.clone()));
        }
        effects.push(effect_by_name(n, cfg).ok_or_else(|| ModelError::UnknownEffect(n.clone()))?);
        seen.push(n.clone());
    }
    for f in &parts.families {
        if seen.contains(&f.name) {
            return Err(ModelError::Duplicate(f.name.clone()));
        }
        effects.push(Box::new(build_family(f, cfg)?));
        seen.push(f.name.clone());
    }
    for d in &parts.user_effects {
        if seen.contains(&d.name) {
            return Err(ModelError::Duplicate(d.name.clone()));
        }
        effects.push(build_user_effect(d, cfg)?);
        seen.push(d.name.clone());
    }
    Model::from_effects(effects, cfg.clone())
}

/// Build the `line_family` effect of a family definition.
pub fn build_family(f: &FamilyDef, cfg: &ModelConfig) -> Result<LineFamily, ModelError> {
    let bad = |m: String| ModelError::Bad(format!("family '{}': {m}", f.name));
    let ok_name = !f.name.is_empty()
        && f.name
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic())
        && f.name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !ok_name {
        return Err(bad(
            "name must be letters, digits and '_', starting with a letter".into(),
        ));
    }
    if super::CATALOG.contains(&f.name.as_str()) {
        return Err(bad("name is a catalog effect".into()));
    }
    let index_names: Vec<String> = f.ranges.iter().map(|r| r.0.clone()).collect();
    let formula = parse_formula(&f.freq, &index_names)
        .map_err(|e| bad(format!("freq \"{}\": {e}", f.freq)))?;
    let z = cfg.teeth as f64;
    let mut members: Vec<FamilyMember> = Vec::new();
    // checked: ranges are each ≤ 10 001 wide, but their product can overflow
    let total: i64 = f
        .ranges
        .iter()
        .try_fold(1i64, |t, r| {
            r.2.checked_sub(r.1)
                .and_then(|w| w.checked_add(1))
                .and_then(|w| t.checked_mul(w))
                .filter(|&t| t <= 2000)
        })
        .unwrap_or(i64::MAX);
    if total > 2000 {
        return Err(bad(format!("{total} members (at most 2000)")));
    }
    for q in 0..total {
        // mixed-radix enumeration, last index fastest
        let mut rem = q;
        let mut vals = vec![0i64; f.ranges.len()];
        for (i, r) in f.ranges.iter().enumerate().rev() {
            let w = r.2 - r.1 + 1;
            vals[i] = r.1 + rem % w;
            rem /= w;
        }
        let c = formula.eval(z, &vals).abs();
        if c > 1e-9
            && !members
                .iter()
                .any(|m| (m.order - c).abs() < 1e-9 * c.max(1.0))
        {
            members.push(FamilyMember {
                indices: vals,
                order: c,
            });
        }
    }
    if members.is_empty() {
        return Err(bad("no member at a non-zero frequency".into()));
    }
    Ok(LineFamily::new(&f.name, &f.freq, members))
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

    fn orders(freq: &str, ranges: &[(&str, i64, i64)]) -> Result<Vec<f64>, ModelError> {
        let f = FamilyDef {
            name: "fam".into(),
            freq: freq.into(),
            ranges: ranges
                .iter()
                .map(|(n, a, b)| (n.to_string(), *a, *b))
                .collect(),
        };
        let cfg = ModelConfig {
            teeth: 12,
            ..Default::default()
        };
        Ok(build_family(&f, &cfg)?
            .members()
            .iter()
            .map(|m| m.order)
            .collect())
    }

    #[test]
    fn formulas() {
        assert_eq!(
            orders("m*16*f_r + k*f_r/3", &[("m", 1, 1), ("k", -1, 1)]).unwrap(),
            vec![16.0 - 1.0 / 3.0, 16.0, 16.0 + 1.0 / 3.0]
        );
        assert_eq!(
            orders("m*f_z - k*f_r", &[("m", 2, 2), ("k", 1, 2)]).unwrap(),
            vec![23.0, 22.0]
        );
        assert_eq!(orders("2.5*f_r", &[]).unwrap(), vec![2.5]);
        assert_eq!(
            orders("(7.5 + k)*f_r", &[("k", -1, 1)]).unwrap(),
            vec![6.5, 7.5, 8.5]
        );
        assert_eq!(orders("-f_r + 2*f_r*k", &[("k", 0, 1)]).unwrap(), vec![1.0]);
        for bad in [
            "m*f_r", "2*k", "f_r*f_z", "k*f_r/", "k*f_r/m", "3 f_r", "(k*f_r", "k*f_r)", "k*f_r $",
            "", "k*f_r/0",
        ] {
            let e = orders(bad, &[("k", 1, 2)]);
            assert!(e.is_err(), "{bad} accepted");
            eprintln!("{bad:>10}: {}", e.unwrap_err());
        }
    }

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
