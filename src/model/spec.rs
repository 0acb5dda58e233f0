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

use std::collections::BTreeSet;

use super::effects::{
    effect_by_name, Contribution, DescribedEffect, Description, FamilyMember, FormulaEffect,
    LineFamily, Target,
};
use super::expr::eval::{Samples, Tape};
use super::expr::{Expr, S};
use super::{Effect, Model, ModelConfig, ModelError, ParamSpec};

pub use super::family_formula::{parse_formula, Formula};

// Caps of model files (docs/INPUT_LIMITS.md, "Model files"): each checked before any work.

/// Size of a model file on disk.
pub const MAX_MODEL_FILE_BYTES: u64 = 1 << 20;
/// `[[effect]]` tables, and `[[family]]` tables, per file.
pub const MAX_USER_EFFECTS: usize = 64;
/// Parameters of one user effect (after `{m}` expansion).
pub const MAX_EFFECT_PARAMS: usize = 256;
/// Contributions of one `terms` effect (after expansion over their orders).
pub const MAX_CONTRIBUTIONS: usize = 256;
/// Characters of an effect, parameter or unit name.
pub const MAX_NAME_CHARS: usize = 64;
/// Characters of one formula.
pub const MAX_FORMULA_CHARS: usize = 100_000;
/// Top-level additive terms of one formula.
pub const MAX_ADDITIVE_TERMS: usize = 256;
/// Operations of one checked formula.
pub const MAX_FORMULA_NODES: usize = 4_096;
/// Highest multiple of f_r of a phase (`order(q)`, `mesh_phase(m)`, `line(m, n)`), and of
/// a family member's frequency.
pub const MAX_PHASE_ORDER: u64 = 100_000;
/// Estimated work per sample of the user effects of a model ([`Size::cost`]): a fit's
/// Jacobian costs about this many operations per sample (the catalog's full model is a
/// few hundred).
pub const MAX_MODEL_COST: u64 = 50_000;
/// Angles over one revolution at which every formula must be finite at its start values.
pub const START_ANGLES: usize = 64;
/// Names the formula language gives a meaning (a parameter so named would be shadowed).
pub const RESERVED: &[&str] = &["t", "pi", "theta", "theta_rot", "gain"];

pub use super::defs::{EffectDef, FamilyDef};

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
        if arr.len() > MAX_USER_EFFECTS {
            return Err(format!(
                "{} [[family]] tables, above the limit of {MAX_USER_EFFECTS}",
                arr.len()
            ));
        }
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
            out.families.push(FamilyDef {
                name,
                freq,
                ranges,
                file: String::new(),
            });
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
    if name.chars().count() > MAX_NAME_CHARS {
        return Err(format!(
            "effect '{}': 'name' is longer than {MAX_NAME_CHARS} characters",
            clip(&name)
        ));
    }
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
    if term.chars().count() > MAX_FORMULA_CHARS {
        return Err(format!(
            "effect '{name}': 'term': {} characters, above the limit of {MAX_FORMULA_CHARS} for a formula",
            term.chars().count()
        ));
    }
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
        if pname.chars().count() > MAX_NAME_CHARS {
            return Err(format!(
                "effect '{name}': parameter '{}': 'name' is longer than {MAX_NAME_CHARS} characters",
                clip(pname)
            ));
        }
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
        let unit_text = match pt.get("unit") {
            None => "1",
            Some(v) => v.as_str().ok_or(format!(
                "effect '{name}': parameter '{pname}': 'unit' must be a string"
            ))?,
        };
        if unit_text.chars().count() > MAX_NAME_CHARS || unit_text.chars().any(char::is_control) {
            return Err(format!(
                "effect '{name}': parameter '{pname}': 'unit' must be at most {MAX_NAME_CHARS} printable characters"
            ));
        }
        let unit = static_unit(unit_text);
        let (dl, du) = if unit == "rad" {
            (-1e3, 1e3)
        } else {
            (-1e12, 1e12)
        };
        let field = |k: &str, v: f64| -> Result<f64, String> {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!(
                    "effect '{name}': parameter '{pname}': '{k}' = {v} is not finite"
                ))
            }
        };
        let lower = field("lower", num("lower")?.unwrap_or(dl))?;
        let upper = field("upper", num("upper")?.unwrap_or(du))?;
        // ordered before any use (f64::clamp panics on lower > upper)
        if lower >= upper {
            return Err(format!(
                "effect '{name}': parameter '{pname}': 'lower' = {lower} is not below 'upper' = {upper} (the bounds must be ordered, lower < upper)"
            ));
        }
        let default = field(
            "default",
            num("default")?.unwrap_or(0.0_f64.clamp(lower, upper)),
        )?;
        if !(lower <= default && default <= upper) {
            return Err(format!(
                "effect '{name}': parameter '{pname}': 'default' = {default} is outside [lower, upper] = [{lower}, {upper}]"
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
    if params.len() > MAX_EFFECT_PARAMS {
        return Err(format!(
            "effect '{name}': 'params': {} parameters, above the limit of {MAX_EFFECT_PARAMS} per effect",
            params.len()
        ));
    }
    for (i, (p, _)) in params.iter().enumerate() {
        if !valid_name(&p.name) || p.name.len() > MAX_NAME_CHARS {
            return Err(format!(
                "effect '{name}': parameter '{}': a name must be letters, digits and '_', starting with a letter, at most {MAX_NAME_CHARS} characters",
                clip(&p.name)
            ));
        }
        if RESERVED.contains(&p.name.as_str()) {
            return Err(format!(
                "effect '{name}': parameter '{}': the name is reserved by the formula language ({})",
                p.name,
                RESERVED.join(", ")
            ));
        }
        if params[..i].iter().any(|(q, _)| q.name == p.name) {
            return Err(format!(
                "effect '{name}': parameter '{}' is declared twice in 'params'",
                p.name
            ));
        }
    }
    Ok(EffectDef {
        name,
        term,
        terms,
        params,
        file: String::new(),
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
    if arr.len() > MAX_CONTRIBUTIONS {
        return Err(format!(
            "effect '{name}': 'terms': {} contributions, above the limit of {MAX_CONTRIBUTIONS}",
            arr.len()
        ));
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
        if formula.chars().count() > MAX_FORMULA_CHARS {
            return Err(format!(
                "effect '{name}': term #{}: 'formula': {} characters, above the limit of {MAX_FORMULA_CHARS} for a formula",
                i + 1,
                formula.chars().count()
            ));
        }
        out.push(Contribution {
            target,
            orders,
            formula,
        });
    }
    Ok(out)
}

/// Build the effect of a user effect definition: a [`FormulaEffect`] (one additive term) or,
/// with `terms`, a [`DescribedEffect`]. Checked before it is built: the size of each
/// formula ([`MAX_ADDITIVE_TERMS`], [`MAX_FORMULA_NODES`], [`MAX_PHASE_ORDER`]) and its
/// estimated cost ([`MAX_MODEL_COST`]); after: every formula finite, with finite
/// derivatives, at the start values over a revolution.
pub fn build_user_effect(d: &EffectDef, cfg: &ModelConfig) -> Result<Box<dyn Effect>, ModelError> {
    user_effect(d, cfg)
        .map(|(e, _)| e)
        .map_err(|m| ModelError::Bad(format!("{}{m}", from_file(&d.file))))
}

/// "model file F: " for a definition read from file F.
fn from_file(file: &str) -> String {
    if file.is_empty() {
        String::new()
    } else {
        format!("model file {file}: ")
    }
}

/// The effect and its estimated cost per sample ([`Size::cost`]).
fn user_effect(d: &EffectDef, cfg: &ModelConfig) -> Result<(Box<dyn Effect>, u64), String> {
    if !valid_name(&d.name) {
        return Err(format!(
            "effect '{}': name must be letters, digits and '_', starting with a letter",
            clip(&d.name)
        ));
    }
    if super::CATALOG.contains(&d.name.as_str()) {
        return Err(format!("effect '{}': name is a catalog effect", d.name));
    }
    let specs: Vec<ParamSpec> = d.params.iter().map(|p| p.0.clone()).collect();
    let lin: Vec<(String, bool)> = d
        .params
        .iter()
        .filter_map(|(p, l)| l.map(|l| (p.name.clone(), l)))
        .collect();
    if !d.terms.is_empty() {
        let desc = Description {
            params: specs.clone(),
            terms: d.terms.clone(),
            carrier: false,
        };
        let n_expanded: usize = desc
            .terms
            .iter()
            .map(|c| c.orders.map_or(1, |(lo, hi)| hi + 1 - lo))
            .sum();
        if n_expanded > MAX_CONTRIBUTIONS {
            return Err(format!(
                "effect '{}': 'terms': {n_expanded} contributions over their orders, above the limit of {MAX_CONTRIBUTIONS}",
                d.name
            ));
        }
        // sizes first (a bad formula is reported by DescribedEffect::new below)
        let mut cost = 0;
        if let Ok(exprs) = desc.exprs(cfg) {
            for (i, (t, m, e)) in exprs.iter().enumerate() {
                let what = contribution_name(&desc, i, *t, *m);
                cost += size_of(&d.name, &what, e)?.cost;
            }
            check_cost(&d.name, cost)?;
        }
        let eff = DescribedEffect::new(&d.name, desc.clone(), cfg)?;
        let exprs = desc
            .exprs(cfg)
            .map_err(|e| format!("effect '{}': {e}", d.name))?;
        let mut x: Vec<f64> = specs.iter().map(|p| p.default).collect();
        x.push(1.0); // the mesh gain g of the formulas' `gain`
        let mut names: Vec<String> = specs.iter().map(|p| p.name.clone()).collect();
        names.push("gain".into());
        for (i, (t, m, e)) in exprs.iter().enumerate() {
            let what = contribution_name(&desc, i, *t, *m);
            check_finite(&d.name, &what, e, &names, &x)?;
        }
        return Ok((Box::new(eff), cost));
    }
    let names: Vec<String> = specs.iter().map(|p| p.name.clone()).collect();
    let mut cost = 0;
    if let Ok(e) = Expr::new(&d.term, &names, cfg.teeth) {
        cost = size_of(&d.name, "'term'", &e)?.cost;
        check_cost(&d.name, cost)?;
    }
    let eff = FormulaEffect::new(&d.name, &d.term, specs, &lin, cfg)?;
    // the effect's local parameters: the declared ones, then φ when `theta` added it
    let all = eff.params(cfg);
    let x: Vec<f64> = all.iter().map(|p| p.default).collect();
    let names: Vec<String> = all.iter().map(|p| p.name.clone()).collect();
    check_finite(&d.name, "'term'", eff.expr(), &names, &x)?;
    Ok((Box::new(eff), cost))
}

/// "term #2 (envelope, m = 1)": which contribution of a `terms` list.
fn contribution_name(desc: &Description, i: usize, t: Target, m: usize) -> String {
    // exprs() expands each contribution over its orders, in order
    let mut k = 0;
    for (j, c) in desc.terms.iter().enumerate() {
        let n = c.orders.map_or(1, |(lo, hi)| hi + 1 - lo);
        if i < k + n {
            let target = format!("{t:?}").to_lowercase();
            return if c.orders.is_some() {
                format!("'terms' #{} ({target}, m = {m})", j + 1)
            } else {
                format!("'terms' #{} ({target})", j + 1)
            };
        }
        k += n;
    }
    format!("'terms' #{}", i + 1)
}

/// What a checked formula costs to evaluate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Size {
    /// Top-level additive terms (a + b − c: 3).
    pub additive_terms: usize,
    /// Operations of the formula tree.
    pub nodes: usize,
    /// Estimated work per sample and per Jacobian evaluation: Σ over operations of
    /// 1 + the derivative slots it carries (forward mode, as [`crate::model::expr::eval::Tape`]).
    pub cost: u64,
    /// Highest |multiple of θ_rot| of a phase.
    pub max_order: u64,
}

/// Measure a checked formula ([`Size`]).
pub fn measure(e: &Expr) -> Size {
    fn additive(s: &S) -> usize {
        match s {
            S::Add(a, b) | S::Sub(a, b) => additive(a) + additive(b),
            S::Neg(a) => additive(a),
            _ => 1,
        }
    }
    // returns the derivative slots of `s` (parameters; usize::MAX for θ_rot)
    fn walk(s: &S, z: &mut Size) -> BTreeSet<usize> {
        z.nodes += 1;
        let d = match s {
            S::Num(_) | S::T => BTreeSet::new(),
            S::Param(i) => BTreeSet::from([*i]),
            S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => walk(a, z),
            S::Ratio(a) => {
                // a clock at a ratio reads θ_rot
                let mut d = walk(a, z);
                d.insert(usize::MAX);
                d
            }
            S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => {
                let mut d = walk(a, z);
                d.extend(walk(b, z));
                d
            }
            S::Cos(p) | S::Sin(p) => {
                z.max_order = z.max_order.max(p.mult.unsigned_abs());
                let mut d = walk(&p.off, z);
                if p.mult != 0 {
                    d.insert(usize::MAX);
                }
                d
            }
        };
        z.cost = z.cost.saturating_add(1 + d.len() as u64);
        d
    }
    let mut z = Size {
        additive_terms: additive(&e.body),
        max_order: e.mult.unsigned_abs(),
        ..Size::default()
    };
    walk(&e.body, &mut z);
    z
}

/// The size caps of one formula.
fn size_of(effect: &str, what: &str, e: &Expr) -> Result<Size, String> {
    let z = measure(e);
    if z.additive_terms > MAX_ADDITIVE_TERMS {
        return Err(format!(
            "effect '{effect}': {what}: {} additive terms, above the limit of {MAX_ADDITIVE_TERMS} per formula: split it into several effects or use a family",
            z.additive_terms
        ));
    }
    if z.nodes > MAX_FORMULA_NODES {
        return Err(format!(
            "effect '{effect}': {what}: {} operations, above the limit of {MAX_FORMULA_NODES} per formula",
            z.nodes
        ));
    }
    if z.max_order > MAX_PHASE_ORDER {
        return Err(format!(
            "effect '{effect}': {what}: a phase at order {} of f_r, above the limit of {MAX_PHASE_ORDER}",
            z.max_order
        ));
    }
    Ok(z)
}

fn check_cost(effect: &str, cost: u64) -> Result<(), String> {
    if cost > MAX_MODEL_COST {
        return Err(format!(
            "effect '{effect}': estimated cost {cost} operations per sample (each operation times the derivatives it carries), above the limit of {MAX_MODEL_COST}: the fit would not end in reasonable time; use fewer terms or parameters"
        ));
    }
    Ok(())
}

/// Evaluate a formula (value and derivatives) at the start values `x` over one revolution
/// ([`START_ANGLES`] angles at the default shaft speed); refuse a non-finite one, naming
/// the formula and the parameters it reads.
fn check_finite(
    effect: &str,
    what: &str,
    e: &Expr,
    names: &[String],
    x: &[f64],
) -> Result<(), String> {
    let n = START_ANGLES;
    let f_r = 17.5; // the model's default shaft speed (Hz): t spans one revolution
    let rot_cyc: Vec<f64> = (0..n).map(|k| k as f64 / n as f64).collect();
    let t: Vec<f64> = rot_cyc.iter().map(|c| c / f_r).collect();
    let rot_int = vec![0.0; n];
    let s = Samples {
        t: &t,
        rot_int: &rot_int,
        rot_cyc: &rot_cyc,
    };
    let tape = Tape::of(e);
    let np = e.params.len();
    let deps: Vec<usize> = tape.out_deps().to_vec();
    let mut bad: Option<(usize, String)> = None;
    tape.eval(x, &s, true, |i, v, d| {
        if bad.is_some() {
            return;
        }
        if !v.is_finite() {
            bad = Some((i, format!("its value is {v}")));
            return;
        }
        for &j in &deps {
            if !d[j].is_finite() {
                let by = if j < np {
                    format!("'{}'", e.params[j])
                } else {
                    "theta_rot".into()
                };
                bad = Some((i, format!("its derivative by {by} is {}", d[j])));
                return;
            }
        }
    });
    let Some((i, why)) = bad else {
        return Ok(());
    };
    let used: Vec<String> = (0..np.min(names.len()))
        .filter(|&j| e.body.reads_param(j))
        .take(8)
        .map(|j| format!("{} = {}", names[j], x[j]))
        .collect();
    Err(format!(
        "effect '{effect}': {what} is not finite at the start values: {why} at theta_rot = {:.3} rad (angle {} of {n} over a revolution) with {}: change the formula or the parameters' 'default'",
        2.0 * std::f64::consts::PI * rot_cyc[i],
        i + 1,
        if used.is_empty() {
            "no parameters".to_string()
        } else {
            used.join(", ")
        }
    ))
}

fn valid_name(n: &str) -> bool {
    n.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A name for a message: at most 40 characters.
fn clip(n: &str) -> String {
    if n.chars().count() <= 40 {
        n.to_string()
    } else {
        format!("{}…", n.chars().take(40).collect::<String>())
    }
}

/// Build the model a spec describes.
pub fn parse_spec(spec: &str, cfg: &ModelConfig) -> Result<Model, ModelError> {
    let parts = spec_parts(spec)?;
    build_model(&parts, cfg)
}

/// The parameter names the model's catalog effects declare, with their effect: a user
/// parameter may not take one (`phi`, the shared rotation angle, excepted).
fn catalog_params(effects: &[Box<dyn Effect>], cfg: &ModelConfig) -> Vec<(String, String)> {
    let mut v = vec![
        ("c0".to_string(), "the model (mean pressure)".to_string()),
        ("f_r".to_string(), "the model (shaft frequency)".to_string()),
    ];
    for e in effects {
        for p in e.params(cfg) {
            v.push((p.name, format!("catalog effect '{}'", e.name())));
        }
    }
    v
}

/// Build a model from parsed spec parts. Names are unique across the whole model: effects
/// (catalog, families, user effects) and the parameters of families and user effects
/// (against those of the model's catalog effects, `c0`, `f_r`, and each other's).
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
    let mut taken = catalog_params(&effects, cfg);
    let claim = |taken: &mut Vec<(String, String)>,
                 file: &str,
                 owner: &str,
                 p: &str|
     -> Result<(), ModelError> {
        if p == "phi" {
            return Ok(()); // the model's one rotation angle, shared by design
        }
        if let Some((_, by)) = taken.iter().find(|(n, _)| n == p) {
            return Err(ModelError::Bad(format!(
                "{}{owner}: parameter '{p}': the name is already a parameter of {by}: names must be unique across the model",
                from_file(file)
            )));
        }
        taken.push((
            p.to_string(),
            format!(
                "{owner}{}",
                if file.is_empty() {
                    String::new()
                } else {
                    format!(" (in {file})")
                }
            ),
        ));
        Ok(())
    };
    for f in &parts.families {
        if seen.contains(&f.name) {
            return Err(ModelError::Duplicate(f.name.clone()));
        }
        let fam = build_family(f, cfg)?;
        for p in fam.params(cfg) {
            claim(
                &mut taken,
                &f.file,
                &format!("family '{}'", f.name),
                &p.name,
            )?;
        }
        effects.push(Box::new(fam));
        seen.push(f.name.clone());
    }
    let mut cost = 0u64;
    for d in &parts.user_effects {
        if seen.contains(&d.name) {
            return Err(ModelError::Duplicate(d.name.clone()));
        }
        for (p, _) in &d.params {
            claim(
                &mut taken,
                &d.file,
                &format!("effect '{}'", d.name),
                &p.name,
            )?;
        }
        let (e, c) = user_effect(d, cfg)
            .map_err(|m| ModelError::Bad(format!("{}{m}", from_file(&d.file))))?;
        cost = cost.saturating_add(c);
        if cost > MAX_MODEL_COST {
            return Err(ModelError::Bad(format!(
                "{}effect '{}': the user effects together cost an estimated {cost} operations per sample, above the limit of {MAX_MODEL_COST}: the fit would not end in reasonable time",
                from_file(&d.file),
                d.name
            )));
        }
        effects.push(e);
        seen.push(d.name.clone());
    }
    let model = Model::from_effects(effects, cfg.clone())?;
    if !parts.user_effects.is_empty() || !parts.families.is_empty() {
        // each formula is finite alone; their sum on the carriers can still overflow
        // (two envelopes of 1e308, found by tests/fuzz_model.rs)
        let n = START_ANGLES;
        let mut y = vec![0.0; n];
        model.eval_range(&model.defaults(), n as f64 * 17.5, 0, &mut y);
        if let Some(k) = y.iter().position(|v| !v.is_finite()) {
            let names: Vec<String> = parts
                .user_effects
                .iter()
                .map(|d| format!("effect '{}'", d.name))
                .chain(
                    parts
                        .families
                        .iter()
                        .map(|f| format!("family '{}'", f.name)),
                )
                .collect();
            let file = parts
                .user_effects
                .first()
                .map(|d| d.file.as_str())
                .or(parts.families.first().map(|f| f.file.as_str()))
                .unwrap_or("");
            return Err(ModelError::Bad(format!(
                "{}{}: the model is not finite at its start values ({} at angle {} of {n} over a revolution), though each formula is: their sum overflows; lower the parameters' 'default' or bounds",
                from_file(file),
                names.join(", "),
                y[k],
                k + 1
            )));
        }
    }
    Ok(model)
}

/// Build the `line_family` effect of a family definition.
pub fn build_family(f: &FamilyDef, cfg: &ModelConfig) -> Result<LineFamily, ModelError> {
    let bad = |m: String| {
        ModelError::Bad(format!(
            "{}family '{}': {m}",
            from_file(&f.file),
            clip(&f.name)
        ))
    };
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
        if !c.is_finite() || c > MAX_PHASE_ORDER as f64 {
            let at: Vec<String> = f
                .ranges
                .iter()
                .zip(&vals)
                .map(|(r, v)| format!("{} = {v}", r.0))
                .collect();
            return Err(bad(format!(
                "'freq': the member at {} is at {c} f_r: member frequencies must be finite and at most {MAX_PHASE_ORDER} f_r",
                if at.is_empty() { "its one value".to_string() } else { at.join(", ") }
            )));
        }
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
            file: String::new(),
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
