//! The model a spec describes, built from its [`SpecParts`]: catalog effects, line
//! families, user effects (each checked for size, cost and finiteness), a gear train's
//! generated effects; names unique across the whole model.

use super::file::{spec_parts, SpecParts};
use super::limits::{
    check_cost, check_finite, clip, size_of, valid_name, MAX_CONTRIBUTIONS, MAX_MODEL_COST,
    MAX_PHASE_ORDER, START_ANGLES,
};
use crate::model::defs::{EffectDef, FamilyDef};
use crate::model::effects::{
    effect_by_name, DescribedEffect, Description, FamilyMember, FormulaEffect, LineFamily, Target,
};
use crate::model::expr::Expr;
use crate::model::family_formula::parse_formula;
use crate::model::{Effect, Model, ModelConfig, ModelError, ParamSpec, CATALOG};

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
    if CATALOG.contains(&d.name.as_str()) {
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
        // its f64 value and Jacobian from the compiled plan, as the catalog's; the tape
        // where a formula's shape has no plan
        let eff = DescribedEffect::generated(&d.name, desc.clone(), cfg)
            .or_else(|_| DescribedEffect::new(&d.name, desc.clone(), cfg))?;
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
        return build_train_model(parts, train, cfg);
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
    check_sum_finite(parts, &model)?;
    Ok(model)
}

/// A gear train's model: the train's catalog effects first, its generated ones after the
/// file's own; z from the train.
fn build_train_model(
    parts: &SpecParts,
    train: &crate::model::train::Train,
    cfg: &ModelConfig,
) -> Result<Model, ModelError> {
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
    Ok(model)
}

/// The model with user effects or families finite at its start values over a revolution.
fn check_sum_finite(parts: &SpecParts, model: &Model) -> Result<(), ModelError> {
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
    Ok(())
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
    if CATALOG.contains(&f.name.as_str()) {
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
        }
    }
}
