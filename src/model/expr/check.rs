//! Type check of a formula: every value is a scalar or a *phase* (an exact integer multiple
//! q·θ_rot of the shaft angle plus an offset in rad). Phases are what the batch backends
//! reduce exactly in fixed point (2^-32 cycles), so they may only be added, negated,
//! multiplied by constants or sample-free scalars and passed to cos/sin/pulse.
//!
//! Clocks: the offset of a phase may grow with time as c1·t + c2·t² (c1, c2 free of the
//! sample: `clock(f)` = 2π f t is an independent clock at f Hz, mains hum or a second
//! pump) and may hold a real multiple r·θ_rot of the shaft angle (`order(r)` with r not an
//! integer constant, e.g. a fitted belt ratio). Both are reduced exactly: c1, c2 and r·(the
//! shaft's revolution polynomial) in 64/96-bit fixed point in the batch kernels, in f64 on
//! the CPU reference. Any other use of t in a phase is refused with its position.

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
    /// q·θ_rot in rad for a real (non-integer or fitted) ratio q free of the sample: the
    /// angle of a clock at q times the shaft speed (a belt, a coupling, another shaft of a
    /// gear train). Only inside a phase; reduced exactly from the whole and fractional
    /// revolutions in f64, from the shaft's revolution polynomial in fixed point in the
    /// batch kernels (`Lowered`).
    Ratio(Box<S>),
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

const PHASE_USE: &str = "a phase (theta_rot, theta, order(q), clock(f), mesh_phase(m), line(m, n)) can only be added to, negated, multiplied by a constant or a parameter, or passed to cos(), sin() or pulse()";

const T_RULE: &str = "t in a phase is reduced exactly only as c1·t + c2·t² with coefficients free of the sample (write an independent clock as clock(f) = 2·pi·f·t)";

impl S {
    pub fn depends_on_sample(&self) -> bool {
        match self {
            S::Num(_) | S::Param(_) => false,
            S::T | S::Cos(_) | S::Sin(_) | S::Ratio(_) => true,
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
            S::Num(_) | S::Param(_) | S::Ratio(_) => false,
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
            S::Ratio(a) => a.degree(set),
        }
    }
    /// The direct sub-expressions (a cos/sin's phase offset included).
    fn children(&self) -> [Option<&S>; 2] {
        match self {
            S::Num(_) | S::Param(_) | S::T => [None, None],
            S::Cos(p) | S::Sin(p) => [Some(&p.off), None],
            S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) | S::Ratio(a) => {
                [Some(a), None]
            }
            S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => [Some(a), Some(b)],
        }
    }
    /// Walks `self` and its sub-expressions in pre-order (phase offsets included); where
    /// `f` returns false, that node's sub-expressions are skipped.
    pub fn visit(&self, f: &mut dyn FnMut(&S) -> bool) {
        if f(self) {
            for c in self.children().into_iter().flatten() {
                c.visit(f);
            }
        }
    }
    /// Whether `f` holds for `self` or any sub-expression (phase offsets included).
    pub fn any(&self, f: &dyn Fn(&S) -> bool) -> bool {
        f(self) || self.children().into_iter().flatten().any(|c| c.any(f))
    }
    /// Every local parameter `self` reads, in order of appearance (repeats kept).
    pub fn params_read(&self, out: &mut Vec<usize>) {
        self.visit(&mut |s| {
            if let S::Param(i) = s {
                out.push(*i);
            }
            true
        });
    }
    /// Whether t or a ratio of θ_rot appears outside every cos/sin (what a phase's exact
    /// reduction takes over; inside cos/sin they are that phase's own).
    pub fn timed(&self) -> bool {
        match self {
            S::T | S::Ratio(_) => true,
            S::Num(_) | S::Param(_) | S::Cos(_) | S::Sin(_) => false,
            S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) => a.timed(),
            S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b) => a.timed() || b.timed(),
        }
    }
    /// Whether local parameter `p` appears.
    pub fn reads_param(&self, p: usize) -> bool {
        self.any(&|s| matches!(s, S::Param(i) if *i == p))
    }
    /// Whether a clock appears: a real ratio of θ_rot or raw t inside a phase (lines off
    /// the shaft's integer orders).
    pub fn has_clock(&self) -> bool {
        self.any(&|s| match s {
            S::Ratio(_) => true,
            S::Cos(p) | S::Sin(p) => p.off.uses_t(),
            _ => false,
        })
    }
}

/// A phase offset split for exact reduction: `rest` (free of t and of real ratios, may
/// depend on the sample through integer phases), `c1`·t + `c2`·t² (rad/s, rad/s²) and
/// `ratio`·θ_rot, each coefficient free of the sample. None where t or a ratio enters
/// otherwise (inside exp/sqrt/cos, times t, a power above 2).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseSplit {
    pub rest: Option<S>,
    pub c1: Option<S>,
    pub c2: Option<S>,
    pub ratio: Option<S>,
}

impl PhaseSplit {
    /// Whether anything but `rest` is present (the phase needs the exact time words).
    pub fn timed(&self) -> bool {
        self.c1.is_some() || self.c2.is_some() || self.ratio.is_some()
    }
}

fn opt_add(a: Option<S>, b: Option<S>) -> Option<S> {
    match (a, b) {
        (None, x) | (x, None) => x,
        (Some(a), Some(b)) => Some(S::Add(Box::new(a), Box::new(b))),
    }
}

fn opt_mul(a: &Option<S>, b: &Option<S>) -> Option<S> {
    match (a, b) {
        (Some(a), Some(b)) => Some(S::Mul(Box::new(a.clone()), Box::new(b.clone()))),
        _ => None,
    }
}

/// Split `s` as [`PhaseSplit`] (slots: 1, t, t², θ_rot·ratio).
pub fn split_phase(s: &S) -> Option<PhaseSplit> {
    let timed = |s: &S| s.timed();
    let v = split4(s, &timed)?;
    let [rest, c1, c2, ratio] = v;
    for c in [&c1, &c2, &ratio].into_iter().flatten() {
        if c.depends_on_sample() {
            return None;
        }
    }
    Some(PhaseSplit {
        rest,
        c1,
        c2,
        ratio,
    })
}

fn split4(s: &S, timed: &dyn Fn(&S) -> bool) -> Option<[Option<S>; 4]> {
    let is_zero = |s: &S| matches!(s, S::Num(v) if *v == 0.0);
    if !timed(s) {
        return Some([(!is_zero(s)).then(|| s.clone()), None, None, None]);
    }
    // slot of the product of slots i and j: t^a·t^b with a + b ≤ 2; a ratio times a constant
    let slot = |i: usize, j: usize| -> Option<usize> {
        match (i, j) {
            (0, k) | (k, 0) => Some(k),
            (1, 1) => Some(2),
            _ => None,
        }
    };
    let prod = |a: [Option<S>; 4], b: [Option<S>; 4]| -> Option<[Option<S>; 4]> {
        let mut r: [Option<S>; 4] = Default::default();
        for i in 0..4 {
            for j in 0..4 {
                let Some(p) = opt_mul(&a[i], &b[j]) else {
                    continue;
                };
                let k = slot(i, j)?;
                r[k] = opt_add(r[k].take(), Some(p));
            }
        }
        Some(r)
    };
    let neg = |v: [Option<S>; 4]| v.map(|c| c.map(|c| S::Neg(Box::new(c))));
    match s {
        S::T => Some([None, Some(S::Num(1.0)), None, None]),
        S::Ratio(q) if !q.depends_on_sample() => Some([None, None, None, Some((**q).clone())]),
        S::Neg(a) => Some(neg(split4(a, timed)?)),
        S::Add(a, b) | S::Sub(a, b) => {
            let (pa, mut pb) = (split4(a, timed)?, split4(b, timed)?);
            if matches!(s, S::Sub(..)) {
                pb = neg(pb);
            }
            let [a0, a1, a2, a3] = pa;
            let [b0, b1, b2, b3] = pb;
            Some([
                opt_add(a0, b0),
                opt_add(a1, b1),
                opt_add(a2, b2),
                opt_add(a3, b3),
            ])
        }
        S::Mul(a, b) => {
            // a sample-dependent factor (an integer phase's cos) times t is not a polynomial
            let (pa, pb) = (split4(a, timed)?, split4(b, timed)?);
            let free = |v: &[Option<S>; 4]| v[0].as_ref().is_none_or(|c| !c.depends_on_sample());
            if (timed(a) && !free(&pb)) || (timed(b) && !free(&pa)) {
                return None;
            }
            prod(pa, pb)
        }
        S::Div(a, b) if !timed(b) && !b.depends_on_sample() => {
            Some(split4(a, timed)?.map(|c| c.map(|c| S::Div(Box::new(c), b.clone()))))
        }
        S::Powi(a, n) if (0..=2).contains(n) => {
            let pa = split4(a, timed)?;
            let mut r = [Some(S::Num(1.0)), None, None, None];
            for _ in 0..*n {
                r = prod(r, pa.clone())?;
            }
            Some(r)
        }
        _ => None,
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
                self.no_t(&s, n.pos)?;
                Ok(P { mult: 0, off: s })
            }
        }
    }
    /// A scalar argument free of the sample (a clock's frequency, a ratio).
    fn uniform_arg(&mut self, n: &Node, what: &str) -> Result<S, ExprError> {
        let s = self.scalar(n)?;
        if s.depends_on_sample() {
            return Err(self.err(
                n.pos,
                format!(
                    "{what} must not depend on the sample (t, phases): a constant or parameters"
                ),
            ));
        }
        Ok(s)
    }
    fn value(&mut self, n: &Node) -> Result<V, ExprError> {
        Ok(match &n.ast {
            Ast::Num(v) => V::S(S::Num(*v)),
            Ast::Name(name) => self.name(name, n.pos)?,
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
            Ast::Bin(op, l, r) => self.binary(*op, l, r, n.pos)?,
            Ast::Call(f, args) => self.call(f, args, n.pos)?,
        })
    }
    /// A name: t, π, a phase (θ_rot, θ) or one of the effect's parameters.
    fn name(&self, name: &str, pos: usize) -> Result<V, ExprError> {
        Ok(match name {
            "t" => V::S(S::T),
            "pi" => V::S(S::Num(std::f64::consts::PI)),
            "theta_rot" => V::P(P {
                mult: 1,
                off: S::Num(0.0),
            }),
            "theta" => {
                let i = self.phi.ok_or_else(|| self.err(pos, "internal: no phi"))?;
                V::P(P {
                    mult: 1,
                    off: S::Param(i),
                })
            }
            _ => match self.params.iter().position(|p| p == name) {
                Some(i) => V::S(S::Param(i)),
                None => {
                    return Err(self.err(
                        pos,
                        format!("unknown name '{name}' (not a parameter of this effect nor t, theta_rot, theta, pi)"),
                    ))
                }
            },
        })
    }
    /// `l op r`: arithmetic on values, a phase moved by an offset or multiplied.
    fn binary(&mut self, op: char, l: &Node, r: &Node, pos: usize) -> Result<V, ExprError> {
        let (a, c) = (self.value(l)?, self.value(r)?);
        Ok(match (op, a, c) {
            ('+', V::S(a), V::S(c)) => V::S(S::Add(b(a), b(c))),
            ('-', V::S(a), V::S(c)) => V::S(S::Sub(b(a), b(c))),
            ('*', V::S(a), V::S(c)) => V::S(S::Mul(b(a), b(c))),
            ('/', V::S(a), V::S(c)) => V::S(S::Div(b(a), b(c))),
            ('^', V::S(a), V::S(c)) => {
                let k = int_const(&c).filter(|k| k.abs() <= 16).ok_or_else(|| {
                    self.err(r.pos, "exponent must be an integer constant in −16..16")
                })?;
                V::S(S::Powi(b(a), k as i32))
            }
            ('+', V::P(p), V::S(s)) | ('+', V::S(s), V::P(p)) => {
                self.no_t(&s, pos)?;
                V::P(P {
                    mult: p.mult,
                    off: S::Add(b(p.off), b(s)),
                })
            }
            ('-', V::P(p), V::S(s)) => {
                self.no_t(&s, pos)?;
                V::P(P {
                    mult: p.mult,
                    off: S::Sub(b(p.off), b(s)),
                })
            }
            ('-', V::S(s), V::P(p)) => {
                self.no_t(&s, pos)?;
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
                // a real multiple: the integer part of θ_rot becomes a ratio
                None if !s.depends_on_sample() => {
                    let off = S::Mul(b(s.clone()), b(p.off));
                    V::P(P {
                        mult: 0,
                        off: if p.mult == 0 {
                            off
                        } else {
                            S::Add(
                                b(S::Ratio(b(S::Mul(b(S::Num(p.mult as f64)), b(s))))),
                                b(off),
                            )
                        },
                    })
                }
                None => {
                    return Err(self.err(
                        pos,
                        format!("{PHASE_USE}; a multiple of a phase must be free of the sample"),
                    ))
                }
            },
            _ => return Err(self.err(pos, PHASE_USE)),
        })
    }
    /// `f(args)`: the functions of the formula language.
    fn call(&mut self, f: &str, args: &[Node], pos: usize) -> Result<V, ExprError> {
        let want = |k: usize, me: &Self| -> Result<(), ExprError> {
            if args.len() != k {
                Err(me.err(
                    pos,
                    format!("{f}() takes {k} argument(s), got {}", args.len()),
                ))
            } else {
                Ok(())
            }
        };
        Ok(match f {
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
                // an integer q is a shaft order (exact in u32); any other q free of
                // the sample a clock at q times the shaft speed
                want(1, self)?;
                let q = self.uniform_arg(&args[0], "order(q): q")?;
                match int_const(&q) {
                    Some(q) => V::P(P { mult: q, off: S::Num(0.0) }),
                    None => V::P(P { mult: 0, off: S::Ratio(b(q)) }),
                }
            }
            "clock" => {
                // an independent clock at f Hz: the phase 2π f t, reduced exactly
                want(1, self)?;
                let f = self.uniform_arg(&args[0], "clock(f): f")?;
                V::P(P {
                    mult: 0,
                    off: S::Mul(b(S::Num(std::f64::consts::TAU)), b(S::Mul(b(f), b(S::T)))),
                })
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
            _ => return Err(self.err(pos, format!("unknown function '{f}' (known: cos, sin, exp, sqrt, pulse, order, clock, mesh_phase, line)"))),
        })
    }
    fn no_t(&self, s: &S, pos: usize) -> Result<(), ExprError> {
        if s.uses_t() && split_phase(s).is_none() {
            Err(self.err(pos, T_RULE))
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
