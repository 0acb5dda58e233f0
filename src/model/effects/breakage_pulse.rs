//! `breakage_pulse`: the once-per-revolution breakage disturbance k_km,m p_Km(t) in the mesh
//! envelope of Eq. 12, p_Km = K_m (d_gap/d_ref) b(θ − θ_b) (Eq. 8), with the pulse
//! b(x) = exp(κ_b (cos x − 1)) − e^{−κ_b} I₀(κ_b) of angular width ~1/√κ_b, mean removed
//! (MODEL.md §2). d_gap/d_ref is degenerate with k_km,m and held at 1 here.

use super::{
    k_m_spec, phi_spec, set_if_free, Block, BlockState, Description, Effect, JacBlock, ModelConfig,
    ParamSpec, ParamTable, Relaxed, SignatureFamily, Target, Term,
};

/// Smallest √K_m a relaxed read-back leaves, Hz.
const S_FLOOR: f64 = 1e-3;

pub struct BreakagePulse {
    m: usize,
    idx: Vec<usize>,
    i_s: usize,
    i_tb: usize,
    i_kb: usize,
    /// Its batch kernels, generated from its description.
    kernels: super::GeneratedKernels,
    /// Its f64 value and Jacobian, generated from its description.
    f64: super::GeneratedF64,
}

impl BreakagePulse {
    /// Envelope term of carrier m, k_km,m K_m b(θ − θ_b) (Eq. 8); `k_m` is read in its
    /// internal representation s = √K_m, so K_m = k_m^2.
    pub const ENVELOPE: &'static str = "k_km{m} * k_m^2 * pulse(theta - theta_b, kappa_b)";
    pub fn new(cfg: &ModelConfig) -> Self {
        let mut e = BreakagePulse {
            m: cfg.m,
            idx: Vec::new(),
            i_s: 0,
            i_tb: 0,
            i_kb: 0,
            kernels: Default::default(),
            f64: Default::default(),
        };
        e.f64 = super::GeneratedF64::of(e.description(cfg), cfg);
        e
    }
}

impl Effect for BreakagePulse {
    fn name(&self) -> &str {
        "breakage_pulse"
    }
    fn describe(&self) -> String {
        "once-per-revolution breakage pulse k_km,m K_m b(θ − θ_b) on the mesh envelopes".into()
    }
    fn phi_only_relative(&self) -> bool {
        true
    }
    fn screen_axes(&self) -> Vec<super::ScreenAxis> {
        // Eq. 8's b(θ − θ_b): no spectrum gives θ_b, κ_b or the sign of k_km,m
        vec![super::ScreenAxis::Pulse {
            theta: "theta_b".into(),
            kappa: "kappa_b".into(),
            amps: (1..=self.m).map(|m| format!("k_km{m}")).collect(),
        }]
    }
    fn trial_start(&self, r: &dyn super::TrialRecord, set: &mut super::SetPublic<'_>) {
        // the pulse in the carriers' envelopes: k_km,m K_m b(θ − θ_b), so k_km,m is the
        // projection over the current K_m (1 without one)
        if let Some((ang, kappa, proj)) = r.carrier_pulse() {
            set("theta_b", ang);
            set("kappa_b", kappa);
            let k_m = r.current("k_m").filter(|v| *v > 0.0).unwrap_or(1.0);
            for (m, p) in proj {
                set(&format!("k_km{m}"), p / k_m);
            }
        }
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["k_km1".into(), "theta_b".into(), "kappa_b".into()]
    }
    fn pulse(&self) -> Option<(&'static str, &'static str)> {
        Some(("theta_b", "kappa_b"))
    }
    fn stage(&self) -> u8 {
        2
    }
    fn needs_mesh(&self) -> bool {
        true
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut k_m = k_m_spec();
        k_m.default = 1.0; // 1 Hz² when held (pulse without shift): k_km,m then in Pa
        let mut v = vec![
            phi_spec(),
            k_m,
            ParamSpec::angle("theta_b"),
            ParamSpec::new("kappa_b", "1", 1.0, 400.0, 8.0),
        ];
        for m in 1..=self.m {
            v.push(ParamSpec::new(
                &format!("k_km{m}"),
                "Pa/Hz^2",
                -1e15,
                1e15,
                0.0,
            ));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = (1..=self.m).map(|m| p.idx(&format!("k_km{m}"))).collect();
        self.i_s = p.idx("k_m");
        self.i_tb = p.idx("theta_b");
        self.i_kb = p.idx("kappa_b");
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
            (-40, 40),
            "dense comb m f_z ± k f_r, slowly decaying in k",
        )]
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        (1..=self.m as u32)
            .map(|m| Term::PulseLine {
                m,
                i_theta: self.i_tb,
                i_kappa: self.i_kb,
            })
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        // k_km,m K_m b cos(Φ + ζ_m) = b (c cos Φ + d sin Φ): k_km,m K_m = c cos ζ − d sin ζ
        // K_m read back as 0 (the shift unresolved on the search's window) would leave
        // k_km,m = 0, where the pulse angle and width have no gradient for LM: the shift
        // starts at a floor instead (1e-3 Hz moves a line 0.006 cycles per second per order).
        if x[self.i_s] < S_FLOOR && !fixed[self.i_s] {
            x[self.i_s] = S_FLOOR;
        }
        let k_m = x[self.i_s] * x[self.i_s];
        if k_m <= 0.0 {
            return;
        }
        for (o, &ik) in self.idx.iter().enumerate() {
            let m = o as u32 + 1;
            let (Some((c, d)), Some((_, zeta))) = (
                r.pair(&Term::PulseLine {
                    m,
                    i_theta: self.i_tb,
                    i_kappa: self.i_kb,
                }),
                r.line(&Term::Line { m, n: 0 }),
            ) else {
                continue;
            };
            set_if_free(x, fixed, Some(ik), (c * zeta.cos() - d * zeta.sin()) / k_m);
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
