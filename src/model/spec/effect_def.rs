//! An `[[effect]]` table of a model file read into an [`EffectDef`]: its name, its `term`
//! or `terms` (targets and order ranges), and its parameters (units, bounds, defaults,
//! `{m}` expansion), each field checked against the caps of [`super::limits`].

use super::limits::{
    clip, valid_name, MAX_CONTRIBUTIONS, MAX_EFFECT_PARAMS, MAX_FORMULA_CHARS, MAX_NAME_CHARS,
    RESERVED,
};
use crate::model::defs::EffectDef;
use crate::model::effects::{Contribution, Target};
use crate::model::ParamSpec;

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

pub(super) fn parse_effect_def(e: &toml::Value, i: usize) -> Result<EffectDef, String> {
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
        parse_param(&name, p, !terms.is_empty(), &mut params)?;
    }
    if params.len() > MAX_EFFECT_PARAMS {
        return Err(format!(
            "effect '{name}': 'params': {} parameters, above the limit of {MAX_EFFECT_PARAMS} per effect",
            params.len()
        ));
    }
    check_param_names(&name, &params)?;
    Ok(EffectDef {
        name,
        term,
        terms,
        params,
        file: String::new(),
    })
}

/// One entry of `params`: checked, then pushed (expanded over its `orders` for a name
/// with `{m}`); `linear` only in the `term` form.
fn parse_param(
    name: &str,
    p: &toml::Value,
    with_terms: bool,
    params: &mut Vec<(ParamSpec, Option<bool>)>,
) -> Result<(), String> {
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
    let (unit, lower, upper, default) = unit_and_bounds(name, pname, pt)?;
    let linear = match pt.get("linear") {
        None => None,
        Some(v) => Some(v.as_bool().ok_or(format!(
            "effect '{name}': parameter '{pname}': 'linear' must be true or false"
        ))?),
    };
    if linear.is_some() && with_terms {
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
        (false, None) => params.push((ParamSpec::new(pname, unit, lower, upper, default), linear)),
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
    Ok(())
}

/// A parameter's unit (`1` when absent) and its bounds and default: finite, ordered, the
/// default inside (defaults: ±1e3 for rad, ±1e12 otherwise; the default 0 clamped in).
fn unit_and_bounds(
    name: &str,
    pname: &str,
    pt: &toml::Table,
) -> Result<(&'static str, f64, f64, f64), String> {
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
    Ok((unit, lower, upper, default))
}

/// Every parameter name valid, not reserved by the formula language, declared once.
fn check_param_names(name: &str, params: &[(ParamSpec, Option<bool>)]) -> Result<(), String> {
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
    Ok(())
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
