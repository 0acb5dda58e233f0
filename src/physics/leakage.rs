//! Internal leakage from the outlet to the inlet (the physics of Eqs. 2, 3, 5).
//!
//! * Sealing arc, per gear: the teeth whose tip lands lie under the casing bore form seals in
//!   series. Each tooth k is a tip gap (Eq. 2: b h³/(12 μ l_t) conductance, Couette b ω r_a h/2)
//!   in parallel with its two end faces (Eq. 5 without K_m: b_f d_gap³/(12 μ l_f), Couette
//!   b_f ω r_m d_gap/2 each), b_f the tooth height, l_f the tooth thickness at r_m. The fluxes
//!   are tooth-frame fluxes (Eq. 2 sign: Couette adds to leakage). Quasi-static inter-tooth
//!   spaces give one flux through the chain: Q = (Δp + Σ R_k C_k)/Σ R_k, R_k = f_k/G_k with
//!   f_k ∈ [0, 1] the overlap of the tip land with the bore (teeth enter and leave smoothly,
//!   so the number of sealing teeth alternates continuously at the tooth frequency).
//!   Because the kinematic flow uses r_a, the film between r_a and the bore r_c that the
//!   moving tooth spaces carry, b ω (r_c² − r_a²)/2 per gear, is credited here.
//! * Radial end-face path (Eq. 3): n_faces · w d_gap³ Δp/(12 μ L) from the high-pressure land
//!   to the drained shaft bore. Pure Poiseuille: the d_gap³ law.
//! * Broken tooth (driving gear): tip gap h + Δh, Δh = breakage · h_a* m, tip radius r_a − Δh,
//!   tip land = tooth thickness there, end-face width r_a − Δh − r_f. Its Couette flux
//!   b ω (r_a − Δh)(h + Δh)/2 is this model's version of Eq. 3's Q_br = b_f ω K_m d_gap/2.
//!
//! The leakage is affine in Δp at every angle: Q_leak = a(θ) Δp + c(θ).

use super::spec::{GearGeometry, PumpSpec};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy)]
struct Tooth {
    /// 1/G: resistance per unit overlap fraction, Pa s/m³.
    r: f64,
    /// Couette flux, m³/s.
    c: f64,
    /// Angular half-width of the tip land, rad.
    half: f64,
}

/// Affine leakage coefficients at one angle: Q_leak = (a_series + a_radial) Δp + c_series.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LeakCoeffs {
    /// Sealing-arc conductance (both gears), m³/(s Pa).
    pub a_series: f64,
    /// Sealing-arc offset (Couette − carried film, both gears), m³/s.
    pub c_series: f64,
    /// Eq. 3 radial end-face conductance, m³/(s Pa).
    pub a_radial: f64,
}

impl LeakCoeffs {
    #[inline]
    pub fn total(&self, dp: f64) -> f64 {
        (self.a_series + self.a_radial) * dp + self.c_series
    }
}

/// Precomputed leakage model for one pump state.
#[derive(Debug, Clone)]
pub struct LeakageModel {
    z: usize,
    pitch: f64,
    seal_start: f64,
    seal_end: f64,
    healthy: Tooth,
    broken: Option<(usize, Tooth)>,
    carry: f64,
    a_radial: f64,
}

fn tooth(geo: &GearGeometry, mu: f64, omega: f64, d: f64, h: f64, r_tip: f64) -> Tooth {
    let l_t = geo.tooth_thickness_at(r_tip).max(1e-6);
    let b_f = (r_tip - geo.r_f).max(0.0);
    let g = geo.b * h.powi(3) / (12.0 * mu * l_t)
        + 2.0 * b_f * d.powi(3) / (12.0 * mu * geo.flank_land);
    let c = geo.b * omega * r_tip * h / 2.0 + 2.0 * b_f * omega * geo.r_m * d / 2.0;
    Tooth {
        r: 1.0 / g,
        c,
        half: l_t / (2.0 * r_tip),
    }
}

impl LeakageModel {
    pub fn new(spec: &PumpSpec, d_gap: f64, breakage: f64, broken_tooth: usize) -> LeakageModel {
        let geo = spec.geometry();
        let mu = spec.oil.viscosity;
        let omega = spec.omega();
        let h = spec.clearance.tip;
        let healthy = tooth(&geo, mu, omega, d_gap, h, geo.r_a);
        let broken = if breakage > 0.0 {
            let dh = breakage * spec.gear.addendum_coeff * spec.gear.module;
            Some((
                broken_tooth % geo.z,
                tooth(&geo, mu, omega, d_gap, h + dh, geo.r_a - dh),
            ))
        } else {
            None
        };
        let c = &spec.clearance;
        LeakageModel {
            z: geo.z,
            pitch: 2.0 * PI / geo.z as f64,
            seal_start: spec.casing.seal_start_deg.to_radians(),
            seal_end: spec.casing.seal_end_deg.to_radians(),
            healthy,
            broken,
            carry: geo.b * omega * (geo.r_c * geo.r_c - geo.r_a * geo.r_a) / 2.0,
            a_radial: c.side_faces as f64 * c.side_path_width * d_gap.powi(3)
                / (12.0 * mu * c.side_path_length),
        }
    }

    /// One gear's chain: (1/ΣR, ΣRC/ΣR). `offset`: angle of tooth 0 behind the driving tooth 0.
    #[inline]
    fn chain(&self, theta: f64, offset: f64, with_broken: bool) -> (f64, f64) {
        let two_pi = 2.0 * PI;
        let psi0 = (theta - offset).rem_euclid(two_pi);
        let mut sr = 0.0;
        let mut src = 0.0;
        for k in 0..self.z {
            let mut psi = psi0 - k as f64 * self.pitch;
            if psi < 0.0 {
                psi += two_pi;
            }
            let t = match self.broken {
                Some((kb, ref tb)) if with_broken && kb == k => tb,
                _ => &self.healthy,
            };
            let lo = (psi - t.half).max(self.seal_start);
            let hi = (psi + t.half).min(self.seal_end);
            if hi > lo {
                let f = (hi - lo) / (2.0 * t.half);
                let r = f * t.r;
                sr += r;
                src += r * t.c;
            }
        }
        (1.0 / sr, src / sr)
    }

    /// Leakage coefficients at shaft angle θ (driving tooth k at the pitch point at θ = k 2π/z;
    /// the driven gear's teeth are half a pitch behind).
    #[inline]
    pub fn eval(&self, theta: f64) -> LeakCoeffs {
        let (a1, c1) = self.chain(theta, 0.0, true);
        let (a2, c2) = self.chain(theta, 0.5 * self.pitch, false);
        LeakCoeffs {
            a_series: a1 + a2,
            c_series: c1 + c2 - 2.0 * self.carry,
            a_radial: self.a_radial,
        }
    }
}

/// Healthy leakage averaged over one tooth pitch (2000 points, midpoint rule), m³/s.
pub fn mean_leakage(spec: &PumpSpec, dp: f64, d_gap: f64) -> f64 {
    let m = LeakageModel::new(spec, d_gap, 0.0, 0);
    let n = 2000;
    let pitch = 2.0 * PI / spec.gear.teeth as f64;
    (0..n)
        .map(|i| m.eval((i as f64 + 0.5) / n as f64 * pitch).total(dp))
        .sum::<f64>()
        / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn affine_in_dp_and_periodic_in_pitch() {
        let s = PumpSpec::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/data/pumps/cbw10.toml"
        ))
        .unwrap();
        let m = LeakageModel::new(&s, 25e-6, 0.0, 0);
        let pitch = 2.0 * PI / s.gear.teeth as f64;
        for i in 0..50 {
            let th = 0.37 + i as f64 * 0.011;
            let c = m.eval(th);
            let q = |dp: f64| c.total(dp);
            assert!(((q(2e5) + q(6e5)) / 2.0 - q(4e5)).abs() < 1e-18);
            let c2 = m.eval(th + 3.0 * pitch);
            assert!((c2.total(5e5) - c.total(5e5)).abs() < 1e-15);
        }
        // a broken tooth adds leakage somewhere in the revolution
        let mb = LeakageModel::new(&s, 25e-6, 0.3, 2);
        let mx = (0..1000)
            .map(|i| {
                mb.eval(i as f64 * 2.0 * PI / 1000.0).total(5e5)
                    - m.eval(i as f64 * 2.0 * PI / 1000.0).total(5e5)
            })
            .fold(0.0, f64::max);
        assert!(mx > 0.0);
    }
}
