//! `speed_profile` (beyond Eq. 12): a shaft speed that varies smoothly over the record (a
//! run-up, a slow-down, a cyclic load), f_r(t) = f_r + Σ_j a_j h_j(t) with h_j the
//! piecewise-linear hats on K + 1 knots t_j = j·T/K (j = 0..K, T the span), j = 1..K: the
//! speed is continuous and linear between knots, f_r is the speed at t = 0 (no hat there,
//! so f_r and the a_j are not degenerate). Its warp ∫₀ᵗ (f_r(τ) − f_r) dτ = Σ_j a_j H_j(t)
//! is quadratic on each segment: the f64 reference adds it to the revolutions exactly as
//! `speed_drift`'s, and the batch path packs each segment's quadratic (and one segment past
//! the span) as fixed-point phase words: its first sample, constant cycles (2^-32), the
//! 64-bit coefficient of the sample offset u and the 96-bit one of u² ([`crate::model::fixed`]),
//! so every sample's phase is exact to a few 2^-32 cycles however long the record.
//!
//! Parameters: `sp_span` (s) and `sp_knots` (K) place the knots; both are held (the fit sets
//! them from the record: fit/start.rs `profile_start`, which chooses K from the ridge track
//! by BIC). `sp1`..`sp24` (Hz) are the speed deviations at the knots; those above K are held
//! at 0. Beyond the span the speed stays at its last knot's.

use super::{
    Block, BlockState, Description, Effect, JacBlock, ModelConfig, ParamSpec, ParamTable,
    SignatureFamily, SignatureKind, Warp,
};

/// Most segments (knot parameters) a profile has.
pub const KNOTS_MAX: usize = 24;
/// Batch words per segment: first sample, constant cycles, t increment (2), t² (3).
const SEG_WORDS: usize = 7;

#[derive(Default)]
pub struct SpeedProfile {
    i_span: usize,
    i_k: usize,
    i_a: Vec<usize>,
}

/// Knots of a profile: span T (s) and segment count K from the parameter vector; None when
/// the span is not set (0: the warp is then zero).
pub fn knots(span: f64, k: f64) -> Option<(f64, usize)> {
    let k = (k.round() as i64).clamp(1, KNOTS_MAX as i64) as usize;
    (span > 0.0 && span.is_finite()).then_some((span, k))
}

/// ∫₀ᵗ h_j (revolutions per Hz of a_j) for hat j ∈ 1..=K of width h = T/K.
#[inline]
pub fn hat_integral(j: usize, kk: usize, h: f64, t: f64) -> f64 {
    let tj = j as f64 * h;
    let a = t - (tj - h);
    if a <= 0.0 {
        return 0.0;
    }
    if t <= tj {
        return a * a / (2.0 * h);
    }
    let b = t - tj;
    if j == kk {
        // the last hat holds its value beyond the span
        return 0.5 * h + b;
    }
    if b >= h {
        return h;
    }
    0.5 * h + b - b * b / (2.0 * h)
}

/// The hat h_j(t) itself (the speed's shape), for the start's least squares.
#[inline]
pub fn hat(j: usize, kk: usize, h: f64, t: f64) -> f64 {
    let u = t / h - j as f64;
    if j == kk && u >= 0.0 {
        return 1.0;
    }
    (1.0 - u.abs()).max(0.0)
}

impl SpeedProfile {
    /// The parameters the fit places from the record (the knots' span and count), not
    /// fitted: a refit on another stretch places them again.
    pub const PLACED: [&'static str; 2] = ["sp_span", "sp_knots"];
    fn knots_of(&self, x: &[f64]) -> Option<(f64, usize)> {
        knots(x[self.i_span], x[self.i_k])
    }
}

impl Effect for SpeedProfile {
    fn name(&self) -> &str {
        "speed_profile"
    }
    fn describe(&self) -> String {
        "smooth shaft-speed profile f_r(t) = f_r + Σ a_j h_j(t) on knots over the record (run-up, slow-down, fluctuation)".into()
    }
    fn test_values(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("sp_span", 0.5),
            ("sp_knots", 4.0),
            ("sp1", 0.05),
            ("sp2", 0.12),
            ("sp3", -0.04),
            ("sp4", 0.08),
        ]
    }
    fn fault_params(&self) -> Vec<String> {
        Vec::new()
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        let mut span = ParamSpec::new("sp_span", "s", 0.0, 1e7, 0.0);
        span.fixed = true;
        let mut k = ParamSpec::new("sp_knots", "1", 1.0, KNOTS_MAX as f64, 8.0);
        k.fixed = true;
        let mut v = vec![span, k];
        for j in 1..=KNOTS_MAX {
            v.push(ParamSpec::new(&format!("sp{j}"), "Hz", -1e4, 1e4, 0.0));
        }
        v
    }
    fn bind(&mut self, p: &ParamTable) {
        self.i_span = p.idx("sp_span");
        self.i_k = p.idx("sp_knots");
        self.i_a = (1..=KNOTS_MAX).map(|j| p.idx(&format!("sp{j}"))).collect();
    }
    fn is_speed_profile(&self) -> bool {
        true
    }
    fn holds_on_window(&self, x: &[f64], t_window: f64) -> Vec<usize> {
        // A knot past the window's end is seen only through the rising half of its hat
        // (or not at all): held at its start (the ridge track over the whole record) until
        // a window reaches it, so the short first windows do not throw it about.
        let Some((span, kk)) = self.knots_of(x) else {
            return Vec::new();
        };
        let h = span / kk as f64;
        (1..=kk)
            .filter(|&j| j as f64 * h > t_window * (1.0 + 1e-9))
            .map(|j| self.i_a[j - 1])
            .collect()
    }
    fn warp(&self, x: &[f64], t: &[f64]) -> Option<Warp> {
        let (span, kk) = self.knots_of(x)?;
        let h = span / kk as f64;
        let mut rev = vec![0.0; t.len()];
        let mut grads = Vec::with_capacity(kk);
        for j in 1..=kk {
            let g: Vec<f64> = t.iter().map(|&t| hat_integral(j, kk, h, t)).collect();
            let a = x[self.i_a[j - 1]];
            if a != 0.0 {
                rev.iter_mut().zip(&g).for_each(|(r, g)| *r += a * g);
            }
            grads.push((self.i_a[j - 1], g));
        }
        Some(Warp { rev, grads })
    }
    fn add_terms(&self, _b: &Block, _x: &[f64], _st: &mut BlockState) {}
    fn add_jacobian(&self, _b: &Block, _x: &[f64], _st: &BlockState, _jac: &mut JacBlock) {}
    fn signature(&self, cfg: &ModelConfig) -> Vec<SignatureFamily> {
        vec![SignatureFamily::other(
            SignatureKind::Smear,
            (1, cfg.m as i32),
            "line skirts widening with order (a speed that varies)",
        )]
    }
    fn batch_part(&self, _cfg: &ModelConfig) -> Option<crate::model::kernel::part::BatchPart<'_>> {
        use crate::model::kernel::part::*;
        let mut p = BatchPart::new(
            1 + SEG_WORDS * (KNOTS_MAX + 1),
            Box::new(|x, c, w| {
                w.iter_mut().for_each(|v| *v = 0);
                let Some((span, kk)) = self.knots_of(x) else {
                    // no span: one segment of zero warp
                    w[0] = 1;
                    return;
                };
                // K segments on the span and one past it (the speed held at its last knot)
                w[0] = kk as u32 + 1;
                let h = span / kk as f64;
                // speed deviation at knot j (0 at t = 0)
                let dv = |j: usize| if j == 0 { 0.0 } else { x[self.i_a[j - 1]] };
                // the warp at the segment's knot t_s = s·h (exact sum of the earlier ones)
                let mut w_knot = 0.0;
                for s in 0..=kk {
                    let t_s = s as f64 * h;
                    // the segment's first sample and how far past its knot that sample is
                    let k_s = if s == 0 { 0.0 } else { (t_s * c.fs).ceil() };
                    let u0 = k_s / c.fs - t_s;
                    // on the segment f(t) − f_r = v_s + g_s (t − t_s)
                    let (v_s, g_s) = if s == kk {
                        (dv(kk), 0.0)
                    } else {
                        (dv(s), (dv(s + 1) - dv(s)) / h)
                    };
                    // in the local sample offset u (τ = u0 + u/f_s): c0 + c1 u + c2 u²
                    let c0 = w_knot + v_s * u0 + 0.5 * g_s * u0 * u0;
                    let c1 = (v_s + g_s * u0) / c.fs;
                    let c2 = 0.5 * g_s / (c.fs * c.fs);
                    let ws = &mut w[1 + SEG_WORDS * s..1 + SEG_WORDS * (s + 1)];
                    ws[0] = k_s.min(u32::MAX as f64) as u32;
                    ws[1] = (c0.rem_euclid(1.0) * 4294967296.0).round() as u64 as u32;
                    let (hi, lo) = inc64(c1);
                    ws[2] = hi;
                    ws[3] = lo;
                    let (d2, d1, d0) = quad96(c2);
                    ws[4..7].copy_from_slice(&[d2, d1, d0]);
                    w_knot += v_s * h + 0.5 * g_s * h * h;
                }
            }),
        );
        p.wgsl_warp = Some(Box::new(|c| {
            let b = c.base;
            format!(
                "{{ // speed profile: the segment of sample k, its quadratic warp
    let nseg = pu{b};
    var s = 0u;
    for (var j = 1u; j < nseg; j = j + 1u) {{
        if (k >= cand[cb + {b}u + 1u + {SEG_WORDS}u * j]) {{ s = j; }}
    }}
    let o = cb + {b}u + 1u + {SEG_WORDS}u * s;
    let u = k - cand[o];
    rot += cand[o + 1u] + phase64(cand[o + 2u], cand[o + 3u], u) + quad96(cand[o + 4u], cand[o + 5u], cand[o + 6u], u);
}}"
            )
        }));
        p.cpu_warp = Some(speed_profile_tile);
        Some(p)
    }
    fn description(&self, _cfg: &ModelConfig) -> Option<Description> {
        // piecewise in t: not one expression of the formula language
        None
    }
}

crate::cpu_kernel! {
fn speed_profile_tile(w: &[u32], t: &mut crate::model::kernel::tile::Tile) {
    use crate::model::kernel::part::{phase64, quad_phase};
    let nseg = (w[0] as usize).clamp(1, KNOTS_MAX + 1);
    for i in 0..crate::model::kernel::tile::T {
        let k = t.k[i];
        let mut s = 0;
        for j in 1..nseg {
            if k >= w[1 + SEG_WORDS * j] {
                s = j;
            }
        }
        let ws = &w[1 + SEG_WORDS * s..1 + SEG_WORDS * (s + 1)];
        let u = k.wrapping_sub(ws[0]);
        t.rot[i] = t.rot[i]
            .wrapping_add(ws[1])
            .wrapping_add(phase64(ws[2], ws[3], u))
            .wrapping_add(quad_phase((ws[4], ws[5], ws[6]), u));
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hats' integrals are the integrals of the hats (trapezoid on a fine grid), the
    /// last one holding its value past the span.
    #[test]
    fn hat_integrals_integrate_the_hats() {
        let (kk, h) = (4, 0.25);
        for j in 1..=kk {
            let n = 20000;
            let dt = 1.5 / n as f64;
            let mut acc = 0.0;
            for i in 0..n {
                let (t0, t1) = (i as f64 * dt, (i + 1) as f64 * dt);
                acc += 0.5 * dt * (hat(j, kk, h, t0) + hat(j, kk, h, t1));
                if i % 997 == 0 {
                    let want = hat_integral(j, kk, h, t1);
                    assert!((acc - want).abs() < 1e-6, "j {j} t {t1}: {acc} vs {want}");
                }
            }
        }
    }
}
