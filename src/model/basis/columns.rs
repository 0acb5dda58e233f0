//! The relaxed basis's columns at samples ([`Basis::columns_at`]): per sample one sin_cos
//! for the shaft phasor and one for the first carrier, every line their product, every
//! pulse evaluated once; the pulse columns' factors shared by candidates
//! ([`PulseFactors`]); a direct one-sin_cos-per-line reference for the tests.

use std::f64::consts::TAU;

use super::layout::{Basis, Term};
use crate::model::{shared, trig};

/// e^{i2π n·cycles} for n = 1..out.len() into out[n] (out[0] stays 1): one sin_cos, the
/// rest as products (rounding ~n·1e-16 for the few tens of orders a basis has).
#[inline]
fn powers(out: &mut [(f64, f64)], cycles: f64) {
    if out.len() < 2 {
        return;
    }
    let (sn, cs) = trig::sin_cos_turns(cycles);
    out[1] = (cs, sn);
    for n in 2..out.len() {
        let (a, c) = (out[n - 1], out[1]);
        out[n] = (a.0 * c.0 - a.1 * c.1, a.0 * c.1 + a.1 * c.0);
    }
}

/// Per pulse (θ, κ parameter indices) its (κ, mean of b over a turn, θ) at `x`.
pub(crate) fn pulse_constants(pulses: &[(usize, usize)], x: &[f64]) -> Vec<(f64, f64, f64)> {
    pulses
        .iter()
        .map(|&(ia, ik)| (x[ik], shared::pulse_mean(x[ik]).0, x[ia]))
        .collect()
}

/// The terms of a basis by kind for [`Basis::columns_at`]'s sample loop: column offsets with
/// the carrier order m, |n| and the sign of n (lines), the order (line families), m and the
/// pulse (pulse lines), the pulse (additive pulses).
#[derive(Default)]
struct ColumnPlan {
    consts: Vec<usize>,
    lines: Vec<(usize, usize, usize, bool)>,
    /// (offset, order of the revolutions, own cycles per sample): line families' orders
    /// and fitted clocks' lines.
    orders: Vec<(usize, f64, f64)>,
    pulse_lines: Vec<(usize, usize, usize)>,
    pulses: Vec<(usize, usize)>,
}

/// The parts of a basis's pulse columns that do not depend on the pulses
/// ([`Basis::pulse_factors`]): a pulse column is b(θ − θ_b; κ) times this factor (carrier
/// m's cos or sin, 1 for an additive pulse), θ = 2π·rev + φ.
pub struct PulseFactors {
    /// The distinct pulses (parameter indices of θ_b, κ_b).
    pulses: Vec<(usize, usize)>,
    /// The basis columns of the pulse terms, in column order.
    pub cols: Vec<usize>,
    /// Per pulse column, its pulse.
    of: Vec<usize>,
    phi: Option<usize>,
    /// Per sample 2π·frac(rev).
    theta0: Vec<f64>,
    /// Row-major samples × pulse columns.
    base: Vec<f64>,
}

impl PulseFactors {
    /// The pulse columns for the pulses and φ of `x`, row-major samples × width, as
    /// [`Basis::columns_at`] writes them.
    pub fn columns(&self, x: &[f64], out: &mut [f64]) {
        let w = self.of.len();
        let phi = self.phi.map(|i| x[i]).unwrap_or(0.0);
        let consts = pulse_constants(&self.pulses, x);
        let mut b = vec![0.0; consts.len()];
        for (i, &th0) in self.theta0.iter().enumerate() {
            let theta = th0 + phi;
            for (bq, &(kb, mean, tb)) in b.iter_mut().zip(&consts) {
                *bq = shared::pulse_value(kb, mean, theta - tb);
            }
            let (row, base) = (&mut out[i * w..(i + 1) * w], &self.base[i * w..(i + 1) * w]);
            for ((o, &f), &q) in row.iter_mut().zip(base).zip(&self.of) {
                *o = b[q] * f;
            }
        }
    }
}

impl Basis {
    /// Columns of samples k0..k0+len for the nonlinear values in `x`, row-major
    /// (`out[i * n_cols + j]`). f64 with exact phase reduction in cycles.
    pub fn columns(&self, x: &[f64], fs: f64, k0: usize, len: usize, out: &mut [f64]) {
        let ks: Vec<usize> = (k0..k0 + len).collect();
        self.columns_at(x, fs, &ks, out)
    }

    /// Sample k's shaft revolutions as whole and fractional parts (integer orders of the
    /// whole part vanish in cycles, as in `Block::new`; with the drift warp) and the cycles
    /// of carrier 1, z·rev + √K_m·t, reduced.
    #[inline]
    pub(crate) fn sample_phase(
        &self,
        f_r: f64,
        s: f64,
        drift: f64,
        k: usize,
        fs: f64,
    ) -> (f64, f64, f64) {
        let k = k as f64;
        let t = k / fs;
        let rev = f_r * k / fs;
        let mut ri = trig::floor(rev);
        let mut rc = rev - ri;
        if drift != 0.0 {
            let w = 0.5 * drift * t * t;
            let v = rc + w;
            let whole = trig::floor(v);
            ri += whole;
            rc = v - whole;
        }
        (ri, rc, self.teeth * rc + trig::fract(s * t))
    }

    /// The distinct pulses of the pulse terms (parameter indices of θ, κ) and, per term,
    /// which of them it uses (usize::MAX for the other terms).
    pub(crate) fn distinct_pulses(&self) -> (Vec<(usize, usize)>, Vec<usize>) {
        let mut pulses: Vec<(usize, usize)> = Vec::new();
        let mut pulse_of = vec![usize::MAX; self.terms.len()];
        for (j, t) in self.terms.iter().enumerate() {
            if let Term::PulseLine {
                i_theta, i_kappa, ..
            }
            | Term::Pulse { i_theta, i_kappa } = t
            {
                let key = (*i_theta, *i_kappa);
                pulse_of[j] = pulses.iter().position(|&u| u == key).unwrap_or_else(|| {
                    pulses.push(key);
                    pulses.len() - 1
                });
            }
        }
        (pulses, pulse_of)
    }

    /// What the pulse columns of candidates that share `x`'s
    /// f_r, √K_m and drift are made of at the samples `ks`: everything but the pulse itself,
    /// which [`PulseFactors::columns`] evaluates per candidate (its angle, width and φ).
    pub fn pulse_factors(&self, x: &[f64], fs: f64, ks: &[usize]) -> PulseFactors {
        let f_r = x[self.i_fr];
        let s = self.i_s.map(|i| x[i]).unwrap_or(0.0);
        let drift = self.i_drift.map(|i| x[i]).unwrap_or(0.0);
        let (pulses, pulse_of) = self.distinct_pulses();
        // per pulse column: its basis column, its pulse and the carrier order it multiplies
        // (with cos or sin)
        let mut of: Vec<(usize, usize, u32, bool)> = Vec::new();
        for (j, t) in self.terms.iter().enumerate() {
            let (o, q) = (self.offset[j], pulse_of[j]);
            match t {
                Term::PulseLine { m, .. } => of.extend([(o, q, *m, false), (o + 1, q, *m, true)]),
                Term::Pulse { .. } => of.push((o, q, 0, false)),
                _ => {}
            }
        }
        let w = of.len();
        let m_max = of.iter().map(|o| o.2 as usize).max().unwrap_or(0);
        let mut theta0 = Vec::with_capacity(ks.len());
        let mut base = vec![0.0; ks.len() * w];
        let mut carrier = vec![(1.0f64, 0.0f64); m_max + 1];
        for (i, &k) in ks.iter().enumerate() {
            let (_, rc, cyc1) = self.sample_phase(f_r, s, drift, k, fs);
            theta0.push(TAU * rc);
            powers(&mut carrier, cyc1);
            for (c, &(_, _, m, sin)) in of.iter().enumerate() {
                let cm = carrier[m as usize];
                base[i * w + c] = if sin { cm.1 } else { cm.0 };
            }
        }
        PulseFactors {
            pulses,
            cols: of.iter().map(|o| o.0).collect(),
            of: of.iter().map(|o| o.1).collect(),
            phi: self.i_phi,
            theta0,
            base,
        }
    }

    /// Columns at the sample indices `ks` (row i for sample ks[i]).
    ///
    /// Per sample one sin_cos for the shaft phasor e^{i2π rev} and one for the first carrier
    /// (e^{i2π(z rev + √K_m t)}, cycles reduced as in `Block::new`), whose powers are the
    /// carriers m; each line (m, n) is the product of carrier m with the n-th power of the
    /// shaft phasor (|n|, m ≤ a few tens: the products' rounding stays ~1e-15), and each pulse b(θ − θ_b) is evaluated once per
    /// sample, not once per carrier it multiplies.
    pub fn columns_at(&self, x: &[f64], fs: f64, ks: &[usize], out: &mut [f64]) {
        let p = self.n_cols;
        let f_r = x[self.i_fr];
        let s = self.i_s.map(|i| x[i]).unwrap_or(0.0);
        let drift = self.i_drift.map(|i| x[i]).unwrap_or(0.0);
        let phi = self.i_phi.map(|i| x[i]).unwrap_or(0.0);
        // the distinct pulses (κ, mean of the pulse, θ_0) and which one each term uses
        let (distinct, pulse_of) = self.distinct_pulses();
        let pulses = pulse_constants(&distinct, x);
        let (mut m_max, mut n_max) = (0usize, 0usize);
        for t in &self.terms {
            match t {
                Term::Line { m, n } => {
                    m_max = m_max.max(*m as usize);
                    n_max = n_max.max(n.unsigned_abs() as usize);
                }
                Term::PulseLine { m, .. } => m_max = m_max.max(*m as usize),
                _ => {}
            }
        }
        // the terms by kind, with what each reads (the sample loop then has no match)
        let mut plan = ColumnPlan::default();
        for (j, t) in self.terms.iter().enumerate() {
            let o = self.offset[j];
            match t {
                Term::Const => plan.consts.push(o),
                Term::Line { m, n } => {
                    plan.lines
                        .push((o, *m as usize, n.unsigned_abs() as usize, *n < 0))
                }
                Term::Order { c } => plan.orders.push((o, *c, 0.0)),
                Term::Clock(c) => {
                    let (q, hz) = c.at(x);
                    plan.orders.push((o, q, hz / fs))
                }
                Term::PulseLine { m, .. } => plan.pulse_lines.push((o, *m as usize, pulse_of[j])),
                Term::Pulse { .. } => plan.pulses.push((o, pulse_of[j])),
            }
        }
        let mut carrier = vec![(1.0f64, 0.0f64); m_max + 1];
        let mut rot = vec![(1.0f64, 0.0f64); n_max + 1];
        let mut b = vec![0.0f64; pulses.len()];
        for (i, &k) in ks.iter().enumerate() {
            let (ri, rc, cyc1) = self.sample_phase(f_r, s, drift, k, fs);
            let theta = TAU * rc + phi;
            powers(&mut rot, rc);
            // carrier m is the m-th power of carrier 1 (its cycles m (z rev + √K_m t)):
            // one sin_cos per sample, the products' rounding ~m·1e-16
            powers(&mut carrier, cyc1);
            for (bq, &(kb, mean, tb)) in b.iter_mut().zip(&pulses) {
                *bq = shared::pulse_value(kb, mean, theta - tb);
            }
            let row = &mut out[i * p..(i + 1) * p];
            for &o in &plan.consts {
                row[o] = 1.0;
            }
            for &(o, m, n, neg) in &plan.lines {
                let c = carrier[m];
                let r = rot[n];
                // e^{-i x} = conj(e^{i x}) for negative orders
                let rs = if neg { -r.1 } else { r.1 };
                row[o] = c.0 * r.0 - c.1 * rs;
                row[o + 1] = c.0 * rs + c.1 * r.0;
            }
            for &(o, c, per_sample) in &plan.orders {
                let cyc = shared::order_cycles(c, ri, rc) + (per_sample * k as f64).rem_euclid(1.0);
                let (sn, cs) = trig::sin_cos_turns(cyc);
                row[o] = cs;
                row[o + 1] = sn;
            }
            for &(o, m, q) in &plan.pulse_lines {
                let (bq, c) = (b[q], carrier[m]);
                row[o] = bq * c.0;
                row[o + 1] = bq * c.1;
            }
            for &(o, q) in &plan.pulses {
                row[o] = b[q];
            }
        }
    }
    /// [`Basis::columns_at`] term by term: one sin_cos per line (the reference the phasor
    /// products are tested against).
    #[cfg(test)]
    fn columns_at_direct(&self, x: &[f64], fs: f64, ks: &[usize], out: &mut [f64]) {
        let p = self.n_cols;
        let f_r = x[self.i_fr];
        let s = self.i_s.map(|i| x[i]).unwrap_or(0.0);
        let drift = self.i_drift.map(|i| x[i]).unwrap_or(0.0);
        let phi = self.i_phi.map(|i| x[i]).unwrap_or(0.0);
        // per-term pulse constants (κ, mean of the pulse, θ_0)
        let pulses: Vec<Option<(f64, f64, f64)>> = self
            .terms
            .iter()
            .map(|t| match t {
                Term::PulseLine {
                    i_theta, i_kappa, ..
                }
                | Term::Pulse { i_theta, i_kappa } => {
                    let kb = x[*i_kappa];
                    Some((kb, shared::pulse_mean(kb).0, x[*i_theta]))
                }
                _ => None,
            })
            .collect();
        for (i, &k) in ks.iter().enumerate() {
            let t = k as f64 / fs;
            // (the same revolutions; each line's own sin_cos)
            let (ri, rc, _) = self.sample_phase(f_r, s, drift, k, fs);
            let shift_c = |m: u32| (m as f64 * s * t).fract();
            let theta = TAU * rc + phi;
            let row = &mut out[i * p..(i + 1) * p];
            for (j, term) in self.terms.iter().enumerate() {
                let o = self.offset[j];
                match term {
                    Term::Const => row[o] = 1.0,
                    Term::Line { m, n } => {
                        let ord = *m as f64 * self.teeth + *n as f64;
                        let c = ord * rc + shift_c(*m);
                        let (sn, cs) = (TAU * c).sin_cos();
                        row[o] = cs;
                        row[o + 1] = sn;
                    }
                    Term::Order { c } => {
                        let cyc = shared::order_cycles(*c, ri, rc);
                        let (sn, cs) = (TAU * cyc).sin_cos();
                        row[o] = cs;
                        row[o + 1] = sn;
                    }
                    Term::Clock(cl) => {
                        let (q, hz) = cl.at(x);
                        let cyc = shared::order_cycles(q, ri, rc) + (hz * t).rem_euclid(1.0);
                        let (sn, cs) = (TAU * cyc).sin_cos();
                        row[o] = cs;
                        row[o + 1] = sn;
                    }
                    Term::PulseLine { m, .. } => {
                        let (kb, mean, tb) = pulses[j].unwrap();
                        let b = shared::pulse_value(kb, mean, theta - tb);
                        let c = *m as f64 * self.teeth * rc + shift_c(*m);
                        let (sn, cs) = (TAU * c).sin_cos();
                        row[o] = b * cs;
                        row[o + 1] = b * sn;
                    }
                    Term::Pulse { .. } => {
                        let (kb, mean, t0) = pulses[j].unwrap();
                        row[o] = shared::pulse_value(kb, mean, theta - t0);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, ModelConfig};

    /// The phasor products equal one sin_cos per line, for every term kind: lines with
    /// negative and positive sideband orders, shifted carriers, a drift warp, pulse lines
    /// and an additive pulse.
    #[test]
    fn phasor_columns_equal_direct_ones() {
        let mut names = crate::model::nominal_effects();
        names.extend([
            "breakage_shift",
            "breakage_pulse",
            "speed_drift",
            "rev_pulse",
        ]);
        let cfg = ModelConfig {
            teeth: 13,
            ..Default::default()
        };
        let model = Model::new(&names, cfg).unwrap();
        let fs = 25_000.0;
        let basis = Basis::new(&model, fs, 40.0);
        assert!(basis
            .terms
            .iter()
            .any(|t| matches!(t, Term::Line { n, .. } if *n < 0)));
        assert!(basis.terms.iter().any(|t| matches!(t, Term::Pulse { .. })));
        let mut x = model.defaults();
        x[model.i_fr] = 23.456789;
        for (name, v) in [
            ("k_m", 0.17),
            ("drift", 0.031),
            ("phi", 0.7),
            ("theta_b", -2.1),
        ] {
            x[model.params.idx(name)] = v;
        }
        let ks: Vec<usize> = (0..400).map(|i| i * 3001 + (i % 7)).collect();
        let p = basis.n_cols;
        let (mut a, mut b) = (vec![0.0; ks.len() * p], vec![0.0; ks.len() * p]);
        basis.columns_at(&x, fs, &ks, &mut a);
        basis.columns_at_direct(&x, fs, &ks, &mut b);
        let worst = a
            .iter()
            .zip(&b)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0, f64::max);
        // the columns are O(1) (pulses up to e^0 − mean); products of unit phasors round
        // at ~1e-16 per factor, sin_cos of the carrier cycles at ~1e-13
        assert!(worst < 1e-11, "worst {worst:e}");
    }
}
