//! The Jacobian and the warp of [`GeneratedF64`].

use super::super::description::Target;
use super::super::{Block, BlockState, JacBlock, Warp};
use super::{Arr, Coef, GeneratedF64};
use crate::model::expr::plan::{acc, acc_prod, AVals, AtomVals, BlockIn, Node, UVals};

/// One slot of a unit: (slot, constant, c·array terms).
type Run<'a> = (usize, f64, Vec<(f64, &'a [f64])>);

impl Coef {
    #[inline]
    fn get(&self, u: &UVals) -> f64 {
        match *self {
            Coef::Val(r, f) => f * u.v[r],
            Coef::Der(r, j, f) => f * u.der(r, j),
        }
    }
}

/// An array of the Jacobian (None: the constant 1).
fn arr<'a>(
    a: Arr,
    at: &'a AtomVals,
    av: &'a AVals,
    plan: &crate::model::expr::plan::Plan,
) -> Option<&'a [f64]> {
    match a {
        Arr::One => None,
        Arr::Atom(j) => Some(at.get(j)),
        Arr::Val(r) => Some(&av.v[r]),
        Arr::Der(r, s) => av.der(plan, r, s),
    }
}

impl GeneratedF64 {
    /// Add ∂p/∂x of its parameters (and its ∂p/∂θ, ∂p/∂θ_rot, ∂p/∂g parts).
    pub fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        let Some(g) = &self.gen else { return };
        let mut u = UVals::default();
        g.plan.u.eval(&self.local(x, st.gain), true, &mut u);
        if let Some(f) = &g.gain {
            for &(c, _) in f {
                for &j in g.plan.u.deps(c) {
                    let d = u.der(c, j);
                    if j < g.np && d != 0.0 {
                        jac.gain_grads.push((self.idx[j], d));
                    }
                }
            }
        }
        if g.units.is_empty() {
            return;
        }
        let len = b.len;
        let inp = Self::input(b);
        let at = AtomVals::new(&g.plan.a.atoms, &g.need_jac, &inp);
        let av = g.plan.eval_arrays(&at, &u, true);
        let on: Vec<bool> = g
            .units
            .iter()
            .map(|un| un.target == Target::Additive || g.carrier || st.active[un.o])
            .collect();
        // the phase weight −E_m sin Φ_m, once per order
        let mut wph: Vec<Option<Vec<f64>>> = vec![None; st.env.len()];
        for (un, &on) in g.units.iter().zip(&on) {
            if on && un.target == Target::Phase && wph[un.o].is_none() {
                let (e, s) = (&st.env[un.o][..len], &st.sin_ph[un.o][..len]);
                wph[un.o] = Some((0..len).map(|i| -e[i] * s[i]).collect());
            }
        }
        let weight = |ui: usize| -> Option<&[f64]> {
            let un = &g.units[ui];
            match un.target {
                Target::Envelope => Some(&st.cos_ph[un.o][..len]),
                Target::Phase => wph[un.o].as_deref(),
                _ => None,
            }
        };
        let (np, sl) = (g.np, g.plan.sl);
        let dgain = jac.wants_dgain();
        let idx = &self.idx;
        // per unit, its slots: one pass over up to three of them (two arrays each, as the
        // hand code's loops), else a pass per slot
        let mut r0 = 0;
        let direct = &g.jac.direct;
        while r0 < direct.len() {
            let ui = direct[r0].0;
            let r1 = r0 + direct[r0..].iter().take_while(|d| d.0 == ui).count();
            if on[ui] {
                let w = weight(ui);
                let mut runs: Vec<Run> = Vec::new();
                for (_, slot, terms) in &direct[r0..r1] {
                    if *slot == np && !dgain {
                        continue;
                    }
                    let mut c0 = 0.0;
                    let mut ts: Vec<(f64, &[f64])> = Vec::with_capacity(terms.len());
                    for (c, a) in terms {
                        match arr(*a, &at, &av, &g.plan) {
                            None => c0 += c.get(&u),
                            Some(a) => ts.push((c.get(&u), a)),
                        }
                    }
                    runs.push((*slot, c0, ts));
                }
                let slots: Vec<usize> = runs.iter().map(|r| r.0).collect();
                let two = runs.iter().all(|r| (1..=2).contains(&r.2.len()));
                let mut outs = outs_mut(jac, &slots, np, sl, idx, len);
                match (&mut outs[..], two) {
                    ([a, b, c], true) => fused([a, b, c], w, &runs),
                    ([a, b], true) => fused([a, b], w, &runs),
                    _ => {
                        for (o, r) in outs.iter_mut().zip(&runs) {
                            acc(o, w, r.1, &r.2);
                        }
                    }
                }
            }
            r0 = r1;
        }
        if g.jac.omegas.is_empty() {
            return;
        }
        let om = build_omegas(g, &on, &weight, &u, dgain, len);
        let om: Vec<&[f64]> = om.chunks(len.max(1)).collect();
        for (slot, pairs) in &g.jac.uses {
            let ps: Vec<(&[f64], Option<&[f64]>)> = pairs
                .iter()
                .map(|(k, a)| (om[*k], arr(*a, &at, &av, &g.plan)))
                .collect();
            if *slot == np && !dgain {
                continue;
            }
            acc_prod(outs_mut(jac, &[*slot], np, sl, idx, len)[0], &ps);
        }
    }

    /// Its warp: the extra revolutions w(t) and ∂w/∂parameter of each parameter it reads.
    pub fn warp(&self, x: &[f64], t: &[f64]) -> Option<Warp> {
        let g = self.gen.as_ref()?;
        let f = g.warp.as_ref()?;
        let mut u = UVals::default();
        g.plan.u.eval(&self.local(x, 1.0), true, &mut u);
        let zeros = vec![0.0; t.len()];
        let inp = BlockIn {
            len: t.len(),
            t,
            rot_int: &zeros,
            rot_cyc: &zeros,
            cos_th: &zeros,
            sin_th: &zeros,
        };
        let at = AtomVals::new(&g.plan.a.atoms, &g.need_val, &inp);
        let av = g.plan.eval_arrays(&at, &u, true);
        let node = |n: Node| match n {
            Node::One => None,
            Node::Atom(a) => Some(at.get(a)),
            Node::Arr(r) => Some(&av.v[r][..]),
        };
        let sum = |terms: &[(f64, Option<&[f64]>)]| {
            let mut v = vec![0.0; t.len()];
            let c0: f64 = terms.iter().filter(|p| p.1.is_none()).map(|p| p.0).sum();
            let ts: Vec<(f64, &[f64])> =
                terms.iter().filter_map(|p| p.1.map(|a| (p.0, a))).collect();
            acc(&mut v, None, c0, &ts);
            v
        };
        let rev = sum(&f
            .iter()
            .map(|&(c, n)| (u.v[c], node(n)))
            .collect::<Vec<_>>());
        let mut grads = Vec::new();
        for j in 0..g.np {
            let mut terms: Vec<(f64, Option<&[f64]>)> = Vec::new();
            for &(c, n) in f {
                if g.plan.u.deps(c).contains(&j) {
                    terms.push((u.der(c, j), node(n)));
                }
                if let Node::Arr(r) = n {
                    if let Some(d) = av.der(&g.plan, r, j) {
                        terms.push((u.v[c], Some(d)));
                    }
                }
            }
            if !terms.is_empty() {
                grads.push((self.idx[j], sum(&terms)));
            }
        }
        Some(Warp { rev, grads })
    }
}

/// outs_k[i] += c_k·w[i] (w = 1 when None), one pass for up to four outputs.
fn axpy_multi(outs: &mut [&mut [f64]], cs: &[f64], w: Option<&[f64]>) {
    let Some(w) = w else {
        for (o, c) in outs.iter_mut().zip(cs) {
            o.iter_mut().for_each(|v| *v += c);
        }
        return;
    };
    let n = w.len();
    match (&mut outs[..], cs) {
        ([a], [ca]) => {
            let a = &mut a[..n];
            for i in 0..n {
                a[i] += ca * w[i];
            }
        }
        ([a, b], [ca, cb]) => {
            let (a, b) = (&mut a[..n], &mut b[..n]);
            for i in 0..n {
                a[i] += ca * w[i];
                b[i] += cb * w[i];
            }
        }
        ([a, b, c], [ca, cb, cc]) => {
            let (a, b, c) = (&mut a[..n], &mut b[..n], &mut c[..n]);
            for i in 0..n {
                a[i] += ca * w[i];
                b[i] += cb * w[i];
                c[i] += cc * w[i];
            }
        }
        ([a, b, c, d, rest @ ..], [ca, cb, cc, cd, cr @ ..]) => {
            let (a, b, c, d) = (&mut a[..n], &mut b[..n], &mut c[..n], &mut d[..n]);
            for i in 0..n {
                a[i] += ca * w[i];
                b[i] += cb * w[i];
                c[i] += cc * w[i];
                d[i] += cd * w[i];
            }
            if !rest.is_empty() {
                axpy_multi(rest, cr, Some(w));
            }
        }
        _ => {}
    }
}

/// The output arrays of `slots` (distinct), in that order.
fn outs_mut<'a>(
    jac: &'a mut JacBlock,
    slots: &[usize],
    np: usize,
    sl: crate::model::expr::plan::Slots,
    idx: &[usize],
    len: usize,
) -> Vec<&'a mut [f64]> {
    let JacBlock {
        cols,
        dtheta,
        drot,
        dgain,
        ..
    } = jac;
    let mut got: Vec<Option<&'a mut [f64]>> = (0..slots.len()).map(|_| None).collect();
    let want_col = |c: usize| slots.iter().position(|&s| s < np && idx[s] == c);
    for (c, col) in cols.iter_mut().enumerate() {
        if let Some(k) = want_col(c) {
            got[k] = Some(&mut col[..len]);
        }
    }
    if let Some(k) = slots.iter().position(|&s| s == np) {
        got[k] = Some(&mut dgain[..len]);
    }
    if let Some(k) = slots.iter().position(|&s| s == sl.theta()) {
        got[k] = Some(&mut dtheta[..len]);
    }
    if let Some(k) = slots.iter().position(|&s| s == sl.rot()) {
        got[k] = Some(&mut drot[..len]);
    }
    got.into_iter().map(|o| o.expect("slot output")).collect()
}

/// outs_k[i] += w[i]·(c0_k + a_k a_k[i] + b_k b_k[i]) in one pass (one or two arrays a
/// slot; a missing second is zero).
fn fused<const K: usize>(outs: [&mut &mut [f64]; K], w: Option<&[f64]>, runs: &[Run]) {
    let n = outs[0].len();
    let c0: [f64; K] = std::array::from_fn(|k| runs[k].1);
    let ca: [f64; K] = std::array::from_fn(|k| runs[k].2[0].0);
    let aa: [&[f64]; K] = std::array::from_fn(|k| &runs[k].2[0].1[..n]);
    let cb: [f64; K] = std::array::from_fn(|k| runs[k].2.get(1).map_or(0.0, |t| t.0));
    let bb: [&[f64]; K] =
        std::array::from_fn(|k| &runs[k].2.get(1).unwrap_or(&runs[k].2[0]).1[..n]);
    let outs = outs.map(|o| &mut o[..n]);
    match w {
        Some(w) => {
            let w = &w[..n];
            for i in 0..n {
                for k in 0..K {
                    outs[k][i] += w[i] * (c0[k] + ca[k] * aa[k][i] + cb[k] * bb[k][i]);
                }
            }
        }
        None => {
            for i in 0..n {
                for k in 0..K {
                    outs[k][i] += c0[k] + ca[k] * aa[k][i] + cb[k] * bb[k][i];
                }
            }
        }
    }
}

/// Ω_k = Σ_u c_u w_u of every Ω some output reads: per run of omegas over the same units,
/// a pass per unit (an Ω only ∂p/∂g reads is not built without a gain effect).
fn build_omegas<'a>(
    g: &super::Gen,
    on: &[bool],
    weight: &dyn Fn(usize) -> Option<&'a [f64]>,
    u: &UVals,
    dgain: bool,
    len: usize,
) -> Vec<f64> {
    let np = g.np;
    // Ω_k = Σ_u c_u w_u: per run of omegas over the same units, a pass per unit
    let mut om: Vec<f64> = vec![0.0; len * g.jac.omegas.len()];
    // (an Ω only ∂p/∂g reads is not built without a gain effect)
    let wanted: Vec<bool> = (0..g.jac.omegas.len())
        .map(|k| {
            dgain
                || g.jac
                    .uses
                    .iter()
                    .any(|(s, ps)| *s != np && ps.iter().any(|p| p.0 == k))
        })
        .collect();
    for &(k0, k1) in &g.jac.om_groups {
        let mut outs: Vec<&mut [f64]> = om[k0 * len..k1 * len]
            .chunks_mut(len)
            .zip(&wanted[k0..k1])
            .filter_map(|(o, &w)| w.then_some(o))
            .collect();
        if outs.is_empty() {
            continue;
        }
        for (p, &(ui, _)) in g.jac.omegas[k0].iter().enumerate() {
            if !on[ui] {
                continue;
            }
            let cs: Vec<f64> = (k0..k1)
                .filter(|&k| wanted[k])
                .map(|k| g.jac.omegas[k][p].1.get(u))
                .collect();
            axpy_multi(&mut outs, &cs, weight(ui));
        }
    }
    om
}
