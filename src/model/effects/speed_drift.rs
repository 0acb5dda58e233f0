//! `speed_drift` (beyond Eq. 12): a slow linear speed drift f_r(t) = f_r + drift·t, which
//! adds drift·t²/2 shaft revolutions to θ and to every harmonic (smears high orders most).

use super::{
    Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily, SignatureKind, Target,
};

#[derive(Default)]
pub struct SpeedDrift {
    i_d: usize,
}

impl SpeedDrift {
    /// Extra shaft revolutions drift·t²/2.
    pub const WARP: &'static str = "drift * t^2 / 2";
}

impl Effect for SpeedDrift {
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        vec![("drift", 0.004)]
    }
    fn name(&self) -> &str {
        "speed_drift"
    }
    fn describe(&self) -> String {
        "linear shaft-speed drift f_r(t) = f_r + drift·t (smears high orders)".into()
    }
    fn trial_start(&self, r: &dyn super::TrialRecord, set: &mut super::SetPublic<'_>) {
        if let Some((drift, f_r0)) = r.mesh_line_drift() {
            set("drift", drift);
            // f_r at t = 0 for f_r(t) = f_r + drift t, matching the mean speed
            set("f_r", f_r0);
        }
    }
    fn fault_params(&self) -> Vec<String> {
        vec!["drift".into()]
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![ParamSpec::new("drift", "Hz/s", -10.0, 10.0, 0.0)]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.i_d = p.idx("drift");
    }
    fn warp(&self, x: &[f64], t: &[f64]) -> Option<super::Warp> {
        let d = x[self.i_d];
        let g: Vec<f64> = t.iter().map(|t| 0.5 * t * t).collect();
        Some(super::Warp::one(
            self.i_d,
            g.iter().map(|g| d * g).collect(),
            g,
        ))
    }
    fn add_terms(&self, _b: &Block, _x: &[f64], _st: &mut BlockState) {}
    fn add_jacobian(&self, _b: &Block, _x: &[f64], _st: &BlockState, _jac: &mut JacBlock) {}
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::other(
            SignatureKind::Smear,
            (1, cfg.m as i32),
            "line skirts widening with order",
        )]
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        use crate::model::kernel::part::*;
        let mut p = BatchPart::new(
            3,
            Box::new(|x, c, w| {
                // drift·t²/2 revolutions = D k², D = drift / (2 fs²), 96-bit fixed point
                let (d2, d1, d0) = quad96(x[self.i_d] / (2.0 * c.fs * c.fs));
                w[0] = d2;
                w[1] = d1;
                w[2] = d0;
            }),
        );
        p.wgsl_warp = Some(Box::new(|c| {
            format!("rot += quad96({}, {}, {}, k);", c.u(0), c.u(1), c.u(2))
        }));
        p.cpu_warp = Some(speed_drift_tile);
        Some(p)
    }
    fn description(&self, cfg: &ModelConfig) -> Option<Description> {
        Some(Description::new(self.params(cfg)).term(Target::Warp, None, Self::WARP))
    }
}

crate::cpu_kernel! {
fn speed_drift_tile(w: &[u32], t: &mut crate::model::kernel::tile::Tile) {
    let d = (w[0], w[1], w[2]);
    for i in 0..crate::model::kernel::tile::T {
        t.rot[i] = t.rot[i].wrapping_add(crate::model::kernel::part::quad_phase(d, t.k[i]));
    }
}
}
