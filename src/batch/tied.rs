//! The tied solve of a relaxed Gram system (MODEL.md §5, "tied solve"): the least-squares
//! coefficients of a basis with its ties restored ([`crate::model::basis::Ties`]), written
//! back as relaxed coefficients (so that every backend scores them as it scores a relaxed
//! solution).
//!
//! The unknowns split into a part F that does not depend on φ (free columns, each pulse
//! pair as a real multiple of e^{iζ_m}) and the sideband amplitudes W(φ) (w_{m,n} at
//! ζ_m ± nφ). F is eliminated once per candidate (Schur complement of the sideband
//! columns); each trial φ then costs a solve of W's 2 × (orders × levels) unknowns. φ is
//! searched over its period π (w → −w absorbs φ + π): a grid from the relaxed read-back
//! φ = ½ arg Σ u_m l̄_m (exact when nothing else shares the sidebands), then golden sections.

use super::psd::Psd;
use crate::model::basis::{Basis, Relaxed, Ties};
use std::f64::consts::PI;

/// Steps of the φ grid over π, and golden-section rounds around its best step (28: φ to
/// ~1e-6 rad, each round a solve of the sideband unknowns only).
const PHI_STEPS: usize = 12;
const PHI_ROUNDS: usize = 28;

/// One tied sideband level: its order n and its carrier's phase ζ_m.
struct Level {
    n: f64,
    zeta: f64,
}

/// The unknowns of the tied system: the sideband levels, the relaxed columns of the tied
/// sideband pairs ((c, d) of +n, then of −n, per level), the φ-free unknowns as (column,
/// weight) lists.
struct Unknowns {
    levels: Vec<Level>,
    rcol: Vec<usize>,
    fcol: Vec<Vec<(usize, f64)>>,
}

/// The unknowns of `ties` on `p` columns, each carrier's ζ_m from the relaxed solution `c0`
/// (a dropped carrier's lines stay free).
fn unknowns(ties: &Ties, c0: &[f64], p: usize) -> Unknowns {
    let mut levels: Vec<Level> = Vec::new();
    // relaxed columns of the tied sideband pairs: (c, d) of +n, then of −n, per level
    let mut rcol: Vec<usize> = Vec::new();
    // the φ-free unknowns as (column, weight) lists
    let mut fcol: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut tied = vec![false; p];
    for o in &ties.orders {
        let (c, d) = (c0[o.carrier], c0[o.carrier + 1]);
        if c == 0.0 && d == 0.0 {
            // the carrier was dropped (collinear): its lines stay free
            continue;
        }
        let zeta = (-d).atan2(c);
        let (sz, cz) = zeta.sin_cos();
        for &(n, up, lo) in &o.sidebands {
            levels.push(Level { n: n as f64, zeta });
            rcol.extend([up, up + 1, lo, lo + 1]);
            for k in [up, up + 1, lo, lo + 1] {
                tied[k] = true;
            }
        }
        for &q in &o.pulses {
            // k e^{iζ} = c − i d: c = k cos ζ, d = −k sin ζ
            fcol.push(vec![(q, cz), (q + 1, -sz)]);
            tied[q] = true;
            tied[q + 1] = true;
        }
    }
    for (k, _) in tied.iter().enumerate().filter(|(_, &t)| !t) {
        fcol.push(vec![(k, 1.0)]);
    }
    Unknowns { levels, rcol, fcol }
}

/// G_FF (f × f) and b_F of the φ-free unknowns `fcol` from G (p × p) and b.
fn gram_free(fcol: &[Vec<(usize, f64)>], g: &[f64], b: &[f64], p: usize) -> (Vec<f64>, Vec<f64>) {
    let f = fcol.len();
    let mut gff = vec![0.0; f * f];
    let mut bf = vec![0.0; f];
    for i in 0..f {
        for &(a, wa) in &fcol[i] {
            bf[i] += wa * b[a];
            for j in i..f {
                let v: f64 = fcol[j].iter().map(|&(c, wc)| wc * g[a * p + c]).sum();
                gff[i * f + j] += wa * v;
            }
        }
        for j in 0..i {
            gff[i * f + j] = gff[j * f + i];
        }
    }
    (gff, bf)
}

/// The sideband system after F's elimination: the Schur complement S_R (r × r), r_R, and
/// the energy F explains alone.
struct Sidebands<'a> {
    levels: &'a [Level],
    sr: Vec<f64>,
    rr: Vec<f64>,
    r: usize,
    e_f: f64,
}

impl Sidebands<'_> {
    /// The explained part of yᵀy at φ, with W's solution and per level the two columns of
    /// T_W on its four relaxed columns.
    fn at(&self, phi: f64) -> (f64, Vec<f64>, Vec<[f64; 8]>) {
        let (sr, rr, r) = (&self.sr, &self.rr, self.r);
        let nw = 2 * self.levels.len();
        // per level the two columns of T_W on its four relaxed columns
        let tw: Vec<[f64; 8]> = self
            .levels
            .iter()
            .map(|l| {
                let (sp, cp) = (l.zeta + l.n * phi).sin_cos();
                let (sm, cm) = (l.zeta - l.n * phi).sin_cos();
                [cp, -sp, cm, -sm, -sp, -cp, -sm, -cm]
            })
            .collect();
        let col = |u: usize| -> (usize, &[f64]) {
            let (lv, k) = (u / 2, u % 2);
            (4 * lv, &tw[lv][4 * k..4 * k + 4])
        };
        let mut sw = vec![0.0; nw * nw];
        let mut rw = vec![0.0; nw];
        for u in 0..nw {
            let (su, wu) = col(u);
            rw[u] = (0..4).map(|a| wu[a] * rr[su + a]).sum();
            for v in u..nw {
                let (sv, wv) = col(v);
                let mut acc = 0.0;
                for a in 0..4 {
                    let row = &sr[(su + a) * r + sv..(su + a) * r + sv + 4];
                    acc += wu[a] * (0..4).map(|c| row[c] * wv[c]).sum::<f64>();
                }
                sw[u * nw + v] = acc;
                sw[v * nw + u] = acc;
            }
        }
        let v = Psd::new(&sw, nw).solve(&rw);
        (self.e_f + dot(&rw, &v), v, tw)
    }
}

/// Coefficients (relaxed layout, one per column of `basis`) of the least-squares solution of
/// G c = b with `ties` (the basis's own) restored.
pub fn solve(basis: &Basis, ties: &Ties, g: &[f64], b: &[f64]) -> Vec<f64> {
    let p = basis.n_cols;
    let c0 = Psd::new(g, p).solve(b);
    let Unknowns { levels, rcol, fcol } = unknowns(ties, &c0, p);
    let (f, r) = (fcol.len(), rcol.len());
    // G_FF, b_F, G_RF (r × f), G_RR, b_R
    let (gff, bf) = gram_free(&fcol, g, b, p);
    let grf: Vec<f64> = rcol
        .iter()
        .flat_map(|&s| {
            fcol.iter()
                .map(move |cols| cols.iter().map(|&(c, wc)| wc * g[s * p + c]).sum::<f64>())
        })
        .collect();
    let fac = Psd::new(&gff, f);
    let xb = fac.solve(&bf);
    let e_f: f64 = bf.iter().zip(&xb).map(|(u, v)| u * v).sum();
    if r == 0 {
        return expand(&fcol, &xb, &[], &[], p);
    }
    // X[s] = G_FF⁻¹ G_F,s; Schur complement S_R = G_RR − G_RF X, r_R = b_R − G_RF x_b
    let xs: Vec<Vec<f64>> = (0..r)
        .map(|s| fac.solve(&grf[s * f..(s + 1) * f]))
        .collect();
    let mut sr = vec![0.0; r * r];
    let mut rr = vec![0.0; r];
    for s in 0..r {
        let gs = &grf[s * f..(s + 1) * f];
        rr[s] = b[rcol[s]] - dot(gs, &xb);
        for t in s..r {
            let v = g[rcol[s] * p + rcol[t]] - dot(gs, &xs[t]);
            sr[s * r + t] = v;
            sr[t * r + s] = v;
        }
    }
    let side = Sidebands {
        levels: &levels,
        sr,
        rr,
        r,
        e_f,
    };
    let best_phi = match ties.phi_held {
        Some(phi) => phi,
        None => {
            // the relaxed read-back's φ (u l̄ = e^{2iφ}|w|² when tied)
            let relaxed = Relaxed { basis, coef: c0 };
            let phi0 = relaxed.sidebands(basis.max_mesh_order() as usize).0;
            let step = PI / PHI_STEPS as f64;
            let (mut best, mut e_best) = (phi0, f64::NEG_INFINITY);
            for k in 0..PHI_STEPS {
                let phi = phi0 + k as f64 * step;
                let e = side.at(phi).0;
                if e > e_best {
                    (best, e_best) = (phi, e);
                }
            }
            golden(|phi| side.at(phi).0, best - step, best + step, PHI_ROUNDS)
        }
    };
    let (_, v, tw) = side.at(best_phi);
    // the sideband pairs' relaxed coefficients y_W = T_W v, then u_F = x_b − Σ_s y_W[s] X[s]
    let mut yw = vec![0.0; r];
    for (lv, t) in tw.iter().enumerate() {
        for a in 0..4 {
            yw[4 * lv + a] = t[a] * v[2 * lv] + t[4 + a] * v[2 * lv + 1];
        }
    }
    let mut uf = xb;
    for (s, x) in xs.iter().enumerate() {
        for (u, xv) in uf.iter_mut().zip(x) {
            *u -= yw[s] * xv;
        }
    }
    expand(&fcol, &uf, &rcol, &yw, p)
}

/// The relaxed coefficient vector of F's unknowns `uf` and the sideband columns' values.
fn expand(
    fcol: &[Vec<(usize, f64)>],
    uf: &[f64],
    rcol: &[usize],
    yw: &[f64],
    p: usize,
) -> Vec<f64> {
    let mut c = vec![0.0; p];
    for (cols, &u) in fcol.iter().zip(uf) {
        for &(k, w) in cols {
            c[k] += w * u;
        }
    }
    for (&k, &y) in rcol.iter().zip(yw) {
        c[k] = y;
    }
    c
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(u, v)| u * v).sum()
}

/// The maximizer of `f` on [lo, hi] by golden sections (`rounds` of them).
fn golden(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, rounds: usize) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut a = hi - g * (hi - lo);
    let mut bb = lo + g * (hi - lo);
    let (mut fa, mut fb) = (f(a), f(bb));
    for _ in 0..rounds {
        if fa > fb {
            hi = bb;
            bb = a;
            fb = fa;
            a = hi - g * (hi - lo);
            fa = f(a);
        } else {
            lo = a;
            a = bb;
            fa = fb;
            bb = lo + g * (hi - lo);
            fb = f(bb);
        }
    }
    if fa > fb {
        a
    } else {
        bb
    }
}
