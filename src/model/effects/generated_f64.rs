//! [`GeneratedF64`]: a catalog effect's f64 value and Jacobian generated from its
//! description (its only f64 code), compiled once into a [`Plan`] (linear forms over
//! the block's sample quantities, `crate::model::expr::plan`) and evaluated a block at a
//! time. The Jacobian is put through the framework's chain rule as the tape's
//! ([`super::DescribedEffect`]): a carrier E_m cos Φ_m weighs an envelope term by cos Φ_m
//! and a phase term by −E_m sin Φ_m; θ goes to [`JacBlock::dtheta`], θ_rot to
//! [`JacBlock::drot`], the gain to [`JacBlock::dgain`]. Partials that several orders
//! share (a pulse's angle and width, the θ of every order's cos θ) are summed over the
//! orders' weights first and applied once.

use std::collections::HashMap;

use super::description::{Description, Target};
use super::{Block, BlockState, ModelConfig, ParamTable};
use std::f64::consts::TAU;

use crate::model::expr::plan::{acc, phase_of, Atom, AtomVals, BlockIn, Form, Node, Plan, UVals};
use crate::model::trig;

/// A coefficient of the Jacobian: f·value or f·∂value/∂slot of a uniform register.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Coef {
    Val(usize, f64),
    Der(usize, usize, f64),
}

/// A sample array of the Jacobian: 1, an atom, an array's value or its derivative.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Arr {
    One,
    Atom(usize),
    Val(usize),
    Der(usize, usize),
}

/// The (coefficient, array) terms of one unit's slot.
type SlotTerms = Vec<(Coef, Arr)>;

/// The units (and their coefficients) of one (slot, array) of the Jacobian.
type Group = ((usize, Arr), Vec<(usize, Coef)>);

struct Unit {
    target: Target,
    o: usize,
    form: Form,
}

/// The Jacobian's passes: per (unit, slot) the terms that only that unit gives, and per
/// slot the arrays weighted by a sum over units (built once per block).
#[derive(Default)]
struct JacPlan {
    direct: Vec<(usize, usize, SlotTerms)>,
    omegas: Vec<Vec<(usize, Coef)>>,
    /// Runs of omegas over the same units (built in one pass per unit).
    om_groups: Vec<(usize, usize)>,
    uses: Vec<(usize, Vec<(usize, Arr)>)>,
}

struct Gen {
    plan: Plan,
    units: Vec<Unit>,
    gain: Option<Form>,
    warp: Option<Form>,
    carrier: bool,
    jac: JacPlan,
    /// The description's parameters (local slot `np` is the gain).
    np: usize,
    names: Vec<String>,
    /// The atoms the value (less the phases added in place) and the Jacobian read.
    need_val: Vec<bool>,
    need_jac: Vec<bool>,
}

/// The f64 value and Jacobian of a catalog effect, generated from its description.
#[derive(Default)]
pub struct GeneratedF64 {
    gen: Option<Gen>,
    idx: Vec<usize>,
}

fn node_arr(n: Node) -> Arr {
    match n {
        Node::One => Arr::One,
        Node::Atom(a) => Arr::Atom(a),
        Node::Arr(r) => Arr::Val(r),
    }
}

fn compile(desc: &Description, cfg: &ModelConfig) -> Result<Gen, String> {
    let exprs = desc.exprs(cfg)?;
    let np = desc.params.len();
    let phi = desc.params.iter().position(|p| p.name == "phi");
    let mut plan = Plan::new(np + 1, phi);
    let (mut units, mut gain, mut warp) = (Vec::new(), None, None);
    for (target, m, e) in &exprs {
        let form = match target {
            Target::Phase => plan.phase_form(e.mult, &e.body)?,
            _ => plan.form(&e.body)?,
        };
        match target {
            Target::Gain => gain = Some(form),
            Target::Warp => warp = Some(form),
            _ => units.push(Unit {
                target: *target,
                o: m.saturating_sub(1),
                form,
            }),
        }
    }
    let jac = jac_plan(&mut plan, &units);
    let mut need_val = plan.arr_atoms();
    let mut need_jac = need_val.clone();
    for un in &units {
        for &(_, n) in &un.form {
            if let Node::Atom(a) = n {
                need_val[a] |= !matches!(plan.a.atoms[a], Atom::Phase(_) | Atom::T);
            }
        }
    }
    if let Some(f) = &warp {
        for &(_, n) in f {
            if let Node::Atom(a) = n {
                need_val[a] = true;
            }
        }
    }
    let jac_arrs = jac
        .direct
        .iter()
        .flat_map(|d| d.2.iter().map(|t| t.1))
        .chain(jac.uses.iter().flat_map(|u| u.1.iter().map(|p| p.1)));
    for a in jac_arrs {
        if let Arr::Atom(j) = a {
            need_jac[j] = true;
        }
    }
    Ok(Gen {
        plan,
        units,
        gain,
        warp,
        carrier: desc.carrier,
        jac,
        np,
        names: desc.params.iter().map(|p| p.name.clone()).collect(),
        need_val,
        need_jac,
    })
}

/// Every (unit, slot, coefficient, array) of the Jacobian, grouped by (slot, array).
fn jac_plan(plan: &mut Plan, units: &[Unit]) -> JacPlan {
    let mut groups: Vec<Group> = Vec::new();
    let mut add = |slot: usize, arr: Arr, ui: usize, c: Coef| match groups
        .iter_mut()
        .find(|g| g.0 == (slot, arr))
    {
        Some(g) => g.1.push((ui, c)),
        None => groups.push(((slot, arr), vec![(ui, c)])),
    };
    for (ui, u) in units.iter().enumerate() {
        for &(c, node) in &u.form {
            for &j in plan.u.deps(c) {
                add(j, node_arr(node), ui, Coef::Der(c, j, 1.0));
            }
            match node {
                Node::One => {}
                Node::Atom(a) => {
                    if let Some((slot, f, p)) = plan.a.atoms[a].der(plan.sl) {
                        let arr = p.map_or(Arr::One, |p| {
                            Arr::Atom(plan.a.atoms.iter().position(|b| *b == p).expect("partner"))
                        });
                        add(slot, arr, ui, Coef::Val(c, f));
                    }
                }
                Node::Arr(r) => {
                    for &slot in plan.arr_deps(r) {
                        add(slot, Arr::Der(r, slot), ui, Coef::Val(c, 1.0));
                    }
                }
            }
        }
    }
    let mut jp = JacPlan::default();
    let mut direct: HashMap<(usize, usize), Vec<(Coef, Arr)>> = HashMap::new();
    let mut order: Vec<(usize, usize)> = Vec::new();
    for ((slot, arr), list) in groups {
        if let [(ui, c)] = list[..] {
            let e = direct.entry((ui, slot)).or_insert_with(|| {
                order.push((ui, slot));
                Vec::new()
            });
            e.push((c, arr));
            continue;
        }
        let k = match jp.omegas.iter().position(|w| *w == list) {
            Some(k) => k,
            None => {
                jp.omegas.push(list);
                jp.omegas.len() - 1
            }
        };
        match jp.uses.iter_mut().find(|u| u.0 == slot) {
            Some(u) => u.1.push((k, arr)),
            None => jp.uses.push((slot, vec![(k, arr)])),
        }
    }
    // omegas over the same units next to each other, in runs
    let key = |w: &Vec<(usize, Coef)>| w.iter().map(|p| p.0).collect::<Vec<usize>>();
    let mut perm: Vec<usize> = (0..jp.omegas.len()).collect();
    perm.sort_by_key(|&k| key(&jp.omegas[k]));
    let mut new_of = vec![0; perm.len()];
    for (n, &k) in perm.iter().enumerate() {
        new_of[k] = n;
    }
    jp.omegas = perm.iter().map(|&k| jp.omegas[k].clone()).collect();
    for u in &mut jp.uses {
        u.1.iter_mut().for_each(|p| p.0 = new_of[p.0]);
    }
    let mut k0 = 0;
    for k in 1..=jp.omegas.len() {
        if k == jp.omegas.len() || key(&jp.omegas[k]) != key(&jp.omegas[k0]) {
            jp.om_groups.push((k0, k));
            k0 = k;
        }
    }
    // a unit's slots next to each other (one fused pass over them, `jac::fused`)
    order.sort_by_key(|k| k.0);
    jp.direct = order
        .into_iter()
        .map(|key| (key.0, key.1, direct.remove(&key).unwrap_or_default()))
        .collect();
    jp
}

impl GeneratedF64 {
    /// Compile the description (None: the effect has none; the error: it cannot be).
    pub fn new(desc: Option<Description>, cfg: &ModelConfig) -> Result<Self, String> {
        let gen = match desc {
            Some(d) => Some(compile(&d, cfg)?),
            None => None,
        };
        Ok(GeneratedF64 {
            gen,
            idx: Vec::new(),
        })
    }
    /// The catalog effect's f64 code from its description (a catalog description always
    /// compiles: tests/formula_effect.rs builds every one).
    pub fn of(desc: Option<Description>, cfg: &ModelConfig) -> Self {
        Self::new(desc, cfg).expect("catalog description compiles")
    }
    /// Bind the description's parameters by name.
    pub fn bind(&mut self, p: &ParamTable) {
        if let Some(g) = &self.gen {
            self.idx = g.names.iter().map(|n| p.idx(n)).collect();
        }
    }
    fn local(&self, x: &[f64], gain: f64) -> Vec<f64> {
        let mut v: Vec<f64> = self.idx.iter().map(|&i| x[i]).collect();
        v.push(gain);
        v
    }
    fn input(b: &Block) -> BlockIn<'_> {
        BlockIn {
            len: b.len,
            t: &b.t,
            rot_int: &b.rot_int,
            rot_cyc: &b.rot_cyc,
            cos_th: &b.cos_th,
            sin_th: &b.sin_th,
        }
    }
    /// Add the effect's terms to the block accumulators.
    pub fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let Some(g) = &self.gen else { return };
        let mut u = UVals::default();
        g.plan.u.eval(&self.local(x, st.gain), false, &mut u);
        if let Some(f) = &g.gain {
            st.gain = f.iter().map(|&(c, _)| u.v[c]).sum();
        }
        if g.units.is_empty() {
            return;
        }
        let inp = Self::input(b);
        let at = AtomVals::new(&g.plan.a.atoms, &g.need_val, &inp);
        let av = g.plan.eval_arrays(&at, &u, false);
        let len = b.len;
        for un in &g.units {
            let out = match un.target {
                Target::Additive => &mut st.y[..len],
                _ if !g.carrier && !st.active[un.o] => continue,
                t => {
                    st.active[un.o] = true;
                    if t == Target::Envelope {
                        &mut st.env[un.o][..len]
                    } else {
                        &mut st.phase[un.o][..len]
                    }
                }
            };
            let mut c0 = 0.0;
            let mut terms: Vec<(f64, &[f64])> = Vec::with_capacity(un.form.len());
            for &(c, n) in &un.form {
                match n {
                    Node::One => c0 += u.v[c],
                    Node::Atom(a) if un.target == Target::Phase && g.plan.a.atoms[a] == Atom::T => {
                        // a phase c·t growing with t (Eq. 4's 2π m √K_m t): reduced in
                        // cycles, c/2π per second
                        let q = u.v[c] / TAU;
                        for (o, &t) in out.iter_mut().zip(&b.t[..len]) {
                            *o += TAU * trig::fract(q * t);
                        }
                    }
                    Node::Atom(a) => {
                        if let Atom::Phase(m) = g.plan.a.atoms[a] {
                            // the carrier phase, reduced as it is added
                            let cv = u.v[c];
                            for (o, &r) in out.iter_mut().zip(&b.rot_cyc[..len]) {
                                *o += cv * phase_of(m, r);
                            }
                        } else {
                            terms.push((u.v[c], at.get(a)))
                        }
                    }
                    Node::Arr(r) => terms.push((u.v[c], &av.v[r])),
                }
            }
            acc(out, None, c0, &terms);
        }
    }
}

#[path = "generated_f64_jac.rs"]
mod jac;
