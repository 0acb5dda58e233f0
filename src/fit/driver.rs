//! The fit of one record: start from the spectrum, Levenberg–Marquardt over growing windows
//! (0.1 s → 0.4 → 1.6 → 6.4 → all: the error surface in f_r narrows as 1/T, so each window's
//! optimum is inside the next one's basin), multi-start over the breakage-pulse angle,
//! standard errors from the final Jacobian, canonical form.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::lm::levenberg_marquardt;
use super::problem::RecordProblem;
use super::screen::{screen, Near, ScreenStats};
use super::start::{speed_estimate, start_values, start_values_from};
use crate::model::Model;

/// Options of a fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Nominal shaft speed, Hz (a hint refined from the data).
    pub f_r_hint: f64,
    /// The hint is a tachometer measurement.
    pub tach: bool,
    /// Healthy reference: its mesh amplitudes a_h{m} are held (identifies g_d).
    pub reference: Option<BTreeMap<String, f64>>,
    /// Parameters held at given public values.
    pub hold: BTreeMap<String, f64>,
    /// Start from these public values instead of the spectrum (a previous fit).
    pub from: Option<BTreeMap<String, f64>>,
    /// Window lengths in seconds before the full record.
    pub windows: Vec<f64>,
    pub max_iter: usize,
    /// Report progress on stderr.
    pub progress: bool,
    /// Batch screen before each window ([`super::screen`]) on this backend; None: no screen.
    pub screen: Option<crate::batch::SharedBatch>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            f_r_hint: 17.5,
            tach: false,
            reference: None,
            hold: BTreeMap::new(),
            from: None,
            windows: vec![0.1, 0.4, 1.6, 6.4],
            max_iter: 200,
            progress: false,
            screen: None,
        }
    }
}

/// A fit's result, also the `fit` JSON object of INTERFACE.md.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitResult {
    pub record: String,
    pub model: Vec<String>,
    pub backend: String,
    pub n_samples: usize,
    pub fs: f64,
    /// Eq. 14, unit².
    pub j: f64,
    pub rel_error: f64,
    pub params: BTreeMap<String, f64>,
    /// NaN (written as null) where the Jacobian is singular.
    #[serde(deserialize_with = "nan_map")]
    pub stderr: BTreeMap<String, f64>,
    #[serde(default)]
    pub unit: String,
    #[serde(default)]
    pub teeth: u32,
    #[serde(default)]
    pub nl: usize,
    #[serde(default)]
    pub m: usize,
    #[serde(default)]
    pub n_free_params: usize,
    #[serde(default)]
    pub bic: f64,
    #[serde(default)]
    pub iterations: usize,
    #[serde(default)]
    pub converged: bool,
    #[serde(default)]
    pub seconds: f64,
    #[serde(default)]
    pub start: String,
    #[serde(default)]
    pub fixed: Vec<String>,
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Candidates the batch screen evaluated (0: no screen) and the windows where LM from
    /// the screen's candidate beat LM from the current point.
    #[serde(default)]
    pub screened: usize,
    #[serde(default)]
    pub screen_moves: usize,
    /// Seconds the screen's batch evaluations took.
    #[serde(default)]
    pub screen_seconds: f64,
}

/// Read a map whose values may be null (serde_json writes NaN as null) as NaN.
fn nan_map<'de, D: serde::Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    let m: BTreeMap<String, Option<f64>> = Deserialize::deserialize(d)?;
    Ok(m.into_iter()
        .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
        .collect())
}

impl FitResult {
    /// The parts of a fit's result that follow from the model, the (canonical) internal
    /// parameters `x`, their standard errors `se` (internal) and the samples: parameters and
    /// errors in public units, J, rel error, BIC, held parameters. Run details (iterations,
    /// time, start, record name, warnings) are left at their defaults for the caller.
    pub fn from_model(
        model: &Model,
        x: &[f64],
        se: &[f64],
        y: &[f64],
        fs: f64,
        j: f64,
    ) -> FitResult {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        let var: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
        let n_free = model.params.n_free();
        FitResult {
            record: String::new(),
            model: model.effect_names(),
            backend: "cpu".into(),
            n_samples: y.len(),
            fs,
            j,
            rel_error: j / var,
            params: model.params.to_public_map(x),
            stderr: model
                .params
                .specs
                .iter()
                .zip(x)
                .zip(se)
                .map(|((s, &v), &e)| (s.name.clone(), s.stderr_public(v, e)))
                .collect(),
            unit: "Pa".into(),
            teeth: model.config.teeth,
            nl: model.config.nl,
            m: model.config.m,
            n_free_params: n_free,
            bic: bic(j, y.len(), n_free),
            iterations: 0,
            converged: true,
            seconds: 0.0,
            start: String::new(),
            fixed: model
                .params
                .specs
                .iter()
                .filter(|s| s.fixed)
                .map(|s| s.name.clone())
                .collect(),
            warnings: Vec::new(),
            screened: 0,
            screen_moves: 0,
            screen_seconds: 0.0,
        }
    }
}

/// Outcome with the internal parameter vector (for chaining fits).
pub struct FitOutcome {
    pub result: FitResult,
    pub x: Vec<f64>,
}

/// BIC of a Gaussian least-squares fit: n ln(J/n) + k ln n.
pub fn bic(j: f64, n: usize, k: usize) -> f64 {
    let n = n as f64;
    n * (j / n).ln() + k as f64 * n.ln()
}

/// Fit `model` to the samples `y` (f_s `fs`).
pub fn fit_samples(model: &mut Model, y: &[f64], fs: f64, opts: &FitOptions) -> FitOutcome {
    let t0 = Instant::now();
    let p = model.n_params();
    let mut x = model.defaults();
    // Hold what the user or the reference fixes.
    let mut hold = opts.hold.clone();
    if let Some(r) = &opts.reference {
        for (k, v) in r {
            if k.starts_with("a_h") && model.params.index(k).is_some() {
                hold.insert(k.clone(), *v);
            }
        }
    }
    for (k, v) in &hold {
        if let Some(i) = model.params.index(k) {
            model.params.specs[i].fixed = true;
            x[i] = model.params.specs[i].to_internal(*v);
        }
    }
    // the spectrum's speed estimate at the caller's hint (made once: the screen's
    // alternative start below uses it too)
    let mut est_at_hint = None;
    let (start, info) = match &opts.from {
        Some(prev) => {
            // Previous fit: its values where the model has them, the spectrum for the rest.
            let hint = prev.get("f_r").copied().unwrap_or(opts.f_r_hint);
            let info = start_values(model, y, fs, hint, true, &mut x);
            let mut from = prev.clone();
            from.retain(|k, _| !hold.contains_key(k));
            model.params.set_from_public(&mut x, &from);
            (
                format!("previous fit (new parameters: {})", info.method),
                info,
            )
        }
        None => {
            let est = speed_estimate(model, y, fs, opts.f_r_hint);
            let info = start_values_from(model, y, fs, &est, opts.f_r_hint, opts.tach, &mut x);
            est_at_hint = Some(est);
            (info.method.clone(), info)
        }
    };
    // g_d start: the measured mesh lines (g_d·A_mH) against the reference A_mH, least squares.
    let g_d_start = |info: &super::start::StartInfo, x: &mut [f64]| {
        let (Some(r), Some(ig)) = (&opts.reference, model.params.index("g_d")) else {
            return;
        };
        if model.params.specs[ig].fixed {
            return;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for &(m, a) in &info.mesh_amplitudes {
            if let Some(v) = r.get(&format!("a_h{m}")) {
                num += a * v;
                den += v * v;
            }
        }
        if den > 0.0 {
            x[ig] = num / den;
        }
    };
    g_d_start(&info, &mut x);
    // Other starts the batch screen weighs against the first on the first window: the
    // spectrum's own speed when a tachometer or a previous fit gave it.
    // (Held parameters are already in x, and start_values leaves fixed ones alone.)
    let mut start = start;
    let mut alt: Option<(Vec<f64>, String)> = None;
    if opts.screen.is_some() && (opts.tach || opts.from.is_some()) {
        let mut xs = x.clone();
        let est = est_at_hint.unwrap_or_else(|| speed_estimate(model, y, fs, opts.f_r_hint));
        let info = start_values_from(model, y, fs, &est, opts.f_r_hint, false, &mut xs);
        g_d_start(&info, &mut xs);
        if (xs[model.i_fr] - x[model.i_fr]).abs() > 1e-9 * x[model.i_fr] {
            alt = Some((xs, format!("spectrum: {}", info.method)));
        }
    }
    let lm = super::problem::lm_options(model, opts.max_iter);
    let mut iterations = 0;
    let mut last = None;
    let mut windows: Vec<usize> = opts
        .windows
        .iter()
        .map(|w| (w * fs) as usize)
        .filter(|&n| n < y.len())
        .collect();
    windows.push(y.len());
    let pulse = model
        .params
        .index("theta_b")
        .filter(|&i| opts.from.is_none() && !model.params.specs[i].fixed);
    let mut stats = ScreenStats::default();
    let trace = std::env::var_os("PULSEFIT_TRACE").is_some();
    for (wi, &n) in windows.iter().enumerate() {
        // Starts of this window's LM: the current point, and the screen's pick when it
        // found a lower J (LM runs from both and the lower cost after LM wins: J before
        // LM ranks basins only roughly).
        let mut starts = vec![(x.clone(), None)];
        if let Some(b) = &opts.screen {
            let others = match &alt {
                Some((xs, _)) if wi == 0 => std::slice::from_ref(xs),
                _ => &[],
            };
            let mut xs = x.clone();
            // the angles on the two windows after the start, the frequencies on every one
            let near = (wi > 0).then(|| Near {
                t_prev: windows[wi - 1] as f64 / fs,
                angles: wi <= 2,
            });
            if let Some(k) = screen(model, &mut xs, near, others, &y[..n], fs, b, &mut stats) {
                starts.push((xs, Some(k)));
            }
            if trace {
                eprintln!(
                    "\n  window {:.1} s screen: {} candidates so far, {}",
                    n as f64 / fs,
                    stats.candidates,
                    if starts.len() > 1 {
                        "a candidate beat the current point"
                    } else {
                        "kept the current point"
                    }
                );
            }
        }
        let prob = RecordProblem::new(model, &y[..n], fs);
        if opts.progress {
            eprint!(
                "\rfit: window {}/{} ({:.1} s) ",
                wi + 1,
                windows.len(),
                n as f64 / fs
            );
        }
        if wi == 0 && pulse.is_some() {
            // The pulse angle is not in the spectrum's start: multi-start over θ_b, κ_b.
            let it = pulse.unwrap();
            let ik = model.params.idx("kappa_b");
            let kb_free = !model.params.specs[ik].fixed;
            let angles: Vec<(f64, f64)> = (0..8)
                .flat_map(|j| [(j as f64 * PI / 4.0, 4.0), (j as f64 * PI / 4.0, 16.0)])
                .collect();
            starts = starts
                .iter()
                .flat_map(|(xs, k)| {
                    angles.iter().map(move |&(tb, kb)| {
                        let mut xs = xs.clone();
                        xs[it] = tb;
                        if kb_free {
                            xs[ik] = kb;
                        }
                        (xs, *k)
                    })
                })
                .collect();
        }
        let tw = Instant::now();
        let (r, k) = starts
            .par_iter()
            .map(|(xs, k)| (levenberg_marquardt(&prob, xs, &lm), *k))
            .min_by(|a, b| a.0.cost.total_cmp(&b.0.cost))
            .unwrap();
        if let Some(k) = k {
            stats.moves += 1;
            if k > 0 {
                let label = alt.as_ref().map_or("", |a| a.1.as_str());
                start = format!("{label} (the batch screen preferred it to: {start})");
            }
        }
        iterations += r.iterations;
        x = r.x.clone();
        if trace {
            eprintln!(
                "\n  window {:.1} s: {} start(s), best {} iterations, {:.2} s, rel cost {:.4e} ({}){}",
                n as f64 / fs,
                starts.len(),
                r.iterations,
                tw.elapsed().as_secs_f64(),
                r.cost,
                r.reason,
                if k.is_some() { ", from the screen's candidate" } else { "" }
            );
        }
        last = Some(r);
    }
    // Standard errors: s² (R_Fᵀ R_F)⁻¹ over the free parameters, from the solver's last
    // linearization on the whole record (no extra Jacobian pass).
    let last = last.expect("the full-record window always runs");
    let j = last.cost;
    let se: Vec<f64> = (0..p)
        .map(|i| {
            if model.params.specs[i].fixed {
                0.0
            } else {
                last.stderr[i]
            }
        })
        .collect();
    model.canonicalize(&mut x);
    if opts.progress {
        eprintln!(
            "\rfit: done in {:.1} s, {} LM iterations          ",
            t0.elapsed().as_secs_f64(),
            iterations
        );
    }
    let mut warnings = if last.converged {
        Vec::new()
    } else {
        vec![format!(
            "Levenberg–Marquardt did not converge on the whole record: {}",
            last.reason
        )]
    };
    warnings.extend(stats.skipped.clone());
    let result = FitResult {
        iterations,
        converged: last.converged,
        seconds: t0.elapsed().as_secs_f64(),
        start,
        warnings,
        // what ran the screen (LM is always the CPU's)
        backend: match (&opts.screen, &stats.backend) {
            (_, Some(name)) => name.clone(),
            (Some(_), None) => "cpu (batch screen did not run)".into(),
            (None, None) => "cpu".into(),
        },
        screened: stats.candidates,
        screen_moves: stats.moves,
        screen_seconds: stats.seconds,
        ..FitResult::from_model(model, &x, &se, y, fs, j)
    };
    FitOutcome { result, x }
}
