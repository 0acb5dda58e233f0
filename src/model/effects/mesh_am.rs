//! `mesh_am`: amplitude modulation of the mesh carriers by shaft rotation, a_m cos θ(t)
//! in the envelope of Eq. 12 (a_m = k_am A', pressure units).

use super::{
    phi_spec, set_if_free, Block, BlockState, Description, Effect, JacBlock, ModelConfig,
    ParamSpec, ParamTable, Relaxed, SignatureFamily, Target, Term,
};

pub struct MeshAm {
    m: usize,
    idx: Vec<usize>,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl MeshAm {
    /// Envelope term of carrier m, a_m cos θ (Eq. 12).
    pub const ENVELOPE: &'static str = "am{m} * cos(theta)";
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = MeshAm {
            m: cfg.m,
            idx: Vec::new(),
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
}

impl Effect for MeshAm {
    fn name(&self) -> &str {
        "mesh_am"
    }
    fn describe(&self) -> String {
        "amplitude modulation a_m cos θ of the mesh harmonics (first sidebands m f_z ± f_r)".into()
    }
    fn determines_phi(&self) -> bool {
        true
    }
    fn start_sidebands(&self, sb: &super::SidebandStart, set: &mut super::SetPublic<'_>) {
        // a_m = 2 Re(u_m e^{−iφ}) (Eq. 12's first sidebands)
        set("phi", sb.phi);
        for o in &sb.orders {
            set(&format!("am{}", o.m), 2.0 * o.re);
        }
    }
    fn screen_axes(&self) -> Vec<super::ScreenAxis> {
        vec![super::ScreenAxis::Circle("phi".into())]
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["am1".into()]
    }
    fn stage(&self) -> u8 {
        2
    }
    fn needs_mesh(&self) -> bool {
        true
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut v = vec![phi_spec()];
        for m in 1..=self.m {
            v.push(ParamSpec::new(&format!("am{m}"), "Pa", -1e12, 1e12, 0.0));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = (1..=self.m).map(|m| p.idx(&format!("am{m}"))).collect();
        self.kernels.bind(p);
        self.f64.bind(p);
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::lines(
            (1, self.m as i32),
            (-1, 1),
            "first sidebands m f_z ± f_r, symmetric",
        )]
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        // a free pair per first sideband m f_z ± f_r (φ and the tie to ζ_m relaxed)
        (1..=self.m as u32)
            .flat_map(|m| [Term::Line { m, n: -1 }, Term::Line { m, n: 1 }])
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        let (phi, orders) = r.sidebands(self.m);
        set_if_free(x, fixed, r.basis.i_phi, phi);
        for (o, &ia) in self.idx.iter().enumerate() {
            if let Some(s) = orders.iter().find(|s| s.m == o + 1) {
                set_if_free(x, fixed, Some(ia), s.am);
            }
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(
            Target::Envelope,
            Some((1, self.m)),
            Self::ENVELOPE,
        ))
    }
}
