//! `line_family` (beyond Eq. 12): a user-defined family of lines whose frequencies are a
//! linear formula in f_r and f_z (MODEL.md §3, "a user-defined line family"), one free
//! amplitude and phase per member: Σ_j A_j cos(2π c_j·rev + ψ_j), rev the shaft revolutions
//! (θ_rot / 2π, with any speed drift) and c_j the member's frequency in units of f_r.
//! Parameters `{name}_a{j}`, `{name}_p{j}`, j = 1..N. The formula is parsed by
//! `model::spec` (model files, `[[family]]`).

use std::f64::consts::{PI, TAU};

use super::{
    order_cycles, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily,
};

/// One member of a family: its index values (in the order of the family's index names) and
/// its frequency in units of f_r.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyMember {
    pub indices: Vec<i64>,
    pub order: f64,
}

pub struct LineFamily {
    name: String,
    formula: String,
    members: Vec<FamilyMember>,
    /// (amplitude index, phase index) per member.
    idx: Vec<(usize, usize)>,
}

impl LineFamily {
    /// A family of members (orders in units of f_r, > 0, distinct). `formula` is kept for
    /// descriptions only.
    pub fn new(name: &str, formula: &str, members: Vec<FamilyMember>) -> Self {
        LineFamily {
            name: name.to_string(),
            formula: formula.to_string(),
            members,
            idx: Vec::new(),
        }
    }
    pub fn members(&self) -> &[FamilyMember] {
        &self.members
    }
    pub fn formula(&self) -> &str {
        &self.formula
    }
}

impl Effect for LineFamily {
    fn name(&self) -> &str {
        &self.name
    }
    fn describe(&self) -> String {
        let orders: Vec<String> = self
            .members
            .iter()
            .map(|m| format!("{:.4}", m.order))
            .collect();
        format!(
            "custom line family {} at {} (orders of f_r: {})",
            self.name,
            self.formula,
            orders.join(", ")
        )
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut v = Vec::new();
        for j in 1..=self.members.len() {
            v.push(ParamSpec::new(
                &format!("{}_a{j}", self.name),
                "Pa",
                -1e12,
                1e12,
                0.0,
            ));
            v.push(ParamSpec::angle(&format!("{}_p{j}", self.name)));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.idx = (1..=self.members.len())
            .map(|j| {
                (
                    p.idx(&format!("{}_a{j}", self.name)),
                    p.idx(&format!("{}_p{j}", self.name)),
                )
            })
            .collect();
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        for (mem, &(ia, ip)) in self.members.iter().zip(&self.idx) {
            let (a, psi) = (x[ia], x[ip]);
            for i in 0..b.len {
                // c_j·rev reduced in cycles from the whole and fractional revolutions (exact
                // for non-integer c_j over long records).
                let c = order_cycles(mem.order, b.rot_int[i], b.rot_cyc[i]);
                st.y[i] += a * (TAU * c + psi).cos();
            }
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        for (mem, &(ia, ip)) in self.members.iter().zip(&self.idx) {
            let (a, psi) = (x[ia], x[ip]);
            for i in 0..b.len {
                let c = order_cycles(mem.order, b.rot_int[i], b.rot_cyc[i]);
                let (s, co) = (TAU * c + psi).sin_cos();
                jac.cols[ia][i] += co;
                jac.cols[ip][i] -= a * s;
                jac.drot[i] -= a * s * mem.order;
            }
        }
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        // SignatureFamily only spans integer orders: the family is described by the range
        // of its orders of f_r (m = 0); the exact orders are in the note.
        let lo = self
            .members
            .iter()
            .map(|m| m.order)
            .fold(f64::INFINITY, f64::min);
        let hi = self.members.iter().map(|m| m.order).fold(0.0, f64::max);
        let orders: Vec<String> = self
            .members
            .iter()
            .map(|m| format!("{:.4}", m.order))
            .collect();
        vec![SignatureFamily::lines(
            (0, 0),
            (lo.floor().max(0.0) as i32, hi.ceil() as i32),
            &format!(
                "custom family {} = {}: orders of f_r {}",
                self.name,
                self.formula,
                orders.join(", ")
            ),
        )]
    }
    fn canonicalize_orders(&self, _p: &ParamTable, x: &mut [f64]) {
        for &(ia, ip) in &self.idx {
            if x[ia] < 0.0 {
                x[ia] = -x[ia];
                x[ip] += PI;
            }
        }
    }
}
