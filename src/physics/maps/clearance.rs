//! The clearance map: identified g_d (± stderr) against d_gap, and the least-squares cubic
//! form g_d(d) = 1 + κ((d/d_ref)³ − 1) (Eq. 7, MODEL.md §2).

use crate::bail;
use crate::error::Result;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::super::sim::simulate;
use super::super::spec::PumpSpec;
use crate::fit::driver::FitResult;

use super::*;

/// One row of the clearance map.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ClearancePoint {
    /// Simulated side clearance, m.
    pub d_gap: f64,
    /// Identified g_d and its standard error (fit of `nominal + clearance_gain`).
    pub g_d: f64,
    #[serde(with = "nan_null")]
    pub g_d_stderr: f64,
    /// rel. error J / Σ(y − ȳ)² of that fit.
    pub rel_error: f64,
    /// Identified c0 (mean pressure), Pa.
    pub c0: f64,
    /// Simulated mean pressure, Pa.
    pub mean_pressure: f64,
}

/// Identified g_d versus d_gap for one pump, with its cubic-form fit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClearanceMap {
    /// Healthy clearance of the pump file (the reference record's d_gap), m.
    pub d_ref: f64,
    /// Effects of the fits (the reference is fitted with `model` minus `clearance_gain`).
    pub model: Vec<String>,
    pub options: MapOptions,
    /// The healthy (d_ref) record's fit: the `--reference` of every map fit.
    pub reference: FitResult,
    /// Rows sorted by d_gap (d_ref included).
    pub points: Vec<ClearancePoint>,
    /// Least-squares κ with d_ref held at the pump file's value (through (d_ref, 1)).
    pub kappa_at_d_ref: f64,
    /// Least-squares (κ, d_ref) of the two-parameter form (linear in a = 1 − κ, b = κ/d_ref³).
    pub kappa: f64,
    pub kappa_d_ref: f64,
    /// RMS and largest |residual| of the two-parameter cubic form over the table, in g_d.
    pub cubic_rms: f64,
    pub cubic_max_abs: f64,
    /// The same residuals expressed as the d_gap error they would cause (largest, relative);
    /// `None` when some tabulated g_d has no preimage under the cubic form at all.
    pub cubic_max_rel_d_error: Option<f64>,
    /// Table rows whose g_d the cubic form cannot reach.
    pub cubic_no_preimage: usize,
    /// +1 if g_d rises with d_gap, −1 if it falls, 0 if the table is not strictly monotonic.
    pub monotonic: i32,
    /// Which inversion `invert_d_gap` uses inside the table, and why.
    pub inversion: String,
}

/// Simulate the healthy pump at d_ref and at each of `d_values` (m), fit Eq. 12
/// (`opts.nominal` + `clearance_gain`, the d_ref record's nominal fit as the reference) to
/// every record and tabulate g_d (± stderr) versus d_gap. Each point uses its own noise seed
/// (`opts.seed + i`).
pub fn clearance_map(spec: &PumpSpec, d_values: &[f64], opts: &MapOptions) -> Result<ClearanceMap> {
    let d_ref = spec.clearance.d_gap;
    let nominal: Vec<&str> = opts.nominal.iter().map(|s| s.as_str()).collect();
    let mut full = nominal.clone();
    full.push("clearance_gain");
    let href = simulate(spec, &opts.sim(None, 0.0, opts.seed))?;
    let mut reference = fit_effects(
        spec,
        &nominal,
        opts.nl,
        opts.m,
        &href.pressure,
        href.fs,
        None,
        None,
    )?;
    if !speed_ok(spec, &reference) {
        let st = exact_start(spec, opts.nl, opts.m, &href.pressure, href.fs);
        reference = fit_effects(
            spec,
            &nominal,
            opts.nl,
            opts.m,
            &href.pressure,
            href.fs,
            None,
            Some(st),
        )?;
    }
    if !speed_ok(spec, &reference) {
        bail!(
            "clearance map: the healthy reference fit failed (f_r = {} Hz)",
            reference.params["f_r"]
        );
    }
    let mut ds: Vec<f64> = d_values.to_vec();
    if !ds.iter().any(|d| ((d - d_ref) / d_ref).abs() < 1e-9) {
        ds.push(d_ref);
    }
    ds.sort_by(|a, b| a.total_cmp(b));
    let points: Vec<Result<ClearancePoint>> = ds
        .par_iter()
        .enumerate()
        .map(|(i, &d)| {
            let r = simulate(spec, &opts.sim(Some(d), 0.0, opts.seed + 1 + i as u64))?;
            // Start from the healthy fit (its speed; phases refined): the spectrum's speed
            // estimate is unreliable without rotational lines.
            let st = exact_start(spec, opts.nl, opts.m, &r.pressure, r.fs);
            let f = fit_effects(
                spec,
                &full,
                opts.nl,
                opts.m,
                &r.pressure,
                r.fs,
                Some(&reference),
                Some(st),
            )?;
            if !speed_ok(spec, &f) {
                bail!(
                    "clearance map: fit at d_gap = {:.1} um failed (f_r = {} Hz)",
                    d * 1e6,
                    f.params["f_r"]
                );
            }
            Ok(ClearancePoint {
                d_gap: d,
                g_d: f.params["g_d"],
                g_d_stderr: f.stderr.get("g_d").copied().unwrap_or(f64::NAN),
                rel_error: f.rel_error,
                c0: f.params["c0"],
                mean_pressure: r.mean_pressure,
            })
        })
        .collect();
    let points = points.into_iter().collect::<Result<Vec<_>>>()?;
    Ok(finish_clearance_map(
        d_ref,
        full.iter().map(|s| s.to_string()).collect(),
        opts.clone(),
        reference,
        points,
    ))
}

/// Cubic-form fits, monotonicity and the inversion choice of a tabulated map.
pub fn finish_clearance_map(
    d_ref: f64,
    model: Vec<String>,
    options: MapOptions,
    reference: FitResult,
    mut points: Vec<ClearancePoint>,
) -> ClearanceMap {
    points.sort_by(|a, b| a.d_gap.total_cmp(&b.d_gap));
    // κ with d_ref held: g − 1 = κ x, x = (d/d_ref)³ − 1.
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for p in &points {
        let x = (p.d_gap / d_ref).powi(3) - 1.0;
        sxy += x * (p.g_d - 1.0);
        sxx += x * x;
    }
    let kappa_at_d_ref = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    // Two-parameter form: g = a + b d³ (a = 1 − κ, b = κ / d_ref³), linear least squares.
    let n = points.len() as f64;
    let u: Vec<f64> = points.iter().map(|p| (p.d_gap / d_ref).powi(3)).collect();
    let (su, sg) = (
        u.iter().sum::<f64>(),
        points.iter().map(|p| p.g_d).sum::<f64>(),
    );
    let (mu, mg) = (su / n, sg / n);
    let (mut suu, mut sug) = (0.0, 0.0);
    for (ui, p) in u.iter().zip(&points) {
        suu += (ui - mu) * (ui - mu);
        sug += (ui - mu) * (p.g_d - mg);
    }
    let bu = if suu > 0.0 { sug / suu } else { 0.0 };
    let a = mg - bu * mu;
    let kappa = 1.0 - a;
    // b in units of 1/d_ref³: bu = κ (d_ref/d_ref*)³  →  d_ref* = d_ref (κ / bu)^(1/3)
    let kappa_d_ref = if bu != 0.0 && kappa / bu > 0.0 {
        d_ref * (kappa / bu).cbrt()
    } else {
        f64::NAN
    };
    let res: Vec<f64> = u
        .iter()
        .zip(&points)
        .map(|(ui, p)| p.g_d - (a + bu * ui))
        .collect();
    let cubic_rms = (res.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
    let cubic_max_abs = res.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    // d error the cubic form would make at each table point: invert the cubic at the
    // tabulated g and compare with the tabulated d.
    let mut worst: f64 = 0.0;
    let mut cubic_no_preimage = 0;
    for p in &points {
        let d = cubic_inverse(kappa, kappa_d_ref, p.g_d);
        if d.is_finite() {
            worst = worst.max((d / p.d_gap - 1.0).abs());
        } else {
            cubic_no_preimage += 1;
        }
    }
    let cubic_max_rel_d_error = (cubic_no_preimage == 0).then_some(worst);
    let inc = points.windows(2).all(|w| w[1].g_d > w[0].g_d);
    let dec = points.windows(2).all(|w| w[1].g_d < w[0].g_d);
    let monotonic = if inc {
        1
    } else if dec {
        -1
    } else {
        0
    };
    let d_err = match cubic_max_rel_d_error {
        Some(e) => format!("up to {:.0} % in d_gap", 100.0 * e),
        None => {
            format!("{cubic_no_preimage} tabulated g_d values have no preimage under it at all")
        }
    };
    let inversion = format!(
        "monotone cubic Hermite (Fritsch-Carlson) through the tabulated g_d inside [{:.1}, {:.1}] um, \
         the cubic form only outside: the two-parameter cubic form leaves residuals up to {:.2e} in g_d \
         ({d_err}) over the table, while the table is the fitted estimator itself",
        points.first().map_or(f64::NAN, |p| p.d_gap * 1e6),
        points.last().map_or(f64::NAN, |p| p.d_gap * 1e6),
        cubic_max_abs,
    );
    ClearanceMap {
        d_ref,
        model,
        options,
        reference,
        points,
        kappa_at_d_ref,
        kappa,
        kappa_d_ref,
        cubic_rms,
        cubic_max_abs,
        cubic_max_rel_d_error,
        cubic_no_preimage,
        monotonic,
        inversion,
    }
}
