//! The batch part of a [`Generated`] effect ([`Generated::part`]): the record packed from
//! the parameters, the WGSL snippets and the CPU tile programs of the warp, sample and
//! order stages, with the per-thread shape buffers the sample stage leaves to the order
//! stage.

use super::tiles::{
    exact_phase_tile, lines_tile, order_tile, rate_tile, shaped_tile, warp_quad_tile, warp_tile,
};
use super::units::{Coef, Generated, Site, Unit};
use crate::model::expr::eval::eval_uniform;
use crate::model::expr::{wgsl, S};
use crate::model::kernel::part::{inc64, quad96, BatchPart, PackCtx, WgslCtx};
use crate::model::kernel::tile::{GenBufs, OrderAcc, Tile, T};

use super::units::MAX_LINES;

impl Generated {
    /// The batch part; `idx[j]` is the model index of local parameter j.
    pub fn part<'a>(&'a self, idx: &'a [usize]) -> BatchPart<'a> {
        let mut p = BatchPart::new(
            self.words,
            Box::new(move |x: &[f64], c: &PackCtx, w: &mut [u32]| self.pack(idx, x, c, w)),
        );
        p.orders = self.orders;
        p.creates = self.creates;
        p.reads_rev = self.units.iter().any(|u| u.ratio.is_some())
            || self.shapes.iter().any(|sh| sh.lowered.follows_rev())
            || self
                .units
                .iter()
                .any(|u| u.f32_part.as_ref().is_some_and(|(l, _)| l.follows_rev()));
        if let Some(u) = self.units.iter().find(|u| u.site == Site::Warp) {
            // only the parts the warp has (drift·t²/2: the t² words alone)
            let (c0, c1, c2) = (u.c0.is_some(), u.c1.is_some(), u.c2.is_some());
            p.wgsl_warp = Some(Box::new(move |c| {
                let mut v = Vec::new();
                if c0 {
                    v.push(c.u(0));
                }
                if c1 {
                    v.push(format!("phase64({}, {}, k)", c.u(1), c.u(2)));
                }
                if c2 {
                    v.push(format!("quad96({}, {}, {}, k)", c.u(3), c.u(4), c.u(5)));
                }
                if v.is_empty() {
                    String::new()
                } else {
                    format!("rot += {};", v.join(" + "))
                }
            }));
            p.cpu_warp = Some(if c2 && !c0 && !c1 {
                warp_quad_tile
            } else {
                warp_tile
            });
        }
        if !self.shapes.is_empty()
            || self.shared.is_some()
            || self
                .units
                .iter()
                .any(|u| matches!(u.site, Site::Additive | Site::Gain))
        {
            p.wgsl_sample = Some(Box::new(move |c| self.wgsl_sample(c)));
            p.cpu_sample_dyn = Some(Box::new(move |w: &[u32], t: &mut Tile| {
                self.cpu_sample(w, t)
            }));
        }
        if self.orders.is_some() {
            p.wgsl_order = Some(Box::new(move |c| self.wgsl_order(c)));
            p.cpu_order_dyn = Some(Box::new(
                move |m: usize, _j: usize, w: &[u32], t: &Tile, acc: &mut OrderAcc| {
                    self.cpu_order(m, w, t, acc)
                },
            ));
        }
        p
    }

    /// The record words from the parameters (`idx[j]`: model index of local parameter j):
    /// the shapes' and units' f32 words, the warp's and the phases' fixed-point words.
    fn pack(&self, idx: &[usize], x: &[f64], c: &PackCtx, w: &mut [u32]) {
        let np = self.np;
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
                w[u.w_c0()] = ((q * c.rev[0]).rem_euclid(1.0) * 4294967296.0).round() as u64 as u32;
            }
        }
        for (j, l) in self.lines.iter().enumerate() {
            for (k, e) in l.cab.iter().enumerate() {
                w[self.lines_base + 3 * j + k] = (eval_uniform(e, &local) as f32).to_bits();
            }
        }
        if let Some((r, b)) = &self.shared {
            let (hi, lo) = inc64(eval_uniform(r, &local) / c.fs);
            w[*b] = hi;
            w[*b + 1] = lo;
        }
    }

    /// The f32 part of a unit in WGSL: a shaped term's coefficient times its shape, or the
    /// lowered formula.
    fn wgsl_f32(&self, u: &Unit, c: &WgslCtx) -> Option<String> {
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
    }

    /// The sample stage in WGSL: the shared shapes (`let`s), the additive terms and the gain.
    fn wgsl_sample(&self, c: &WgslCtx) -> String {
        let mut s = String::new();
        for (i, sh) in self.shapes.iter().enumerate() {
            if sh.is_cth {
                s += &format!("let ds{}_{i} = cth;\n", c.base);
                continue;
            }
            let (f, u) = (|k: usize| c.f(sh.base + k), |k: usize| c.u(sh.base + k));
            let e = wgsl::body(&wgsl::Words {
                f: &f,
                u: &u,
                l: &sh.lowered,
            });
            s += &format!("let ds{}_{i} = {e};\n", c.base);
        }
        if let Some((_, b)) = &self.shared {
            s += &format!(
                "let ds{}_r = phase64({}, {}, k);\n",
                c.base,
                c.u(*b),
                c.u(*b + 1)
            );
        }
        if !self.lines.is_empty() {
            // the lines by the angle-sum recurrence from cos/sin θ_rot (one cosine a sample)
            s += "{ var cn = c1; var sn = s1;\n";
            let mut n = 1;
            for (j, l) in self.lines.iter().enumerate() {
                while n < l.q {
                    s += "{ let t = cn * c1 - sn * s1; sn = sn * c1 + cn * s1; cn = t; }\n";
                    n += 1;
                }
                let f = |k: usize| c.f(self.lines_base + 3 * j + k);
                s += &format!("add += {} + {} * cn + {} * sn;\n", f(0), f(1), f(2));
            }
            s += "}\n";
        }
        for (ui, u) in self.units.iter().enumerate() {
            if self.lines.iter().any(|l| l.unit == ui) {
                continue;
            }
            match (u.site, self.wgsl_f32(u, c)) {
                (Site::Additive, Some(e)) => s += &format!("add += {e};\n"),
                (Site::Gain, Some(e)) => s += &format!("gain = {e};\n"),
                _ => {}
            }
        }
        s
    }

    /// The sample stage on a CPU tile: the shapes and the shared rate's phase into this
    /// effect's buffers of the tile (kept for the order stage), the lines, the other
    /// additive terms and the gain.
    fn cpu_sample(&self, w: &[u32], t: &mut Tile) {
        if self.shapes.iter().any(|sh| !sh.is_cth) || self.shared.is_some() {
            let key = self.key();
            let pos = match t.gen.iter().position(|b| b.key == key) {
                Some(p) => p,
                None => {
                    if t.gen.len() >= MAX_SHAPE_KEYS {
                        // effects of earlier models: the order stage recomputes what it
                        // does not find
                        t.gen.clear();
                    }
                    t.gen.push(GenBufs::default());
                    t.gen.len() - 1
                }
            };
            let mut b = std::mem::take(&mut t.gen[pos]);
            self.fill_bufs(w, t, &mut b);
            t.gen[pos] = b;
        }
        if !self.lines.is_empty() {
            let mut ls = [(0u32, 0f32, 0f32); MAX_LINES];
            let mut c = 0f32;
            let n = self.lines.len().min(MAX_LINES);
            for (j, (l, line)) in ls.iter_mut().zip(&self.lines).enumerate() {
                let f = |k: usize| f32::from_bits(w[self.lines_base + 3 * j + k]);
                *l = (line.q, f(1), f(2));
                c += f(0);
            }
            lines_tile(&ls[..n], c, t);
        }
        for (ui, u) in self.units.iter().enumerate() {
            let (Some((_, prog)), true) =
                (&u.f32_part, matches!(u.site, Site::Additive | Site::Gain))
            else {
                continue;
            };
            if self.lines.iter().any(|l| l.unit == ui) {
                continue;
            }
            if u.site == Site::Gain {
                t.gain = match prog.uniform_value(&w[u.base..], t.gain) {
                    Some(g) => g,
                    None => {
                        let mut g = [0f32; T];
                        SCRATCH.with(|sc| {
                            prog.run_into(&w[u.base..], t, &mut sc.borrow_mut(), &mut g)
                        });
                        g[0]
                    }
                };
            } else {
                SCRATCH.with(|sc| prog.run(&w[u.base..], t, &mut sc.borrow_mut()));
            }
        }
    }

    /// This effect's per-sample buffers of the tile: the shapes, the shared rate's phase.
    fn fill_bufs(&self, w: &[u32], t: &Tile, b: &mut GenBufs) {
        b.key = self.key();
        b.f.resize(self.shapes.len(), [0.0; T]);
        if !self.shapes.is_empty() {
            SCRATCH.with(|sc| {
                let sc = &mut sc.borrow_mut();
                for (sh, buf) in self.shapes.iter().zip(b.f.iter_mut()) {
                    if sh.is_cth {
                        continue; // read from the tile
                    }
                    *buf = [0.0; T];
                    sh.prog.run_into(&w[sh.base..], t, sc, buf);
                }
            });
        }
        if let Some((_, r)) = &self.shared {
            b.u.resize(1, [0; T]);
            rate_tile(w[*r], w[*r + 1], t, &mut b.u[0]);
        }
    }

    /// The order stage of carrier `c.m` in WGSL: envelope terms into `env`, phases into the
    /// exact u32 cycles `phu` and the f32 offset `phf`.
    fn wgsl_order(&self, c: &WgslCtx) -> String {
        let mut s = String::new();
        for u in self.units.iter().filter(|u| u.site.order() == Some(c.m)) {
            let e = self.wgsl_f32(u, c);
            if let Site::Envelope(_) = u.site {
                if let Some(e) = e {
                    s += &format!("env += {e};\n");
                }
                continue;
            }
            if u.mult != 0 {
                s += &format!("phu += rot * {}u;\n", u.mult as u32);
            }
            if u.shared {
                s += &format!("phu += {}u * ds{}_r;\n", c.m, c.base);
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
    }

    /// The order stage of carrier m on a CPU tile: the record values of its terms summed
    /// once, then one pass per accumulator (a buffer the sample stage did not leave is
    /// recomputed).
    fn cpu_order(&self, m: usize, w: &[u32], t: &Tile, acc: &mut OrderAcc) {
        let Some((lo, _)) = self.orders else { return };
        let own;
        let bufs = if self.shapes.iter().all(|sh| sh.is_cth) && self.shared.is_none() {
            None
        } else {
            let key = self.key();
            match t.gen.iter().find(|b| b.key == key) {
                Some(b) => Some(b),
                None => {
                    let mut b = GenBufs::default();
                    self.fill_bufs(w, t, &mut b);
                    own = b;
                    Some(&own)
                }
            }
        };
        let (g, plan) = (t.gain, &self.plans[m - lo]);
        let (mut env_c, mut phf_c) = (0f32, 0f32);
        for v in &plan.env {
            env_c += v.value(w, g);
        }
        for v in &plan.phf {
            phf_c += v.value(w, g);
        }
        let mut env_sh: Option<(f32, &[f32; T])> = None;
        for &(si, k, env) in &plan.shaped {
            let k = k.value(w, g);
            let shape: &[f32; T] = match (self.shapes[si].is_cth, bufs) {
                (true, _) => &t.cth,
                (false, Some(b)) => &b.f[si],
                (false, None) => continue, // not reached: such a shape has buffers
            };
            match (env, env_sh) {
                (true, None) => env_sh = Some((k, shape)),
                (true, Some(_)) => shaped_tile(k, shape, &mut acc.env),
                (false, _) => shaped_tile(k, shape, &mut acc.phf),
            }
        }
        for &ui in &plan.per_sample {
            let u = &self.units[ui];
            if let Some((_, prog)) = &u.f32_part {
                SCRATCH.with(|sc| {
                    let out = match u.site {
                        Site::Envelope(_) => &mut acc.env,
                        _ => &mut acc.phf,
                    };
                    prog.run_into(&w[u.base..], t, &mut sc.borrow_mut(), out)
                });
            }
        }
        for &ui in &plan.timed {
            let u = &self.units[ui];
            let wu = &w[u.base..];
            let inc = u.has_c1().then(|| (wu[u.w_c1()], wu[u.w_c1() + 1]));
            let quad = u
                .has_c2()
                .then(|| (wu[u.w_c2()], wu[u.w_c2() + 1], wu[u.w_c2() + 2]));
            exact_phase_tile(0, 0, inc, quad, t, &mut acc.phu);
        }
        let mut c0 = 0u32;
        for &i in &plan.c0 {
            c0 = c0.wrapping_add(w[i]);
        }
        let (mult, qm) = (plan.mult, plan.qm);
        let rate = bufs.and_then(|b| b.u.first()).filter(|_| qm != 0);
        order_tile([env_c, phf_c], env_sh, [mult, c0, qm], rate, t, acc);
    }

    /// Key of this effect's shape buffers (per thread, between the sample and order stages
    /// of one tile).
    fn key(&self) -> usize {
        self as *const Generated as usize
    }
}

/// Generated effects whose buffers a tile keeps at most (cleared beyond).
const MAX_SHAPE_KEYS: usize = 64;

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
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
        tile.gen.clear();
        order(1, 0, &w, &tile, &mut b);
        let top = a.env.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(top > 0.0, "the pulse envelope is not zero");
        assert_eq!(a.env, b.env);
    }
}
