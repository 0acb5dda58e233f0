#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The batch part generated from an effect's description (`DescribedEffect`): each
//! contribution's record words, WGSL snippet and CPU tile program, from the same checked
//! formula the f64 value and derivatives come from.
//!
//! Precision (part.rs): the θ_rot multiple of a phase goes to the u32 carrier cycles `phu`
//! exactly (`rot·q`, wrapping); the part of a phase or a warp that grows with raw t must be
//! a polynomial c1·t + c2·t² with coefficients free of the sample, which is reduced in
//! 64-bit (`phase64`) and 96-bit (`quad96`) fixed point from host-side f64 coefficients
//! (Eq. 4's 2π m √K_m t, the drift warp drift·t²/2); the rest of a phase is an f32 offset
//! `phf` of a few rad. Any other use of t in a phase or warp is refused, naming the term:
//! in f32 it would lose the phase at the end of a 30-s record.
//!
//! Speed: an order term is factored into a record coefficient times a per-sample shape
//! (cos θ, cos φ − cos θ, a pulse) that the orders share: computed once per sample in the
//! sample stage (a WGSL `let`; on the CPU a per-thread buffer kept until the order stage),
//! as the hand kernels do; the CPU tile programs fuse lines and pulses
//! ([`super::formula::TileProg`]).

use std::f64::consts::TAU;

use super::formula::TileProg;
use super::part::{inc64, phase64, quad96, quad_phase, BatchPart, PackCtx, WgslCtx};
use super::tile::{OrderAcc, Tile, T};
use crate::model::expr::eval::eval_uniform;
use crate::model::expr::{split_phase, wgsl, Expr, Lowered, PhaseSplit, S};

/// Where one generated contribution goes (the targets of a description, per order m).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Site {
    Additive,
    Envelope(usize),
    Phase(usize),
    Gain,
    Warp,
}

impl Site {
    fn order(self) -> Option<usize> {
        match self {
            Site::Envelope(m) | Site::Phase(m) => Some(m),
            _ => None,
        }
    }
}

/// One contribution: its f32 part (lowered formula), its exact θ_rot multiple and the
/// fixed-point coefficients of t and t² (in cycles, or revolutions for a warp).
struct Unit {
    site: Site,
    /// First word of the unit in the effect's record.
    base: usize,
    /// The f32 part (absent where it is zero) and its tile program.
    f32_part: Option<(Lowered, TileProg)>,
    /// Exact multiple of θ_rot (a phase).
    mult: i64,
    /// A warp's constant revolutions (local-parameter expression).
    c0: Option<S>,
    /// Cycles per second and per second² (local-parameter expressions).
    c1: Option<S>,
    c2: Option<S>,
    /// A real multiple of θ_rot (a clock at a ratio to the shaft): its cycles follow the
    /// shaft's revolution polynomial ([`PackCtx::rev`]) into the t and t² words and a
    /// constant word.
    ratio: Option<S>,
    src: String,
    /// An order term coef × shape: the shared per-sample shape (index into
    /// [`Generated::shapes`]) and the coefficient (`f32_part` is then the coefficient's).
    shaped: Option<(usize, Coef)>,
}

/// The record-only coefficient of a shaped term.
#[derive(Debug, Clone, Copy)]
enum Coef {
    Num(f32),
    /// Word of the unit.
    Word(usize),
}

/// A per-sample factor shared by the order terms of an effect (cos θ of mesh_am and
/// mesh_fm, the pulse of breakage_pulse): evaluated once per sample, not once per order.
struct Shape {
    s: S,
    base: usize,
    lowered: Lowered,
    prog: TileProg,
}

impl Unit {
    fn n_f32_words(&self) -> usize {
        self.f32_part.as_ref().map_or(0, |(l, _)| l.n_words())
    }
    fn has_c1(&self) -> bool {
        self.c1.is_some() || self.ratio.is_some()
    }
    fn has_c2(&self) -> bool {
        self.c2.is_some() || self.ratio.is_some()
    }
    /// Offsets (within the unit) of the t, t² and constant fixed-point words.
    fn w_c1(&self) -> usize {
        self.n_f32_words()
    }
    fn w_c2(&self) -> usize {
        self.w_c1() + 2 * self.has_c1() as usize
    }
    fn w_c0(&self) -> usize {
        self.w_c2() + 3 * self.has_c2() as usize
    }
    fn words(&self) -> usize {
        self.w_c0() + self.ratio.is_some() as usize
    }
}

/// A description's generated batch kernels (built once per effect, see [`Generated::part`]).
pub struct Generated {
    units: Vec<Unit>,
    shapes: Vec<Shape>,
    words: usize,
    orders: Option<(usize, usize)>,
    creates: bool,
    /// Local parameters (the gain g is local index `np`).
    np: usize,
}

/// Words of the warp record (always first): constant u32 cycles, t increment (2), t² (3).
const WARP_WORDS: usize = 6;

/// s = coef × shape with coef free of the sample and of the gain (local `gain`); None:
/// one (coef 1 or shape 1). The shape is what order terms of an effect share.
fn factor(s: &S, gain: usize) -> (Option<S>, Option<S>) {
    let free = |s: &S| !s.depends_on_sample() && !s.reads_param(gain);
    let bx = Box::new;
    let times = |a: Option<S>, b: Option<S>| match (a, b) {
        (None, x) | (x, None) => x,
        (Some(a), Some(b)) => Some(S::Mul(bx(a), bx(b))),
    };
    if free(s) {
        return (Some(s.clone()), None);
    }
    match s {
        S::Mul(a, b) => {
            let ((ca, sa), (cb, sb)) = (factor(a, gain), factor(b, gain));
            (times(ca, cb), times(sa, sb))
        }
        S::Div(a, b) if free(b) => {
            let (ca, sa) = factor(a, gain);
            let c = match ca {
                Some(c) => S::Div(bx(c), b.clone()),
                None => S::Div(bx(S::Num(1.0)), b.clone()),
            };
            (Some(c), sa)
        }
        S::Neg(a) => {
            let (ca, sa) = factor(a, gain);
            (Some(S::Neg(bx(ca.unwrap_or(S::Num(1.0))))), sa)
        }
        _ => (None, Some(s.clone())),
    }
}

const T_RULE: &str = "raw t in a phase or warp is reduced exactly only as c1·t + c2·t² with coefficients free of the sample (64/96-bit fixed point); evaluated in f32 it would lose the phase at the end of a long record";

impl Generated {
    /// Generate the kernels of the contributions (their site and checked formula; `np`
    /// local parameters, the gain g after them); `carrier`: the envelope/phase
    /// contributions create the carriers. Refuses, naming the term, what f32 cannot
    /// evaluate accurately.
    pub fn new(terms: &[(Site, &Expr)], np: usize, carrier: bool) -> Result<Generated, String> {
        let mut units = Vec::new();
        let mut shapes: Vec<Shape> = Vec::new();
        let mut base = 0;
        // the warp's words first, at fixed offsets (its CPU kernel is a plain fn)
        let mut sorted: Vec<&(Site, &Expr)> = terms.iter().filter(|t| t.0 == Site::Warp).collect();
        if sorted.len() > 1 {
            return Err("one warp per effect".into());
        }
        sorted.extend(terms.iter().filter(|t| t.0 != Site::Warp));
        for (site, e) in sorted {
            let src = e.src.clone();
            let refuse = |why: &str| Err(format!("{site:?} term \"{src}\": {why}"));
            let body = &e.body;
            let mut warp_c0 = None;
            let mut shaped = None;
            let (f32_s, c1, c2, ratio) = match site {
                Site::Phase(_) | Site::Warp => match split_phase(body) {
                    Some(PhaseSplit { ratio: Some(_), .. }) if *site == Site::Warp => {
                        return refuse("a warp is a function of t only")
                    }
                    Some(PhaseSplit {
                        rest,
                        c1,
                        c2,
                        ratio,
                    }) => (rest, c1, c2, ratio),
                    None => return refuse(T_RULE),
                },
                _ => (Some(body.clone()), None, None, None),
            };
            for c in [&c1, &c2, &ratio].into_iter().flatten() {
                if c.depends_on_sample() {
                    return refuse(&format!(
                        "a coefficient of t depends on the sample; {T_RULE}"
                    ));
                }
                if c.reads_param(np) {
                    return refuse("the mesh gain inside a coefficient of t");
                }
            }
            // a warp is in revolutions, a phase in rad: the fixed point holds cycles
            let scale = if *site == Site::Warp { 1.0 } else { 1.0 / TAU };
            let cyc = |c: Option<S>| c.map(|c| S::Mul(Box::new(S::Num(scale)), Box::new(c)));
            let (c1, c2) = (cyc(c1), cyc(c2));
            let mult = if matches!(site, Site::Phase(_)) {
                e.mult
            } else {
                0
            };
            let f32_part = match (site, f32_s) {
                (Site::Warp, c0) => {
                    if c0.as_ref().is_some_and(|c| c.depends_on_sample()) {
                        return refuse("a warp is a function of t only");
                    }
                    // constant revolutions: one u32 word of cycles
                    warp_c0 = c0;
                    None
                }
                (Site::Gain, Some(g)) => {
                    if g.depends_on_sample() || g.reads_param(np) {
                        return refuse("a gain is one value per record, free of the gain");
                    }
                    Some(
                        Expr {
                            body: g,
                            ..(*e).clone()
                        }
                        .lower(),
                    )
                }
                (Site::Envelope(_) | Site::Phase(_), Some(b)) => {
                    let lower = |body: S| {
                        Expr {
                            body,
                            ..(*e).clone()
                        }
                        .lower_with_gain(Some(np))
                    };
                    match factor(&b, np) {
                        (Some(coef), Some(sh)) if sh.depends_on_sample() => {
                            let si = match shapes.iter().position(|x| x.s == sh) {
                                Some(i) => i,
                                None => {
                                    let l = lower(sh.clone());
                                    let prog = TileProg::new(&l);
                                    let n = l.n_words();
                                    shapes.push(Shape {
                                        s: sh,
                                        base,
                                        lowered: l,
                                        prog,
                                    });
                                    base += n;
                                    shapes.len() - 1
                                }
                            };
                            let l = lower(coef);
                            shaped = match l.body {
                                crate::model::expr::L::Num(v) => Some((si, Coef::Num(v))),
                                crate::model::expr::L::Word(k) => Some((si, Coef::Word(k))),
                                _ => None,
                            };
                            if shaped.is_some() {
                                Some(l)
                            } else {
                                Some(lower(b))
                            }
                        }
                        _ => Some(lower(b)),
                    }
                }
                (_, Some(b)) => Some(
                    Expr {
                        body: b,
                        ..(*e).clone()
                    }
                    .lower_with_gain(Some(np)),
                ),
                (_, None) => None,
            };
            let f32_part = f32_part.map(|l| {
                let p = TileProg::new(&l);
                (l, p)
            });
            let mut u = Unit {
                site: *site,
                base,
                f32_part,
                mult,
                c0: warp_c0,
                c1,
                c2,
                ratio,
                src,
                shaped,
            };
            if u.site == Site::Warp {
                // fixed layout: [cycles of c0, inc64 of c1 (2), quad96 of c2 (3)]
                u.base = 0;
                base = WARP_WORDS;
                units.push(u);
                continue;
            }
            base += u.words();
            units.push(u);
        }
        let ms: Vec<usize> = units.iter().filter_map(|u| u.site.order()).collect();
        let orders = ms.iter().min().map(|&lo| (lo, *ms.iter().max().unwrap()));
        Ok(Generated {
            units,
            shapes,
            words: base,
            orders,
            creates: carrier,
            np,
        })
    }

    /// The batch part; `idx[j]` is the model index of local parameter j.
    pub fn part<'a>(&'a self, idx: &'a [usize]) -> BatchPart<'a> {
        let np = self.np;
        let mut p = BatchPart::new(
            self.words,
            Box::new(move |x: &[f64], c: &PackCtx, w: &mut [u32]| {
                let mut local: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
                local.push(1.0); // the gain is read per record, never packed
                debug_assert_eq!(local.len(), np + 1);
                for sh in &self.shapes {
                    let n = sh.lowered.n_words();
                    sh.lowered
                        .pack(&local, c.fs, &c.rev, &mut w[sh.base..sh.base + n]);
                }
                for u in &self.units {
                    let w = &mut w[u.base..];
                    if u.site == Site::Warp {
                        let c0 = u.c0.as_ref().map_or(0.0, |s| eval_uniform(s, &local));
                        w[0] = (c0.rem_euclid(1.0) * 4294967296.0).round() as u64 as u32;
                        let (hi, lo) =
                            u.c1.as_ref()
                                .map_or((0, 0), |s| inc64(eval_uniform(s, &local) / c.fs));
                        let (d2, d1, d0) = u.c2.as_ref().map_or((0, 0, 0), |s| {
                            quad96(eval_uniform(s, &local) / (c.fs * c.fs))
                        });
                        w[1..6].copy_from_slice(&[hi, lo, d2, d1, d0]);
                        continue;
                    }
                    if let Some((l, _)) = &u.f32_part {
                        l.pack(&local, c.fs, &c.rev, &mut w[..l.n_words()]);
                    }
                    let v = |s: &Option<S>| s.as_ref().map_or(0.0, |s| eval_uniform(s, &local));
                    // a ratio's cycles q·(r0 + r1 t + r2 t²) join the t and t² words
                    let q = v(&u.ratio);
                    if u.has_c1() {
                        let (hi, lo) = inc64((v(&u.c1) + q * c.rev[1]) / c.fs);
                        w[u.w_c1()] = hi;
                        w[u.w_c1() + 1] = lo;
                    }
                    if u.has_c2() {
                        let (d2, d1, d0) = quad96((v(&u.c2) + q * c.rev[2]) / (c.fs * c.fs));
                        w[u.w_c2()..u.w_c2() + 3].copy_from_slice(&[d2, d1, d0]);
                    }
                    if u.ratio.is_some() {
                        w[u.w_c0()] =
                            ((q * c.rev[0]).rem_euclid(1.0) * 4294967296.0).round() as u64 as u32;
                    }
                }
            }),
        );
        p.orders = self.orders;
        p.creates = self.creates;
        p.reads_rev = self.units.iter().any(|u| u.ratio.is_some())
            || self.shapes.iter().any(|sh| sh.lowered.follows_rev())
            || self
                .units
                .iter()
                .any(|u| u.f32_part.as_ref().is_some_and(|(l, _)| l.follows_rev()));
        let f32_expr = |u: &Unit, c: &WgslCtx| -> Option<String> {
            if let Some((si, coef)) = u.shaped {
                let k = match coef {
                    Coef::Num(v) => format!("{v:?}"),
                    Coef::Word(i) => c.f(u.base + i),
                };
                return Some(format!("{k} * ds{}_{si}", c.base));
            }
            u.f32_part.as_ref().map(|(l, _)| {
                let (f, w) = (|i: usize| c.f(u.base + i), |i: usize| c.u(u.base + i));
                wgsl::body(&wgsl::Words { f: &f, u: &w, l })
            })
        };
        if self.units.iter().any(|u| u.site == Site::Warp) {
            p.wgsl_warp = Some(Box::new(|c| {
                format!(
                    "rot += {} + phase64({}, {}, k) + quad96({}, {}, {}, k);",
                    c.u(0),
                    c.u(1),
                    c.u(2),
                    c.u(3),
                    c.u(4),
                    c.u(5)
                )
            }));
            p.cpu_warp = Some(warp_tile);
        }
        if !self.shapes.is_empty()
            || self
                .units
                .iter()
                .any(|u| matches!(u.site, Site::Additive | Site::Gain))
        {
            p.wgsl_sample = Some(Box::new(move |c| {
                let mut s = String::new();
                for (i, sh) in self.shapes.iter().enumerate() {
                    let (f, u) = (|k: usize| c.f(sh.base + k), |k: usize| c.u(sh.base + k));
                    let e = wgsl::body(&wgsl::Words {
                        f: &f,
                        u: &u,
                        l: &sh.lowered,
                    });
                    s += &format!("let ds{}_{i} = {e};\n", c.base);
                }
                for u in &self.units {
                    match (u.site, f32_expr(u, c)) {
                        (Site::Additive, Some(e)) => s += &format!("add += {e};\n"),
                        (Site::Gain, Some(e)) => s += &format!("gain = {e};\n"),
                        _ => {}
                    }
                }
                s
            }));
            p.cpu_sample_dyn = Some(Box::new(move |w: &[u32], t: &mut Tile| {
                SCRATCH.with(|sc| {
                    let sc = &mut sc.borrow_mut();
                    if !self.shapes.is_empty() {
                        SHAPES.with(|b| {
                            let mut b = b.borrow_mut();
                            if b.len() >= MAX_SHAPE_KEYS && !b.contains_key(&self.key()) {
                                // effects of earlier models: the order stage recomputes a
                                // shape it does not find
                                b.clear();
                            }
                            let bufs = b.entry(self.key()).or_default();
                            bufs.resize(self.shapes.len(), [0.0; T]);
                            for (sh, buf) in self.shapes.iter().zip(bufs.iter_mut()) {
                                *buf = [0.0; T];
                                sh.prog.run_into(&w[sh.base..], t, sc, buf);
                            }
                        });
                    }
                    for u in &self.units {
                        let (Some((_, prog)), true) =
                            (&u.f32_part, matches!(u.site, Site::Additive | Site::Gain))
                        else {
                            continue;
                        };
                        if u.site == Site::Gain {
                            let mut g = [0f32; T];
                            prog.run_into(&w[u.base..], t, sc, &mut g);
                            t.gain = g[0];
                        } else {
                            prog.run(&w[u.base..], t, sc);
                        }
                    }
                });
            }));
        }
        if self.orders.is_some() {
            p.wgsl_order = Some(Box::new(move |c| {
                let mut s = String::new();
                for u in self.units.iter().filter(|u| u.site.order() == Some(c.m)) {
                    let e = f32_expr(u, c);
                    if let Site::Envelope(_) = u.site {
                        if let Some(e) = e {
                            s += &format!("env += {e};\n");
                        }
                        continue;
                    }
                    if u.mult != 0 {
                        s += &format!("phu += rot * {}u;\n", u.mult as u32);
                    }
                    if u.has_c1() {
                        let b = u.base + u.w_c1();
                        s += &format!("phu += phase64({}, {}, k);\n", c.u(b), c.u(b + 1));
                    }
                    if u.ratio.is_some() {
                        s += &format!("phu += {};\n", c.u(u.base + u.w_c0()));
                    }
                    if u.has_c2() {
                        let b = u.base + u.w_c2();
                        s += &format!(
                            "phu += quad96({}, {}, {}, k);\n",
                            c.u(b),
                            c.u(b + 1),
                            c.u(b + 2)
                        );
                    }
                    if let Some(e) = e {
                        s += &format!("phf += {e};\n");
                    }
                }
                s
            }));
            p.cpu_order_dyn = Some(Box::new(
                move |m: usize, _j: usize, w: &[u32], t: &Tile, acc: &mut OrderAcc| {
                    SCRATCH.with(|sc| {
                        let sc = &mut sc.borrow_mut();
                        for u in self.units.iter().filter(|u| u.site.order() == Some(m)) {
                            let wu = &w[u.base..];
                            let out = match u.site {
                                Site::Envelope(_) => &mut acc.env,
                                _ => &mut acc.phf,
                            };
                            if let Some((si, coef)) = u.shaped {
                                let k = match coef {
                                    Coef::Num(v) => v,
                                    Coef::Word(i) => f32::from_bits(wu[i]),
                                };
                                let found = SHAPES.with(|b| match b.borrow().get(&self.key()) {
                                    Some(bufs) => {
                                        shaped_tile(k, &bufs[si], out);
                                        true
                                    }
                                    None => false,
                                });
                                if !found {
                                    let (sh, mut buf) = (&self.shapes[si], [0.0; T]);
                                    sh.prog.run_into(&w[sh.base..], t, sc, &mut buf);
                                    shaped_tile(k, &buf, out);
                                }
                                if matches!(u.site, Site::Envelope(_)) {
                                    continue;
                                }
                            }
                            if let Site::Envelope(_) = u.site {
                                if let Some((_, prog)) = &u.f32_part {
                                    prog.run_into(wu, t, sc, &mut acc.env);
                                }
                                continue;
                            }
                            let inc = u.has_c1().then(|| (wu[u.w_c1()], wu[u.w_c1() + 1]));
                            let quad = u
                                .has_c2()
                                .then(|| (wu[u.w_c2()], wu[u.w_c2() + 1], wu[u.w_c2() + 2]));
                            let c0 = if u.ratio.is_some() { wu[u.w_c0()] } else { 0 };
                            if u.mult != 0 || inc.is_some() || quad.is_some() || c0 != 0 {
                                exact_phase_tile(u.mult as u32, c0, inc, quad, t, &mut acc.phu);
                            }
                            if let (Some((_, prog)), None) = (&u.f32_part, u.shaped) {
                                prog.run_into(wu, t, sc, &mut acc.phf);
                            }
                        }
                    });
                },
            ));
        }
        p
    }

    /// Key of this effect's shape buffers (per thread, between the sample and order stages
    /// of one tile).
    fn key(&self) -> usize {
        self as *const Generated as usize
    }

    /// The terms generated (site and formula), for messages and tests.
    pub fn terms(&self) -> Vec<(Site, &str)> {
        self.units
            .iter()
            .map(|u| (u.site, u.src.as_str()))
            .collect()
    }
}

type ShapeBufs = std::collections::HashMap<usize, Vec<[f32; T]>>;

/// Generated effects whose shapes a thread keeps at most (the map is cleared beyond).
const MAX_SHAPE_KEYS: usize = 64;

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    /// The shapes of the current tile, per generated effect ([`Generated::key`]).
    static SHAPES: std::cell::RefCell<ShapeBufs> = std::cell::RefCell::new(ShapeBufs::new());
}

crate::cpu_kernel! {
fn shaped_tile(k: f32, shape: &[f32; T], out: &mut [f32; T]) {
    for i in 0..T {
        out[i] = k.mul_add(shape[i], out[i]);
    }
}
}

crate::cpu_kernel! {
fn exact_phase_tile(mult: u32, c0: u32, inc: Option<(u32, u32)>, quad: Option<(u32, u32, u32)>, t: &Tile, phu: &mut [u32; T]) {
    // q·θ_rot, c0, c1 t and c2 t² in u32 cycles, all wrapping (exact reduction, fixed.rs)
    for i in 0..T {
        phu[i] = phu[i].wrapping_add(t.rot[i].wrapping_mul(mult)).wrapping_add(c0);
    }
    if let Some((hi, lo)) = inc {
        for i in 0..T {
            phu[i] = phu[i].wrapping_add(phase64(hi, lo, t.k[i]));
        }
    }
    if let Some(d) = quad {
        for i in 0..T {
            phu[i] = phu[i].wrapping_add(quad_phase(d, t.k[i]));
        }
    }
}
}

crate::cpu_kernel! {
fn warp_tile(w: &[u32], t: &mut Tile) {
    let (c0, hi, lo, d) = (w[0], w[1], w[2], (w[3], w[4], w[5]));
    for i in 0..T {
        let k = t.k[i];
        t.rot[i] = t.rot[i]
            .wrapping_add(c0)
            .wrapping_add(phase64(hi, lo, k))
            .wrapping_add(quad_phase(d, k));
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::effects::{effect_by_name, DescribedEffect};
    use crate::model::{Effect, Model, ModelConfig};

    /// An order stage that does not find its shapes (the per-thread map cleared in between)
    /// recomputes them: the same accumulators as after the sample stage.
    #[test]
    fn order_stage_without_its_shapes_recomputes_them() {
        let cfg = ModelConfig::default();
        let d = effect_by_name("breakage_pulse", &cfg)
            .unwrap()
            .description(&cfg)
            .unwrap();
        let e = DescribedEffect::new("breakage_pulse", d, &cfg).unwrap();
        let effects: Vec<Box<dyn Effect>> = vec![
            effect_by_name("rotation", &cfg).unwrap(),
            effect_by_name("mesh", &cfg).unwrap(),
            Box::new(e),
        ];
        let model = Model::from_effects(effects, cfg.clone()).unwrap();
        let mut x = model.defaults();
        for (i, v) in x.iter_mut().enumerate() {
            *v += 0.3 + 0.01 * i as f64;
        }
        let eff = model
            .effects
            .iter()
            .find(|e| e.name() == "breakage_pulse")
            .unwrap();
        let part = eff.batch_part(&model.config).unwrap();
        let mut w = vec![0u32; part.words];
        let ctx = PackCtx {
            fs: 20480.0,
            cfg: &model.config,
            rev: model.rev_poly(&x),
        };
        (part.pack)(&x, &ctx, &mut w);
        let mut tile = Tile::boxed();
        for i in 0..T {
            tile.k[i] = i as u32;
            tile.rot[i] = (i as u32).wrapping_mul(0x0123_4567);
            let (s, c) = crate::model::kernel::tile::sincos_u32(tile.rot[i]);
            (tile.c1[i], tile.s1[i], tile.cth[i], tile.sth[i]) = (c, s, c, s);
        }
        let acc = || OrderAcc {
            env: [0.0; T],
            phu: [0; T],
            phf: [0.0; T],
        };
        let order = part.cpu_order_dyn.as_ref().unwrap();
        let (mut a, mut b) = (acc(), acc());
        (part.cpu_sample_dyn.as_ref().unwrap())(&w, &mut tile);
        order(1, 0, &w, &tile, &mut a);
        SHAPES.with(|s| s.borrow_mut().clear());
        order(1, 0, &w, &tile, &mut b);
        let top = a.env.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(top > 0.0, "the pulse envelope is not zero");
        assert_eq!(a.env, b.env);
    }
}
