//! `line_family` (beyond Eq. 12): a user-defined family of lines whose frequencies are a
//! linear formula in f_r and f_z (MODEL.md §3, "a user-defined line family"), one free
//! amplitude and phase per member: Σ_j A_j cos(2π c_j·rev + ψ_j), rev the shaft revolutions
//! (θ_rot / 2π, with any speed drift) and c_j the member's frequency in units of f_r.
//! Parameters `{name}_a{j}`, `{name}_p{j}`, j = 1..N. The formula is parsed by
//! `model::spec` (model files, `[[family]]`).

use std::f64::consts::{PI, TAU};

use super::{
    order_cycles, set_pair, Block, BlockState, Effect, JacBlock, ModelConfig, ParamSpec,
    ParamTable, Relaxed, SignatureFamily, Term,
};
use crate::model::trig;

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
    /// f_r, and speed_drift's `drift` when the model has it (batch packing).
    i_fr: usize,
    i_drift: Option<usize>,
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
            i_fr: 0,
            i_drift: None,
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
        self.i_fr = p.idx("f_r");
        // Only `speed_drift` declares `drift`; its warp drift·t²/2 is the only one there is.
        self.i_drift = p.index("drift");
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        for (mem, &(ia, ip)) in self.members.iter().zip(&self.idx) {
            let (a, psi) = (x[ia], x[ip]);
            for i in 0..b.len {
                // c_j·rev reduced in cycles from the whole and fractional revolutions (exact
                // for non-integer c_j over long records).
                let c = order_cycles(mem.order, b.rot_int[i], b.rot_cyc[i]);
                st.y[i] += a * trig::cos(TAU * c + psi);
            }
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        for (mem, &(ia, ip)) in self.members.iter().zip(&self.idx) {
            let (a, psi) = (x[ia], x[ip]);
            for i in 0..b.len {
                let c = order_cycles(mem.order, b.rot_int[i], b.rot_cyc[i]);
                let (s, co) = trig::sin_cos(TAU * c + psi);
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
    /// Per member its own 64-bit phase increment inc64(c_j f_r / fs) (host f64), so that
    /// c_j·rev stays exact for non-integer c_j over long records (a reduced u32 shaft phase
    /// cannot be multiplied by 16/3); with speed_drift also its own 96-bit quadratic
    /// coefficient c_j·drift/(2 fs²), which applies the warp exactly to any order. ψ_j is
    /// folded into the phase as 2^-32 cycles. Words per member: hi, lo, ψ, A [, d2, d1, d0].
    fn relaxed_terms(&self, _cfg: &ModelConfig, _p: &ParamTable) -> Vec<Term> {
        self.members
            .iter()
            .map(|mem| Term::Order { c: mem.order })
            .collect()
    }
    fn from_relaxed(&self, r: &Relaxed, x: &mut [f64], fixed: &[bool]) {
        for (mem, &(ia, ip)) in self.members.iter().zip(&self.idx) {
            if let Some((a, psi)) = r.line(&Term::Order { c: mem.order }) {
                set_pair(x, fixed, (ia, a), (ip, psi));
            }
        }
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        use crate::model::kernel::part::*;
        let wpm = if self.i_drift.is_some() { 7 } else { 4 };
        let n = self.members.len();
        let mut p = BatchPart::new(
            wpm * n,
            Box::new(move |x, c, w| {
                let f_r = x[self.i_fr];
                let d = self.i_drift.map(|i| x[i] / (2.0 * c.fs * c.fs));
                for (j, (mem, &(ia, ip))) in self.members.iter().zip(&self.idx).enumerate() {
                    let w = &mut w[wpm * j..wpm * (j + 1)];
                    let (hi, lo) = inc64(mem.order * f_r / c.fs);
                    w[0] = hi;
                    w[1] = lo;
                    w[2] = cycles_u32(x[ip] / TAU);
                    w[3] = f32w(x[ia]);
                    if let Some(d) = d {
                        let (d2, d1, d0) = quad96(mem.order * d);
                        w[4] = d2;
                        w[5] = d1;
                        w[6] = d0;
                    }
                }
            }),
        );
        p.wgsl_sample = Some(Box::new(move |c| {
            let mut s = String::new();
            for j in 0..n {
                let u = |i: usize| c.u(wpm * j + i);
                let quad = if wpm == 7 {
                    format!(" + quad96({}, {}, {}, k)", u(4), u(5), u(6))
                } else {
                    String::new()
                };
                s += &format!(
                    "add += {} * cos(u2rad(phase64({}, {}, k){quad} + {}));\n",
                    c.f(wpm * j + 3),
                    u(0),
                    u(1),
                    u(2)
                );
            }
            s
        }));
        p.cpu_sample = Some(if wpm == 7 {
            family_drift_tile
        } else {
            family_tile
        });
        Some(p)
    }
}

/// frac(c)·2^32 (wrapped, rounded).
fn cycles_u32(c: f64) -> u32 {
    (c.rem_euclid(1.0) * 4294967296.0).round() as u64 as u32
}

/// Σ_j A_j cos(2π (phase64_j(k) [+ quad_j(k)] + ψ_j)) into `add`, W words per member.
#[inline(always)]
fn family_members<const W: usize>(w: &[u32], t: &mut crate::model::kernel::tile::Tile) {
    use crate::model::kernel::part::{phase64, quad_phase};
    use crate::model::kernel::tile::{cos_u32, T};
    for m in w.chunks_exact(W) {
        let (hi, lo, psi) = (m[0], m[1], m[2]);
        let a = f32::from_bits(m[3]);
        for i in 0..T {
            let k = t.k[i];
            let mut ph = phase64(hi, lo, k).wrapping_add(psi);
            if W == 7 {
                ph = ph.wrapping_add(quad_phase((m[4], m[5], m[6]), k));
            }
            t.add[i] = a.mul_add(cos_u32(ph), t.add[i]);
        }
    }
}

crate::cpu_kernel! {
fn family_tile(w: &[u32], t: &mut crate::model::kernel::tile::Tile) {
    family_members::<4>(w, t)
}
}

crate::cpu_kernel! {
fn family_drift_tile(w: &[u32], t: &mut crate::model::kernel::tile::Tile) {
    family_members::<7>(w, t)
}
}
