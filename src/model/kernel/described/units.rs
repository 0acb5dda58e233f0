//! The units of a generated batch part ([`Generated::new`]): each contribution of a
//! description split into its f32 part, its exact θ_rot multiple and the fixed-point
//! coefficients of t and t², order terms factored into a record coefficient times a shared
//! per-sample shape; their words in the effect's record.

use std::f64::consts::TAU;

use crate::model::expr::eval::eval_uniform;
use crate::model::expr::{split_phase, Expr, Lowered, PhaseSplit, S};
use crate::model::kernel::formula::{TileProg, UVal};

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
    pub(super) fn order(self) -> Option<usize> {
        match self {
            Site::Envelope(m) | Site::Phase(m) => Some(m),
            _ => None,
        }
    }
}

/// One contribution: its f32 part (lowered formula), its exact θ_rot multiple and the
/// fixed-point coefficients of t and t² (in cycles, or revolutions for a warp).
pub(super) struct Unit {
    pub(super) site: Site,
    /// First word of the unit in the effect's record.
    pub(super) base: usize,
    /// The f32 part (absent where it is zero) and its tile program.
    pub(super) f32_part: Option<(Lowered, TileProg)>,
    /// Exact multiple of θ_rot (a phase).
    pub(super) mult: i64,
    /// A warp's constant revolutions (local-parameter expression).
    pub(super) c0: Option<S>,
    /// Cycles per second and per second² (local-parameter expressions).
    pub(super) c1: Option<S>,
    pub(super) c2: Option<S>,
    /// A real multiple of θ_rot (a clock at a ratio to the shaft): its cycles follow the
    /// shaft's revolution polynomial ([`PackCtx::rev`]) into the t and t² words and a
    /// constant word.
    pub(super) ratio: Option<S>,
    pub(super) src: String,
    /// An order term coef × shape: the shared per-sample shape (index into
    /// [`Generated::shapes`]) and the coefficient (`f32_part` is then the coefficient's).
    pub(super) shaped: Option<(usize, Coef)>,
    /// Its t rate is m × the effect's shared rate ([`Generated::shared`]): the order stage
    /// adds m times the per-sample phase the sample stage reduced once.
    pub(super) shared: bool,
}

/// The record-only coefficient of a shaped term.
#[derive(Debug, Clone, Copy)]
pub(super) enum Coef {
    Num(f32),
    /// Word of the unit.
    Word(usize),
}

/// A per-sample factor shared by the order terms of an effect (cos θ of mesh_am and
/// mesh_fm, the pulse of breakage_pulse): evaluated once per sample, not once per order.
pub(super) struct Shape {
    pub(super) s: S,
    pub(super) base: usize,
    pub(super) lowered: Lowered,
    pub(super) prog: TileProg,
    /// The shape is cos θ itself, which the tile and the shader already hold (`cth`): no
    /// buffer, no pass.
    pub(super) is_cth: bool,
}

impl Unit {
    pub(super) fn n_f32_words(&self) -> usize {
        self.f32_part.as_ref().map_or(0, |(l, _)| l.n_words())
    }
    pub(super) fn has_c1(&self) -> bool {
        self.c1.is_some() || self.ratio.is_some()
    }
    pub(super) fn has_c2(&self) -> bool {
        self.c2.is_some() || self.ratio.is_some()
    }
    /// Offsets (within the unit) of the t, t² and constant fixed-point words.
    pub(super) fn w_c1(&self) -> usize {
        self.n_f32_words()
    }
    pub(super) fn w_c2(&self) -> usize {
        self.w_c1() + 2 * self.has_c1() as usize
    }
    pub(super) fn w_c0(&self) -> usize {
        self.w_c2() + 3 * self.has_c2() as usize
    }
    pub(super) fn words(&self) -> usize {
        self.w_c0() + self.ratio.is_some() as usize
    }
}

/// A description's generated batch kernels (built once per effect, see [`Generated::part`]).
pub struct Generated {
    pub(super) units: Vec<Unit>,
    pub(super) shapes: Vec<Shape>,
    pub(super) words: usize,
    pub(super) orders: Option<(usize, usize)>,
    pub(super) creates: bool,
    /// Local parameters (the gain g is local index `np`).
    pub(super) np: usize,
    /// The order stage of each order lo..=hi, laid out once.
    pub(super) plans: Vec<OrderPlan>,
    /// Additive lines c + a·cos(qθ_rot + ψ) run together by the angle-sum recurrence
    /// from cos/sin θ_rot, as C + A cos qθ_rot + B sin qθ_rot with C, A, B computed on the
    /// host (three record words from `lines_base` on, per line), sorted by q.
    pub(super) lines: Vec<Line>,
    pub(super) lines_base: usize,
    /// A t rate (cycles/s, local-parameter expression) the orders' phases share as m × it
    /// (Eq. 4's m √K_m), and its two fixed-point words: reduced once per sample.
    pub(super) shared: Option<(S, usize)>,
}

/// One additive line of the recurrence: its unit, q and (C, A, B) over the local
/// parameters.
pub(super) struct Line {
    pub(super) unit: usize,
    pub(super) q: u32,
    pub(super) cab: [S; 3],
}

/// What the order stage of one carrier does, laid out when the kernels are generated (no
/// walk over the units and their formulas per tile): the record values summed into the
/// envelope and the phase offset, the shaped terms, the exact phase.
#[derive(Default)]
pub(super) struct OrderPlan {
    pub(super) env: Vec<UVal>,
    pub(super) phf: Vec<UVal>,
    /// Shape index, coefficient, into the envelope (else the phase offset).
    pub(super) shaped: Vec<(usize, UVal, bool)>,
    /// Σ exact θ_rot multiples, the ratios' constant-cycle words, Σ m of the shared rate.
    pub(super) mult: u32,
    pub(super) c0: Vec<usize>,
    pub(super) qm: u32,
    /// Units whose f32 part varies per sample (run as tile programs), and those with t or
    /// t² words of their own.
    pub(super) per_sample: Vec<usize>,
    pub(super) timed: Vec<usize>,
}

fn plan(units: &[Unit], of: &[usize], m: usize) -> OrderPlan {
    let mut p = OrderPlan::default();
    for &ui in of {
        let u = &units[ui];
        let env = matches!(u.site, Site::Envelope(_));
        if let Some((si, coef)) = u.shaped {
            let k = match coef {
                Coef::Num(v) => UVal::Num(v),
                Coef::Word(i) => UVal::Word(u.base + i),
            };
            p.shaped.push((si, k, env));
        } else if let Some((_, prog)) = &u.f32_part {
            match (prog.simple(), env) {
                (Some(v), true) => p.env.push(v.shifted(u.base)),
                (Some(v), false) => p.phf.push(v.shifted(u.base)),
                (None, _) => p.per_sample.push(ui),
            }
        }
        if env {
            continue;
        }
        p.mult = p.mult.wrapping_add(u.mult as u32);
        if u.ratio.is_some() {
            p.c0.push(u.base + u.w_c0());
        }
        if u.shared {
            p.qm = p.qm.wrapping_add(m as u32);
        }
        if u.has_c1() || u.has_c2() {
            p.timed.push(ui);
        }
    }
    p
}

/// Lines the recurrence runs at most (highest q), and how many per effect.
pub(super) const MAX_LINE_Q: u32 = 32;
pub(super) const MAX_LINES: usize = 64;

/// The t rate the phase terms share as m × it, in cycles/s: every phase term with a t
/// coefficient (no ratio) has c1 = m·r for one r (checked on three parameter points), and
/// there are at least two.
fn shared_rate(terms: &[(Site, &Expr)], np: usize) -> Option<S> {
    let mut rates = Vec::new();
    for (site, e) in terms {
        let Site::Phase(m) = site else { continue };
        let sp = split_phase(&e.body)?;
        match (&sp.c1, &sp.ratio) {
            (Some(c1), None) if !c1.depends_on_sample() && !c1.reads_param(np) => {
                rates.push((*m as f64, c1.clone()))
            }
            (None, _) => {}
            _ => return None,
        }
    }
    let (m0, r0) = rates.first()?.clone();
    if rates.len() < 2 || m0 < 1.0 {
        return None;
    }
    for k in 0..3 {
        // points off any special value of the parameters (the gain 1 after them)
        let x: Vec<f64> = (0..=np)
            .map(|i| {
                if i == np {
                    1.0
                } else {
                    0.4 + (0.618_034 * (1 + i + 7 * k) as f64).fract()
                }
            })
            .collect();
        let r = eval_uniform(&r0, &x) / m0;
        if !r.is_finite() || r == 0.0 {
            return None;
        }
        for (m, c) in &rates {
            let v = eval_uniform(c, &x);
            if (v - m * r).abs() > 1e-12 * (m * r).abs() {
                return None;
            }
        }
    }
    Some(S::Mul(Box::new(S::Num(1.0 / (TAU * m0))), Box::new(r0)))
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
        let rate = shared_rate(terms, np);
        for (site, e) in sorted {
            let mut u = unit(site, e, np, &mut shapes, &mut base)?;
            if rate.is_some() && matches!(u.site, Site::Phase(_)) && u.c1.is_some() {
                u.c1 = None;
                u.shared = true;
            }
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
        let shared = rate.map(|r| {
            base += 2;
            (r, base - 2)
        });
        let ms: Vec<usize> = units.iter().filter_map(|u| u.site.order()).collect();
        let orders = ms.iter().min().map(|&lo| (lo, *ms.iter().max().unwrap()));
        let plans = orders.map_or(Vec::new(), |(lo, hi)| {
            (lo..=hi)
                .map(|m| {
                    let of: Vec<usize> = (0..units.len())
                        .filter(|&i| units[i].site.order() == Some(m))
                        .collect();
                    plan(&units, &of, m)
                })
                .collect()
        });
        let line = |(i, u): (usize, &Unit)| match (&u.site, &u.f32_part) {
            (Site::Additive, Some((l, p))) => {
                let q = p.line_q().filter(|&q| q <= MAX_LINE_Q)?;
                let (c, a, b) = p.line_s(&l.words)?;
                Some(Line {
                    unit: i,
                    q,
                    cab: [c, a, b],
                })
            }
            _ => None,
        };
        let mut lines: Vec<Line> = units.iter().enumerate().filter_map(line).collect();
        if lines.len() < 2 {
            lines.clear();
        }
        lines.sort_by_key(|l| l.q);
        lines.truncate(MAX_LINES);
        let lines_base = base;
        base += 3 * lines.len();
        Ok(Generated {
            units,
            shapes,
            words: base,
            orders,
            creates: carrier,
            np,
            plans,
            lines,
            lines_base,
            shared,
        })
    }

    /// The terms generated (site and formula), for messages and tests.
    pub fn terms(&self) -> Vec<(Site, &str)> {
        self.units
            .iter()
            .map(|u| (u.site, u.src.as_str()))
            .collect()
    }
}

/// One contribution's unit: its phase or warp split into the f32 rest, the exact θ_rot
/// multiple and the fixed-point coefficients of t and t² (cycles), and its f32 part
/// lowered (shapes it shares pushed to `shapes`, their words from `base` on). Refused,
/// naming the term, where f32 cannot evaluate it accurately.
fn unit(
    site: &Site,
    e: &Expr,
    np: usize,
    shapes: &mut Vec<Shape>,
    base: &mut usize,
) -> Result<Unit, String> {
    let src = e.src.clone();
    let refuse = |why: &str| Err(format!("{site:?} term \"{src}\": {why}"));
    let body = &e.body;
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
    let (f32_part, warp_c0, shaped) = f32_part(site, e, f32_s, np, shapes, base)
        .map_err(|why| format!("{site:?} term \"{src}\": {why}"))?;
    let f32_part = f32_part.map(|l| {
        let p = TileProg::new(&l);
        (l, p)
    });
    Ok(Unit {
        site: *site,
        base: *base,
        f32_part,
        mult,
        c0: warp_c0,
        c1,
        c2,
        ratio,
        src,
        shaped,
        shared: false,
    })
}

/// A unit's f32 part: lowered (an order term coef × shared shape, the shape pushed once),
/// a warp's constant revolutions, or a gain; (f32 part, warp constant, shaped term).
#[allow(clippy::type_complexity)]
fn f32_part(
    site: &Site,
    e: &Expr,
    f32_s: Option<S>,
    np: usize,
    shapes: &mut Vec<Shape>,
    base: &mut usize,
) -> Result<(Option<Lowered>, Option<S>, Option<(usize, Coef)>), String> {
    let mut warp_c0 = None;
    let mut shaped = None;
    let f32_part = match (site, f32_s) {
        (Site::Warp, c0) => {
            if c0.as_ref().is_some_and(|c| c.depends_on_sample()) {
                return Err("a warp is a function of t only".into());
            }
            // constant revolutions: one u32 word of cycles
            warp_c0 = c0;
            None
        }
        (Site::Gain, Some(g)) => {
            if g.depends_on_sample() || g.reads_param(np) {
                return Err("a gain is one value per record, free of the gain".into());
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
                            let is_cth = matches!((&sh, e.phi), (S::Cos(p), Some(phi))
                                if p.mult == 1 && p.off == S::Param(phi));
                            shapes.push(Shape {
                                s: sh,
                                base: *base,
                                lowered: l,
                                prog,
                                is_cth,
                            });
                            *base += n;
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
    Ok((f32_part, warp_c0, shaped))
}
