//! Type check of a formula: every value is a scalar or a *phase* (an exact integer multiple
//! q·θ_rot of the shaft angle plus a scalar offset in rad). Phases are what the batch
//! backends reduce exactly in u32 fixed point (2^-32 cycles), so they may only be added,
//! negated, multiplied by integer constants and passed to cos/sin/pulse; anything else
//! (θ_rot·x with x not an integer, raw t inside cos/sin) is refused with its position.

use super::parse::{Ast, Node};
use super::ExprError;

/// A scalar expression (per sample), in the effect's local parameter numbering.
#[derive(Debug, Clone, PartialEq)]
pub enum S {
    Num(f64),
    Param(usize),
    /// Time since the first sample, s.
    T,
    Neg(Box<S>),
    Add(Box<S>, Box<S>),
    Sub(Box<S>, Box<S>),
    Mul(Box<S>, Box<S>),
    Div(Box<S>, Box<S>),
    Powi(Box<S>, i32),
    Exp(Box<S>),
    Sqrt(Box<S>),
    Cos(Box<P>),
    Sin(Box<P>),
    /// Mean of the von Mises pulse exp(κ(cos x − 1)) over a revolution (Bessel I0 e^-κ).
    PulseMean(Box<S>),
}

/// A phase: mult·θ_rot (exact) + off (rad).
#[derive(Debug, Clone, PartialEq)]
pub struct P {
    pub mult: i64,
    pub off: S,
}

enum V {
    S(S),
    P(P),
}

pub(super) struct Ctx<'a> {
    pub src: &'a str,
    pub params: &'a [String],
    pub teeth: u32,
    /// Local index of φ (declared on first use of `theta`).
    pub phi: Option<usize>,
}

const PHASE_USE: &str = "a phase (theta_rot, theta, order(q), mesh_phase(m), line(m, n)) can only be added to, negated, multiplied by an integer constant, or passed to cos(), sin() or pulse()";

impl S {
    pub fn depends_on_sample(&self) -> bool {
        match self {
            S::Num(_) | S::Param(_) => false,
            S::T | S::Cos(_) | S::Sin(_) => true,
            S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => {
                a.depends_on_sample()
            }
            S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => {
                a.depends_on_sample() || b.depends_on_sample()
            }
        }
    }
    pub fn uses_t(&self) -> bool {
        match self {
            S::T => true,
            S::Num(_) | S::Param(_) => false,
            S::Cos(p) | S::Sin(p) => p.off.uses_t(),
            S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => a.uses_t(),
            S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => a.uses_t() || b.uses_t(),
        }
    }
    /// Degree in the parameters of `set` (2 = not affine).
    pub fn degree(&self, set: &[bool]) -> u8 {
        match self {
            S::Num(_) | S::T => 0,
            S::Param(i) => set[*i] as u8,
            S::Neg(a) => a.degree(set),
            S::Add(a, b) | S::Sub(a, b) => a.degree(set).max(b.degree(set)),
            S::Mul(a, b) => (a.degree(set) + b.degree(set)).min(2),
            S::Div(a, b) => {
                if b.degree(set) > 0 {
                    2
                } else {
                    a.degree(set)
                }
            }
            S::Powi(a, n) => match (a.degree(set), n) {
                (0, _) => 0,
                (d, 1) => d,
                _ => 2,
            },
            S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => 2 * (a.degree(set) > 0) as u8,
            S::Cos(p) | S::Sin(p) => 2 * (p.off.degree(set) > 0) as u8,
        }
    }
}

fn int_const(s: &S) -> Option<i64> {
    match s {
        S::Num(v) if v.fract() == 0.0 && v.abs() < 1e9 => Some(*v as i64),
        S::Neg(a) => int_const(a).map(|v| -v),
        _ => None,
    }
}

fn b(s: S) -> Box<S> {
    Box::new(s)
}

impl Ctx<'_> {
    fn err(&self, pos: usize, msg: impl Into<String>) -> ExprError {
        ExprError::at(self.src, pos, msg.into())
    }
    fn scalar(&mut self, n: &Node) -> Result<S, ExprError> {
        match self.value(n)? {
            V::S(s) => Ok(s),
            V::P(_) => Err(self.err(n.pos, PHASE_USE)),
        }
    }
    fn int_arg(&mut self, n: &Node, what: &str) -> Result<i64, ExprError> {
        let s = self.scalar(n)?;
        int_const(&s).ok_or_else(|| self.err(n.pos, format!("{what} must be an integer constant")))
    }
    fn phase_of(&mut self, n: &Node) -> Result<P, ExprError> {
        match self.value(n)? {
            V::P(p) => Ok(p),
            V::S(s) => {
                if s.uses_t() {
                    return Err(self.err(
                        n.pos,
                        "raw t inside cos()/sin() loses phase precision in f32 (t reaches the record length): write the phase with order(q), mesh_phase(m) or line(m, n), which are reduced exactly",
                    ));
                }
                Ok(P { mult: 0, off: s })
            }
        }
    }
    fn value(&mut self, n: &Node) -> Result<V, ExprError> {
        Ok(match &n.ast {
            Ast::Num(v) => V::S(S::Num(*v)),
            Ast::Name(name) => match name.as_str() {
                "t" => V::S(S::T),
                "pi" => V::S(S::Num(std::f64::consts::PI)),
                "theta_rot" => V::P(P {
                    mult: 1,
                    off: S::Num(0.0),
                }),
                "theta" => {
                    let i = self.phi.ok_or_else(|| self.err(n.pos, "internal: no phi"))?;
                    V::P(P {
                        mult: 1,
                        off: S::Param(i),
                    })
                }
                _ => match self.params.iter().position(|p| p == name) {
                    Some(i) => V::S(S::Param(i)),
                    None => {
                        return Err(self.err(
                            n.pos,
                            format!("unknown name '{name}' (not a parameter of this effect nor t, theta_rot, theta, pi)"),
                        ))
                    }
                },
            },
            Ast::Neg(a) => match self.value(a)? {
                V::S(s) => V::S(match s {
                    S::Num(v) => S::Num(-v),
                    s => S::Neg(b(s)),
                }),
                V::P(p) => V::P(P {
                    mult: -p.mult,
                    off: S::Neg(b(p.off)),
                }),
            },
            Ast::Bin(op, l, r) => {
                let (a, c) = (self.value(l)?, self.value(r)?);
                match (op, a, c) {
                    ('+', V::S(a), V::S(c)) => V::S(S::Add(b(a), b(c))),
                    ('-', V::S(a), V::S(c)) => V::S(S::Sub(b(a), b(c))),
                    ('*', V::S(a), V::S(c)) => V::S(S::Mul(b(a), b(c))),
                    ('/', V::S(a), V::S(c)) => V::S(S::Div(b(a), b(c))),
                    ('^', V::S(a), V::S(c)) => {
                        let k = int_const(&c)
                            .filter(|k| k.abs() <= 16)
                            .ok_or_else(|| self.err(r.pos, "exponent must be an integer constant in −16..16"))?;
                        V::S(S::Powi(b(a), k as i32))
                    }
                    ('+', V::P(p), V::S(s)) | ('+', V::S(s), V::P(p)) => {
                        self.no_t(&s, n.pos)?;
                        V::P(P {
                            mult: p.mult,
                            off: S::Add(b(p.off), b(s)),
                        })
                    }
                    ('-', V::P(p), V::S(s)) => {
                        self.no_t(&s, n.pos)?;
                        V::P(P {
                            mult: p.mult,
                            off: S::Sub(b(p.off), b(s)),
                        })
                    }
                    ('-', V::S(s), V::P(p)) => {
                        self.no_t(&s, n.pos)?;
                        V::P(P {
                            mult: -p.mult,
                            off: S::Sub(b(s), b(p.off)),
                        })
                    }
                    ('+', V::P(p), V::P(q)) => V::P(P {
                        mult: p.mult + q.mult,
                        off: S::Add(b(p.off), b(q.off)),
                    }),
                    ('-', V::P(p), V::P(q)) => V::P(P {
                        mult: p.mult - q.mult,
                        off: S::Sub(b(p.off), b(q.off)),
                    }),
                    ('*', V::S(s), V::P(p)) | ('*', V::P(p), V::S(s)) => match int_const(&s) {
                        Some(k) => V::P(P {
                            mult: p.mult * k,
                            off: S::Mul(b(S::Num(k as f64)), b(p.off)),
                        }),
                        None => return Err(self.err(n.pos, format!("{PHASE_USE}; a non-integer multiple of the shaft angle is not periodic in a revolution"))),
                    },
                    _ => return Err(self.err(n.pos, PHASE_USE)),
                }
            }
            Ast::Call(f, args) => {
                let want = |k: usize, me: &Self| -> Result<(), ExprError> {
                    if args.len() != k {
                        Err(me.err(n.pos, format!("{f}() takes {k} argument(s), got {}", args.len())))
                    } else {
                        Ok(())
                    }
                };
                match f.as_str() {
                    "cos" | "sin" => {
                        want(1, self)?;
                        let p = self.phase_of(&args[0])?;
                        V::S(if f == "cos" { S::Cos(Box::new(p)) } else { S::Sin(Box::new(p)) })
                    }
                    "exp" | "sqrt" => {
                        want(1, self)?;
                        let a = self.scalar(&args[0])?;
                        V::S(if f == "exp" { S::Exp(b(a)) } else { S::Sqrt(b(a)) })
                    }
                    "pulse" => {
                        // the mean-free von Mises pulse b(x; κ) = exp(κ(cos x − 1)) − mean (Eq. 8)
                        want(2, self)?;
                        let p = self.phase_of(&args[0])?;
                        let k = self.scalar(&args[1])?;
                        if k.depends_on_sample() {
                            return Err(self.err(args[1].pos, "pulse width κ must not depend on the sample (t, phases)"));
                        }
                        V::S(S::Sub(
                            b(S::Exp(b(S::Mul(
                                b(k.clone()),
                                b(S::Sub(b(S::Cos(Box::new(p))), b(S::Num(1.0)))),
                            )))),
                            b(S::PulseMean(b(k))),
                        ))
                    }
                    "order" => {
                        want(1, self)?;
                        let q = self.int_arg(&args[0], "order(q): q")?;
                        V::P(P { mult: q, off: S::Num(0.0) })
                    }
                    "mesh_phase" => {
                        want(1, self)?;
                        let m = self.int_arg(&args[0], "mesh_phase(m): m")?;
                        V::P(P { mult: m * self.teeth as i64, off: S::Num(0.0) })
                    }
                    "line" => {
                        want(2, self)?;
                        let m = self.int_arg(&args[0], "line(m, n): m")?;
                        let k = self.int_arg(&args[1], "line(m, n): n")?;
                        V::P(P { mult: m * self.teeth as i64 + k, off: S::Num(0.0) })
                    }
                    _ => return Err(self.err(n.pos, format!("unknown function '{f}' (known: cos, sin, exp, sqrt, pulse, order, mesh_phase, line)"))),
                }
            }
        })
    }
    fn no_t(&self, s: &S, pos: usize) -> Result<(), ExprError> {
        if s.uses_t() {
            Err(self.err(pos, "raw t added to a phase loses precision in f32: use order(q), mesh_phase(m) or line(m, n)"))
        } else {
            Ok(())
        }
    }
}

/// Type-check a syntax tree: the term must be a scalar.
pub(super) fn check(ctx: &mut Ctx, n: &Node) -> Result<S, ExprError> {
    match ctx.value(n)? {
        V::S(s) => Ok(s),
        V::P(_) => Err(ctx.err(
            n.pos,
            "the term is a phase, not a pressure: take its cos() or sin()",
        )),
    }
}

/// Type-check a contribution to a carrier phase Φ_m: a phase (its θ_rot multiple reduced
/// exactly) or a scalar offset in rad. A scalar offset may read raw t: the generated batch
/// kernels (`crate::model::kernel::described`) reduce c1·t + c2·t² in fixed point and refuse
/// any other use of t there.
pub(super) fn check_phase(ctx: &mut Ctx, n: &Node) -> Result<P, ExprError> {
    match ctx.value(n)? {
        V::P(p) => Ok(p),
        V::S(s) => Ok(P { mult: 0, off: s }),
    }
}
