//! The relaxed basis's layout: its [`Term`]s (the union of the effects' relaxed terms, those
//! above Nyquist dropped), their column offsets, the nonlinear parameters the columns read,
//! the [`Ties`] a solve restores, and its highest orders and frequencies.

use crate::model::Model;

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
    /// A line pair of a clock the model fits (a formula's `order(r)`, `clock(f)`; derived
    /// from its description, `super::derive`): cycles (order + k_r·r)·rev + (hz + k_f·f)·t
    /// with `ratio` = (index of r, k_r) and `rate` = (index of f, k_f).
    Clock(ClockLine),
}

/// The phase of a [`Term::Clock`] pair and how far it reaches over its parameters' ranges.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockLine {
    pub order: f64,
    pub ratio: Option<(usize, f64)>,
    pub hz: f64,
    pub rate: Option<(usize, f64)>,
    /// Highest |order| of the shaft and highest |Hz| of its own over the ranges (the
    /// basis' Nyquist check and decimation).
    pub reach: [f64; 2],
}

impl ClockLine {
    /// (order of the shaft revolutions, own frequency in Hz) at the parameters `x`.
    pub fn at(&self, x: &[f64]) -> (f64, f64) {
        (
            self.order + self.ratio.map_or(0.0, |(i, k)| k * x[i]),
            self.hz + self.rate.map_or(0.0, |(i, k)| k * x[i]),
        )
    }
    /// Whether parameter `i` moves it.
    pub fn reads(&self, i: usize) -> bool {
        self.ratio.is_some_and(|r| r.0 == i) || self.rate.is_some_and(|r| r.0 == i)
    }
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
                    Term::Clock(c) => c.reach[0] * f_r_max + c.reach[1],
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
                Term::Clock(c) => c.reach[0],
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
                Term::Clock(c) => c.reach[0] * f_r + c.reach[1],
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
}
