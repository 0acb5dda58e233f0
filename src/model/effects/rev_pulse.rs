//! `rev_pulse` (beyond Eq. 12): an additive once-per-revolution pressure pulse
//! a_rp b(θ_rot − θ_rp), b the mean-free von Mises pulse of `breakage_pulse` with width
//! κ_rp. Its lines are a comb at n f_r reaching far above NL.

use super::{
    pulse_mean, set_if_free, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec,
    ParamTable, Relaxed, SignatureFamily, Term,
};
use std::f64::consts::TAU;

#[derive(Default)]
pub struct RevPulse {
    i_a: usize,
    i_t: usize,
    i_k: usize,
}

impl Effect for RevPulse {
    fn name(&self) -> &str {
        "rev_pulse"
    }
    fn describe(&self) -> String {
        "additive once-per-revolution pressure pulse a_rp b(θ − θ_rp) (comb at n f_r)".into()
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![
            ParamSpec::new("a_rp", "Pa", -1e12, 1e12, 0.0),
            ParamSpec::angle("theta_rp"),
            ParamSpec::new("kappa_rp", "1", 1.0, 400.0, 20.0),
        ]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.i_a = p.idx("a_rp");
        self.i_t = p.idx("theta_rp");
        self.i_k = p.idx("kappa_rp");
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let (a, t0, k) = (x[self.i_a], x[self.i_t], x[self.i_k]);
        let (mean, _) = pulse_mean(k);
        for i in 0..b.len {
            let arg = TAU * b.rot_cyc[i] - t0;
            st.y[i] += a * ((k * (arg.cos() - 1.0)).exp() - mean);
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        let (a, t0, k) = (x[self.i_a], x[self.i_t], x[self.i_k]);
        let (mean, dmean) = pulse_mean(k);
        for i in 0..b.len {
            let (s, c) = (TAU * b.rot_cyc[i] - t0).sin_cos();
            let e = (k * (c - 1.0)).exp();
            let db_dx = -k * s * e;
            jac.cols[self.i_a][i] += e - mean;
            jac.cols[self.i_t][i] -= a * db_dx;
            jac.cols[self.i_k][i] += a * ((c - 1.0) * e - dmean);
            jac.drot[i] += a * db_dx;
        }
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::lines(
            (0, 0),
            (1, 200),
            "comb of rotational orders n f_r far above NL",
        )]
    }
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        vec![Term::Pulse {
            i_theta: self.i_t,
            i_kappa: self.i_k,
        }]
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        let t = Term::Pulse {
            i_theta: self.i_t,
            i_kappa: self.i_k,
        };
        if let Some(a) = r.single(&t) {
            set_if_free(x, fixed, Some(self.i_a), a);
        }
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::batch::BatchPart<'_>> {
        use crate::batch::part::*;
        let mut p = BatchPart::new(
            5,
            Box::new(|x, _c, w| {
                let (a, t0, k) = (x[self.i_a], x[self.i_t], x[self.i_k]);
                w[0] = f32w(a);
                w[1] = f32w(k);
                w[2] = f32w(t0.cos());
                w[3] = f32w(t0.sin());
                w[4] = f32w(pulse_mean(k).0);
            }),
        );
        p.wgsl_sample = Some(Box::new(|c| {
            format!(
                "add += {} * (exp({} * (c1 * {} + s1 * {} - 1.0)) - {});",
                c.f(0),
                c.f(1),
                c.f(2),
                c.f(3),
                c.f(4)
            )
        }));
        p.cpu_sample = Some(rev_pulse_tile);
        Some(p)
    }
}

crate::cpu_kernel! {
fn rev_pulse_tile(w: &[u32], t: &mut crate::batch::cpu::Tile) {
    let f = |i: usize| f32::from_bits(w[i]);
    let (a, k, ct, st, mean) = (f(0), f(1), f(2), f(3), f(4));
    for i in 0..crate::batch::cpu::T {
        t.add[i] += a * (crate::batch::cpu::exp_neg(k * (t.c1[i] * ct + t.s1[i] * st - 1.0)) - mean);
    }
}
}
