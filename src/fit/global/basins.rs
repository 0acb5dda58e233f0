//! The last stage of the search: the kept basins (and the best one with its pulse at the
//! next-best angles) read back into model parameters on the last window, best first.

use rayon::prelude::*;

use super::frame::Frame;
use super::pulse::Alt;
use super::shaft::Kept;
use super::Basin;
use crate::batch::profile::profile_one;
use crate::model::basis::Relaxed;
use crate::observe::Trace;

/// The next-best pulses LM also starts from: the last window's, and the first window's
/// where they are not already taken (each grid misranks some records' angles; LM and the
/// prune by J settle it).
pub(super) fn alternatives(
    k: &Kept,
    alt_first: Vec<Alt>,
    mut alt_pulses: Vec<Alt>,
    alt_of: usize,
) -> Vec<Alt> {
    for a in alt_first {
        let best_th = k.bases.get(alt_of).map(|b| b[a.0]);
        let far = |th: f64| crate::model::wrap_angle(th - a.2).abs() > 0.6;
        if best_th.is_some_and(far) && alt_pulses.iter().all(|b| b.0 != a.0 || far(b.2)) {
            alt_pulses.push(a);
        }
    }
    alt_pulses
}

/// Read each basin back into model parameters (profile on the last window's `n` samples),
/// with the best basin's pulse at the next-best angles (refined by LM, pruned by J); best
/// first, and the start's own profiled J there.
pub(super) fn read_back(
    f: &Frame,
    k: &Kept,
    alt_pulses: &[Alt],
    alt_of: usize,
    n: usize,
) -> (Vec<Basin>, f64) {
    let (model, x0, fs) = (f.model, f.x0, f.fs);
    let (tied, yc, mean) = (&f.tied, &f.yc, f.mean);
    let read_back = |mut x: Vec<f64>| -> Basin {
        let pr = profile_one(tied, &x, &yc[..n], fs, 0);
        let r = Relaxed {
            basis: tied,
            coef: pr.coef.clone(),
        };
        model.apply_relaxed(&r, &mut x);
        x[model.i_c0] += mean;
        Basin { x, j: pr.j }
    };
    let mut xs: Vec<Vec<f64>> = k
        .kept
        .iter()
        .zip(&k.bases)
        .map(|((p, _), base)| f.make(p, base))
        .collect();
    if let (Some((p, _)), Some(base)) = (k.kept.get(alt_of), k.bases.get(alt_of)) {
        for &(ia, ik, th, kb) in alt_pulses {
            let mut x = f.make(p, base);
            x[ia] = th;
            if kb.is_finite() {
                x[ik] = kb;
            }
            xs.push(x);
        }
    }
    // (each a whole-window Gram: in parallel, and the start's beside them)
    let (mut basins, start_j) = rayon::join(
        || xs.into_par_iter().map(read_back).collect::<Vec<Basin>>(),
        || profile_one(tied, x0, &yc[..n], fs, 0).j,
    );
    basins.sort_by(|a, b| a.j.total_cmp(&b.j));
    trace(f, &basins, k.t);
    (basins, start_j)
}

/// The search's start and basins, for the fit trace.
fn trace(f: &Frame, basins: &[Basin], t: f64) {
    let obs = &f.opts.obs;
    if !obs.tracing(Trace::Fit) {
        return;
    }
    let (model, x0) = (f.model, f.x0);
    let get = |x: &[f64], k: &str| model.params.index(k).map_or(f64::NAN, |i| x[i]);
    obs.trace(
        Trace::Fit,
        &format!(
            "  search start: f_r {:.5} Hz, drift {:.4e} Hz/s, window {:.2} s",
            x0[model.i_fr],
            get(x0, "drift"),
            t
        ),
    );
    for (i, b) in basins.iter().enumerate() {
        obs.trace(
            Trace::Fit,
            &format!(
                "  search basin {}: profiled J {:.4e}, f_r {:.5} Hz, drift {:.4e} Hz/s, phi {:.3}, theta_b {:.3}, kappa_b {:.2}",
                i + 1,
                b.j,
                b.x[model.i_fr],
                get(&b.x, "drift"),
                get(&b.x, "phi"),
                get(&b.x, "theta_b"),
                get(&b.x, "kappa_b")
            ),
        );
    }
}
