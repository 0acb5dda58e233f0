//! The frequency formula of a model file's line family (`freq = "m*16*f_r + k*f_r/3"`):
//! sums and differences of products of numbers, f_r, f_z and the family's index names, with
//! division by numbers, integer powers and parentheses (parsed by the formula language's own
//! parser, [`crate::model::expr::parse`]); each term exactly one frequency (f_r or f_z) times a
//! polynomial in the indices, so a family's lines are linear in f_r and f_z (MODEL.md §3).

use std::collections::BTreeMap;

use crate::model::expr::parse::{parse, Ast, Node};
use crate::model::expr::ExprError;

/// Monomial key: (power of f_r, power of f_z, index powers by index position).
type Key = (u32, u32, Vec<u32>);

/// A parsed frequency formula: Σ coef · f^1 · Π index^pow.
#[derive(Debug, Clone)]
pub struct Formula {
    terms: BTreeMap<Key, f64>,
}

impl Formula {
    /// Frequency in units of f_r for the given index values (f_z = z f_r).
    pub fn eval(&self, z: f64, vals: &[i64]) -> f64 {
        self.terms
            .iter()
            .map(|((_, pz, pows), c)| {
                let mut v = *c * if *pz == 1 { z } else { 1.0 };
                for (p, x) in pows.iter().zip(vals) {
                    v *= (*x as f64).powi(*p as i32);
                }
                v
            })
            .sum()
    }
}

type Poly = BTreeMap<Key, f64>;

/// The polynomial of a syntax node (the formula language's parser, [`crate::model::expr::parse`]):
/// numbers, f_r, f_z and index names under `+ − *`, division by a number, and a
/// non-negative integer power.
fn poly(src: &str, n: &Node, names: &[String]) -> Result<Poly, ExprError> {
    let at = |msg: String| ExprError::at(src, n.pos, msg);
    let k = names.len();
    Ok(match &n.ast {
        Ast::Num(v) => BTreeMap::from([((0, 0, vec![0; k]), *v)]),
        Ast::Name(id) => {
            let key = match id.as_str() {
                "f_r" => (1, 0, vec![0; k]),
                "f_z" => (0, 1, vec![0; k]),
                _ => {
                    let i = names.iter().position(|x| x == id).ok_or_else(|| {
                        at(format!(
                            "unknown symbol '{id}' (use f_r, f_z{})",
                            if k == 0 {
                                ", or define an index range such as k = [-2, 2]".to_string()
                            } else {
                                format!(" or the indices {}", names.join(", "))
                            }
                        ))
                    })?;
                    let mut p = vec![0; k];
                    p[i] = 1;
                    (0, 0, p)
                }
            };
            BTreeMap::from([(key, 1.0)])
        }
        Ast::Neg(a) => {
            let mut p = poly(src, a, names)?;
            p.values_mut().for_each(|v| *v = -*v);
            p
        }
        Ast::Bin(op, a, b) => {
            let pa = poly(src, a, names)?;
            let pb = poly(src, b, names)?;
            match op {
                '+' | '-' => {
                    let s = if *op == '+' { 1.0 } else { -1.0 };
                    let mut acc = pa;
                    for (key, v) in pb {
                        *acc.entry(key).or_insert(0.0) += s * v;
                    }
                    acc
                }
                '*' => mul(&pa, &pb),
                '/' => {
                    let d = constant(&pb).ok_or_else(|| {
                        ExprError::at(
                            src,
                            b.pos,
                            "division by a non-number (only '/ number' is allowed)".into(),
                        )
                    })?;
                    if d == 0.0 {
                        return Err(ExprError::at(src, b.pos, "division by zero".into()));
                    }
                    pa.into_iter().map(|(key, v)| (key, v / d)).collect()
                }
                '^' => {
                    let e = constant(&pb)
                        .filter(|e| e.fract() == 0.0 && (0.0..=8.0).contains(e))
                        .ok_or_else(|| {
                            ExprError::at(
                                src,
                                b.pos,
                                "an exponent must be an integer 0 to 8".into(),
                            )
                        })?;
                    let one = BTreeMap::from([((0, 0, vec![0; k]), 1.0)]);
                    (0..e as u32).fold(one, |acc, _| mul(&acc, &pa))
                }
                _ => return Err(at(format!("'{op}' is not allowed in a line's frequency"))),
            }
        }
        Ast::Call(f, _) => {
            return Err(at(format!(
                "'{f}(…)': a line's frequency has no functions (numbers, f_r, f_z, indices)"
            )))
        }
    })
}

fn constant(p: &Poly) -> Option<f64> {
    let mut v = 0.0;
    for ((a, b, pw), c) in p {
        if *c == 0.0 {
            continue;
        }
        if *a != 0 || *b != 0 || pw.iter().any(|x| *x != 0) {
            return None;
        }
        v += c;
    }
    Some(v)
}

fn mul(a: &Poly, b: &Poly) -> Poly {
    let mut out = Poly::new();
    for ((ar, az, ap), ac) in a {
        for ((br, bz, bp), bc) in b {
            let k = (
                ar + br,
                az + bz,
                ap.iter().zip(bp).map(|(x, y)| x + y).collect(),
            );
            *out.entry(k).or_insert(0.0) += ac * bc;
        }
    }
    out
}

/// Parse a family frequency formula over the given index names.
pub fn parse_formula(s: &str, index_names: &[String]) -> Result<Formula, String> {
    for n in index_names {
        if n == "f_r" || n == "f_z" {
            return Err(format!("'{n}' cannot be an index name"));
        }
    }
    if s.trim().is_empty() {
        return Err("empty formula".into());
    }
    let node = parse(s).map_err(|e| e.to_string())?;
    let poly = poly(s, &node, index_names).map_err(|e| e.to_string())?;
    let mut terms = BTreeMap::new();
    for (k, c) in poly {
        if c == 0.0 {
            continue;
        }
        if k.0 + k.1 != 1 {
            return Err(if k.0 + k.1 == 0 {
                "a term without f_r or f_z (every term must be a frequency: number·index·f_r or ·f_z)".into()
            } else {
                "a term with a product of frequencies (the formula must be linear in f_r and f_z)"
                    .into()
            });
        }
        terms.insert(k, c);
    }
    if terms.is_empty() {
        return Err("formula is identically zero".into());
    }
    Ok(Formula { terms })
}
