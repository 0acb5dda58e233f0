//! `mesh_fm`: frequency modulation of the mesh carriers by shaft rotation,
//! β_m (cos φ − cos θ(t)) in the phase of Eq. 12 (closed form of k_fm ∫ A'' sin(ω_L τ + φ) dτ).

use super::{
    phi_spec, set_if_free, Block, BlockState, Description, Effect, JacBlock, ModelConfig,
    ParamSpec, ParamTable, Relaxed, SignatureFamily, Target, Term,
};

pub struct MeshFm {
    m: usize,
    idx: Vec<usize>,
    i_phi: usize,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl MeshFm {
    /// Phase term of carrier m, β_m (cos φ − cos θ) (Eq. 12).
    pub const PHASE: &'static str = "beta{m} * (cos(phi) - cos(theta))";
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = MeshFm {
            m: cfg.m,
            idx: Vec::new(),
            i_phi: 0,
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
}

impl Effect for MeshFm {
    fn name(&self) -> &str {
        "mesh_fm"
    }
    fn describe(&self) -> String {
        "frequency modulation β_m (cos φ − cos θ) of the mesh harmonics (Bessel sidebands m f_z ± k f_r)".into()
    }
    fn determines_phi(&self) -> bool {
        true
    }
    fn start_sidebands(&self, sb: &super::SidebandStart, set: &mut super::SetPublic<'_>) {
        // β_m = −2 Im(u_m e^{−iφ}) / A_m (Eq. 12's first sidebands)
        set("phi", sb.phi);
        for o in &sb.orders {
            if o.carrier > 0.0 {
                set(&format!("beta{}", o.m), -2.0 * o.im / o.carrier);
            }
        }
    }
    fn screen_axes(&self) -> Vec<super::ScreenAxis> {
        vec![super::ScreenAxis::Circle("phi".into())]
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["beta1".into()]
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
            v.push(ParamSpec::new(&format!("beta{m}"), "rad", -50.0, 50.0, 0.0));
        }
        v.iter_mut().skip(1).for_each(|p| p.wrap = false);
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.kernels.bind(p);
        self.f64.bind(p);
        self.idx = (1..=self.m).map(|m| p.idx(&format!("beta{m}"))).collect();
        self.i_phi = p.idx("phi");
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        self.f64.add_terms(b, x, st)
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        self.f64.add_jacobian(b, x, st, jac)
    }
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        let _ = cfg;
        vec![SignatureFamily::lines(
            (1, self.m as i32),
            (-3, 3),
            "Bessel sidebands m f_z ± k f_r, phase-asymmetric",
        )]
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        // sidebands ±1 and ±2 (J₂(β)/J₀(β) reaches 10 % at β = 0.8): β_m and φ relaxed
        (1..=self.m as u32)
            .flat_map(|m| {
                (-2..=2)
                    .filter(|&n| n != 0)
                    .map(move |n| Term::Line { m, n })
            })
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        let (phi, orders) = r.sidebands(self.m);
        set_if_free(x, fixed, Some(self.i_phi), phi);
        for (o, &ib) in self.idx.iter().enumerate() {
            if let Some(s) = orders.iter().find(|s| s.m == o + 1) {
                set_if_free(x, fixed, Some(ib), s.beta);
            }
        }
    }
    fn batch_part(&self, cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        self.kernels.part(self.name(), self.description(cfg), cfg)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(Target::Phase, Some((1, self.m)), Self::PHASE))
    }
}
