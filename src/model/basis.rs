//! The relaxed linear basis of a model (MODEL.md §5, variable projection): given the
//! parameters that enter nonlinearly (f_r, √K_m, drift, pulse angles and widths), p(t) is
//! linear in a set of coefficients that least squares solves exactly per candidate.
//!
//! Each effect declares its terms ([`Term`], via [`super::Effect::relaxed_terms`]); the
//! basis is their union (duplicates merged: `mesh_am` and `mesh_fm` share the sidebands).
//! Every line A cos(x + ψ) is written c cos x + d sin x, so (c, d) enter linearly.
//! Relaxations (their profiled J is a lower bound of the tied model's):
//! - `mesh_am`/`mesh_fm`: a free (c, d) pair per sideband m f_z ± k f_r (k = 1 with AM,
//!   1..2 with FM): φ, a_m and β_m leave the search; they are read back from the sideband
//!   phasors and LM on the tied model restores the ties (a_m and β_m share ζ_m and φ).
//! - `breakage_pulse`: the m-th envelope's pulse coefficient as a (c, d) pair on
//!   b(θ − θ_b)·(cos, sin) of carrier m, untied from ζ_m; k_km,m = its projection on ζ_m.
//! - `clearance_gain`: the carriers are free; g_d is the least-squares ratio of the fitted
//!   carrier amplitudes to the reference's.

use std::f64::consts::TAU;

use super::Model;

/// One term of the relaxed basis. Line phases are, in cycles,
/// n·rev + m·(z·rev + √K_m·t), rev the shaft revolutions (with any drift warp).
#[derive(Debug, Clone, PartialEq)]
pub enum Term {
    /// The constant c0 (one column).
    Const,
    /// A line pair cos/sin at n·f_r + m·(f_z + √K_m): rotational harmonic (m = 0),
    /// carrier (n = 0) or sideband.
    Line { m: u32, n: i32 },
    /// A line pair at a non-integer order c of the shaft revolutions (line families).
    Order { c: f64 },
    /// The pulse b(θ − θ_b; κ_b) (parameter indices of θ_b, κ_b) times the pair of carrier
    /// m: the breakage pulse's m-th envelope term (Eq. 8, 12).
    PulseLine {
        m: u32,
        i_theta: usize,
        i_kappa: usize,
    },
    /// An additive pulse b(θ − θ_0; κ) (one column).
    Pulse { i_theta: usize, i_kappa: usize },
}

impl Term {
    /// Columns the term adds.
    pub fn width(&self) -> usize {
        match self {
            Term::Const | Term::Pulse { .. } => 1,
            _ => 2,
        }
    }
}

/// The relaxed basis of a model at a sampling rate: terms, column offsets, and the indices
/// of the nonlinear parameters the columns read.
#[derive(Debug, Clone)]
pub struct Basis {
    pub terms: Vec<Term>,
    /// First column of each term.
    pub offset: Vec<usize>,
    pub n_cols: usize,
    pub teeth: f64,
    pub i_fr: usize,
    /// √K_m (internal value of k_m) when the model shifts the carriers (`breakage_shift`).
    pub i_s: Option<usize>,
    pub i_drift: Option<usize>,
    pub i_phi: Option<usize>,
    /// g_d (carrier amplitudes are g_d·A_mH).
    pub i_gain: Option<usize>,
    /// Terms left out because their highest frequency is above 0.98 × Nyquist.
    pub dropped: Vec<Term>,
    /// The ties a solve restores ([`Basis::with_ties`]); None: the relaxed basis.
    pub ties: Option<Ties>,
}

/// Ties of the model that the relaxed basis drops and a solve can restore per candidate
/// (MODEL.md §5, "tied solve"). Carrier m's sidebands ±n share one complex amplitude w_{m,n}
/// at the phases ζ_m ± nφ: exact for AM times FM to every order in β, since
/// (1 + a cos θ)·e^{iβ cos θ} has the same coefficient at e^{inθ} and e^{−inθ}. Its pulse
/// envelope pairs are real multiples of e^{iζ_m} (k_km,m K_m, Eq. 8). ζ_m comes from the
/// relaxed solve's carrier (the strongest lines: the ties hardly move it), φ from a search
/// over its period π per candidate. Without the sideband tie the pulse's first harmonics,
/// cos(θ − θ_b) times the carrier, are free sideband pairs: a broad pulse's angle then
/// barely changes the relaxed J.
#[derive(Debug, Clone, PartialEq)]
pub struct Ties {
    pub orders: Vec<TiedOrder>,
    /// φ when it is held (the sidebands are then tied at that φ only).
    pub phi_held: Option<f64>,
}

/// One carrier's ties: column offsets of its pair, of each tied sideband level n's (+n, −n)
/// pairs, and of its pulse envelope pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct TiedOrder {
    pub carrier: usize,
    pub sidebands: Vec<(u32, usize, usize)>,
    pub pulses: Vec<usize>,
}

/// e^{i2π n·cycles} for n = 1..out.len() into out[n] (out[0] stays 1): one sin_cos, the
/// rest as products (rounding ~n·1e-16 for the few tens of orders a basis has).
#[inline]
fn powers(out: &mut [(f64, f64)], cycles: f64) {
    if out.len() < 2 {
        return;
    }
    let (sn, cs) = super::trig::sin_cos_turns(cycles);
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
        .map(|&(ia, ik)| (x[ik], super::shared::pulse_mean(x[ik]).0, x[ia]))
        .collect()
}

/// The terms of a basis by kind for [`Basis::columns_at`]'s sample loop: column offsets with
/// the carrier order m, |n| and the sign of n (lines), the order (line families), m and the
/// pulse (pulse lines), the pulse (additive pulses).
#[derive(Default)]
struct ColumnPlan {
    consts: Vec<usize>,
    lines: Vec<(usize, usize, usize, bool)>,
    orders: Vec<(usize, f64)>,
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
                *bq = super::shared::pulse_value(kb, mean, theta - tb);
            }
            let (row, base) = (&mut out[i * w..(i + 1) * w], &self.base[i * w..(i + 1) * w]);
            for ((o, &f), &q) in row.iter_mut().zip(base).zip(&self.of) {
                *o = b[q] * f;
            }
        }
    }
}

impl Basis {
    /// The basis of `model` for records at `fs` whose shaft speed is at most `f_r_max`
    /// (lines above Nyquist there are dropped: they alias).
    pub fn new(model: &Model, fs: f64, f_r_max: f64) -> Basis {
        let z = model.config.teeth as f64;
        let s_max = model
            .params
            .index("k_m")
            .map(|i| model.params.specs[i].upper)
            .unwrap_or(0.0);
        let nyq = 0.98 * fs / 2.0;
        let mut terms = vec![Term::Const];
        let mut dropped = Vec::new();
        for e in &model.effects {
            for t in e.relaxed_terms(&model.config, &model.params) {
                if terms.contains(&t) || dropped.contains(&t) {
                    continue;
                }
                let f_hi = match &t {
                    Term::Const | Term::Pulse { .. } => 0.0,
                    Term::Line { m, n } => {
                        (*m as f64 * z + *n as f64).abs() * f_r_max + *m as f64 * s_max
                    }
                    Term::Order { c } => c.abs() * f_r_max,
                    Term::PulseLine { m, .. } => *m as f64 * (z * f_r_max + s_max),
                };
                if f_hi < nyq {
                    terms.push(t);
                } else {
                    dropped.push(t);
                }
            }
        }
        let mut offset = Vec::with_capacity(terms.len());
        let mut n_cols = 0;
        for t in &terms {
            offset.push(n_cols);
            n_cols += t.width();
        }
        Basis {
            terms,
            offset,
            n_cols,
            teeth: z,
            i_fr: model.i_fr,
            // the effect that moves the mesh lines (breakage_shift's √K_m)
            i_s: model.effects.iter().find_map(|e| e.mesh_shift_param()),
            i_drift: model.params.index("drift"),
            i_phi: model.params.index("phi"),
            i_gain: model.params.index("g_d"),
            dropped,
            ties: None,
        }
    }

    /// This basis with its ties restored in every solve ([`Ties`]); `phi_held` is φ when
    /// it is not free. Sidebands are tied only where the model has φ (AM or FM). The relaxed
    /// basis itself (`ties` None) when nothing ties.
    pub fn with_ties(&self, phi_held: Option<f64>) -> Basis {
        let col = |t: &Term| self.find(t).map(|j| self.offset[j]);
        // the highest sideband order of any carrier
        let n_max = self
            .terms
            .iter()
            .filter_map(|t| match t {
                Term::Line { m, n } if *m > 0 => Some(n.unsigned_abs()),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        let mut orders = Vec::new();
        for m in 1..=self.max_mesh_order() {
            let Some(carrier) = col(&Term::Line { m, n: 0 }) else {
                continue;
            };
            let mut sidebands = Vec::new();
            if self.i_phi.is_some() {
                for n in 1..=n_max {
                    let up = col(&Term::Line { m, n: n as i32 });
                    let lo = col(&Term::Line { m, n: -(n as i32) });
                    if let (Some(u), Some(l)) = (up, lo) {
                        sidebands.push((n, u, l));
                    }
                }
            }
            let pulses: Vec<usize> = self
                .terms
                .iter()
                .zip(&self.offset)
                .filter(|(t, _)| matches!(t, Term::PulseLine { m: q, .. } if *q == m))
                .map(|(_, &o)| o)
                .collect();
            if !sidebands.is_empty() || !pulses.is_empty() {
                orders.push(TiedOrder {
                    carrier,
                    sidebands,
                    pulses,
                });
            }
        }
        Basis {
            ties: (!orders.is_empty()).then(|| Ties {
                orders,
                phi_held: phi_held.filter(|_| self.i_phi.is_some()),
            }),
            ..self.clone()
        }
    }

    /// Highest line order in units of f_r (sets the grid step of a frequency search).
    pub fn max_order(&self) -> f64 {
        self.terms
            .iter()
            .map(|t| match t {
                Term::Line { m, n } => (*m as f64 * self.teeth + *n as f64).abs(),
                Term::PulseLine { m, .. } => *m as f64 * self.teeth + 1.0,
                Term::Order { c } => c.abs(),
                _ => 0.0,
            })
            .fold(1.0, f64::max)
    }

    /// Highest frequency of any term at shaft speed `f_r` and shift `s`, Hz (pulse terms
    /// counted to the sidebands their width reaches, ±3 √κ orders at κ ≤ 400 → ±60).
    pub fn max_freq(&self, f_r: f64, s: f64) -> f64 {
        self.terms
            .iter()
            .map(|t| match t {
                Term::Line { m, n } => {
                    (*m as f64 * self.teeth + *n as f64).abs() * f_r + *m as f64 * s
                }
                Term::PulseLine { m, .. } => *m as f64 * (self.teeth * f_r + s) + 8.0 * f_r,
                Term::Order { c } => c.abs() * f_r,
                Term::Pulse { .. } => 8.0 * f_r,
                Term::Const => 0.0,
            })
            .fold(0.0, f64::max)
    }

    /// Highest carrier order m (sets the grid step in √K_m).
    pub fn max_mesh_order(&self) -> u32 {
        self.terms
            .iter()
            .map(|t| match t {
                Term::Line { m, .. } | Term::PulseLine { m, .. } => *m,
                _ => 0,
            })
            .max()
            .unwrap_or(0)
    }

    /// Index of a term.
    pub fn find(&self, t: &Term) -> Option<usize> {
        self.terms.iter().position(|u| u == t)
    }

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
        let mut ri = super::trig::floor(rev);
        let mut rc = rev - ri;
        if drift != 0.0 {
            let w = 0.5 * drift * t * t;
            let v = rc + w;
            let whole = super::trig::floor(v);
            ri += whole;
            rc = v - whole;
        }
        (ri, rc, self.teeth * rc + super::trig::fract(s * t))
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
                Term::Order { c } => plan.orders.push((o, *c)),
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
                *bq = super::shared::pulse_value(kb, mean, theta - tb);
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
            for &(o, c) in &plan.orders {
                let cyc = super::shared::order_cycles(c, ri, rc);
                let (sn, cs) = super::trig::sin_cos_turns(cyc);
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
                    Some((kb, super::shared::pulse_mean(kb).0, x[*i_theta]))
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
                        let cyc = super::shared::order_cycles(*c, ri, rc);
                        let (sn, cs) = (TAU * cyc).sin_cos();
                        row[o] = cs;
                        row[o + 1] = sn;
                    }
                    Term::PulseLine { m, .. } => {
                        let (kb, mean, tb) = pulses[j].unwrap();
                        let b = (kb * ((theta - tb).cos() - 1.0)).exp() - mean;
                        let c = *m as f64 * self.teeth * rc + shift_c(*m);
                        let (sn, cs) = (TAU * c).sin_cos();
                        row[o] = b * cs;
                        row[o + 1] = b * sn;
                    }
                    Term::Pulse { .. } => {
                        let (kb, mean, t0) = pulses[j].unwrap();
                        row[o] = (kb * ((theta - t0).cos() - 1.0)).exp() - mean;
                    }
                }
            }
        }
    }
}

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
            super::shared::set_if_free(x, &fixed, Some(self.i_c0), c0);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;

    /// The phasor products equal one sin_cos per line, for every term kind: lines with
    /// negative and positive sideband orders, shifted carriers, a drift warp, pulse lines
    /// and an additive pulse.
    #[test]
    fn phasor_columns_equal_direct_ones() {
        let names = [
            "rotation",
            "mesh",
            "mesh_am",
            "mesh_fm",
            "breakage_shift",
            "breakage_pulse",
            "speed_drift",
            "rev_pulse",
        ];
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
