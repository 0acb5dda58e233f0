//! Kinematic (geometric) delivered flow of an external gear pump with two identical gears,
//! after Manring & Kasaragadda (2003, "The theoretical flow ripple of an external gear
//! pump", ASME J. Dyn. Sys. Meas. Control 125): with s the signed distance of the sealing
//! contact point from the pitch point along the line of action,
//!
//!   Q(θ) = b ω (r_a² − r_w² − s²),  s = r_b (θ − j 2π/z) ∈ [−p_b/2, p_b/2),
//!
//! j the tooth passage (the contact switches to the next pair at s = ±p_b/2: ideal
//! trapped-volume relief). This is the sum of the two gears' swept-area terms
//! (b ω/2)(r_a² − ρ_i²), ρ_1² + ρ_2² = 2 r_w² + 2 s². Closed forms: mean = D n with
//! D = 2π b (r_a² − r_w² − p_b²/12), peak-to-peak b ω p_b²/4, harmonic k of the tooth
//! frequency b ω p_b²/(π² k²) (the ripple is a periodic parabola in s).
//!
//! Broken tooth (driving gear): the swept-area identity makes the outlet flow depend only on
//! the sealing contact point, not on the tip radius of the tooth at the casing edge, so a
//! shortened tooth changes the kinematic flow only where its shortened profile ends the
//! contact early: for s > s_max' = sqrt(r_a'² − r_b²) − r_w sin α_w the seal jumps to the
//! next pair (s → s − p_b). Below the threshold breakage ([`breakage_thresholds`]) the
//! kinematic flow is unchanged and the tooth acts only through leakage (see `leakage`).

use super::spec::{GearGeometry, PumpSpec};

use std::f64::consts::PI;

/// Precomputed kinematics of one pump (optionally with one broken driving tooth).
#[derive(Debug, Clone, Copy)]
pub struct Kinematics {
    pub geo: GearGeometry,
    pub omega: f64,
    /// Angular tooth pitch 2π/z.
    pub pitch: f64,
    /// Index of the broken driving tooth and its contact limit s_max' (None: healthy).
    pub broken: Option<(usize, f64)>,
}

impl Kinematics {
    pub fn new(spec: &PumpSpec, breakage: f64, broken_tooth: usize) -> Kinematics {
        let geo = spec.geometry();
        let broken = if breakage > 0.0 {
            Some((broken_tooth % geo.z, contact_limit(spec, breakage)))
        } else {
            None
        };
        Kinematics {
            geo,
            omega: spec.omega(),
            pitch: 2.0 * PI / geo.z as f64,
            broken,
        }
    }

    /// Effective sealing-contact position s (m) at shaft angle θ, and whether the broken
    /// tooth's early contact loss left no tooth pair in contact (s beyond the path).
    #[inline]
    pub fn contact(&self, theta: f64) -> (f64, bool) {
        let x = theta / self.pitch;
        let j = (x + 0.5).floor();
        let mut s = self.geo.r_b * (theta - j * self.pitch);
        let mut lost = false;
        if let Some((kb, smax)) = self.broken {
            let tooth = (j as i64).rem_euclid(self.geo.z as i64) as usize;
            if tooth == kb && s > smax {
                s -= self.geo.p_b;
                lost = s < -self.geo.half_path;
            }
        }
        (s, lost)
    }

    /// Delivered kinematic flow, m³/s.
    #[inline]
    pub fn flow(&self, theta: f64) -> f64 {
        let (s, _) = self.contact(theta);
        let g = &self.geo;
        g.b * self.omega * (g.r_a * g.r_a - g.r_w * g.r_w - s * s)
    }
}

/// Tip radius of the broken tooth: r_a − breakage · h_a* m.
pub fn broken_tip_radius(spec: &PumpSpec, breakage: f64) -> f64 {
    spec.geometry().r_a - breakage * spec.gear.addendum_coeff * spec.gear.module
}

/// The last contact position s_max' (m) on the line of action of a driving tooth whose tip
/// radius is reduced by `breakage` (fraction of the addendum); −∞ when the tooth is broken
/// below its base circle (no involute left).
pub fn contact_limit(spec: &PumpSpec, breakage: f64) -> f64 {
    let g = spec.geometry();
    let ra = broken_tip_radius(spec, breakage);
    if ra <= g.r_b {
        return f64::NEG_INFINITY;
    }
    (ra * ra - g.r_b * g.r_b).sqrt() - g.r_w * g.alpha_w.sin()
}

/// Breakage fractions where (1) the broken tooth's contact ends before the ideal switch at
/// s = p_b/2 (the kinematic flow starts to change), (2) the next pair is not yet in contact
/// when it ends (contact loss: locally the contact ratio drops below 1).
pub fn breakage_thresholds(spec: &PumpSpec) -> (f64, f64) {
    let g = spec.geometry();
    let ha = spec.gear.addendum_coeff * spec.gear.module;
    let ra_for = |s: f64| -> f64 {
        let t = s + g.r_w * g.alpha_w.sin();
        (t * t + g.r_b * g.r_b).sqrt()
    };
    let b1 = (g.r_a - ra_for(g.p_b / 2.0)) / ha;
    let b2 = (g.r_a - ra_for(g.p_b - g.half_path)) / ha;
    (b1, b2)
}

/// Instantaneous kinematic flow of the healthy pump at shaft angle θ (rad; θ = 0: a driving
/// tooth's contact at the pitch point), m³/s, at the spec's speed.
pub fn kinematic_flow(spec: &PumpSpec, theta: f64) -> f64 {
    Kinematics::new(spec, 0.0, 0).flow(theta)
}

/// Kinematic flow with one broken driving tooth (`breakage` ∈ [0, 1] of its addendum lost).
pub fn kinematic_flow_broken(
    spec: &PumpSpec,
    theta: f64,
    breakage: f64,
    broken_tooth: usize,
) -> f64 {
    Kinematics::new(spec, breakage, broken_tooth).flow(theta)
}

/// Geometric displacement D = 2π b (r_a² − r_w² − p_b²/12), m³ per revolution.
pub fn displacement(spec: &PumpSpec) -> f64 {
    let g = spec.geometry();
    2.0 * PI * g.b * (g.r_a * g.r_a - g.r_w * g.r_w - g.p_b * g.p_b / 12.0)
}

/// Mean kinematic flow D n, m³/s.
pub fn mean_flow(spec: &PumpSpec) -> f64 {
    displacement(spec) * spec.f_r()
}

/// Peak-to-peak kinematic flow ripple b ω p_b²/4, m³/s.
pub fn ripple_peak_to_peak(spec: &PumpSpec) -> f64 {
    let g = spec.geometry();
    g.b * spec.omega() * g.p_b * g.p_b / 4.0
}

/// Amplitude of the k-th tooth-frequency harmonic (k z f_r) of the kinematic flow,
/// b ω p_b²/(π² k²), m³/s. Its sign: Q = Q̄ + Σ_k (−1)^{k+1} A_k cos(k z θ).
pub fn ripple_harmonic(spec: &PumpSpec, k: usize) -> f64 {
    let g = spec.geometry();
    let kf = k as f64;
    g.b * spec.omega() * g.p_b * g.p_b / (PI * PI * kf * kf)
}

/// The orifice area that puts the (quasi-static) mean outlet pressure at `p_mean` for the
/// healthy pump at `d_gap` = spec value: A = (D n − Q̄_leak(p)) / (C_d sqrt(2 (p − p_t)/ρ)),
/// Q̄_leak the leakage averaged over one tooth pitch at Δp = p − p_in.
pub fn orifice_area_for_pressure(spec: &PumpSpec, p_mean: f64) -> f64 {
    let q = mean_flow(spec)
        - super::leakage::mean_leakage(
            spec,
            p_mean - spec.circuit.inlet_pressure,
            spec.clearance.d_gap,
        );
    let dp = (p_mean - spec.circuit.tank_pressure).max(1.0);
    q / (spec.circuit.orifice_cd * (2.0 * dp / spec.oil.density).sqrt())
}
