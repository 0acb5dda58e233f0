//! Sensitivity of a fitted record: how J and each mesh harmonic respond to each fault
//! parameter around the optimum (profile curves evaluated on a batch backend), the
//! parameter correlation matrix from the Jacobian at the optimum, and each fault
//! parameter's profile likelihood ([`profile_likelihood`]: J with every other parameter
//! re-fitted, its likelihood-ratio intervals beside the Jacobian's ±SE).

use std::path::Path;

use crate::error::{Error, Result};
use crate::{bail, fail};
use plotters::prelude::*;
use serde::Serialize;

use crate::batch::BatchEvaluator;
use crate::fit::lm::{covariance, LeastSquaresProblem};
use crate::fit::problem::RecordProblem;
use crate::model::effects::mesh_shift_param;
use crate::model::{Model, CATALOG};
use crate::spectrum::lines_at;

/// Fault parameters profiled by default: each effect's (`Effect::fault_params`), its
/// effects in catalog order (then any not in the catalog), each once, where the model has
/// them free.
pub fn fault_params(model: &Model) -> Vec<String> {
    let rank = |e: &&Box<dyn crate::model::Effect>| {
        CATALOG
            .iter()
            .position(|c| *c == e.name())
            .unwrap_or(CATALOG.len())
    };
    let mut effects: Vec<_> = model.effects.iter().collect();
    effects.sort_by_key(rank);
    let mut out: Vec<String> = Vec::new();
    for name in effects.iter().flat_map(|e| e.fault_params()) {
        let free = model
            .params
            .index(&name)
            .is_some_and(|i| !model.params.specs[i].fixed);
        if free && !out.contains(&name) {
            out.push(name);
        }
    }
    out
}

#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    pub name: String,
    /// Public values along the profile (the optimum is the middle point).
    pub values: Vec<f64>,
    /// J(value) / J(optimum) − 1.
    pub rel_dj: Vec<f64>,
    /// Amplitude of the model's mesh line m (index m−1) at each value, unit of the record.
    pub mesh_amp: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Sensitivity {
    pub j0: f64,
    pub profiles: Vec<Profile>,
    /// Free parameters, in the order of `correlation`.
    pub names: Vec<String>,
    pub correlation: Vec<Vec<f64>>,
    pub stderr: Vec<f64>,
    /// Profile likelihoods of the profiled parameters ([`profile_likelihood`]; empty when
    /// not asked for).
    pub likelihood: Vec<LrProfile>,
}

/// Profiles of `params` over ±`span`·|value| (±5 standard errors for a zero value), with
/// `points` points each (odd: the optimum is one of them).
pub fn sensitivity(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &[f64],
    params: &[String],
    span: f64,
    points: usize,
    backend: &mut dyn BatchEvaluator,
) -> Result<Sensitivity> {
    let p = model.n_params();
    let prob = RecordProblem::new(model, y, fs);
    let lin = prob.linearize(x);
    let free: Vec<usize> = (0..p).filter(|&i| !model.params.specs[i].fixed).collect();
    let (cov, se) = covariance(&lin, &free);
    let cov =
        cov.ok_or_else(|| fail!("the Jacobian at the optimum is singular: no correlation matrix"))?;
    let names: Vec<String> = free
        .iter()
        .map(|&i| model.params.specs[i].name.clone())
        .collect();
    let correlation: Vec<Vec<f64>> = free
        .iter()
        .map(|&i| {
            free.iter()
                .map(|&j| cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt().max(1e-300))
                .collect()
        })
        .collect();
    let points = points.max(3) | 1;
    let idx = free_indices(model, params)?;
    // all profile points as one batch of candidates
    let mut cands = Vec::new();
    let mut vals = Vec::new();
    for &i in &idx {
        let spec = &model.params.specs[i];
        let v0 = spec.to_public(x[i]);
        let half = if v0 != 0.0 {
            span * v0.abs()
        } else {
            5.0 * spec.stderr_public(x[i], se[i]).max(1e-12)
        };
        let mut vs = Vec::new();
        for k in 0..points {
            let v = v0 - half + 2.0 * half * k as f64 / (points - 1) as f64;
            let v = v.clamp(
                spec.to_public(spec.lower.max(-1e300)),
                spec.to_public(spec.upper.min(1e300)).max(v0),
            );
            let mut xc = x.to_vec();
            xc[i] = spec.to_internal(v);
            cands.extend_from_slice(&xc);
            vs.push(v);
        }
        vals.push(vs);
    }
    let mut all = cands.clone();
    all.extend_from_slice(x);
    let js = backend
        .evaluate(model, y, fs, &all)
        .map_err(|e| fail!("batch evaluation: {e}"))?;
    let j0 = *js.last().unwrap();
    // mesh-line response: project a 4-s stretch of the model signal on its mesh lines
    let nseg = y.len().min((4.0 * fs) as usize);
    let z = model.config.teeth as f64;
    let orders: Vec<usize> = (1..=model.config.m_total())
        .filter(|m| model.params.index(&format!("a_h{m}")).is_some())
        .collect();
    let mut profiles = Vec::new();
    for (pi, &i) in idx.iter().enumerate() {
        let mut mesh_amp = Vec::new();
        for k in 0..points {
            let xc = &cands[(pi * points + k) * p..(pi * points + k + 1) * p];
            let mut sig = vec![0.0; nseg];
            model.eval_range(xc, fs, 0, &mut sig);
            let s = mesh_shift_param(&model.effects)
                .map(|j| xc[j])
                .unwrap_or(0.0);
            let fm = z * xc[model.i_fr] + s;
            let freqs: Vec<f64> = orders
                .iter()
                .map(|&m| m as f64 * fm)
                .filter(|f| *f < fs / 2.0)
                .collect();
            mesh_amp.push(
                lines_at(&sig, fs, &freqs)
                    .iter()
                    .map(|l| l.amplitude)
                    .collect(),
            );
        }
        let rel_dj = (0..points)
            .map(|k| js[pi * points + k] / j0 - 1.0)
            .collect();
        profiles.push(Profile {
            name: model.params.specs[i].name.clone(),
            values: vals[pi].clone(),
            rel_dj,
            mesh_amp,
        });
    }
    let stderr = free
        .iter()
        .map(|&i| model.params.specs[i].stderr_public(x[i], se[i]))
        .collect();
    Ok(Sensitivity {
        j0,
        profiles,
        names,
        correlation,
        stderr,
        likelihood: Vec::new(),
    })
}

/// χ²₁ quantiles of the likelihood-ratio intervals: 68 % and 95 %.
pub const CHI2_68: f64 = 0.988_946;
pub const CHI2_95: f64 = 3.841_459;

/// Steps of a profile-likelihood walk, in Jacobian standard errors from the optimum.
const LR_STEPS: [f64; 11] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0, 12.0];

/// One parameter's profile likelihood: ΔJ(v) = min over every other free parameter of
/// J − J₀, in units of σ̂² = J₀/(N − p); its likelihood-ratio intervals (ΔJ = σ̂²·χ²₁
/// quantile) beside the Jacobian's ±z·SE. Public values throughout.
#[derive(Debug, Clone, Serialize)]
pub struct LrProfile {
    pub name: String,
    pub value: f64,
    /// The Jacobian's standard error (public, delta method).
    pub stderr: f64,
    /// Profile points, sorted by value (the optimum among them, ΔJ 0).
    pub values: Vec<f64>,
    pub dj_sigma2: Vec<f64>,
    /// Likelihood-ratio intervals, 68 % and 95 % (a bound where the profile stays below the
    /// level up to it).
    pub lr68: (f64, f64),
    pub lr95: (f64, f64),
    /// ±z·SE intervals (z = √χ²₁ quantile: 0.994, 1.960).
    pub se68: (f64, f64),
    pub se95: (f64, f64),
    /// The 95 % interval's lower / upper end is the parameter's bound.
    pub at_bound: (bool, bool),
    /// Where the two 95 % intervals disagree (an end more than 25 % of z·SE apart): "bound"
    /// (an end at or past a bound) or "nonlinear"; None where they agree.
    pub disagree: Option<String>,
}

/// Profile likelihood of each of `params` around the fit `x` (internal values): from the
/// optimum outwards in steps of its Jacobian standard error ([`LR_STEPS`]), each point an LM
/// fit of every other free parameter on the whole record with this one held (warm-started
/// from the previous point), until ΔJ passes the 95 % level with a margin or the bound is
/// reached; the interval ends interpolated in √ΔJ (linear in the value for a quadratic
/// profile). Parameters run in parallel.
pub fn profile_likelihood(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &[f64],
    params: &[String],
) -> Result<Vec<LrProfile>> {
    use rayon::prelude::*;
    let p = model.n_params();
    let prob = RecordProblem::new(model, y, fs);
    let lin = prob.linearize(x);
    let fixed = model.params.fixed();
    let free: Vec<usize> = (0..p).filter(|&i| !fixed[i]).collect();
    let (_, se) = covariance(&lin, &free);
    let j0 = prob.cost(x);
    let dof = y.len().saturating_sub(free.len()).max(1) as f64;
    let sigma2 = j0 / dof;
    let idx = free_indices(model, params)?;
    let out = idx
        .par_iter()
        .map(|&i| {
            let spec = &model.params.specs[i];
            let range = spec.upper - spec.lower;
            let h = if se[i].is_finite() && se[i] > 0.0 {
                se[i]
            } else {
                1e-3 * (x[i].abs() + 1e-6)
            };
            let mut lm = crate::fit::problem::lm_options(model, 60);
            let mut fx = fixed.clone();
            fx[i] = true;
            lm.fixed = Some(fx);
            // (internal value, ΔJ/σ²) per side, from the optimum outwards
            let mut sides: Vec<(Vec<(f64, f64)>, bool)> = Vec::new();
            for dir in [-1.0, 1.0] {
                let mut pts = vec![(x[i], 0.0)];
                let mut prev = x.to_vec();
                let mut hit = false;
                for t in LR_STEPS {
                    let mut v = x[i] + dir * t * h;
                    let bound = if dir < 0.0 { spec.lower } else { spec.upper };
                    if (dir < 0.0 && v <= bound) || (dir > 0.0 && v >= bound) {
                        if !bound.is_finite() || !range.is_finite() {
                            break;
                        }
                        v = bound;
                        hit = true;
                    }
                    let mut x0 = prev.clone();
                    x0[i] = v;
                    let r = crate::fit::lm::levenberg_marquardt(&prob, &x0, &lm);
                    let dj = ((r.cost - j0) / sigma2).max(0.0);
                    pts.push((v, dj));
                    prev = r.x;
                    if hit || dj > 1.5 * CHI2_95 {
                        break;
                    }
                }
                sides.push((pts, hit));
            }
            // the end of a side at `level`: the first crossing, else its last point
            let end = |pts: &[(f64, f64)], hit: bool, level: f64| -> (f64, bool) {
                for w in pts.windows(2) {
                    let ((va, da), (vb, db)) = (w[0], w[1]);
                    if db >= level {
                        let (ra, rb) = (da.sqrt(), db.sqrt());
                        let f = if rb > ra {
                            (level.sqrt() - ra) / (rb - ra)
                        } else {
                            1.0
                        };
                        return (va + f * (vb - va), false);
                    }
                }
                (pts.last().map(|p| p.0).unwrap_or(x[i]), hit)
            };
            let pubv = |v: f64| spec.to_public(v);
            let ends = |level: f64| {
                let (lo, blo) = end(&sides[0].0, sides[0].1, level);
                let (hi, bhi) = end(&sides[1].0, sides[1].1, level);
                // a square transform folds at 0: the public interval's ends are ordered
                let (a, b) = (pubv(lo), pubv(hi));
                ((a.min(b), a.max(b)), (blo, bhi))
            };
            let (lr68, _) = ends(CHI2_68);
            let (lr95, at_bound) = ends(CHI2_95);
            let v0 = spec.to_public(x[i]);
            let se_pub = spec.stderr_public(x[i], se[i]);
            let z = |c: f64| c.sqrt() * se_pub;
            let se68 = (v0 - z(CHI2_68), v0 + z(CHI2_68));
            let se95 = (v0 - z(CHI2_95), v0 + z(CHI2_95));
            let (pub_lo, pub_hi) = (spec.to_public(spec.lower), spec.to_public(spec.upper));
            let tol = 0.25 * z(CHI2_95);
            let lo_off = (lr95.0 - se95.0).abs() > tol;
            let hi_off = (lr95.1 - se95.1).abs() > tol;
            let disagree = if (lo_off && (at_bound.0 || se95.0 < pub_lo))
                || (hi_off && (at_bound.1 || se95.1 > pub_hi))
            {
                Some("bound".to_string())
            } else if lo_off || hi_off || !se_pub.is_finite() {
                Some("nonlinear".to_string())
            } else {
                None
            };
            let mut pts: Vec<(f64, f64)> = sides
                .iter()
                .flat_map(|(p, _)| p.iter().skip(1).map(|&(v, d)| (pubv(v), d)))
                .collect();
            pts.push((v0, 0.0));
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            LrProfile {
                name: spec.name.clone(),
                value: v0,
                stderr: se_pub,
                values: pts.iter().map(|p| p.0).collect(),
                dj_sigma2: pts.iter().map(|p| p.1).collect(),
                lr68,
                lr95,
                se68,
                se95,
                at_bound,
                disagree,
            }
        })
        .collect();
    Ok(out)
}

/// The profile likelihoods as one SVG/PNG, one panel per parameter: ΔJ/σ̂² against the
/// value, the χ²₁ levels (68 %, 95 %), the likelihood-ratio intervals (blue) and ±z·SE
/// (red), marked where they disagree.
pub fn plot_likelihood(lr: &[LrProfile], path: &Path) -> Result<()> {
    let rows = lr.len().max(1) as u32;
    crate::plotting::draw_by_extension!(path, (900, 280 * rows), |root| draw_lr(root, lr))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))
}

fn draw_lr<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    lr: &[LrProfile],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((lr.len().max(1), 1));
    for (r, pr) in lr.iter().enumerate() {
        let mut lo = pr.values.iter().cloned().fold(f64::INFINITY, f64::min);
        let mut hi = pr.values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        for v in [pr.se95.0, pr.se95.1] {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !(hi > lo) {
            lo -= 1.0;
            hi += 1.0;
        }
        let ymax = pr
            .dj_sigma2
            .iter()
            .cloned()
            .fold(1.5 * CHI2_95, f64::max)
            .min(4.0 * CHI2_95);
        let tag = match &pr.disagree {
            Some(w) => format!(" — LR and ±SE disagree ({w})"),
            None => String::new(),
        };
        let mut ch = ChartBuilder::on(&panels[r])
            .caption(
                format!("profile likelihood ΔJ/σ̂² vs {}{tag}", pr.name),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, 0.0..ymax)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        ch.draw_series(LineSeries::new(
            pr.values
                .iter()
                .cloned()
                .zip(pr.dj_sigma2.iter().map(|d| d.min(ymax))),
            BLUE.stroke_width(2),
        ))
        .map_err(perr)?;
        for (level, (a, b), (c, d)) in [(CHI2_68, pr.lr68, pr.se68), (CHI2_95, pr.lr95, pr.se95)] {
            ch.draw_series(LineSeries::new(
                [(lo, level), (hi, level)],
                BLACK.mix(0.3).stroke_width(1),
            ))
            .map_err(perr)?;
            ch.draw_series(LineSeries::new(
                [(a, level), (b, level)],
                BLUE.stroke_width(4),
            ))
            .map_err(perr)?;
            ch.draw_series(LineSeries::new(
                [(c.max(lo), level * 1.06), (d.min(hi), level * 1.06)],
                RED.stroke_width(3),
            ))
            .map_err(perr)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Profiles (ΔJ/J and mesh amplitudes relative to the optimum) as one SVG/PNG, one row per
/// parameter; the correlation matrix as a heatmap in `corr_path`.
pub fn plot(s: &Sensitivity, path: &Path, corr_path: &Path) -> Result<()> {
    let rows = s.profiles.len().max(1) as u32;
    crate::plotting::draw_by_extension!(path, (1000, 260 * rows), |root| draw_profiles(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", path.display()))?;
    crate::plotting::draw_by_extension!(corr_path, (900, 900), |root| draw_corr(root, s))
        .unwrap_or_else(|| bail!("{}: plot must be .svg or .png", corr_path.display()))?;
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> Error {
    fail!("plot: {e}")
}

fn draw_profiles<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((s.profiles.len().max(1), 2));
    for (r, pr) in s.profiles.iter().enumerate() {
        let (lo, hi) = (pr.values[0], *pr.values.last().unwrap());
        let xr = if hi > lo { lo..hi } else { lo - 1.0..lo + 1.0 };
        let ymax = pr.rel_dj.iter().cloned().fold(1e-12, f64::max);
        let mut ch = ChartBuilder::on(&panels[2 * r])
            .caption(format!("ΔJ/J₀ vs {}", pr.name), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr.clone(), -0.05 * ymax..ymax * 1.05)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        ch.draw_series(LineSeries::new(
            pr.values.iter().cloned().zip(pr.rel_dj.iter().cloned()),
            BLUE.stroke_width(2),
        ))
        .map_err(perr)?;
        let mid = pr.values.len() / 2;
        let norm: Vec<f64> = pr.mesh_amp[mid].clone();
        let (mut amin, mut amax) = (f64::MAX, f64::MIN);
        for row in &pr.mesh_amp {
            for (a, n) in row.iter().zip(&norm) {
                let v = if *n > 0.0 { a / n } else { 1.0 };
                amin = amin.min(v);
                amax = amax.max(v);
            }
        }
        if !(amax > amin) {
            amin -= 0.01;
            amax += 0.01;
        }
        let mut ch2 = ChartBuilder::on(&panels[2 * r + 1])
            .caption(
                format!("mesh line amplitudes A_m / A_m(opt) vs {}", pr.name),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(xr, amin..amax)
            .map_err(perr)?;
        ch2.configure_mesh()
            .x_desc(pr.name.as_str())
            .draw()
            .map_err(perr)?;
        for m in 0..norm.len() {
            let col = Palette99::pick(m);
            ch2.draw_series(LineSeries::new(
                pr.values
                    .iter()
                    .zip(&pr.mesh_amp)
                    .map(|(v, row)| (*v, if norm[m] > 0.0 { row[m] / norm[m] } else { 1.0 })),
                col.stroke_width(2),
            ))
            .map_err(perr)?
            .label(format!("m = {}", m + 1))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], col.stroke_width(2)));
        }
        ch2.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

fn draw_corr<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Sensitivity,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(perr)?;
    let n = s.names.len();
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "parameter correlation (blue −1 … white 0 … red +1)",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(70)
        .y_label_area_size(70)
        .build_cartesian_2d(0..n, 0..n)
        .map_err(perr)?;
    let names = s.names.clone();
    let names2 = s.names.clone();
    ch.configure_mesh()
        .disable_mesh()
        .x_labels(n)
        .y_labels(n)
        .x_label_formatter(&move |i| names.get(*i).cloned().unwrap_or_default())
        .y_label_formatter(&move |i| names2.get(*i).cloned().unwrap_or_default())
        .x_label_style(("sans-serif", 10))
        .y_label_style(("sans-serif", 10))
        .draw()
        .map_err(perr)?;
    ch.draw_series(
        (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| {
                let c = s.correlation[i][j].clamp(-1.0, 1.0);
                let col = if c >= 0.0 {
                    RGBColor(255, (255.0 * (1.0 - c)) as u8, (255.0 * (1.0 - c)) as u8)
                } else {
                    RGBColor((255.0 * (1.0 + c)) as u8, (255.0 * (1.0 + c)) as u8, 255)
                };
                Rectangle::new([(i, n - 1 - j), (i + 1, n - j)], col.filled())
            }),
    )
    .map_err(perr)?;
    root.present().map_err(perr)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::model::{Model, ModelConfig};

    /// The default profiles are the effects' fault parameters in catalog order, free ones
    /// only: the spec's order does not change them.
    #[test]
    fn fault_params_come_from_the_effects() {
        let names =
            |e: &[&str]| super::fault_params(&Model::new(e, ModelConfig::default()).unwrap());
        let breakage = [
            "rotation",
            "mesh",
            "breakage_pulse",
            "breakage_shift",
            "mesh_fm",
            "mesh_am",
        ];
        assert_eq!(
            names(&breakage),
            ["am1", "beta1", "k_m", "k_km1", "theta_b", "kappa_b"]
        );
        // the whole catalog: every effect's, in catalog order
        assert_eq!(
            names(crate::model::CATALOG),
            ["am1", "beta1", "g_d", "k_m", "k_km1", "theta_b", "kappa_b", "drift", "a_rp"]
        );
        assert!(names(&["rotation", "mesh"]).is_empty());
    }
}

/// Model indices of the named parameters, each free in this fit (else the error names it).
fn free_indices(model: &Model, params: &[String]) -> Result<Vec<usize>> {
    params
        .iter()
        .map(|name| {
            let i = model
                .params
                .index(name)
                .ok_or_else(|| fail!("sensitivity: the model has no parameter '{name}'"))?;
            if model.params.specs[i].fixed {
                bail!("sensitivity: '{name}' is held in this fit");
            }
            Ok(i)
        })
        .collect()
}
