//! The shaft stages of the search: stage 0 grids the whole speed range (and the carrier
//! shift √K_m) on a short window; each refinement stage doubles the window and grids ±1
//! previous step around each kept basin, with each basin's drift options.

use super::frame::Frame;
use super::Point;
use crate::batch::profile::Profiled;
use crate::fit::start::measure_drift;
use crate::observe::Trace;

/// The kept basins between stages (each stage's input and output): each a grid point and
/// its profiled J, the parameters it is made on, the window and the grid steps.
pub(super) struct Kept {
    pub kept: Vec<(Point, f64)>,
    pub bases: Vec<Vec<f64>>,
    /// The window of the last stage, s.
    pub t: f64,
    /// The next refinement's steps in f_r and in the carrier shift.
    pub sr: f64,
    pub ss: f64,
}

/// Stage 0: the whole range on the first window (a few revolutions at the slowest speed,
/// enough samples for the basis). Without a shift the carriers move with f_r (step from
/// H); with one, f_r moves only rotational lines and sidebands, f_mesh the carriers. Returns
/// the kept basins and the first window's samples.
pub(super) fn grid0(f: &Frame, count: &mut usize) -> (Kept, usize) {
    let (model, opts, x0) = (f.model, f.opts, f.x0);
    let n_min = (8 * f.basis.n_cols).max(64);
    let t = (4.0 / opts.f_r_lo).max(n_min as f64 / f.fs).min(f.t_rec);
    let n0 = ((t * f.fs) as usize).min(f.y.len());
    let (step_r, step_s) = if f.shift.is_some() {
        (1.0 / (3.0 * f.n_side * t), 1.0 / (3.0 * f.m_max * t))
    } else {
        (1.0 / (3.0 * f.h_rot * t), 0.0)
    };
    let mut pts: Vec<Point> = Vec::new();
    if f.fr_free {
        let nr = (((opts.f_r_hi - opts.f_r_lo) / step_r).ceil() as usize)
            .max(1)
            .max(opts.min_steps);
        for i in 0..=nr {
            let f_r = opts.f_r_lo + (opts.f_r_hi - opts.f_r_lo) * i as f64 / nr as f64;
            if f.shift.is_some() {
                let ns = ((f.s_hi / step_s).ceil() as usize).max(1);
                for j in 0..=ns {
                    pts.push(Point {
                        f_r,
                        s: f.s_hi * j as f64 / ns as f64,
                    });
                }
            } else {
                pts.push(Point { f_r, s: 0.0 });
            }
        }
    } else {
        pts.push(Point {
            f_r: x0[model.i_fr],
            s: f.shift.map(|i| x0[i]).unwrap_or(0.0),
        });
    }
    // the pulse terms need their angle: grid them after the frequencies (their columns
    // are left in at the start's angle: a wrong angle only weakens them)
    let xs: Vec<Vec<f64>> = pts.iter().map(|p| f.make(p, x0)).collect();
    let prof = f.eval(&xs, n0, count);
    let kept = pick(&pts, &prof, opts.keep, step_r, step_s);
    let bases: Vec<Vec<f64>> = kept.iter().map(|_| x0.to_vec()).collect();
    let k = Kept {
        kept,
        bases,
        t,
        sr: step_r,
        ss: step_s,
    };
    (k, n0)
}

/// The `keep` best candidates that are distinct basins (more than two steps apart).
fn pick(
    pts: &[Point],
    prof: &[Profiled],
    keep: usize,
    step_r: f64,
    step_s: f64,
) -> Vec<(Point, f64)> {
    let mut order: Vec<usize> = (0..pts.len()).collect();
    order.sort_by(|&a, &b| prof[a].j.total_cmp(&prof[b].j));
    let mut out: Vec<(Point, f64)> = Vec::new();
    for i in order {
        let p = pts[i];
        let near = out.iter().any(|(q, _)| {
            (q.f_r - p.f_r).abs() <= 2.0 * step_r && (q.s - p.s).abs() <= 2.0 * step_s.max(1e-300)
        });
        if !near {
            out.push((p, prof[i].j));
        }
        if out.len() >= keep {
            break;
        }
    }
    out
}

/// A drifting speed smears the longer windows' lines unless the drift is in the basis.
/// Each basin's drift options: the start's (measured before the fit at the start's speed,
/// or none) and, where it differs, the one measured at the basin's own speed; each
/// refinement stage scores both and keeps the better (the first window is too short for
/// the drift to matter). The start's speed can be an alias of a hint 10 % off, whose
/// segments give no drift (seed 100263) or a wrong one (seed 100135: +0.49 Hz/s against
/// the true −0.26); a basin's coarse speed can lock some segments onto a neighbouring
/// peak (seed 1016: −0.19 Hz/s there against the true +0.13 of the start).
pub(super) fn drift_options(f: &Frame, kept: &[(Point, f64)]) -> (Option<usize>, Vec<Vec<f64>>) {
    let i_drift = f.model.params.index("drift").filter(|&i| !f.fixed[i]);
    let options = kept
        .iter()
        .map(|(p, _)| {
            let Some(id) = i_drift else {
                return Vec::new();
            };
            let mut v = vec![f.x0[id]];
            if let Some((d, se, _, _)) = measure_drift(f.model, f.y, f.fs, p.f_r) {
                f.opts.obs.trace_with(Trace::Fit, || {
                    format!(
                        "  search: drift at f_r {:.5} Hz: {d:.4e} ± {se:.1e} Hz/s",
                        p.f_r
                    )
                });
                if d.abs() > 4.0 * se && (d - f.x0[id]).abs() > 4.0 * se {
                    v.push(d);
                }
            }
            v
        })
        .collect();
    (i_drift, options)
}

/// One refinement of a basin on n samples: ±1 previous step (nr in f_r, ns in the carrier
/// shift) at half of it, moving f_r along f_mesh = z f_r + s; the best point and its J.
pub(super) fn refine(
    f: &Frame,
    p: &Point,
    base: &[f64],
    (nr, ns): (f64, f64),
    n: usize,
    count: &mut usize,
) -> (Point, f64) {
    let mut cands = Vec::new();
    let mut cpts = Vec::new();
    for i in -2i32..=2 {
        let s_range: Vec<i32> = if f.shift.is_some() {
            (-2..=2).collect()
        } else {
            vec![0]
        };
        for &j in &s_range {
            // move along f_mesh = z f_r + s: f_r step i, carrier step j
            let f_r = p.f_r + i as f64 * 0.5 * nr;
            let s = if f.shift.is_some() {
                (p.s - f.z * i as f64 * 0.5 * nr + j as f64 * 0.5 * ns).clamp(0.0, f.s_hi)
            } else {
                0.0
            };
            let q = Point { f_r, s };
            cpts.push(q);
            cands.push(f.make(&q, base));
        }
    }
    let pr = f.eval(&cands, n, count);
    let best = (0..pr.len())
        .min_by(|&a, &b| pr[a].j.total_cmp(&pr[b].j))
        .unwrap();
    (cpts[best], pr[best].j)
}

/// The refinement stages: double the window, grid ±1 previous step at half of it, each
/// basin with the better of its drift options; up to the longest window. Returns the
/// stages run.
pub(super) fn refine_stages(
    f: &Frame,
    k: &mut Kept,
    (i_drift, drift_options): (Option<usize>, Vec<Vec<f64>>),
    count: &mut usize,
) -> usize {
    let opts = f.opts;
    let mut stages = 0;
    while k.t < opts.t_max.min(f.t_rec) * 0.999 && f.fr_free {
        k.t = (2.0 * k.t).min(f.t_rec).min(opts.t_max.max(k.t));
        let n = ((k.t * f.fs) as usize).min(f.y.len());
        let steps = (k.sr, k.ss);
        k.sr *= 0.5;
        k.ss *= 0.5;
        let mut next = Vec::new();
        for (bi, (p, _)) in k.kept.iter().enumerate() {
            let (Some(id), true) = (i_drift, drift_options[bi].len() > 1) else {
                next.push(refine(f, p, &k.bases[bi], steps, n, count));
                continue;
            };
            let mut best: Option<((Point, f64), f64)> = None;
            for &d in &drift_options[bi] {
                let mut b = k.bases[bi].clone();
                b[id] = d;
                let r = refine(f, p, &b, steps, n, count);
                if best.as_ref().is_none_or(|(q, _)| r.1 < q.1) {
                    best = Some((r, d));
                }
            }
            let (r, d) = best.expect("two drift options");
            k.bases[bi][id] = d;
            next.push(r);
        }
        k.kept = next;
        stages += 1;
    }
    stages
}
