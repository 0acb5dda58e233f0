//! f64 evaluation of a formula with forward-mode derivatives (dual numbers over the local
//! parameters and θ_rot): the CPU reference value and the Jacobian columns of LM. Phases
//! are reduced exactly (cycles of q·rev from the integer and fractional revolutions).

use std::f64::consts::TAU;

use super::check::{P, S};
use super::ir::{shared_of, Ins, Leaf, Own, Prog};
use crate::model::shared::order_cycles;

/// What the tape reads per sample besides the shared operations.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Sample {
    Param(usize),
    T,
    /// mult·θ_rot reduced to [0, 2π).
    Phase(i64),
    /// q·θ_rot for the real q of register a, reduced to [0, 2π) (a clock at a ratio).
    Ratio(usize),
}

impl Leaf<usize> for Sample {
    fn operands(&self) -> [Option<usize>; 2] {
        match *self {
            Sample::Ratio(a) => [Some(a), None],
            _ => [None, None],
        }
    }
}

type Op = Ins<Sample>;

/// A formula flattened into operations (children first), with the ones that depend only
/// on the parameters evaluated once per call.
#[derive(Debug, Clone)]
pub struct Tape {
    /// The operations, each once, with per operation the derivative slots that can be
    /// nonzero (sorted): the forward sweep only carries those (a term of a 50-parameter
    /// effect reads a few).
    prog: Prog<Sample>,
    uniform: Vec<bool>,
    /// Local parameters; derivative slot `np` is ∂/∂θ_rot.
    pub np: usize,
}

/// The sample quantities a formula reads: t (s) and the shaft revolutions (whole and
/// fractional, after any warp).
pub struct Samples<'a> {
    pub t: &'a [f64],
    pub rot_int: &'a [f64],
    pub rot_cyc: &'a [f64],
}

impl Tape {
    pub fn new(body: &S, np: usize) -> Tape {
        let mut t = Tape {
            prog: Prog::default(),
            uniform: Vec::new(),
            np,
        };
        t.push_s(body);
        t
    }
    /// The tape of a checked formula: its scalar body, plus mult·θ_rot for a phase-valued
    /// one ([`super::Expr::new_phase`]).
    pub fn of(e: &super::Expr) -> Tape {
        let mut t = Tape {
            prog: Prog::default(),
            uniform: Vec::new(),
            np: e.params.len(),
        };
        t.push_p(&P {
            mult: e.mult,
            off: e.body.clone(),
        });
        t
    }
    /// The derivative slots the final value can depend on (local parameters; `np` is θ_rot).
    pub fn out_deps(&self) -> &[usize] {
        self.prog.deps.last().map(|d| d.as_slice()).unwrap_or(&[])
    }
    /// The register of `op` (the root is the last: a tree is never its own subtree).
    fn push(&mut self, op: Op, uniform: bool) -> usize {
        let own = match op {
            Ins::Leaf(Sample::Param(i)) => vec![i],
            Ins::Leaf(Sample::Phase(_) | Sample::Ratio(_)) => vec![self.np],
            _ => Vec::new(),
        };
        let k = self.prog.push(op, &own);
        if k == self.uniform.len() {
            self.uniform.push(uniform);
        }
        k
    }
    fn un(&self, a: usize) -> bool {
        self.uniform[a]
    }
    fn push_p(&mut self, p: &P) -> usize {
        let off = self.push_s(&p.off);
        if p.mult == 0 {
            return off;
        }
        let ph = self.push(Op::Leaf(Sample::Phase(p.mult)), false);
        self.push(Op::Add(ph, off), false)
    }
    fn push_s(&mut self, s: &S) -> usize {
        let own = match shared_of(s) {
            Ok(ins) => {
                let op: Op = ins.map(|c| self.push_s(c));
                let u = op.operands().into_iter().flatten().all(|a| self.un(a));
                return self.push(op, u);
            }
            Err(own) => own,
        };
        match own {
            Own::Param(i) => self.push(Op::Leaf(Sample::Param(i)), true),
            Own::T => self.push(Op::Leaf(Sample::T), false),
            Own::Ratio(q) => {
                let a = self.push_s(q);
                self.push(Op::Leaf(Sample::Ratio(a)), false)
            }
            Own::Cos(p) | Own::Sin(p) => {
                let a = self.push_p(p);
                let op = if matches!(own, Own::Cos(_)) {
                    Op::Cos(a)
                } else {
                    Op::Sin(a)
                };
                self.push(op, self.un(a))
            }
        }
    }

    /// Evaluate every sample; `sink(i, value, d)` gets ∂/∂(local parameter j) in d[j] and
    /// ∂/∂θ_rot in d[np] (all zero unless `with_der`; nonzero only in [`Tape::out_deps`]).
    pub fn eval(
        &self,
        x: &[f64],
        s: &Samples,
        with_der: bool,
        mut sink: impl FnMut(usize, f64, &[f64]),
    ) {
        let nv = self.np + 1;
        let n = self.prog.len();
        let mut val = vec![0.0; n];
        let mut der = vec![0.0; if with_der { n * nv } else { 0 }];
        let mut cur = Cur {
            x,
            t: 0.0,
            ri: 0.0,
            rc: 0.0,
        };
        for k in 0..n {
            if self.uniform[k] {
                self.step(k, &cur, &mut val, &mut der, nv, with_der);
            }
        }
        for i in 0..s.t.len() {
            cur.t = s.t[i];
            cur.ri = s.rot_int[i];
            cur.rc = s.rot_cyc[i];
            for k in 0..n {
                if !self.uniform[k] {
                    self.step(k, &cur, &mut val, &mut der, nv, with_der);
                }
            }
            let d = if with_der {
                &der[(n - 1) * nv..]
            } else {
                &[][..]
            };
            sink(i, val[n - 1], d);
        }
    }

    #[inline]
    fn step(&self, k: usize, c: &Cur, val: &mut [f64], der: &mut [f64], nv: usize, wd: bool) {
        let leaf = match self.prog.ins[k] {
            Ins::Leaf(l) => l,
            _ => return self.prog.step_f64(k, val, der, nv, wd, f64::sin_cos),
        };
        match leaf {
            Sample::Param(i) => {
                // the row's other slots are never written (zero from the start)
                if wd {
                    der[k * nv + i] = 1.0;
                }
                val[k] = c.x[i];
            }
            Sample::T => val[k] = c.t,
            Sample::Phase(m) => {
                if wd {
                    der[k * nv + self.np] = m as f64;
                }
                val[k] = TAU * order_cycles(m as f64, c.ri, c.rc);
            }
            Sample::Ratio(a) => {
                let q = val[a];
                val[k] = TAU * order_cycles(q, c.ri, c.rc);
                if wd {
                    // ∂(q θ_rot)/∂q = θ_rot (unwrapped), ∂/∂θ_rot = q
                    let th = TAU * (c.ri + c.rc);
                    for &j in &self.prog.deps[k] {
                        der[k * nv + j] = if j == self.np {
                            q
                        } else {
                            th * der[a * nv + j]
                        };
                    }
                }
            }
        }
    }
}

struct Cur<'a> {
    x: &'a [f64],
    t: f64,
    ri: f64,
    rc: f64,
}

/// Value of a parameter-only expression (hoisted record words).
pub fn eval_uniform(s: &S, x: &[f64]) -> f64 {
    match shared_of(s) {
        Ok(ins) => {
            let [a, b] = ins.operands();
            let v = |c: Option<&S>| c.map_or(0.0, |c| eval_uniform(c, x));
            ins.fwd(v(a), v(b), f64::sin_cos).0
        }
        Err(Own::Param(i)) => x[i],
        Err(_) => f64::NAN,
    }
}
