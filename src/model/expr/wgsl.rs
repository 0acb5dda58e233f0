//! WGSL of a lowered formula: one f32 expression per sample over the shader's variables
//! (`k`, `rot`, the record words `pf{n}`); phases as `rot * q` in u32 (exact, wrapping)
//! turned into radians by `u2rad` (shaders/phase.wgsl) before the f32 offset is added.

use super::L;

/// The WGSL expression of `l`; `word(i)` names the i-th record word as f32.
pub fn expr(l: &L, word: &dyn Fn(usize) -> String, inv_fs: &str) -> String {
    let e = |a: &L| expr(a, word, inv_fs);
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
        L::Cos(m, off) => format!("cos({} + {})", phase(*m), e(off)),
        L::Sin(m, off) => format!("sin({} + {})", phase(*m), e(off)),
        L::Gain => "gain".into(),
    }
}

fn phase(m: u32) -> String {
    if m == 0 {
        "0.0".into()
    } else {
        format!("u2rad(rot * {m}u)")
    }
}

fn lit(v: f32) -> String {
    if v.is_finite() {
        format!("{v:?}")
    } else {
        "0.0".into()
    }
}
