//! `breakage_pulse`: the once-per-revolution breakage disturbance k_km,m p_Km(t) in the mesh
//! envelope of Eq. 12, p_Km = K_m (d_gap/d_ref) b(θ − θ_b) (Eq. 8), with the pulse
//! b(x) = exp(κ_b (cos x − 1)) − e^{−κ_b} I₀(κ_b) of angular width ~1/√κ_b, mean removed
//! (MODEL.md §2). d_gap/d_ref is degenerate with k_km,m and held at 1 here.

use crate::model::shared::{pulse_mean, pulse_value};

use super::{
    k_m_spec, phi_spec, set_if_free, Block, BlockState, Description, Effect, JacBlock, ModelConfig,
    ParamSpec, ParamTable, Relaxed, SignatureFamily, Target, Term,
};
use crate::model::trig;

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
}

impl BreakagePulse {
    /// Envelope term of carrier m, k_km,m K_m b(θ − θ_b) (Eq. 8); `k_m` is read in its
    /// internal representation s = √K_m, so K_m = k_m^2.
    pub const ENVELOPE: &'static str = "k_km{m} * k_m^2 * pulse(theta - theta_b, kappa_b)";
    pub fn new(m: usize) -> Self {
        BreakagePulse {
            m,
            idx: Vec::new(),
            i_s: 0,
            i_tb: 0,
            i_kb: 0,
            kernels: Default::default(),
        }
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
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let (k_m, tb, kb) = (x[self.i_s] * x[self.i_s], x[self.i_tb], x[self.i_kb]);
        let (mean, _) = pulse_mean(kb);
        for i in 0..b.len {
            let pulse = k_m * pulse_value(kb, mean, b.theta[i] - tb);
            for (o, &ik) in self.idx.iter().enumerate() {
                st.env[o][i] += x[ik] * pulse;
            }
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], st: &BlockState, jac: &mut JacBlock) {
        let s = x[self.i_s];
        let (k_m, tb, kb) = (s * s, x[self.i_tb], x[self.i_kb]);
        let (mean, dmean) = pulse_mean(kb);
        for i in 0..b.len {
            let (sx, cx) = trig::sin_cos(b.theta[i] - tb);
            let e = (kb * (cx - 1.0)).exp();
            let bval = e - mean;
            // Σ_m k_km,m cos Φ_m: the pulse's weight in p
            let mut w = 0.0;
            for (o, &ik) in self.idx.iter().enumerate() {
                let c = st.cos_ph[o][i];
                jac.cols[ik][i] += k_m * bval * c;
                w += x[ik] * c;
            }
            jac.cols[self.i_s][i] += w * 2.0 * s * bval;
            let db_dx = -kb * sx * e;
            jac.cols[self.i_tb][i] -= w * k_m * db_dx;
            jac.cols[self.i_kb][i] += w * k_m * ((cx - 1.0) * e - dmean);
            jac.dtheta[i] += w * k_m * db_dx;
        }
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
