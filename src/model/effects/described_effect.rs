//! [`DescribedEffect`]: the f64 value and derivatives of a [`Description`] (every
//! contribution on the forward-mode tape, through the framework's chain rule), its warp,
//! signature and the batch part generated from it.

use super::description::{Description, Target};
use super::{
    Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable, SignatureFamily,
};
use crate::model::expr::eval::{Samples, Tape};
use crate::model::expr::Expr;
use crate::model::kernel::described::{Generated, Site};

struct Unit {
    target: Target,
    /// Order index o = m − 1 (envelope, phase).
    o: usize,
    tape: Tape,
}

/// The f64 value and derivatives of a [`Description`]: every contribution on the
/// forward-mode [`Tape`], its partials put through the framework's chain rule (a carrier
/// E_m cos Φ_m: ∂/∂E_m = cos Φ_m, ∂/∂Φ_m = −E_m sin Φ_m; the gain through
/// [`JacBlock::dgain`]; θ_rot through [`JacBlock::drot`], which carries the warps).
pub struct DescribedEffect {
    name: String,
    about: String,
    specs: Vec<ParamSpec>,
    units: Vec<Unit>,
    carrier: bool,
    stage: u8,
    modulates: bool,
    /// The parameters its warp reads (local indices; empty without a warp).
    warp_params: Vec<usize>,
    desc: Description,
    idx: Vec<usize>,
    /// The batch kernels generated from the description, or why they cannot be.
    kernels: Result<Generated, String>,
    /// The compiled f64 plan ([`GeneratedF64`]) instead of the tape, when built by
    /// [`DescribedEffect::generated`].
    gen: Option<super::GeneratedF64>,
}

/// The batch kernels of a description's checked contributions.
fn generate(
    name: &str,
    exprs: &[(Target, usize, Expr)],
    desc: &Description,
) -> Result<Generated, String> {
    let sites: Vec<(Site, &Expr)> = exprs
        .iter()
        .map(|(t, m, e)| {
            let site = match t {
                Target::Additive => Site::Additive,
                Target::Envelope => Site::Envelope(*m),
                Target::Phase => Site::Phase(*m),
                Target::Gain => Site::Gain,
                Target::Warp => Site::Warp,
            };
            (site, e)
        })
        .collect();
    Generated::new(&sites, desc.params.len(), desc.carrier)
        .map_err(|e| format!("effect '{name}': batch kernels: {e}"))
}

/// A catalog effect's batch kernels generated from its description (its only batch
/// code): built on the first [`Self::part`] after [`Self::bind`], the description's
/// parameters bound by name.
#[derive(Default)]
pub struct GeneratedKernels {
    table: ParamTable,
    gen: std::sync::OnceLock<Result<(Generated, Vec<usize>), String>>,
}

impl GeneratedKernels {
    /// Bind to the model's parameter table (the kernels are generated again after).
    pub fn bind(&mut self, p: &ParamTable) {
        self.table = p.clone();
        self.gen = std::sync::OnceLock::new();
    }
    /// The batch part of effect `name` from its description; None where the description
    /// cannot be generated (the batch evaluators then refuse the model, naming it).
    pub fn part(
        &self,
        name: &str,
        desc: Option<Description>,
        cfg: &ModelConfig,
    ) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        let g = self.gen.get_or_init(|| {
            let desc = desc.ok_or_else(|| format!("effect '{name}': no description"))?;
            let exprs = desc
                .exprs(cfg)
                .map_err(|e| format!("effect '{name}': {e}"))?;
            let g = generate(name, &exprs, &desc)?;
            let idx = desc
                .params
                .iter()
                .map(|s| {
                    self.table
                        .index(&s.name)
                        .ok_or_else(|| format!("effect '{name}': '{}' not bound", s.name))
                })
                .collect::<Result<Vec<usize>, String>>()?;
            Ok((g, idx))
        });
        g.as_ref().ok().map(|(g, idx)| g.part(idx))
    }
}

impl DescribedEffect {
    pub fn new(name: &str, desc: Description, cfg: &ModelConfig) -> Result<Self, String> {
        let exprs = desc
            .exprs(cfg)
            .map_err(|e| format!("effect '{name}': {e}"))?;
        let mut warp_params: Vec<usize> = Vec::new();
        let mut has_warp = false;
        let mut units = Vec::new();
        let kernels = generate(name, &exprs, &desc);
        for (target, m, e) in &exprs {
            if *target == Target::Warp {
                let used: Vec<usize> = (0..desc.params.len())
                    .filter(|&p| e.body.reads_param(p))
                    .collect();
                if used.is_empty() || has_warp {
                    return Err(format!(
                        "effect '{name}': one warp, reading at least one parameter"
                    ));
                }
                has_warp = true;
                warp_params = used;
            }
            if matches!(target, Target::Envelope | Target::Phase) && (*m == 0 || *m > cfg.m_total())
            {
                return Err(format!(
                    "effect '{name}': carrier order {m} outside 1..={}",
                    cfg.m_total()
                ));
            }
            units.push(Unit {
                target: *target,
                o: m.saturating_sub(1),
                tape: Tape::of(e),
            });
        }
        let has = |t: Target| units.iter().any(|u| u.target == t);
        let stage = if has(Target::Gain) {
            0
        } else if desc.carrier {
            1
        } else if has(Target::Envelope) || has(Target::Phase) {
            2
        } else {
            3
        };
        let modulates =
            !desc.carrier && (has(Target::Gain) || has(Target::Envelope) || has(Target::Phase));
        let about = desc
            .terms
            .iter()
            .map(|c| {
                format!(
                    "{:?}{}: {}",
                    c.target,
                    c.orders
                        .map_or(String::new(), |(a, b)| format!("[{a}..={b}]")),
                    c.formula
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
        Ok(DescribedEffect {
            name: name.to_string(),
            about,
            specs: desc.params.clone(),
            units,
            carrier: desc.carrier,
            stage,
            modulates,
            warp_params,
            idx: vec![0; desc.params.len()],
            desc,
            kernels,
            gen: None,
        })
    }
    /// The same effect with its f64 value and Jacobian from the compiled plan of
    /// [`super::GeneratedF64`] (what the catalog effects use) instead of the tape.
    pub fn generated(name: &str, desc: Description, cfg: &ModelConfig) -> Result<Self, String> {
        let gen = super::GeneratedF64::new(Some(desc.clone()), cfg)?;
        let mut e = Self::new(name, desc, cfg)?;
        e.gen = Some(gen);
        Ok(e)
    }
    pub fn description(&self) -> &Description {
        &self.desc
    }
    /// The batch kernels generated from the description, or why they cannot be (the term
    /// f32 cannot evaluate accurately).
    pub fn kernels(&self) -> Result<&Generated, &str> {
        self.kernels.as_ref().map_err(|e| e.as_str())
    }
    /// Local values: the parameters, then the gain g.
    fn local(&self, x: &[f64], gain: f64) -> Vec<f64> {
        let mut v: Vec<f64> = self.idx.iter().map(|&i| x[i]).collect();
        v.push(gain);
        v
    }
    fn samples(b: &Block, n: usize) -> Samples<'_> {
        Samples {
            t: &b.t[..n],
            rot_int: &b.rot_int[..n],
            rot_cyc: &b.rot_cyc[..n],
        }
    }
    /// Whether carrier o takes this unit (a modulation of an absent carrier is nothing).
    fn on(&self, st: &BlockState, o: usize) -> bool {
        self.carrier || st.active[o]
    }
}

impl Effect for DescribedEffect {
    fn name(&self) -> &str {
        &self.name
    }
    fn describe(&self) -> String {
        self.about.clone()
    }
    fn stage(&self) -> u8 {
        self.stage
    }
    fn needs_mesh(&self) -> bool {
        self.modulates
    }
    fn carrier_orders(&self) -> Option<(usize, usize)> {
        // a description that creates the carriers (mesh) covers its contributions' orders
        if !self.carrier {
            return None;
        }
        self.desc
            .terms
            .iter()
            .filter_map(|c| c.orders)
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        self.specs.clone()
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = self.specs.iter().map(|s| p.idx(&s.name)).collect();
        if let Some(g) = &mut self.gen {
            g.bind(p);
        }
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        if let Some(g) = &self.gen {
            return g.add_terms(b, x, st);
        }
        let xl = self.local(x, st.gain);
        let s = Self::samples(b, b.len);
        for u in &self.units {
            match u.target {
                Target::Additive => u.tape.eval(&xl, &s, false, |i, v, _| st.y[i] += v),
                Target::Envelope | Target::Phase => {
                    if self.carrier {
                        st.active[u.o] = true;
                    } else if !st.active[u.o] {
                        continue;
                    }
                    let acc = if u.target == Target::Envelope {
                        &mut st.env[u.o]
                    } else {
                        &mut st.phase[u.o]
                    };
                    u.tape.eval(&xl, &s, false, |i, v, _| acc[i] += v);
                }
                Target::Gain => {
                    let mut g = 1.0;
                    u.tape
                        .eval(&xl, &Self::samples(b, 1), false, |_, v, _| g = v);
                    st.gain = g;
                }
                Target::Warp => {}
            }
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        if let Some(g) = &self.gen {
            return g.add_jacobian(b, x, st, jac);
        }
        let xl = self.local(x, st.gain);
        let s = Self::samples(b, b.len);
        let np = self.idx.len();
        for u in &self.units {
            // w(i): the factor of the chain rule from the unit's value to p
            let w: Box<dyn Fn(usize) -> f64> = match u.target {
                Target::Additive => Box::new(|_| 1.0),
                Target::Envelope if self.on(st, u.o) => Box::new(|i| st.cos_ph[u.o][i]),
                Target::Phase if self.on(st, u.o) => {
                    Box::new(|i| -st.env[u.o][i] * st.sin_ph[u.o][i])
                }
                Target::Gain => {
                    let mut grads = Vec::new();
                    u.tape.eval(&xl, &Self::samples(b, 1), true, |_, _, d| {
                        for (j, &dj) in d.iter().enumerate().take(np) {
                            if dj != 0.0 {
                                grads.push((self.idx[j], dj));
                            }
                        }
                    });
                    jac.gain_grads.extend(grads);
                    continue;
                }
                _ => continue,
            };
            let dgain = jac.wants_dgain();
            let deps = u.tape.out_deps();
            u.tape.eval(&xl, &s, true, |i, _, d| {
                let wi = w(i);
                for &j in deps {
                    if j < np {
                        jac.cols[self.idx[j]][i] += d[j] * wi;
                    } else if j == np {
                        if dgain {
                            jac.dgain[i] += d[np] * wi;
                        }
                    } else {
                        // θ_rot: JacBlock::finish spreads it to f_r and the warps
                        jac.drot[i] += d[np + 1] * wi;
                    }
                }
            });
        }
    }
    fn warp(&self, x: &[f64], t: &[f64]) -> Option<super::Warp> {
        if let Some(g) = &self.gen {
            return g.warp(x, t);
        }
        if self.warp_params.is_empty() {
            return None;
        }
        let u = self.units.iter().find(|u| u.target == Target::Warp)?;
        let xl = self.local(x, 1.0);
        let zeros = vec![0.0; t.len()];
        let s = Samples {
            t,
            rot_int: &zeros,
            rot_cyc: &zeros,
        };
        let mut w = vec![0.0; t.len()];
        let mut g = vec![vec![0.0; t.len()]; self.warp_params.len()];
        u.tape.eval(&xl, &s, true, |i, v, d| {
            w[i] = v;
            for (gk, &j) in g.iter_mut().zip(&self.warp_params) {
                gk[i] = d[j];
            }
        });
        Some(super::Warp {
            rev: w,
            grads: self
                .warp_params
                .iter()
                .zip(g)
                .map(|(&j, gk)| (self.idx[j], gk))
                .collect(),
        })
    }
    /// The lines of its additive contributions and the first-order sidebands of its
    /// modulations, where the formulas are sums of lines ([`crate::model::basis::derive`]):
    /// a fitted clock's lines in the relaxed basis, so that the search profiles their
    /// amplitudes and phases.
    fn relaxed_terms(&self, cfg: &ModelConfig, p: &ParamTable) -> Vec<crate::model::basis::Term> {
        use crate::model::basis::derive::{additive_terms, carrier_terms};
        let Ok(exprs) = self.desc.exprs(cfg) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (target, m, e) in &exprs {
            // (`gain`, the formulas' pseudo-parameter, has no index: no clock reads it)
            let idx: Vec<usize> = e
                .params
                .iter()
                .map(|n| p.index(n).unwrap_or(usize::MAX))
                .collect();
            let terms = match target {
                Target::Additive => additive_terms(e, &self.specs, &idx),
                // a modulation's sidebands (the carriers themselves are the mesh's)
                Target::Envelope | Target::Phase if !self.carrier && e.mult == 0 => {
                    carrier_terms(e, *m, cfg.teeth as f64, &self.specs, &idx)
                }
                _ => None,
            };
            // a clock read where its lines cannot be derived: none of the effect's clock
            // pairs (the basis would miss part of what the clock moves, and the clock stage
            // takes the Gauss–Newton step)
            if terms.is_none() && e.body.has_clock() {
                return Vec::new();
            }
            // (a term two contributions share is one column: `Basis::new` keeps it once)
            out.extend(terms.unwrap_or_default());
        }
        out
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        self.desc.signature(cfg).unwrap_or_default()
    }
    /// Its own description (what the model's formulas are read from: the clock axes, the
    /// ratios of a modulation the model already has).
    fn description(&self, _cfg: &ModelConfig) -> Option<Description> {
        Some(self.desc.clone())
    }
    /// Generated from the description ([`Generated`]); None (the batch evaluators then
    /// refuse the model, naming the effect) where a term cannot be evaluated in f32.
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.as_ref().ok().map(|g| g.part(&self.idx))
    }
}
