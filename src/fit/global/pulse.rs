//! The breakage stages of the search: the pulse's angle and width gridded (on the tied
//! basis) at the best basin of the first window and again at every kept basin on the last,
//! and, with a narrow pulse and a carrier shift, extra frequency stages that resolve f_r
//! by the pulse's far lines.

use std::f64::consts::PI;

use super::frame::Frame;
use super::shaft::{refine, Kept};
use super::{Point, ALT_PULSES};

/// A next-best pulse: (angle index, width index, θ_b, κ_b).
pub(super) type Alt = (usize, usize, f64, f64);

/// Each effect with a pulse names its angle and width (Effect::pulse): the free ones.
pub(super) fn pulses(f: &Frame) -> Vec<(usize, usize)> {
    let model = f.model;
    model
        .effects
        .iter()
        .filter_map(|e| e.pulse())
        .filter_map(|(a, k)| Some((model.params.index(a)?, model.params.index(k)?)))
        .filter(|&(a, _)| !f.fixed[a])
        .collect()
}

/// Pulse angle and width: a coarse θ × κ grid, then two finer ones around the best point
/// (the pulse width 1/√κ can be narrower than the coarse step). Sets the pulse of `base`
/// and returns the best J with the next-best distinct angles of the coarse grid (a pulse's
/// J in θ_b has side minima where the comb's phases nearly line up again: LM starts there
/// too).
pub(super) fn pulse_grid(
    f: &Frame,
    pulses: &[(usize, usize)],
    p: &Point,
    base: &mut [f64],
    n: usize,
    count: &mut usize,
) -> (f64, Vec<Alt>) {
    let mut j_best = f64::INFINITY;
    let mut alts: Vec<Alt> = Vec::new();
    for &(ia, ik) in pulses {
        let kappas: Vec<f64> = if f.fixed[ik] {
            vec![f64::NAN]
        } else {
            vec![1.5, 4.0, 10.0, 25.0, 60.0]
        };
        let mut grid: Vec<(f64, f64)> = kappas
            .iter()
            .flat_map(|&kb| {
                let n_ang = angles_for(kb);
                (0..n_ang).map(move |a| (-PI + 2.0 * PI * a as f64 / n_ang as f64, kb))
            })
            .collect();
        // (the distinct next-best angles are counted on the coarsest grid's step)
        let step_coarse = 2.0 * PI / 16.0;
        let mut step_a = step_coarse;
        for round in 0..3 {
            let cands: Vec<Vec<f64>> = grid
                .iter()
                .map(|&(th, kb)| {
                    let mut x = f.make(p, base);
                    x[ia] = th;
                    if kb.is_finite() {
                        x[ik] = kb;
                    }
                    x
                })
                .collect();
            let pr = f.eval_in(&f.tied, &cands, n, count);
            let best = (0..pr.len())
                .min_by(|&a, &b| pr[a].j.total_cmp(&pr[b].j))
                .unwrap();
            let (th, kb) = grid[best];
            if round == 0 {
                let js: Vec<f64> = pr.iter().map(|q| q.j).collect();
                next_best(&grid, &js, th, step_coarse, (ia, ik), &mut alts);
            }
            base[ia] = th;
            if kb.is_finite() {
                base[ik] = kb;
            }
            j_best = pr[best].j;
            if round == 0 {
                step_a = 2.0 * PI / angles_for(kb) as f64;
            }
            step_a /= 3.0;
            grid = finer(th, kb, step_a);
        }
    }
    (j_best, alts)
}

/// Angles at most ~0.8 pulse widths (1/√κ) apart for each width, 16 at least: a narrow
/// pulse between two angles of a coarser grid is not seen at all (seed 100296 of the long
/// run, κ_b 48: every basin a wide pulse elsewhere).
fn angles_for(kb: f64) -> usize {
    if kb.is_finite() {
        ((2.0 * PI * kb.sqrt() / 1.25).ceil() as usize).max(16)
    } else {
        16
    }
}

/// The next finer grid around (θ, κ): ±2 angle steps, κ × 0.7, 1, 1.4.
fn finer(th: f64, kb: f64, step_a: f64) -> Vec<(f64, f64)> {
    (-2..=2)
        .flat_map(|i| {
            let k: Vec<f64> = if kb.is_finite() {
                [0.7, 1.0, 1.4]
                    .iter()
                    .map(|f| (kb * f).clamp(1.0, 400.0))
                    .collect()
            } else {
                vec![kb]
            };
            k.into_iter().map(move |kk| (th + i as f64 * step_a, kk))
        })
        .collect()
}

/// The coarse grid's next-best angles more than 1.5 coarse steps from each other and from
/// the best `th`, up to [`ALT_PULSES`].
fn next_best(
    grid: &[(f64, f64)],
    js: &[f64],
    th: f64,
    step_coarse: f64,
    (ia, ik): (usize, usize),
    alts: &mut Vec<Alt>,
) {
    let mut order: Vec<usize> = (0..js.len()).collect();
    order.sort_by(|&a, &b| js[a].total_cmp(&js[b]));
    let mut taken = vec![th];
    for i in order {
        let (t2, k2) = grid[i];
        if taken
            .iter()
            .all(|&u| crate::model::wrap_angle(u - t2).abs() > 1.5 * step_coarse)
        {
            taken.push(t2);
            alts.push((ia, ik, t2, k2));
        }
        if taken.len() > ALT_PULSES {
            break;
        }
    }
}

/// The pulse on the best basin of the first window (the others take its pick): the
/// frequency refinement then sees the pulse's lines. Returns its next-best angles.
pub(super) fn first_basin(
    f: &Frame,
    pulses: &[(usize, usize)],
    k: &mut Kept,
    n0: usize,
    count: &mut usize,
) -> Vec<Alt> {
    if pulses.is_empty() {
        return Vec::new();
    }
    let p = k.kept[0].0;
    let (j, alts) = pulse_grid(f, pulses, &p, &mut k.bases[0], n0, count);
    k.kept[0].1 = j;
    let b0 = k.bases[0].clone();
    for b in k.bases.iter_mut().skip(1) {
        for &(ia, ik) in pulses {
            b[ia] = b0[ia];
            b[ik] = b0[ik];
        }
    }
    alts
}

/// The pulse again, at every kept basin on the last window (`n` samples): the first window
/// spans a few revolutions, too few to rank pulse angles reliably (a wrong pick there ended
/// fits in a pulse local minimum, κ_b at its bound); the next-best angles come from the
/// best basin. Returns them and that basin's index (usize::MAX without a pulse).
pub(super) fn every_basin(
    f: &Frame,
    pulses: &[(usize, usize)],
    k: &mut Kept,
    n: usize,
    count: &mut usize,
) -> (Vec<Alt>, usize) {
    let mut alt_pulses: Vec<Alt> = Vec::new();
    let mut alt_of = usize::MAX;
    if !pulses.is_empty() {
        let mut j_min = f64::INFINITY;
        for bi in 0..k.kept.len() {
            let p = k.kept[bi].0;
            let (j, alts) = pulse_grid(f, pulses, &p, &mut k.bases[bi], n, count);
            k.kept[bi].1 = j;
            if j < j_min {
                j_min = j;
                alt_pulses = alts;
                alt_of = bi;
            }
        }
    }
    (alt_pulses, alt_of)
}

/// A narrow pulse puts lines out to ±2.5√κ f_r around each carrier (b's harmonics fall as
/// e^(−k²/2κ)), further than the sidebands that set the f_r steps: they resolve f_r (at a
/// fixed carrier frequency) far better. Each basin gets extra stages on the last window,
/// halving the steps until the f_r step is a third of their basin; otherwise it is handed
/// to LM half a basin off along the f_r–√K_m valley, where LM crawls (k_km,m ∝ 1/K_m).
/// Returns the stages run.
pub(super) fn narrow(
    f: &Frame,
    pulses: &[(usize, usize)],
    k: &mut Kept,
    n: usize,
    count: &mut usize,
) -> usize {
    let mut stages = 0;
    if pulses.is_empty() || f.shift.is_none() || !f.fr_free {
        return stages;
    }
    for bi in 0..k.kept.len() {
        let reach = pulses
            .iter()
            .map(|&(_, ik)| 2.5 * k.bases[bi][ik].max(1.0).sqrt())
            .fold(f.n_side, f64::max);
        let target = 1.0 / (12.0 * reach * k.t);
        let (mut br, mut bs) = (k.sr, k.ss);
        while br > target {
            k.kept[bi] = refine(f, &k.kept[bi].0, &k.bases[bi], (br, bs), n, count);
            br *= 0.5;
            bs *= 0.5;
            stages += 1;
        }
    }
    stages
}
