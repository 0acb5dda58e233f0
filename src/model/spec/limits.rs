//! The caps of model files (docs/INPUT_LIMITS.md, "Model files") and the checks of one
//! formula against them: its size ([`measure`]), its estimated cost per sample, and its
//! finiteness at the start values over a revolution; names as messages show them.

use std::collections::BTreeSet;

use crate::model::expr::eval::{Samples, Tape};
use crate::model::expr::{Expr, S};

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
pub(super) fn size_of(effect: &str, what: &str, e: &Expr) -> Result<Size, String> {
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

pub(super) fn check_cost(effect: &str, cost: u64) -> Result<(), String> {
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
pub(super) fn check_finite(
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

pub(super) fn valid_name(n: &str) -> bool {
    n.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A name for a message: at most 40 characters.
pub(super) fn clip(n: &str) -> String {
    if n.chars().count() <= 40 {
        n.to_string()
    } else {
        format!("{}…", n.chars().take(40).collect::<String>())
    }
}
