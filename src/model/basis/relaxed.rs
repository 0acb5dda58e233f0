//! The solved coefficients of a relaxed basis ([`Relaxed`]): pairs as lines, the sideband
//! phasors read as φ, AM depths and FM indices, and the model's parameters set from them
//! ([`Model::apply_relaxed`]).

use super::layout::{Basis, Term};
use crate::model::{shared, Model};

/// The solved coefficients of a basis, read back by the effects into model parameters.
#[derive(Debug, Clone)]
pub struct Relaxed<'b> {
    pub basis: &'b Basis,
    pub coef: Vec<f64>,
}

impl Relaxed<'_> {
    /// (c, d) of a pair term: the term is c cos x + d sin x.
    pub fn pair(&self, t: &Term) -> Option<(f64, f64)> {
        let j = self.basis.find(t)?;
        let o = self.basis.offset[j];
        (self.basis.terms[j].width() == 2).then(|| (self.coef[o], self.coef[o + 1]))
    }
    /// A pair as amplitude and phase of A cos(x + ψ): A = |(c, d)|, ψ = atan2(−d, c).
    pub fn line(&self, t: &Term) -> Option<(f64, f64)> {
        self.pair(t).map(|(c, d)| (c.hypot(d), (-d).atan2(c)))
    }
    /// The coefficient of a one-column term.
    pub fn single(&self, t: &Term) -> Option<f64> {
        let j = self.basis.find(t)?;
        (self.basis.terms[j].width() == 1).then(|| self.coef[self.basis.offset[j]])
    }
}

/// AM depth and FM index of carrier m read from its first sidebands.
#[derive(Debug, Clone, Copy)]
pub struct SidebandOrder {
    pub m: usize,
    pub am: f64,
    pub beta: f64,
}

impl Relaxed<'_> {
    /// The mesh gain g_d at `x` (1 without `clearance_gain`).
    pub fn gain(&self, x: &[f64]) -> f64 {
        self.basis.i_gain.map(|i| x[i]).unwrap_or(1.0)
    }

    /// φ and, per carrier m = 1..=m_max with both first sidebands, a_m and β_m, from the
    /// sideband phasors relative to the carrier's phase ζ_m: u_m = e^{iφ}(a_m − i A_m β_m)/2,
    /// l_m = e^{−iφ}(a_m − i A_m β_m)/2 to first order in β, so φ = ½ arg Σ u_m l̄_m.
    pub fn sidebands(&self, m_max: usize) -> (f64, Vec<SidebandOrder>) {
        let polar = |a: f64, p: f64| (a * p.cos(), a * p.sin());
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let mut acc = (0.0, 0.0);
        let mut per = Vec::new();
        for m in 1..=m_max as u32 {
            let (Some((a, zeta)), Some(u), Some(l)) = (
                self.line(&Term::Line { m, n: 0 }),
                self.line(&Term::Line { m, n: 1 }),
                self.line(&Term::Line { m, n: -1 }),
            ) else {
                continue;
            };
            let rot = polar(1.0, -zeta);
            let u = mul(polar(u.0, u.1), rot);
            let l = mul(polar(l.0, l.1), rot);
            let p = mul(u, (l.0, -l.1));
            acc = (acc.0 + p.0, acc.1 + p.1);
            per.push((m as usize, a, u));
        }
        let phi = 0.5 * acc.1.atan2(acc.0);
        let orders = per
            .into_iter()
            .map(|(m, a, u)| {
                let w = mul(u, polar(1.0, -phi));
                SidebandOrder {
                    m,
                    am: 2.0 * w.0,
                    beta: if a > 0.0 { -2.0 * w.1 / a } else { 0.0 },
                }
            })
            .collect();
        (phi, orders)
    }
}

impl Model {
    /// Internal parameters from solved basis coefficients: `x` holds the nonlinear values
    /// (and held ones); each effect reads its linear parameters back, in stage order.
    pub fn apply_relaxed(&self, r: &Relaxed, x: &mut [f64]) {
        let fixed = self.params.fixed();
        let phi_before = r.basis.i_phi.map(|i| x[i]);
        if let Some(c0) = r.single(&Term::Const) {
            shared::set_if_free(x, &fixed, Some(self.i_c0), c0);
        }
        for e in &self.effects {
            e.from_relaxed(r, x, &fixed);
        }
        // The pulse columns saw θ = 2π rev + φ at the φ they were evaluated with; φ read back
        // from the sidebands moves θ, so each pulse angle moves with it (the pulse stays at
        // its shaft angle).
        if let (Some(i), Some(before)) = (r.basis.i_phi, phi_before) {
            let d = x[i] - before;
            let mut seen = Vec::new();
            for t in &r.basis.terms {
                if let Term::PulseLine { i_theta, .. } | Term::Pulse { i_theta, .. } = t {
                    if !seen.contains(i_theta) && !fixed[*i_theta] {
                        seen.push(*i_theta);
                        x[*i_theta] += d;
                    }
                }
            }
        }
    }
}
