//! `mesh` (orders 1..M) and `mesh_high` (orders M+1..m_high): the tooth-mesh carriers
//! g_d A_mH cos(2π m f_z t + ζ_m) of Eq. 11/12. This effect creates carrier m; the
//! modulating effects (mesh_am, mesh_fm, breakage_*) add to its envelope and phase.

use std::f64::consts::PI;

use super::{
    set_pair, Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    Relaxed, SignatureFamily, Target, Term,
};

pub struct Mesh {
    name: &'static str,
    lo: usize,
    hi: usize,
    /// (order m, a_h index, zeta index)
    idx: Vec<(usize, usize, usize)>,
    /// Indices of the same order's am{m}, k_km{m} (flipped with A_mH's sign).
    partners: Vec<Vec<usize>>,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl Mesh {
    /// Carrier m's envelope g A_mH (the gain g of clearance_gain, 1 without it; Eq. 12).
    pub const ENVELOPE: &'static str = "gain * a_h{m}";
    /// Carrier m's phase m z θ_rot + ζ_m (Eq. 11), reduced exactly.
    pub const PHASE: &'static str = "mesh_phase({m}) + zeta{m}";
    pub fn new(name: &'static str, lo: usize, hi: usize, cfg: &ModelConfig) -> Self {
        let mut e = Mesh {
            name,
            lo,
            hi,
            idx: Vec::new(),
            partners: Vec::new(),
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
}

impl Effect for Mesh {
    fn name(&self) -> &str {
        self.name
    }
    fn describe(&self) -> String {
        format!(
            "tooth-mesh harmonics A_mH cos(2π m f_z t + ζ_m), m = {}..{}",
            self.lo, self.hi
        )
    }
    fn carrier_orders(&self) -> Option<(usize, usize)> {
        Some((self.lo, self.hi))
    }
    fn diagnose_eligible(&self, ctx: &super::DiagnoseContext) -> bool {
        // orders above M (`mesh_high`) extend the mesh below them, when there are any
        self.lo == 1 || (ctx.has_mesh && self.hi >= self.lo)
    }
    fn stage(&self) -> u8 {
        1
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut v = Vec::new();
        for m in self.lo..=self.hi {
            v.push(ParamSpec::new(
                &format!("a_h{m}"),
                "Pa",
                -1e12,
                1e12,
                20000.0 / (m * m) as f64,
            ));
            v.push(ParamSpec::angle(&format!("zeta{m}")));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.kernels.bind(p);
        self.f64.bind(p);
        self.idx = (self.lo..=self.hi)
            .map(|m| (m, p.idx(&format!("a_h{m}")), p.idx(&format!("zeta{m}"))))
            .collect();
        self.partners = (self.lo..=self.hi)
            .map(|m| {
                ["am", "k_km"]
                    .iter()
                    .filter_map(|pre| p.index(&format!("{pre}{m}")))
                    .collect()
            })
            .collect();
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::lines(
            (self.lo as i32, self.hi as i32),
            (0, 0),
            "mesh harmonics m f_z",
        )]
    }
    fn canonicalize_orders(&self, _p: &ParamTable, x: &mut [f64]) {
        for (j, &(_, ia, iz)) in self.idx.iter().enumerate() {
            if x[ia] < 0.0 {
                x[ia] = -x[ia];
                x[iz] += PI;
                for &q in &self.partners[j] {
                    x[q] = -x[q];
                }
            }
        }
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        self.idx
            .iter()
            .map(|&(m, _, _)| Term::Line { m: m as u32, n: 0 })
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        // the carrier's amplitude is g_d·A_mH (g_d already read back: stage 0 runs first)
        let gain = r.gain(x);
        for &(m, ia, iz) in &self.idx {
            if let Some((a, zeta)) = r.line(&Term::Line { m: m as u32, n: 0 }) {
                set_pair(x, fixed, (ia, a / gain), (iz, zeta));
            }
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(
            Description::new(self.params(cfg))
                .term(Target::Envelope, Some((self.lo, self.hi)), Self::ENVELOPE)
                .term(Target::Phase, Some((self.lo, self.hi)), Self::PHASE)
                .carrier(),
        )
    }
}
