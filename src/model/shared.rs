//! Numerics shared by the effects and the relaxed basis (so that neither imports the
//! other): the von Mises pulse and its mean, exact order cycles of the shaft revolutions, and the
//! read-back setters of relaxed coefficients.

use std::f64::consts::TAU;

/// e^{−κ} I₀(κ) = mean over x of exp(κ (cos x − 1)), and its derivative in κ, by the
/// trapezoid rule on the circle (exponentially convergent for this periodic integrand).
pub fn pulse_mean(kappa: f64) -> (f64, f64) {
    const N: usize = 512;
    let (mut s, mut ds) = (0.0, 0.0);
    for j in 0..N {
        let c = (TAU * j as f64 / N as f64).cos() - 1.0;
        let e = (kappa * c).exp();
        s += e;
        ds += c * e;
    }
    (s / N as f64, ds / N as f64)
}

/// The mean-free von Mises pulse b = exp(κ (cos x − 1)) − mean at the angle x (Eq. 8;
/// `mean` from [`pulse_mean`]).
#[inline(always)]
pub fn pulse_value(kappa: f64, mean: f64, x: f64) -> f64 {
    (kappa * (super::trig::cos(x) - 1.0)).exp() - mean
}

/// Cycles of `order` times the shaft revolutions, reduced to [0, 1) (exact for integers).
#[inline]
pub fn order_cycles(order: f64, rot_int: f64, rot_cyc: f64) -> f64 {
    let a = (order * rot_int).rem_euclid(1.0) + order * rot_cyc;
    a - a.floor()
}

/// Set x[i] to v unless the parameter is held (read-back of relaxed coefficients).
pub(crate) fn set_if_free(x: &mut [f64], fixed: &[bool], i: Option<usize>, v: f64) {
    if let Some(i) = i {
        if !fixed[i] && v.is_finite() {
            x[i] = v;
        }
    }
}

/// Set an (amplitude, phase) pair unless held.
pub(crate) fn set_pair(x: &mut [f64], fixed: &[bool], a: (usize, f64), p: (usize, f64)) {
    set_if_free(x, fixed, Some(a.0), a.1);
    set_if_free(x, fixed, Some(p.0), p.1);
}
