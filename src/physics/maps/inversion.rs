//! Inverting the clearance map: g_d → d_gap by monotone cubic Hermite interpolation
//! (Fritsch–Carlson) inside the table, the fitted cubic form only outside it.

use crate::fit::driver::FitResult;

use super::*;

/// d with 1 + κ((d/d_ref)³ − 1) = g (NaN where there is none).
pub(super) fn cubic_inverse(kappa: f64, d_ref: f64, g: f64) -> f64 {
    if kappa == 0.0 || !d_ref.is_finite() {
        return f64::NAN;
    }
    let c = (g - 1.0) / kappa + 1.0;
    if c > 0.0 {
        d_ref * c.cbrt()
    } else {
        f64::NAN
    }
}

impl ClearanceMap {
    /// Fritsch–Carlson slopes of the monotone cubic Hermite through (d_i, g_i).
    fn slopes(&self) -> Vec<f64> {
        let p = &self.points;
        let n = p.len();
        if n < 2 {
            return vec![0.0; n];
        }
        let h: Vec<f64> = (0..n - 1).map(|i| p[i + 1].d_gap - p[i].d_gap).collect();
        let del: Vec<f64> = (0..n - 1)
            .map(|i| (p[i + 1].g_d - p[i].g_d) / h[i])
            .collect();
        let mut s = vec![0.0; n];
        s[0] = del[0];
        s[n - 1] = del[n - 2];
        for i in 1..n - 1 {
            if del[i - 1] * del[i] <= 0.0 {
                s[i] = 0.0;
            } else {
                // weighted harmonic mean (Fritsch & Butland), monotone by construction
                let (w1, w2) = (2.0 * h[i] + h[i - 1], h[i] + 2.0 * h[i - 1]);
                s[i] = (w1 + w2) / (w1 / del[i - 1] + w2 / del[i]);
            }
        }
        s
    }

    /// The tabulated g_d(d) (monotone cubic Hermite) and its slope; the cubic form outside.
    pub fn g_of_d(&self, d: f64) -> (f64, f64) {
        let p = &self.points;
        let n = p.len();
        if n < 2 || d < p[0].d_gap || d > p[n - 1].d_gap {
            let g = 1.0 + self.kappa * ((d / self.kappa_d_ref).powi(3) - 1.0);
            let dg = 3.0 * self.kappa * d * d / self.kappa_d_ref.powi(3);
            return (g, dg);
        }
        let s = self.slopes();
        let i = (0..n - 1).find(|&i| d <= p[i + 1].d_gap).unwrap_or(n - 2);
        let h = p[i + 1].d_gap - p[i].d_gap;
        let t = (d - p[i].d_gap) / h;
        let (y0, y1, m0, m1) = (p[i].g_d, p[i + 1].g_d, s[i] * h, s[i + 1] * h);
        let (t2, t3) = (t * t, t * t * t);
        let g = (2.0 * t3 - 3.0 * t2 + 1.0) * y0
            + (t3 - 2.0 * t2 + t) * m0
            + (-2.0 * t3 + 3.0 * t2) * y1
            + (t3 - t2) * m1;
        let dg = ((6.0 * t2 - 6.0 * t) * y0
            + (3.0 * t2 - 4.0 * t + 1.0) * m0
            + (-6.0 * t2 + 6.0 * t) * y1
            + (3.0 * t2 - 2.0 * t) * m1)
            / h;
        (g, dg)
    }

    /// Standard error of the tabulated g_d at d (linear interpolation of the row stderrs).
    fn g_stderr_at(&self, d: f64) -> f64 {
        let p = &self.points;
        if p.is_empty() {
            return 0.0;
        }
        if d <= p[0].d_gap {
            return p[0].g_d_stderr;
        }
        for w in p.windows(2) {
            if d <= w[1].d_gap {
                let t = (d - w[0].d_gap) / (w[1].d_gap - w[0].d_gap);
                return w[0].g_d_stderr * (1.0 - t) + w[1].g_d_stderr * t;
            }
        }
        p[p.len() - 1].g_d_stderr
    }
}

/// Result of an inversion, with the method used.
#[derive(Debug, Clone, PartialEq)]
pub struct Inversion {
    pub d_gap: f64,
    pub d_gap_stderr: f64,
    /// "table" (monotone cubic Hermite between rows) or "cubic form" (outside the table).
    pub method: &'static str,
}

/// Invert an identified g_d (± stderr) to d_gap (± stderr), m: the tabulated monotone map
/// inside the table (bisection on the monotone Hermite interpolant), the fitted cubic form
/// outside it. The stderr combines the fit's and the map row's g_d stderr through the local
/// slope. NaN where the map is not monotonic or g_d has no preimage.
pub fn invert_d_gap(map: &ClearanceMap, g_d: f64, g_d_stderr: f64) -> (f64, f64) {
    match invert_d_gap_detailed(map, g_d, g_d_stderr) {
        Some(i) => (i.d_gap, i.d_gap_stderr),
        None => (f64::NAN, f64::NAN),
    }
}

/// As [`invert_d_gap`], saying which method was used; `None` where there is no preimage.
pub fn invert_d_gap_detailed(map: &ClearanceMap, g_d: f64, g_d_stderr: f64) -> Option<Inversion> {
    let p = &map.points;
    if p.len() < 2 || map.monotonic == 0 || !g_d.is_finite() {
        return None;
    }
    let sgn = map.monotonic as f64;
    let (g_lo, g_hi) = (p[0].g_d, p[p.len() - 1].g_d);
    let inside = (g_d - g_lo) * sgn >= 0.0 && (g_hi - g_d) * sgn >= 0.0;
    let (d, method) = if inside {
        let (mut a, mut b) = (p[0].d_gap, p[p.len() - 1].d_gap);
        for _ in 0..200 {
            let c = 0.5 * (a + b);
            if (map.g_of_d(c).0 - g_d) * sgn < 0.0 {
                a = c;
            } else {
                b = c;
            }
        }
        (0.5 * (a + b), "table")
    } else {
        (cubic_inverse(map.kappa, map.kappa_d_ref, g_d), "cubic form")
    };
    if !d.is_finite() || d <= 0.0 {
        return None;
    }
    let slope = map.g_of_d(d).1;
    let se_g = (g_d_stderr.powi(2) + map.g_stderr_at(d).powi(2)).sqrt();
    let se = if slope != 0.0 {
        se_g / slope.abs()
    } else {
        f64::INFINITY
    };
    Some(Inversion {
        d_gap: d,
        d_gap_stderr: se,
        method,
    })
}

/// d_gap (± stderr), m, from a fit that has `g_d` (a `clearance_gain` fit with the healthy
/// reference); `None` when the fit has no g_d or the map cannot invert it.
pub fn d_gap_from_fit(map: &ClearanceMap, fit: &FitResult) -> Option<(f64, f64)> {
    let g = *fit.params.get("g_d")?;
    let se = fit
        .stderr
        .get("g_d")
        .copied()
        .filter(|v| v.is_finite())
        .unwrap_or(0.0);
    invert_d_gap_detailed(map, g, se).map(|i| (i.d_gap, i.d_gap_stderr))
}
