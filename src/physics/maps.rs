//! Maps from the physical parameters of a pump to the spectral parameters an Eq. 12 fit
//! identifies, built by simulating the pump and *fitting* the simulated records (not by
//! reading lines off the simulator), so that a fit of a measured record can be inverted
//! with the same estimator that built the map.
//!
//! * [`simulate_record`]: one simulated record + sidecar with the physical truth.
//! * [`clearance_map`]: identified g_d (± stderr) versus d_gap; least-squares κ and d_ref of
//!   g_d(d) = 1 + κ((d/d_ref)³ − 1) (Eq. 7, MODEL.md §2); [`invert_d_gap`] inverts the
//!   tabulated map (monotone cubic Hermite, Fritsch–Carlson) inside the table and the
//!   fitted cubic form only outside it (the cubic form is poor for this physics: Eq. 5's
//!   Couette term is linear in d, so the leakage is not cubic; see `mod.rs`).
//! * [`breakage_map`]: the breakage-pulse parameters (k_km,m·K_m, θ_b, κ_b) and the K_m of
//!   `breakage_shift` versus breakage severity.
//! * [`PumpMap`] JSON ([`save_map`], [`load_map`]) and [`d_gap_from_fit`] for `fit`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::{bail, fail};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sim::{simulate, SimOptions, SimResult};
use super::spec::PumpSpec;
use crate::fit::driver::{fit_samples, FitOptions, FitResult};
use crate::model::{Model, ModelConfig};
use crate::records::{self, Sidecar, Truth, Unit};

/// JSON has no NaN: written as `null`, read back as NaN.
mod nan_null {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

mod nan_null_vec {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let o: Vec<Option<f64>> = v.iter().map(|x| x.is_finite().then_some(*x)).collect();
        o.serialize(s)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect())
    }
}

/// Version of the map JSON layout.
pub const MAP_FORMAT: u32 = 1;

// ---------------------------------------------------------------------------------------
// Simulated records
// ---------------------------------------------------------------------------------------

/// Simulate the pump of `spec_path` with `opts` and write the record (format by extension,
/// samples in Pa) and its sidecar: fs, rpm, teeth, unit, and `[truth]` with `f_r`, `f_z`,
/// `d_gap` (m) as parameters and the physical truth under `[truth.extra]` (pump file and
/// name, d_ref, d_gap_um, breakage, broken tooth and its mesh angle, seal arc, seed, noise,
/// quantisation, substeps, theta_start, mean pressure, mean flow and leakage, contact loss).
pub fn simulate_record(spec_path: &Path, opts: &SimOptions, out_path: &Path) -> Result<SimResult> {
    let spec = PumpSpec::load(spec_path)?;
    let r = simulate(&spec, opts)?;
    records::write_record(out_path, &r.pressure, r.fs, Unit::Pa)?;
    records::write_sidecar(out_path, &sim_sidecar(&spec, spec_path, opts, &r))?;
    Ok(r)
}

/// The sidecar of a simulated record (see [`simulate_record`]).
pub fn sim_sidecar(spec: &PumpSpec, spec_path: &Path, opts: &SimOptions, r: &SimResult) -> Sidecar {
    use toml::Value as V;
    let mut extra: BTreeMap<String, V> = BTreeMap::new();
    let mut put = |k: &str, v: V| {
        extra.insert(k.to_string(), v);
    };
    put(
        "generator",
        V::String("pulsefit physics simulator (lumped outlet volume, RK4)".into()),
    );
    put("pump_file", V::String(spec_path.display().to_string()));
    put("pump_name", V::String(spec.name.clone()));
    put("d_ref", V::Float(spec.clearance.d_gap));
    put("d_gap", V::Float(r.d_gap));
    put("d_gap_um", V::Float(r.d_gap * 1e6));
    put("breakage", V::Float(r.breakage));
    put("broken_tooth", V::Integer(opts.broken_tooth as i64));
    put(
        "broken_tooth_mesh_angle",
        V::Float(r.broken_tooth_mesh_angle),
    );
    put(
        "broken_tooth_seal_arc",
        V::Array(vec![
            V::Float(r.broken_tooth_seal_arc.0),
            V::Float(r.broken_tooth_seal_arc.1),
        ]),
    );
    put("theta_start", V::Float(r.theta_start));
    put("duration", V::Float(opts.duration));
    put("substeps", V::Integer(opts.substeps as i64));
    put("warmup", V::Float(opts.warmup));
    if let Some(q) = opts.quantization_pa {
        put("quantization_pa", V::Float(q));
    }
    put("mean_pressure", V::Float(r.mean_pressure));
    put("mean_flow", V::Float(r.mean_flow));
    put("leakage_mean", V::Float(r.leakage_mean));
    put("contact_loss", V::Boolean(r.contact_loss));
    let params = BTreeMap::from([
        ("f_r".to_string(), r.f_r),
        ("f_z".to_string(), r.f_z),
        ("d_gap".to_string(), r.d_gap),
    ]);
    Sidecar {
        fs: Some(r.fs),
        rpm: Some(spec.circuit.speed_rpm),
        teeth: Some(r.teeth as u32),
        unit: Some("Pa".into()),
        truth: Some(Truth {
            model: vec![],
            nl: None,
            m: None,
            noise_pa: Some(opts.noise_pa),
            seed: Some(opts.seed),
            params,
            extra,
        }),
        ..Default::default()
    }
}

// ---------------------------------------------------------------------------------------
// Fitting simulated records
// ---------------------------------------------------------------------------------------

/// How the maps simulate and fit each point.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MapOptions {
    /// Record length of each simulated point, s.
    pub duration: f64,
    pub fs: f64,
    /// Sensor noise of the simulated records, Pa (std).
    pub noise_pa: f64,
    pub seed: u64,
    /// Rotational and mesh orders of the fitted model.
    pub nl: usize,
    pub m: usize,
    /// Effects of the nominal part of the model (the clearance map adds `clearance_gain`;
    /// the breakage map uses its own list).
    pub nominal: Vec<String>,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            duration: 2.0,
            fs: 20480.0,
            noise_pa: 0.0,
            seed: 1,
            nl: 6,
            m: 6,
            nominal: vec!["rotation".into(), "mesh".into()],
        }
    }
}

impl MapOptions {
    fn sim(&self, d_gap: Option<f64>, breakage: f64, seed: u64) -> SimOptions {
        SimOptions {
            fs: self.fs,
            duration: self.duration,
            d_gap,
            breakage,
            noise_pa: self.noise_pa,
            seed,
            ..SimOptions::default()
        }
    }
}

/// Fit the effects `names` to samples `y` of `spec`'s pump (speed hint from the spec),
/// starting from `from` (public values; the spectrum for the rest) when given.
#[allow(clippy::too_many_arguments)]
pub fn fit_effects(
    spec: &PumpSpec,
    names: &[&str],
    nl: usize,
    m: usize,
    y: &[f64],
    fs: f64,
    reference: Option<&FitResult>,
    from: Option<BTreeMap<String, f64>>,
) -> Result<FitResult> {
    let cfg = ModelConfig {
        nl,
        m,
        teeth: spec.gear.teeth as u32,
        m_high: m.max(10),
    };
    let mut model = Model::new(names, cfg).map_err(|e| fail!("model {names:?}: {e}"))?;
    let opts = FitOptions {
        f_r_hint: spec.f_r(),
        reference: reference.map(|r| r.params.clone()),
        from,
        ..FitOptions::default()
    };
    Ok(fit_samples(&mut model, y, fs, &opts).result)
}

/// Start values at the simulator's exact speed (the simulated shaft speed is constant and
/// known): c0, and every rotational and mesh line by the exact single-line DFT over whole
/// revolutions. Used where the spectrum's speed estimate fails on records without
/// rotational lines (healthy and worn simulated pumps: see the report of issue 5).
pub fn exact_start(
    spec: &PumpSpec,
    nl: usize,
    m: usize,
    y: &[f64],
    fs: f64,
) -> BTreeMap<String, f64> {
    let f_r = spec.f_r();
    let f_z = spec.f_z();
    let n = (((y.len() as f64 / fs) * f_r).floor() / f_r * fs).round() as usize;
    let x = &y[..n.clamp(1, y.len())];
    let mut p = BTreeMap::new();
    p.insert("f_r".to_string(), f_r);
    p.insert("c0".to_string(), x.iter().sum::<f64>() / x.len() as f64);
    for k in 1..=nl {
        let (a, ph) = super::spectral::tone(x, fs, k as f64 * f_r);
        p.insert(format!("a_l{k}"), a);
        p.insert(format!("psi{k}"), ph);
    }
    for k in 1..=m {
        let (a, ph) = super::spectral::tone(x, fs, k as f64 * f_z);
        p.insert(format!("a_h{k}"), a);
        p.insert(format!("zeta{k}"), ph);
    }
    p
}

/// The speed of a fit of a simulated record is right to 1e-4 Hz (else the fit failed).
fn speed_ok(spec: &PumpSpec, f: &FitResult) -> bool {
    (f.params["f_r"] - spec.f_r()).abs() < 1e-4
}

// ---------------------------------------------------------------------------------------
// Clearance map
// ---------------------------------------------------------------------------------------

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

/// d with 1 + κ((d/d_ref)³ − 1) = g (NaN where there is none).
fn cubic_inverse(kappa: f64, d_ref: f64, g: f64) -> f64 {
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

// ---------------------------------------------------------------------------------------
// Breakage map
// ---------------------------------------------------------------------------------------

/// One row of the breakage map.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BreakagePoint {
    /// Fraction of the broken tooth's addendum lost.
    pub severity: f64,
    /// Fit of `rotation,mesh,mesh_am,mesh_fm,breakage_pulse` (K_m held at 1 Hz², so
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
    /// rel. error of the nominal-only fit (`rotation,mesh,mesh_am,mesh_fm`) for comparison.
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
        let e = (kappa * (x.cos() - 1.0)).exp();
        s0 += e;
        s1 += e * x.cos();
    }
    (s0 / N as f64, 2.0 * s1 / N as f64)
}

/// Effects of the breakage fits.
pub const BREAKAGE_MODEL: &[&str] = &["rotation", "mesh", "mesh_am", "mesh_fm", "breakage_pulse"];
pub const BREAKAGE_SHIFT_MODEL: &[&str] = &[
    "rotation",
    "mesh",
    "mesh_am",
    "mesh_fm",
    "breakage_pulse",
    "breakage_shift",
];

/// Simulate the pump (d_gap = d_ref) at each breakage severity and fit the breakage models.
pub fn breakage_map(spec: &PumpSpec, severities: &[f64], opts: &MapOptions) -> Result<BreakageMap> {
    let mut sev = severities.to_vec();
    sev.sort_by(|a, b| a.total_cmp(b));
    let rows: Vec<Result<BreakagePoint>> = sev
        .par_iter()
        .enumerate()
        .map(|(i, &s)| {
            let r = simulate(spec, &opts.sim(None, s, opts.seed + 100 + i as u64))?;
            let fit = |names: &[&str], from| {
                fit_effects(spec, names, opts.nl, opts.m, &r.pressure, r.fs, None, from)
            };
            let exact = exact_start(spec, opts.nl, opts.m, &r.pressure, r.fs);
            // Pulse fit: the driver's multi-start over θ_b from the spectrum's start; where
            // the spectrum's speed is wrong (no rotational lines: the healthy record), a
            // multi-start over θ_b from the exact start instead.
            let f0 = fit(&BREAKAGE_MODEL[..4], Some(exact.clone()))?;
            let mut fp = fit(BREAKAGE_MODEL, None)?;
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
                        fit(BREAKAGE_MODEL, Some(st))
                    })
                    .collect();
                for t in tries {
                    let t = t?;
                    if t.j < fp.j {
                        fp = t;
                    }
                }
            }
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
            let mut fs = fit(BREAKAGE_SHIFT_MODEL, Some(st.clone()))?;
            if fs.j > 1.01 * fp.j {
                // a superset model ending worse is a local minimum: retry from √K_m = 10 µHz
                let k1 = 1e-10;
                for m in 1..=opts.m {
                    if let Some(v) = st.get_mut(&format!("k_km{m}")) {
                        *v *= k0 / k1;
                    }
                }
                st.insert("k_m".into(), k1);
                let f2 = fit(BREAKAGE_SHIFT_MODEL, Some(st))?;
                if f2.j < fs.j {
                    fs = f2;
                }
            }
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
        })
        .collect();
    Ok(BreakageMap {
        model: BREAKAGE_MODEL.iter().map(|s| s.to_string()).collect(),
        model_shift: BREAKAGE_SHIFT_MODEL.iter().map(|s| s.to_string()).collect(),
        options: opts.clone(),
        points: rows.into_iter().collect::<Result<Vec<_>>>()?,
    })
}

// ---------------------------------------------------------------------------------------
// Map file, tables, plots
// ---------------------------------------------------------------------------------------

/// The map file of one pump (`data/pumps/<pump>.map.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PumpMap {
    pub format: u32,
    /// Pump file the map was built from (as given) and its name.
    pub pump_file: String,
    pub pump_name: String,
    pub teeth: usize,
    pub rpm: f64,
    pub clearance: ClearanceMap,
    #[serde(default)]
    pub breakage: Option<BreakageMap>,
}

pub fn save_map(path: &Path, map: &PumpMap) -> Result<()> {
    let text = serde_json::to_string_pretty(map)?;
    std::fs::write(path, text).map_err(|e| fail!("{}: cannot write: {e}", path.display()))
}

/// Read a map file written by [`save_map`].
pub fn load_map(path: &Path) -> Result<PumpMap> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| fail!("{}: cannot read: {e}", path.display()))?;
    let m: PumpMap = serde_json::from_str(&text)
        .map_err(|e| fail!("{}: not a pump map: {e}", path.display()))?;
    if m.format != MAP_FORMAT {
        bail!(
            "{}: map format {} (this build reads {MAP_FORMAT})",
            path.display(),
            m.format
        );
    }
    Ok(m)
}

/// CSV of the clearance map: d_gap_um, g_d, g_d_stderr, cubic-form g_d, rel_error, c0, mean p.
pub fn write_clearance_csv(path: &Path, map: &ClearanceMap) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .map_err(|e| fail!("{}: cannot write: {e}", path.display()))?;
    w.write_record([
        "d_gap_um",
        "g_d",
        "g_d_stderr",
        "g_d_cubic_form",
        "rel_error",
        "c0_pa",
        "mean_pressure_pa",
    ])?;
    for p in &map.points {
        let gc = 1.0 + map.kappa * ((p.d_gap / map.kappa_d_ref).powi(3) - 1.0);
        w.write_record([
            format!("{:.3}", p.d_gap * 1e6),
            format!("{:.7}", p.g_d),
            format!("{:.3e}", p.g_d_stderr),
            format!("{gc:.7}"),
            format!("{:.4e}", p.rel_error),
            format!("{:.1}", p.c0),
            format!("{:.1}", p.mean_pressure),
        ])?;
    }
    w.flush()?;
    Ok(())
}

/// CSV of the breakage map.
pub fn write_breakage_csv(path: &Path, map: &BreakageMap) -> Result<()> {
    let mut w = csv::Writer::from_path(path)
        .map_err(|e| fail!("{}: cannot write: {e}", path.display()))?;
    let m = map.options.m;
    let mut head: Vec<String> = vec!["severity".into(), "pulse_norm_pa".into()];
    head.extend((1..=m).map(|i| format!("k_km{i}_K_m_pa")));
    head.extend((1..=m).map(|i| format!("k_km{i}_K_m_stderr_pa")));
    head.push("pulse_rev1_norm_pa".into());
    head.extend((1..=m).map(|i| format!("pulse_rev1_{i}_pa")));
    head.extend(
        [
            "theta_b",
            "kappa_b",
            "phi",
            "pulse_shaft_angle",
            "broken_tooth_mesh_angle",
            "am1_pa",
            "beta1",
            "a_l1_pa",
            "rel_error",
            "rel_error_no_pulse",
            "k_m_hz2",
            "k_m_stderr_hz2",
            "rel_error_shift",
            "contact_loss",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    w.write_record(&head)?;
    for p in &map.points {
        let mut row = vec![format!("{:.3}", p.severity), format!("{:.2}", p.pulse_norm)];
        row.extend(p.pulse.iter().map(|v| format!("{v:.2}")));
        row.extend(p.pulse_stderr.iter().map(|v| format!("{v:.3}")));
        row.push(format!("{:.2}", p.pulse_rev1_norm));
        row.extend(p.pulse_rev1.iter().map(|v| format!("{v:.2}")));
        row.extend([
            format!("{:.4}", p.theta_b),
            format!("{:.3}", p.kappa_b),
            format!("{:.4}", p.phi),
            format!("{:.4}", p.pulse_shaft_angle),
            format!("{:.4}", p.broken_tooth_mesh_angle),
            format!("{:.2}", p.am1),
            format!("{:.5}", p.beta1),
            format!("{:.2}", p.a_l1),
            format!("{:.4e}", p.rel_error),
            format!("{:.4e}", p.rel_error_no_pulse),
            format!("{:.3e}", p.k_m),
            format!("{:.3e}", p.k_m_stderr),
            format!("{:.4e}", p.rel_error_shift),
            p.contact_loss.to_string(),
        ]);
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> Error {
    fail!("plot: {e}")
}

/// Plot the clearance map (g_d ± stderr, the tabulated interpolant, the cubic form) to SVG
/// or PNG by extension.
pub fn plot_clearance_map(path: &Path, map: &ClearanceMap, title: &str) -> Result<()> {
    crate::plotting::draw_by_extension!(path, (1000, 650), |area| draw_clearance(area, map, title))
        .unwrap_or_else(|| bail!("{}: plot format by extension: .svg or .png", path.display()))
}

fn draw_clearance<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    map: &ClearanceMap,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(perr)?;
    let p = &map.points;
    let (d0, d1) = (p[0].d_gap * 1e6, p[p.len() - 1].d_gap * 1e6);
    let (mut g0, mut g1) = (f64::INFINITY, f64::NEG_INFINITY);
    for q in p {
        g0 = g0.min(q.g_d - q.g_d_stderr);
        g1 = g1.max(q.g_d + q.g_d_stderr);
    }
    let pad = 0.08 * (g1 - g0).max(1e-4);
    let mut ch = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(d0 - 2.0..d1 + 2.0, g0 - pad..g1 + pad)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("side clearance d_gap (um)")
        .y_desc("identified g_d")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let n = 300;
    let curve: Vec<(f64, f64)> = (0..=n)
        .map(|i| d0 + (d1 - d0) * i as f64 / n as f64)
        .map(|d| (d, map.g_of_d(d * 1e-6).0))
        .collect();
    ch.draw_series(LineSeries::new(curve, BLUE.stroke_width(2)))
        .map_err(perr)?
        .label("table (monotone Hermite)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    let cubic: Vec<(f64, f64)> = (0..=n)
        .map(|i| d0 + (d1 - d0) * i as f64 / n as f64)
        .map(|d| {
            (
                d,
                1.0 + map.kappa * ((d * 1e-6 / map.kappa_d_ref).powi(3) - 1.0),
            )
        })
        .collect();
    ch.draw_series(LineSeries::new(cubic, RED.stroke_width(1)))
        .map_err(perr)?
        .label(format!(
            "1 + k((d/d_ref)^3 - 1), k = {:.2e}, d_ref = {:.1} um",
            map.kappa,
            map.kappa_d_ref * 1e6
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    ch.draw_series(p.iter().map(|q| {
        PathElement::new(
            vec![
                (q.d_gap * 1e6, q.g_d - q.g_d_stderr),
                (q.d_gap * 1e6, q.g_d + q.g_d_stderr),
            ],
            BLACK,
        )
    }))
    .map_err(perr)?;
    ch.draw_series(
        p.iter()
            .map(|q| Circle::new((q.d_gap * 1e6, q.g_d), 4, BLACK.filled())),
    )
    .map_err(perr)?
    .label("fitted g_d (Eq. 12 + clearance_gain)")
    .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(perr)?;
    area.present().map_err(perr)?;
    Ok(())
}

/// Plot the breakage map (pulse amplitude per order and its norm versus severity).
pub fn plot_breakage_map(path: &Path, map: &BreakageMap, title: &str) -> Result<()> {
    crate::plotting::draw_by_extension!(path, (1000, 650), |area| draw_breakage(area, map, title))
        .unwrap_or_else(|| bail!("{}: plot format by extension: .svg or .png", path.display()))
}

fn draw_breakage<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    map: &BreakageMap,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(perr)?;
    let p = &map.points;
    let s1 = p.iter().fold(0.0f64, |m, q| m.max(q.severity));
    let top = p.iter().fold(1.0f64, |m, q| m.max(q.pulse_norm)) * 1.1 / 1e3;
    let top = top.max(1e-3);
    let mut ch = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..s1.max(0.1) * 1.05, (1e-3..top).log_scale())
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("breakage severity (fraction of addendum lost)")
        .y_desc("pulse k_km,m K_m (kPa, log)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let norm: Vec<(f64, f64)> = p
        .iter()
        .map(|q| (q.severity, (q.pulse_norm / 1e3).max(1e-3)))
        .collect();
    ch.draw_series(LineSeries::new(norm.clone(), BLACK.stroke_width(2)))
        .map_err(perr)?
        .label("peak |k_km K_m|, norm over orders")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    ch.draw_series(
        norm.iter()
            .map(|&(x, y)| Circle::new((x, y), 4, BLACK.filled())),
    )
    .map_err(perr)?;
    for m in 0..map.options.m.min(6) {
        let c = Palette99::pick(m).to_rgba();
        let pts: Vec<(f64, f64)> = p
            .iter()
            .map(|q| (q.severity, (q.pulse_rev1[m].abs() / 1e3).max(1e-3)))
            .collect();
        ch.draw_series(LineSeries::new(pts, c.stroke_width(1)))
            .map_err(perr)?
            .label(format!("once-per-rev content, order {}", m + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(perr)?;
    area.present().map_err(perr)?;
    Ok(())
}

/// Build both maps for the pump file `spec_path` and write `<out_stem>.map.json`,
/// `<out_stem>.clearance.csv/.svg`, `<out_stem>.breakage.csv/.svg`, and the healthy
/// reference fit `<out_stem>.reference.json` (a `--reference` for fits of this pump).
pub fn build_and_write_maps(
    spec_path: &Path,
    d_values: &[f64],
    severities: &[f64],
    clearance_opts: &MapOptions,
    breakage_opts: &MapOptions,
    out_stem: &Path,
) -> Result<PumpMap> {
    let spec = PumpSpec::load(spec_path)?;
    let clearance = clearance_map(&spec, d_values, clearance_opts)?;
    let breakage = if severities.is_empty() {
        None
    } else {
        Some(breakage_map(&spec, severities, breakage_opts)?)
    };
    let map = PumpMap {
        format: MAP_FORMAT,
        pump_file: spec_path.display().to_string(),
        pump_name: spec.name.clone(),
        teeth: spec.gear.teeth,
        rpm: spec.circuit.speed_rpm,
        clearance,
        breakage,
    };
    let with = |suffix: &str| -> PathBuf {
        let mut s = out_stem.as_os_str().to_owned();
        s.push(suffix);
        PathBuf::from(s)
    };
    save_map(&with(".map.json"), &map)?;
    std::fs::write(
        with(".reference.json"),
        serde_json::to_string_pretty(&map.clearance.reference)?,
    )?;
    write_clearance_csv(&with(".clearance.csv"), &map.clearance)?;
    plot_clearance_map(
        &with(".clearance.svg"),
        &map.clearance,
        &format!("{}: g_d vs side clearance", spec.name),
    )?;
    if let Some(b) = &map.breakage {
        write_breakage_csv(&with(".breakage.csv"), b)?;
        plot_breakage_map(
            &with(".breakage.svg"),
            b,
            &format!("{}: breakage pulse vs severity", spec.name),
        )?;
    }
    Ok(map)
}
