//! The breakage map: the breakage-pulse parameters (k_km,m·K_m, θ_b, κ_b) and the K_m of
//! `breakage_shift` against breakage severity.

use std::collections::BTreeMap;

use crate::error::Result;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::super::sim::simulate;
use super::super::spec::PumpSpec;
use crate::fit::driver::FitResult;

use super::*;

/// One row of the breakage map.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BreakagePoint {
    /// Fraction of the broken tooth's addendum lost.
    pub severity: f64,
    /// Fit of [`breakage_model`] (K_m held at 1 Hz², so
    /// k_km{m} is the pulse amplitude k_km,m·K_m in Pa).
    pub pulse: Vec<f64>,
    #[serde(with = "nan_null_vec")]
    pub pulse_stderr: Vec<f64>,
    /// ‖(k_km,m K_m)_m‖₂ over the orders, Pa.
    pub pulse_norm: f64,
    /// Once-per-revolution content of the pulse: k_km,m K_m · 2 e^{−κ_b} I₁(κ_b), the
    /// cos θ coefficient of k_km,m p_Km (an AM depth, Pa; each first sideband carries half).
    /// Unlike the peak k_km,m K_m it does not trade off against κ_b at κ_b's bound.
    pub pulse_rev1: Vec<f64>,
    pub pulse_rev1_norm: f64,
    pub theta_b: f64,
    pub kappa_b: f64,
    /// The fit's rotation phase φ and the pulse angle in the simulator's shaft angle,
    /// θ_b − φ + theta_start (wrapped; compare with `broken_tooth_mesh_angle`).
    pub phi: f64,
    pub pulse_shaft_angle: f64,
    /// a_1 and β_1 of that fit.
    pub am1: f64,
    pub beta1: f64,
    /// A_1L (first rotational line) of that fit, Pa.
    pub a_l1: f64,
    pub rel_error: f64,
    /// rel. error of the nominal-only fit ([`crate::model::NOMINAL`]) for comparison.
    pub rel_error_no_pulse: f64,
    /// K_m (Hz²) ± stderr from the fit with `breakage_shift` added, and its rel. error
    /// (stderr NaN, `null` in JSON, where K_m sits on its bound 0).
    pub k_m: f64,
    #[serde(with = "nan_null")]
    pub k_m_stderr: f64,
    pub rel_error_shift: f64,
    /// Simulated truth: mesh angle of the broken tooth and contact loss.
    pub broken_tooth_mesh_angle: f64,
    pub contact_loss: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BreakageMap {
    pub model: Vec<String>,
    pub model_shift: Vec<String>,
    pub options: MapOptions,
    pub points: Vec<BreakagePoint>,
}

/// (e^{−κ} I₀(κ), 2 e^{−κ} I₁(κ)): the mean and the cos x coefficient of
/// exp(κ (cos x − 1)) (trapezoid rule on the circle, exponentially convergent).
pub fn pulse_harmonics(kappa: f64) -> (f64, f64) {
    const N: usize = 2048;
    let (mut s0, mut s1) = (0.0, 0.0);
    for j in 0..N {
        let x = std::f64::consts::TAU * j as f64 / N as f64;
        let e = crate::model::shared::pulse_value(kappa, 0.0, x);
        s0 += e;
        s1 += e * x.cos();
    }
    (s0 / N as f64, 2.0 * s1 / N as f64)
}

/// Effects of the breakage fits: the nominal model and the pulse.
pub fn breakage_model() -> Vec<&'static str> {
    let mut v = crate::model::nominal_effects();
    v.push("breakage_pulse");
    v
}

/// [`breakage_model`] and the mesh-line shift.
pub fn breakage_shift_model() -> Vec<&'static str> {
    let mut v = breakage_model();
    v.push("breakage_shift");
    v
}

/// A fit of the effects named to the record, from a start (None: the spectrum's).
type FitWith<'a> = dyn Fn(&[&str], Option<BTreeMap<String, f64>>) -> Result<FitResult> + Sync + 'a;

/// The fit of [`breakage_model`] to record (y, fs): the driver's multi-start over θ_b, and
/// where the spectrum's speed is wrong or it ends worse than the nominal fit `f0`, a
/// multi-start over θ_b from the exact start.
fn pulse_fit(
    spec: &PumpSpec,
    opts: &MapOptions,
    fit: &FitWith,
    exact: &BTreeMap<String, f64>,
    f0: &FitResult,
) -> Result<FitResult> {
    let mut fp = fit(&breakage_model(), None)?;
    // ... and also where it ended worse than the nested model without the pulse.
    if !speed_ok(spec, &fp) || fp.j > f0.j {
        let tries: Vec<Result<FitResult>> = (0..4)
            .into_par_iter()
            .map(|j| {
                let mut st = exact.clone();
                st.insert(
                    "theta_b".into(),
                    -std::f64::consts::PI + j as f64 * std::f64::consts::FRAC_PI_2,
                );
                st.insert("kappa_b".into(), 16.0);
                for m in 1..=opts.m {
                    st.insert(format!("k_km{m}"), 100.0);
                }
                fit(&breakage_model(), Some(st))
            })
            .collect();
        for t in tries {
            let t = t?;
            if t.j < fp.j {
                fp = t;
            }
        }
    }
    Ok(fp)
}

/// The fit of [`breakage_shift_model`] from the pulse fit `fp`.
fn shift_fit(opts: &MapOptions, fit: &FitWith, fp: &FitResult) -> Result<FitResult> {
    // Shift fit from the pulse fit, K_m started at 1e-6 Hz² (√K_m = 1 mHz) with
    // k_km,m scaled so that the pulse k_km,m K_m is unchanged.
    let mut st = fp.params.clone();
    let k0 = 1e-6;
    for m in 1..=opts.m {
        if let Some(v) = st.get_mut(&format!("k_km{m}")) {
            *v /= k0;
        }
    }
    st.insert("k_m".into(), k0);
    let mut fs = fit(&breakage_shift_model(), Some(st.clone()))?;
    if fs.j > 1.01 * fp.j {
        // a superset model ending worse is a local minimum: retry from √K_m = 10 µHz
        let k1 = 1e-10;
        for m in 1..=opts.m {
            if let Some(v) = st.get_mut(&format!("k_km{m}")) {
                *v *= k0 / k1;
            }
        }
        st.insert("k_m".into(), k1);
        let f2 = fit(&breakage_shift_model(), Some(st))?;
        if f2.j < fs.j {
            fs = f2;
        }
    }
    Ok(fs)
}

/// One severity's row: the record simulated (seed by index i) and the nominal, pulse and
/// shift fits.
fn breakage_point(spec: &PumpSpec, opts: &MapOptions, i: usize, s: f64) -> Result<BreakagePoint> {
    let r = simulate(spec, &opts.sim(None, s, opts.seed + 100 + i as u64))?;
    let fit = |names: &[&str], from| {
        fit_effects(spec, names, opts.nl, opts.m, &r.pressure, r.fs, None, from)
    };
    let exact = exact_start(spec, opts.nl, opts.m, &r.pressure, r.fs);
    // Pulse fit: the driver's multi-start over θ_b from the spectrum's start; where
    // the spectrum's speed is wrong (no rotational lines: the healthy record), a
    // multi-start over θ_b from the exact start instead.
    let f0 = fit(&crate::model::nominal_effects(), Some(exact.clone()))?;
    let fp = pulse_fit(spec, opts, &fit, &exact, &f0)?;
    let fs = shift_fit(opts, &fit, &fp)?;
    let k_m_p = fp.params.get("k_m").copied().unwrap_or(1.0);
    let (_, c1) = pulse_harmonics(fp.params["kappa_b"]);
    let pulse: Vec<f64> = (1..=opts.m)
        .map(|m| fp.params[&format!("k_km{m}")] * k_m_p)
        .collect();
    let pulse_stderr: Vec<f64> = (1..=opts.m)
        .map(|m| {
            fp.stderr
                .get(&format!("k_km{m}"))
                .copied()
                .unwrap_or(f64::NAN)
                * k_m_p
        })
        .collect();
    let rev1: Vec<f64> = pulse.iter().map(|v| v * c1).collect();
    Ok(BreakagePoint {
        severity: s,
        pulse_rev1_norm: rev1.iter().map(|v| v * v).sum::<f64>().sqrt(),
        pulse_rev1: rev1,
        pulse_norm: pulse.iter().map(|v| v * v).sum::<f64>().sqrt(),
        pulse,
        pulse_stderr,
        theta_b: fp.params["theta_b"],
        phi: fp.params["phi"],
        pulse_shaft_angle: crate::model::wrap_angle(
            fp.params["theta_b"] - fp.params["phi"] + r.theta_start,
        ),
        kappa_b: fp.params["kappa_b"],
        am1: fp.params.get("am1").copied().unwrap_or(0.0),
        beta1: fp.params.get("beta1").copied().unwrap_or(0.0),
        a_l1: fp.params.get("a_l1").copied().unwrap_or(0.0),
        rel_error: fp.rel_error,
        rel_error_no_pulse: f0.rel_error,
        k_m: fs.params["k_m"],
        k_m_stderr: fs.stderr.get("k_m").copied().unwrap_or(f64::NAN),
        rel_error_shift: fs.rel_error,
        broken_tooth_mesh_angle: r.broken_tooth_mesh_angle,
        contact_loss: r.contact_loss,
    })
}

/// Simulate the pump (d_gap = d_ref) at each breakage severity and fit the breakage models.
pub fn breakage_map(spec: &PumpSpec, severities: &[f64], opts: &MapOptions) -> Result<BreakageMap> {
    let mut sev = severities.to_vec();
    sev.sort_by(|a, b| a.total_cmp(b));
    let rows: Vec<Result<BreakagePoint>> = sev
        .par_iter()
        .enumerate()
        .map(|(i, &s)| breakage_point(spec, opts, i, s))
        .collect();
    Ok(BreakageMap {
        model: breakage_model().iter().map(|s| s.to_string()).collect(),
        model_shift: breakage_shift_model()
            .iter()
            .map(|s| s.to_string())
            .collect(),
        options: opts.clone(),
        points: rows.into_iter().collect::<Result<Vec<_>>>()?,
    })
}
