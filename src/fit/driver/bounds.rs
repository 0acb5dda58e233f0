//! Stage "finish", its look inside the bounds: a fit that ends with a free parameter at a
//! bound restarts from a few interior values before it is done.

use rayon::prelude::*;

use super::RECORD_CHI2;
use crate::batch::profile::profile_one;
use crate::fit::lm::{levenberg_marquardt, LmOptions, LmResult};
use crate::fit::problem::{lm_options, RecordProblem};
use crate::model::basis::{Basis, Relaxed};
use crate::model::Model;

/// Fractions of a parameter's range where [`look_inside_bounds`] restarts.
const INSIDE: [f64; 4] = [1e-3, 4e-3, 1.6e-2, 6.4e-2];

/// A fit that ends with a free parameter at a bound (a squared one, √K_m, also within 1e-3
/// of its range of it) looks
/// into the interior before it is done (issue 27): s = √K_m = 0 is a stationary point of the
/// parameterisation (K_m = s²: the pulse k_km,m s² has no gradient there), so LM stops at the
/// bound with f_r absorbing a small carrier shift (z Δf_r = s). From a few interior values of
/// the parameter ([`INSIDE`] of its range; for the mesh shift with f_r moved back along the
/// valley, z f_r + s held), the linear parameters re-solved on the profiled basis as the
/// global search reads its basins back, LM runs on the whole record; the lowest J wins.
/// Returns a note and the LM iterations spent, None where nothing was at a bound.
pub(super) fn look_inside_bounds(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &mut Vec<f64>,
    last: &mut LmResult,
    max_iter: usize,
) -> Option<(String, usize)> {
    let specs = &model.params.specs;
    let ends: Vec<(usize, bool)> = (0..x.len())
        .filter(|&i| !specs[i].fixed && (specs[i].upper - specs[i].lower).is_finite())
        .filter_map(|i| {
            let s = &specs[i];
            // at the bound as the fit reports it; a squared parameter (s = √K_m, whose
            // stationary point is its bound 0) also within 1e-3 of its range of it
            let tol = match s.transform {
                crate::model::params::Transform::Square => 1e-3 * (s.upper - s.lower),
                _ => 1e-9 * (s.upper - s.lower).abs().clamp(1e-9, 1e6),
            };
            if x[i] <= s.lower + tol {
                Some((i, true))
            } else if x[i] >= s.upper - tol {
                Some((i, false))
            } else {
                None
            }
        })
        .collect();
    if ends.is_empty() {
        return None;
    }
    let starts = inside_starts(model, y, fs, x, &ends);
    let prob = RecordProblem::new(model, y, fs);
    let lm = LmOptions {
        chi2_tol: RECORD_CHI2,
        ..lm_options(model, max_iter)
    };
    let res: Vec<LmResult> = starts
        .par_iter()
        .map(|x0| levenberg_marquardt(&prob, x0, &lm))
        .collect();
    let its = res.iter().map(|r| r.iterations).sum();
    let names: Vec<String> = ends.iter().map(|&(i, _)| specs[i].name.clone()).collect();
    let best = res.into_iter().min_by(|a, b| a.cost.total_cmp(&b.cost))?;
    let j0 = last.cost;
    // a gain below one noise variance σ̂² = J/N is no evidence against the bound
    let sigma2 = j0 / y.len().max(1) as f64;
    if best.cost < j0 - sigma2 {
        let note = format!(
            "{} ended at or next to a bound; a restart from inside found a lower J ({:.6e} against {:.6e}, {:.1} σ² lower) and wins",
            names.join(", "),
            best.cost,
            j0,
            (j0 - best.cost) / sigma2
        );
        *x = best.x.clone();
        *last = best;
        Some((note, its))
    } else {
        Some((
            format!(
                "{} ended at or next to a bound; restarts from inside found no J lower by a noise variance (best {:.6e} against {:.6e}): the bound stands",
                names.join(", "),
                best.cost,
                j0
            ),
            its,
        ))
    }
}

/// The restarts of [`look_inside_bounds`]: each parameter at a bound (`ends`: index, at the
/// lower one) at the [`INSIDE`] fractions of its range, the linear parameters re-solved.
fn inside_starts(
    model: &Model,
    y: &[f64],
    fs: f64,
    x: &[f64],
    ends: &[(usize, bool)],
) -> Vec<Vec<f64>> {
    let specs = &model.params.specs;
    let shift = model.effects.iter().find_map(|e| e.mesh_shift_param());
    let z = model.config.teeth as f64;
    let basis = Basis::new(model, fs, x[model.i_fr] * 1.01);
    let phi_held = basis.i_phi.filter(|&i| specs[i].fixed).map(|i| x[i]);
    let tied = basis.with_ties(phi_held);
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let mut starts = Vec::new();
    for &(i, low) in ends {
        for f in INSIDE {
            let s = &specs[i];
            let v = if low {
                s.lower + f * (s.upper - s.lower)
            } else {
                s.upper - f * (s.upper - s.lower)
            };
            let mut x0 = x.to_vec();
            if Some(i) == shift && !specs[model.i_fr].fixed {
                x0[model.i_fr] -= (v - x[i]) / z;
            }
            x0[i] = v;
            let pr = profile_one(&tied, &x0, &yc, fs, 0);
            model.apply_relaxed(
                &Relaxed {
                    basis: &tied,
                    coef: pr.coef,
                },
                &mut x0,
            );
            x0[model.i_c0] += mean;
            x0[i] = v;
            starts.push(x0);
        }
    }
    starts
}
