//! WGSL of a lowered formula: one f32 expression per sample over the shader's variables
//! (`k`, `rot`, the record words `pf{n}` / `pu{n}`); phases as `rot * q` in u32 (exact,
//! wrapping), plus a clock's fixed-point words (`phase64`, `quad96`), turned into radians by
//! `u2rad` (shaders/phase.wgsl) before the f32 offset is added.

use super::{Lowered, Ph, L};

/// Names of a lowered formula's record words in WGSL.
pub struct Words<'a> {
    /// Word i as f32.
    pub f: &'a dyn Fn(usize) -> String,
    /// Word i as u32.
    pub u: &'a dyn Fn(usize) -> String,
    /// The lowered formula (where its 1/fs and clock words are).
    pub l: &'a Lowered,
}

/// The WGSL expression of the lowered formula's body.
pub fn body(w: &Words) -> String {
    expr(&w.l.body, w)
}

/// The WGSL expression of `l` (a part of `w.l`'s body).
pub fn expr(l: &L, w: &Words) -> String {
    let e = |a: &L| expr(a, w);
    let word = w.f;
    let inv_fs = (w.f)(w.l.inv_fs_word());
    match l {
        L::Num(v) => lit(*v),
        L::Word(i) => word(*i),
        L::T => format!("(f32(k) * {inv_fs})"),
        L::Neg(a) => format!("(-{})", e(a)),
        L::Add(a, b) => format!("({} + {})", e(a), e(b)),
        L::Sub(a, b) => format!("({} - {})", e(a), e(b)),
        L::Mul(a, b) => format!("({} * {})", e(a), e(b)),
        L::Div(a, b) => format!("({} / {})", e(a), e(b)),
        L::Powi(a, n) => {
            let base = e(a);
            let m = n.unsigned_abs().max(1);
            let prod = vec![base.clone(); m as usize].join(" * ");
            match n {
                0 => "1.0".into(),
                n if *n < 0 => format!("(1.0 / ({prod}))"),
                _ => format!("({prod})"),
            }
        }
        L::Exp(a) => format!("exp({})", e(a)),
        L::Sqrt(a) => format!("sqrt({})", e(a)),
        L::Cos(m, off) => format!("cos({} + {})", phase(*m, w), e(off)),
        L::Sin(m, off) => format!("sin({} + {})", phase(*m, w), e(off)),
        L::Gain => "gain".into(),
        // cos(θ_rot + 0) folds to c1 (a pulse at the angle itself)
        L::Rot1(a, b) if **a == L::Num(1.0) && matches!(**b, L::Num(v) if v == 0.0) => "c1".into(),
        L::Rot1(a, b) => format!("(c1 * {} + s1 * {})", e(a), e(b)),
    }
}

fn phase(ph: Ph, w: &Words) -> String {
    let mut u = Vec::new();
    if ph.mult != 0 {
        u.push(format!("rot * {}u", ph.mult));
    }
    if let Some(j) = ph.clock {
        let b = w.l.clock_word(j);
        let n = |i: usize| (w.u)(b + i);
        u.push(n(0));
        u.push(format!("phase64({}, {}, k)", n(1), n(2)));
        u.push(format!("quad96({}, {}, {}, k)", n(3), n(4), n(5)));
    }
    if u.is_empty() {
        "0.0".into()
    } else {
        format!("u2rad({})", u.join(" + "))
    }
}

fn lit(v: f32) -> String {
    if v.is_finite() {
        format!("{v:?}")
    } else {
        "0.0".into()
    }
}
