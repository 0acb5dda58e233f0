//! Effect formulas: one description of a term from which every evaluation comes.
//!
//! A formula (e.g. `a_b * pulse(theta_rot - theta_0, kappa_b) * cos(mesh_phase(2) + psi)`)
//! is parsed ([`parse`]), type-checked into scalars and exact phases ([`check`]), and then
//! - evaluated in f64 with forward-mode derivatives in every parameter and in θ_rot
//!   ([`eval::Tape`], no finite differences), for the CPU reference and LM;
//! - lowered for the batch backends ([`Lowered`]): sub-expressions of the parameters alone
//!   are hoisted into the candidate record (computed on the host in f64), the per-sample
//!   rest becomes WGSL ([`wgsl`]) or the CPU tile interpreter (`crate::model::kernel::formula`);
//! - asked which parameters enter linearly ([`Expr::linear`]).
//!
//! Shared quantities: `t` (s), `theta_rot` (shaft angle after any drift warp), `theta`
//! (θ_rot + φ, Eq. 12), `order(q)` = q·θ_rot (q an integer, or any real ratio or parameter:
//! a clock locked to the shaft), `clock(f)` = 2π f t (an independent clock at f Hz),
//! `mesh_phase(m)` = m·z·θ_rot (the phase of m f_z), `line(m, n)` (m f_z + n f_r), `pi`;
//! functions cos, sin, exp, sqrt, `pulse(x, κ)` (the mean-free von Mises pulse of Eq. 8),
//! and `+ − * / ^` (integer exponents).

pub mod check;
pub mod eval;
pub mod ir;
pub mod parse;
pub mod plan;
pub mod wgsl;

pub use check::{split_phase, PhaseSplit, P, S};

use std::fmt;

/// A formula error: message and position (1-based line and column in the formula text).
#[derive(Debug, Clone, PartialEq)]
pub struct ExprError {
    pub msg: String,
    pub line: usize,
    pub col: usize,
}

impl ExprError {
    pub fn at(src: &str, pos: usize, msg: String) -> Self {
        let pos = pos.min(src.len());
        let before = &src[..pos];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
        ExprError { msg, line, col }
    }
}

impl fmt::Display for ExprError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 1 {
            write!(f, "line {}, column {}: {}", self.line, self.col, self.msg)
        } else {
            write!(f, "column {}: {}", self.col, self.msg)
        }
    }
}

impl std::error::Error for ExprError {}

/// A checked formula over its local parameters (the effect's, then φ if `theta` is used).
#[derive(Debug, Clone)]
pub struct Expr {
    pub src: String,
    pub params: Vec<String>,
    pub body: S,
    /// Local index of φ when the formula uses `theta`.
    pub phi: Option<usize>,
    /// Multiple of θ_rot of a phase-valued formula ([`Expr::new_phase`]): the value is
    /// mult·θ_rot + body; 0 for a scalar term.
    pub mult: i64,
}

impl Expr {
    /// Parse and check `src` over the parameter names; `teeth` is z (f_z = z f_r).
    pub fn new(src: &str, params: &[String], teeth: u32) -> Result<Expr, ExprError> {
        Self::build(src, params, teeth, false)
    }

    /// A phase-valued formula (a contribution to a carrier phase Φ_m): `body` is its scalar
    /// offset and `mult` its exact multiple of θ_rot.
    pub fn new_phase(src: &str, params: &[String], teeth: u32) -> Result<Expr, ExprError> {
        Self::build(src, params, teeth, true)
    }

    fn build(src: &str, params: &[String], teeth: u32, phase: bool) -> Result<Expr, ExprError> {
        let ast = parse::parse(src)?;
        let mut names = params.to_vec();
        let phi = if uses_name(&ast, "theta") && !names.iter().any(|n| n == "phi") {
            names.push("phi".into());
            Some(names.len() - 1)
        } else {
            names.iter().position(|n| n == "phi")
        };
        let mut ctx = check::Ctx {
            src,
            params: &names,
            teeth,
            phi,
        };
        let (body, mult) = if phase {
            let p = check::check_phase(&mut ctx, &ast)?;
            (p.off, p.mult)
        } else {
            (check::check(&mut ctx, &ast)?, 0)
        };
        Ok(Expr {
            src: src.to_string(),
            params: names,
            body,
            phi,
            mult,
        })
    }

    /// The parameters that enter linearly: a set L such that the term is
    /// C + Σ_{p∈L} p·B_p with C and every B_p free of all of L (jointly affine). Chosen
    /// greedily in declaration order, so `a*b*cos(..)` makes `a` linear and `b` not.
    pub fn linear(&self) -> Vec<bool> {
        let mut set = vec![false; self.params.len()];
        for i in 0..set.len() {
            set[i] = true;
            let single = {
                let mut one = vec![false; set.len()];
                one[i] = true;
                self.body.degree(&one)
            };
            if single != 1 || self.body.degree(&set) > 1 {
                set[i] = false;
            }
        }
        set
    }

    /// Lower for the batch backends (hoisting parameter-only sub-expressions).
    pub fn lower(&self) -> Lowered {
        self.lower_with_gain(None)
    }

    /// Lower with local parameter `gain` read per record from the shader's `gain` (the
    /// mesh gain another effect sets, [`L::Gain`]) instead of hoisted into the record.
    pub fn lower_with_gain(&self, gain: Option<usize>) -> Lowered {
        let mut l = Lowered {
            words: Vec::new(),
            uses_t: self.body.uses_t(),
            body: L::Num(0.0),
            gain,
            clocks: Vec::new(),
        };
        l.body = l.lower(&self.body);
        l
    }
}

fn uses_name(n: &parse::Node, name: &str) -> bool {
    use parse::Ast;
    match &n.ast {
        Ast::Name(s) => s == name,
        Ast::Num(_) => false,
        Ast::Neg(a) => uses_name(a, name),
        Ast::Bin(_, a, b) => uses_name(a, name) || uses_name(b, name),
        Ast::Call(_, args) => args.iter().any(|a| uses_name(a, name)),
    }
}

/// The per-sample part of a formula for the batch backends (f32): `Word(i)` reads the
/// i-th hoisted value of the candidate record.
#[derive(Debug, Clone, PartialEq)]
pub enum L {
    Num(f32),
    Word(usize),
    T,
    Neg(Box<L>),
    Add(Box<L>, Box<L>),
    Sub(Box<L>, Box<L>),
    Mul(Box<L>, Box<L>),
    Div(Box<L>, Box<L>),
    Powi(Box<L>, i32),
    Exp(Box<L>),
    Sqrt(Box<L>),
    /// cos/sin of an exact phase (u32 cycles) + off (rad).
    Cos(Ph, Box<L>),
    Sin(Ph, Box<L>),
    /// The mesh gain g of the record (`gain`, set by a gain effect; 1 without one).
    Gain,
    /// c1·a + s1·b with a, b record values and (c1, s1) = (cos, sin) θ_rot, which both
    /// backends already hold per sample: cos(θ_rot + o) and sin(θ_rot + o) for an offset o
    /// of the parameters alone (θ, the pulses), with cos o, sin o hoisted into the record
    /// (two FMAs a sample instead of a cosine).
    Rot1(Box<L>, Box<L>),
}

/// The exact part of a phase in u32 cycles: `mult`·rot (the shaft, wrapping) plus, for a
/// clock, its record words ([`Lowered::clock_word`]: constant cycles, 64-bit increment,
/// 96-bit quadratic coefficient).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ph {
    pub mult: u32,
    pub clock: Option<usize>,
}

impl Ph {
    pub fn shaft(mult: u32) -> Ph {
        Ph { mult, clock: None }
    }
    /// No sample-dependent phase (the offset alone).
    pub fn is_zero(&self) -> bool {
        self.mult == 0 && self.clock.is_none()
    }
}

/// Record words of one clock phase (see [`check::PhaseSplit`]).
pub const CLOCK_WORDS: usize = 6;

/// A lowered formula: hoisted parameter-only values (record words, in order; then 1/fs
/// when `uses_t`; then [`CLOCK_WORDS`] per clock phase) and the per-sample expression.
#[derive(Debug, Clone)]
pub struct Lowered {
    pub words: Vec<S>,
    pub uses_t: bool,
    pub body: L,
    /// Local parameter read as [`L::Gain`] (not hoisted), if any.
    pub gain: Option<usize>,
    /// The clock phases: c1·t + c2·t² (rad/s, rad/s²) + ratio·θ_rot, coefficients over the
    /// local parameters.
    pub clocks: Vec<PhaseSplit>,
}

impl Lowered {
    /// Words this formula packs per candidate.
    pub fn n_words(&self) -> usize {
        self.words.len() + self.uses_t as usize + CLOCK_WORDS * self.clocks.len()
    }
    /// First word of clock phase `j`.
    pub fn clock_word(&self, j: usize) -> usize {
        self.words.len() + self.uses_t as usize + CLOCK_WORDS * j
    }
    /// Index of the 1/fs word.
    pub fn inv_fs_word(&self) -> usize {
        self.words.len()
    }
    fn word(&mut self, s: &S) -> L {
        if let S::Num(v) = s {
            return L::Num(*v as f32);
        }
        let i = match self.words.iter().position(|w| w == s) {
            Some(i) => i,
            None => {
                self.words.push(s.clone());
                self.words.len() - 1
            }
        };
        L::Word(i)
    }
    /// Whether `s` reads the gain parameter.
    fn reads_gain(&self, s: &S) -> bool {
        match (self.gain, s) {
            (None, _) => false,
            (Some(g), S::Param(i)) => *i == g,
            (_, S::Num(_) | S::T) => false,
            (_, S::Cos(p) | S::Sin(p)) => self.reads_gain(&p.off),
            (
                _,
                S::Neg(a) | S::Powi(a, _) | S::Exp(a) | S::Sqrt(a) | S::PulseMean(a) | S::Ratio(a),
            ) => self.reads_gain(a),
            (_, S::Add(a, b) | S::Sub(a, b) | S::Mul(a, b) | S::Div(a, b)) => {
                self.reads_gain(a) || self.reads_gain(b)
            }
        }
    }
    fn lower(&mut self, s: &S) -> L {
        if !s.depends_on_sample() && !self.reads_gain(s) {
            return self.word(s);
        }
        let bx = |l: L| Box::new(l);
        match s {
            S::T => L::T,
            S::Param(i) if Some(*i) == self.gain => L::Gain,
            S::Num(_) | S::Param(_) | S::PulseMean(_) => self.word(s),
            S::Neg(a) => L::Neg(bx(self.lower(a))),
            S::Add(a, c) => L::Add(bx(self.lower(a)), bx(self.lower(c))),
            S::Sub(a, c) => L::Sub(bx(self.lower(a)), bx(self.lower(c))),
            S::Mul(a, c) => L::Mul(bx(self.lower(a)), bx(self.lower(c))),
            S::Div(a, c) => L::Div(bx(self.lower(a)), bx(self.lower(c))),
            S::Powi(a, n) => L::Powi(bx(self.lower(a)), *n),
            S::Exp(a) => L::Exp(bx(self.lower(a))),
            S::Sqrt(a) => L::Sqrt(bx(self.lower(a))),
            S::Cos(p) | S::Sin(p)
                if p.mult == 1
                    && !p.off.depends_on_sample()
                    && !p.off.timed()
                    && !self.reads_gain(&p.off) =>
            {
                // cos(θ_rot + o) = c1 cos o − s1 sin o; sin(θ_rot + o) = s1 cos o + c1 sin o
                let o = |cos: bool, neg: bool| {
                    let v = match &p.off {
                        S::Num(v) => Some(if cos { v.cos() } else { v.sin() }),
                        _ => None,
                    };
                    match v {
                        Some(v) => S::Num(if neg { -v } else { v }),
                        None => {
                            let q = Box::new(P {
                                mult: 0,
                                off: p.off.clone(),
                            });
                            let t = if cos { S::Cos(q) } else { S::Sin(q) };
                            if neg {
                                S::Neg(Box::new(t))
                            } else {
                                t
                            }
                        }
                    }
                };
                let (a, b) = if matches!(s, S::Cos(_)) {
                    (o(true, false), o(false, true))
                } else {
                    (o(false, false), o(true, false))
                };
                L::Rot1(bx(self.word(&a)), bx(self.word(&b)))
            }
            S::Cos(p) | S::Sin(p) => {
                let (ph, off) = self.phase(p);
                if matches!(s, S::Cos(_)) {
                    L::Cos(ph, bx(off))
                } else {
                    L::Sin(ph, bx(off))
                }
            }
            // only inside a phase (the checker's rule)
            S::Ratio(_) => L::Num(f32::NAN),
        }
    }
    /// The exact part and the f32 offset of a phase; a clock's time and ratio terms go to
    /// its record words.
    fn phase(&mut self, p: &P) -> (Ph, L) {
        let split = if p.off.timed() {
            split_phase(&p.off)
        } else {
            None
        };
        match split {
            Some(sp) if sp.timed() => {
                let off = match &sp.rest {
                    Some(r) => self.lower(r),
                    None => L::Num(0.0),
                };
                let j = match self
                    .clocks
                    .iter()
                    .position(|c| c.c1 == sp.c1 && c.c2 == sp.c2 && c.ratio == sp.ratio)
                {
                    Some(j) => j,
                    None => {
                        self.clocks.push(PhaseSplit { rest: None, ..sp });
                        self.clocks.len() - 1
                    }
                };
                (
                    Ph {
                        mult: p.mult as u32,
                        clock: Some(j),
                    },
                    off,
                )
            }
            _ => (Ph::shaft(p.mult as u32), self.lower(&p.off)),
        }
    }
    /// Whether a clock of it follows the shaft at a real ratio (its packing reads `rev`).
    pub fn follows_rev(&self) -> bool {
        self.clocks.iter().any(|c| c.ratio.is_some())
    }
    /// Pack the record words of one candidate from the local parameter values; `rev` is
    /// the shaft's revolutions r0 + r1 t + r2 t² (f_r and the warps) the ratios follow.
    pub fn pack(&self, x: &[f64], fs: f64, rev: &[f64; 3], out: &mut [u32]) {
        for (w, s) in out.iter_mut().zip(&self.words) {
            *w = (eval::eval_uniform(s, x) as f32).to_bits();
        }
        if self.uses_t {
            out[self.inv_fs_word()] = ((1.0 / fs) as f32).to_bits();
        }
        for (j, c) in self.clocks.iter().enumerate() {
            let v = |s: &Option<S>| s.as_ref().map_or(0.0, |s| eval::eval_uniform(s, x));
            let q = v(&c.ratio);
            let tau = std::f64::consts::TAU;
            // cycles(t) = q·rev(t) + (c1 t + c2 t²)/2π
            let c0 = (q * rev[0]).rem_euclid(1.0);
            let c1 = q * rev[1] + v(&c.c1) / tau;
            let c2 = q * rev[2] + v(&c.c2) / tau;
            let w = &mut out[self.clock_word(j)..self.clock_word(j) + CLOCK_WORDS];
            w[0] = (c0 * 4294967296.0).round() as u64 as u32;
            let (hi, lo) = crate::model::fixed::inc64(c1 / fs);
            let (d2, d1, d0) = crate::model::fixed::quad96(c2 / (fs * fs));
            w[1..].copy_from_slice(&[hi, lo, d2, d1, d0]);
        }
    }
}
