//! The frequency formula of a model file's line family (`freq = "m*16*f_r + k*f_r/3"`):
//! sums and differences of products of numbers, f_r, f_z and the family's index names, with
//! division by numbers and parentheses; each term exactly one frequency (f_r or f_z) times a
//! polynomial in the indices, so a family's lines are linear in f_r and f_z (MODEL.md §3).

use std::collections::BTreeMap;

// ---------------------------------------------------------------------------------------
// Formula: sums/differences of products of numbers, f_r, f_z and index names, with
// division by numbers and parentheses; every term must be exactly one frequency (f_r or
// f_z) times a polynomial in the indices.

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

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Id(String),
    Op(char),
}

fn tokenize(s: &str) -> Result<Vec<(Tok, usize)>, String> {
    let b: Vec<char> = s.chars().collect();
    let mut i = 0;
    let mut out = Vec::new();
    while i < b.len() {
        let c = b[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let st = i;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == '.') {
                i += 1;
            }
            if i < b.len() && (b[i] == 'e' || b[i] == 'E') {
                let save = i;
                i += 1;
                if i < b.len() && (b[i] == '+' || b[i] == '-') {
                    i += 1;
                }
                if i < b.len() && b[i].is_ascii_digit() {
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    i = save;
                }
            }
            let t: String = b[st..i].iter().collect();
            let v: f64 = t
                .parse()
                .map_err(|_| format!("bad number '{t}' at column {}", st + 1))?;
            out.push((Tok::Num(v), st));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let st = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == '_') {
                i += 1;
            }
            out.push((Tok::Id(b[st..i].iter().collect()), st));
        } else if "+-*/()".contains(c) {
            out.push((Tok::Op(c), i));
            i += 1;
        } else {
            return Err(format!("unexpected character '{c}' at column {}", i + 1));
        }
    }
    Ok(out)
}

type Poly = BTreeMap<Key, f64>;

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    pos: usize,
    names: &'a [String],
    len: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|t| &t.0)
    }
    fn col(&self) -> usize {
        self.toks
            .get(self.pos)
            .map(|t| t.1 + 1)
            .unwrap_or(self.len + 1)
    }
    fn expr(&mut self) -> Result<Poly, String> {
        let mut acc = self.term()?;
        while let Some(Tok::Op(c)) = self.peek() {
            let c = *c;
            if c != '+' && c != '-' {
                break;
            }
            self.pos += 1;
            let t = self.term()?;
            let s = if c == '+' { 1.0 } else { -1.0 };
            for (k, v) in t {
                *acc.entry(k).or_insert(0.0) += s * v;
            }
        }
        Ok(acc)
    }
    fn term(&mut self) -> Result<Poly, String> {
        let mut acc = self.unary()?;
        while let Some(Tok::Op(c)) = self.peek() {
            let c = *c;
            if c != '*' && c != '/' {
                break;
            }
            self.pos += 1;
            let col = self.col();
            let f = self.unary()?;
            if c == '*' {
                acc = mul(&acc, &f);
            } else {
                let d = constant(&f).ok_or(format!(
                    "division by a non-number at column {col} (only '/ number' is allowed)"
                ))?;
                if d == 0.0 {
                    return Err(format!("division by zero at column {col}"));
                }
                acc.values_mut().for_each(|v| *v /= d);
            }
        }
        Ok(acc)
    }
    fn unary(&mut self) -> Result<Poly, String> {
        match self.peek() {
            Some(Tok::Op('-')) => {
                self.pos += 1;
                let mut p = self.unary()?;
                p.values_mut().for_each(|v| *v = -*v);
                Ok(p)
            }
            Some(Tok::Op('+')) => {
                self.pos += 1;
                self.unary()
            }
            _ => self.atom(),
        }
    }
    fn atom(&mut self) -> Result<Poly, String> {
        let col = self.col();
        let n = self.names.len();
        let tok = self.peek().cloned();
        match tok {
            Some(Tok::Num(v)) => {
                self.pos += 1;
                Ok(BTreeMap::from([((0, 0, vec![0; n]), v)]))
            }
            Some(Tok::Id(id)) => {
                self.pos += 1;
                let key = match id.as_str() {
                    "f_r" => (1, 0, vec![0; n]),
                    "f_z" => (0, 1, vec![0; n]),
                    _ => match self.names.iter().position(|x| *x == id) {
                        Some(i) => {
                            let mut p = vec![0; n];
                            p[i] = 1;
                            (0, 0, p)
                        }
                        None => {
                            return Err(format!(
                                "unknown symbol '{id}' at column {col} (use f_r, f_z{})",
                                if n == 0 {
                                    ", or define an index range such as k = [-2, 2]".to_string()
                                } else {
                                    format!(" or the indices {}", self.names.join(", "))
                                }
                            ))
                        }
                    },
                };
                Ok(BTreeMap::from([(key, 1.0)]))
            }
            Some(Tok::Op('(')) => {
                self.pos += 1;
                let p = self.expr()?;
                match self.peek() {
                    Some(Tok::Op(')')) => {
                        self.pos += 1;
                        Ok(p)
                    }
                    _ => Err(format!("missing ')' at column {}", self.col())),
                }
            }
            Some(Tok::Op(c)) => Err(format!("unexpected '{c}' at column {col}")),
            None => Err(format!("formula ends early at column {col}")),
        }
    }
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
    let toks = tokenize(s)?;
    if toks.is_empty() {
        return Err("empty formula".into());
    }
    let mut p = Parser {
        toks,
        pos: 0,
        names: index_names,
        len: s.chars().count(),
    };
    let poly = p.expr()?;
    if p.pos < p.toks.len() {
        return Err(format!(
            "unexpected '{}' at column {}",
            tok_str(&p.toks[p.pos].0),
            p.col()
        ));
    }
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

fn tok_str(t: &Tok) -> String {
    match t {
        Tok::Num(v) => v.to_string(),
        Tok::Id(s) => s.clone(),
        Tok::Op(c) => c.to_string(),
    }
}
