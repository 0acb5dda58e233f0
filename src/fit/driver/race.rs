//! The race of starts: LM from each of one window's starts (every path's, the multi-start
//! and the screen's candidates together), in rounds, the clearly worse ones stopped between
//! rounds.

use rayon::prelude::*;

use super::{PRUNE_CHI2, RACE_ITER};
use crate::fit::lm::{levenberg_marquardt, levenberg_marquardt_resume, LmOptions, LmResult};
use crate::fit::problem::RecordProblem;

/// LM from each start, in parallel. With several starts, the race runs in rounds of
/// RACE_ITER iterations; after each, a start that has not converged and whose cost, less the
/// reduction its Gauss–Newton model still promises, is PRUNE_CHI2 σ̂² above the lowest cost
/// any start reached (σ̂² = that cost / samples) stops there: LM never raises a cost, so the
/// start that reached it ends at or below it, while the worse one is in a worse basin or far
/// from any and would run to its iteration limit (a screen's candidate that won in 7
/// iterations waited on 200 of the other start's; a wrong basin of the global search ran 200
/// iterations on each of two windows). The others resume where they stopped (their trust
/// region and damping kept: a cold restart re-shrinks the region and takes another path),
/// up to the full limit. Returns each start's result and whether it was stopped.
// `!(a <= b)` on purpose: a NaN cost is stopped too.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub(super) fn race(
    prob: &RecordProblem,
    starts: &[(Vec<f64>, Option<usize>)],
    lm: &LmOptions,
    n: usize,
) -> Vec<(LmResult, Option<usize>, bool)> {
    if starts.len() < 2 || lm.max_iter <= RACE_ITER {
        return starts
            .par_iter()
            .map(|(xs, k)| (levenberg_marquardt(prob, xs, lm), *k, false))
            .collect();
    }
    let upto = |it: usize| LmOptions {
        max_iter: it,
        ..lm.clone()
    };
    let mut cur: Vec<(LmResult, Option<usize>, bool)> = starts
        .par_iter()
        .map(|(xs, k)| (levenberg_marquardt(prob, xs, &upto(RACE_ITER)), *k, false))
        .collect();
    loop {
        let c_best = cur
            .iter()
            .map(|(r, _, _)| r.cost)
            .fold(f64::INFINITY, f64::min);
        let margin = PRUNE_CHI2 * c_best / n.max(1) as f64;
        for (r, _, stopped) in cur.iter_mut() {
            if *stopped || !r.at_iteration_limit() || r.iterations >= lm.max_iter {
                continue;
            }
            // what the Gauss–Newton model at its last point still promises, ‖Qᵀr‖²: a start
            // descending fast toward a better basin is not stopped for being behind (seed
            // 100214: the pulse's own basin 1.8e10 after 40 iterations and falling, a wrong
            // one converged at 1.6e10 stopped it)
            let promise = r
                .linearization
                .as_ref()
                .map_or(0.0, |l| l.qtr.norm_squared());
            if !(r.cost - promise <= c_best + margin) {
                *stopped = true;
            }
        }
        let going = |(r, _, stopped): &(LmResult, Option<usize>, bool)| {
            !*stopped && r.at_iteration_limit() && r.iterations < lm.max_iter
        };
        if !cur.iter().any(going) {
            break;
        }
        // the others go on from where they stopped (trust region and damping kept)
        cur.par_iter_mut()
            .filter(|c| going(c))
            .for_each(|(r, _, _)| {
                let more = RACE_ITER.min(lm.max_iter - r.iterations);
                *r = levenberg_marquardt_resume(prob, r, &upto(more));
            });
    }
    // a start NaN from the beginning is stopped too
    for (r, _, stopped) in cur.iter_mut() {
        if !(r.cost.is_finite()) {
            *stopped = true;
        }
    }
    cur
}
