//! Global identification: a coarse-to-fine search over the parameters that enter
//! nonlinearly, each candidate scored by its profiled J (linear parameters solved per
//! candidate, [`crate::batch::profile`]), so that a candidate in the right basin scores well
//! whatever the amplitudes were at the start.
//!
//! Coordinates: f_r and, with `breakage_shift`, the carrier frequency f_mesh = z f_r + √K_m
//! (nearly orthogonal in J: f_mesh moves the strong carriers, f_r the rotational lines and
//! sidebands; f_r and √K_m themselves correlate at −0.9998). Stage 0 grids the whole speed
//! range on a short window (a few revolutions) in steps of a third of a basin (1/(3 H T), H
//! the highest line order the grid coordinate moves); the pulse angle and width are then
//! gridded at the best basins; each further stage doubles the window and grids ±1 previous
//! step around each kept basin. The pulse stages and the read-back solve with the sideband
//! and pulse ties restored ([`crate::batch::tied`]); the frequency stages with the relaxed
//! basis. Then every fitted clock parameter of a model file (a ratio in `order(r)`, a
//! frequency in `clock(f)`; read off the model's Jacobian, [`clock_axes`]) is gridded at
//! each kept basin over its stated bounds or ±2 % of its start, each candidate scored with
//! the whole model's amplitudes and phases solved in f64 ([`clock_profile`]; the relaxed
//! basis has no clock terms, so this stage runs on the CPU whatever the backend). The kept
//! basins' coefficients are read back into model parameters (LM restores the rest of the
//! model, [`super::driver`]).

use std::f64::consts::PI;
use std::time::Instant;

use rayon::prelude::*;

use super::start::measure_drift;
use crate::batch::profile::{gram_into, profile_cpu_at, profile_one, solve_psd, subset, Profiled};
use crate::model::basis::{Basis, Relaxed};
use crate::model::Model;

/// What the search is given.
#[derive(Debug, Clone)]
pub struct SearchOptions {
    /// Shaft-speed range searched, Hz.
    pub f_r_lo: f64,
    pub f_r_hi: f64,
    /// Basins kept from stage to stage (and handed to LM).
    pub keep: usize,
    /// Longest window the search runs on, s (LM takes over on longer windows).
    pub t_max: f64,
    /// Batch backend of the profiled evaluations (None: the CPU path).
    pub backend: Option<crate::backend::SharedBatch>,
    /// At least this many steps across the speed range in the first stage (0: the basin
    /// width decides alone). An even count puts a point on the range's centre, which a
    /// narrow range around a previous fit's f_r needs.
    pub min_steps: usize,
}

impl SearchOptions {
    /// ±`rel` around a nominal speed.
    pub fn around(f_r: f64, rel: f64) -> Self {
        SearchOptions {
            f_r_lo: f_r * (1.0 - rel),
            f_r_hi: f_r * (1.0 + rel),
            keep: 3,
            t_max: 1.0,
            backend: None,
            min_steps: 0,
        }
    }
}

/// Next-best pulse angles handed to LM besides the best.
const ALT_PULSES: usize = 2;

/// One basin found: internal parameters (linear ones read back from the profile), its
/// profiled J on the search's last window.
#[derive(Debug, Clone)]
pub struct Basin {
    pub x: Vec<f64>,
    pub j: f64,
}

/// The search's outcome.
#[derive(Debug, Clone, Default)]
pub struct SearchReport {
    /// Best first.
    pub basins: Vec<Basin>,
    /// Profiled candidates evaluated.
    pub candidates: usize,
    pub stages: usize,
    /// Length of the last window, s.
    pub window_s: f64,
    pub seconds: f64,
    /// Lines of the model left out of the basis (above Nyquist at the top of the range).
    pub dropped_terms: usize,
    /// Backend fallbacks.
    pub warnings: Vec<String>,
    /// Profiled J of the start `x0` itself on the last window (how the spectral start
    /// compares with the basins).
    pub start_j: f64,
    /// What the clock axes searched (one line per axis and basin) and why a parameter that
    /// looked like a clock was not searched; for the fit trace.
    pub clock_notes: Vec<String>,
}

/// Nonlinear coordinates of a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    f_r: f64,
    /// f_mesh − z f_r = √K_m (0 without breakage_shift).
    s: f64,
}

/// Search `y` (f_s `fs`) for the global basin. `x0` holds held parameters and the values of
/// nonlinear parameters the search does not grid (φ, drift); it is not otherwise trusted.
pub fn global_search(
    model: &Model,
    y: &[f64],
    fs: f64,
    x0: &[f64],
    opts: &SearchOptions,
) -> SearchReport {
    let t_start = Instant::now();
    let np = model.n_params();
    let basis = Basis::new(model, fs, opts.f_r_hi);
    let fixed = model.params.fixed();
    let z = model.config.teeth as f64;
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let t_rec = y.len() as f64 / fs;
    let h_rot = basis.max_order();
    let m_max = basis.max_mesh_order().max(1) as f64;
    // sideband/rotational order reach (what f_r moves when f_mesh is held)
    let n_side = basis
        .terms
        .iter()
        .filter_map(|t| match t {
            crate::model::basis::Term::Line { n, .. } => Some(n.unsigned_abs() as f64),
            crate::model::basis::Term::Order { c } => Some(c.abs()),
            _ => None,
        })
        .fold(1.0, f64::max);
    let shift = basis.i_s.filter(|&i| !fixed[i]);
    let s_hi = shift
        .map(|i| model.params.specs[i].upper)
        .unwrap_or(0.0)
        .min(0.5 * opts.f_r_lo);
    let fr_free = !fixed[model.i_fr];

    // first window: a few revolutions at the slowest speed, enough samples for the basis
    let n_min = (8 * basis.n_cols).max(64);
    let mut t = (4.0 / opts.f_r_lo).max(n_min as f64 / fs).min(t_rec);
    let mut report = SearchReport {
        dropped_terms: basis.dropped.len(),
        ..Default::default()
    };

    let make = |p: &Point, base: &[f64]| -> Vec<f64> {
        let mut x = base.to_vec();
        if fr_free {
            x[model.i_fr] = p.f_r;
        }
        if let Some(i) = shift {
            x[i] = p.s.max(0.0);
        }
        x
    };
    // samples per evaluation: enough for the basis many times over (the window sets the
    // resolution, the sample count the noise of J)
    let max_samples = (48 * basis.n_cols).max(2048);
    let d_max = (fs / (2.2 * basis.max_freq(opts.f_r_hi, s_hi)))
        .floor()
        .max(1.0) as usize;
    let warnings = std::sync::Mutex::new(Vec::<String>::new());
    // The pulse stages and the read-back solve with the sideband and pulse ties restored:
    // relaxed, a broad pulse's first harmonics are free sideband pairs and its angle barely
    // moves J (seed 100215 of the long run and 7 more: pulses 0.9–2.3 rad off, κ_b at 1).
    let phi_held = basis.i_phi.filter(|&i| fixed[i]).map(|i| x0[i]);
    let tied = basis.with_ties(phi_held);
    let eval_in = |basis: &Basis, pts: &[Vec<f64>], n: usize, count: &mut usize| -> Vec<Profiled> {
        *count += pts.len();
        let flat: Vec<f64> = pts.concat();
        let ks = subset(n, max_samples, d_max);
        match &opts.backend {
            Some(b) => {
                let (v, w) = b.profile(basis, &flat, np, &yc, fs, &ks);
                if let Some(w) = w {
                    let mut ws = warnings.lock().unwrap();
                    if !ws.contains(&w) {
                        ws.push(w);
                    }
                }
                v
            }
            None => profile_cpu_at(basis, &flat, np, &yc, fs, &ks),
        }
    };
    let eval = |pts: &[Vec<f64>], n: usize, count: &mut usize| eval_in(&basis, pts, n, count);

    // Stage 0: the whole range. Without a shift the carriers move with f_r (step from H);
    // with one, f_r moves only rotational lines and sidebands, f_mesh the carriers.
    let n0 = ((t * fs) as usize).min(y.len());
    let (step_r, step_s) = if shift.is_some() {
        (1.0 / (3.0 * n_side * t), 1.0 / (3.0 * m_max * t))
    } else {
        (1.0 / (3.0 * h_rot * t), 0.0)
    };
    let mut pts: Vec<Point> = Vec::new();
    if fr_free {
        let nr = (((opts.f_r_hi - opts.f_r_lo) / step_r).ceil() as usize)
            .max(1)
            .max(opts.min_steps);
        for i in 0..=nr {
            let f_r = opts.f_r_lo + (opts.f_r_hi - opts.f_r_lo) * i as f64 / nr as f64;
            if shift.is_some() {
                let ns = ((s_hi / step_s).ceil() as usize).max(1);
                for j in 0..=ns {
                    pts.push(Point {
                        f_r,
                        s: s_hi * j as f64 / ns as f64,
                    });
                }
            } else {
                pts.push(Point { f_r, s: 0.0 });
            }
        }
    } else {
        pts.push(Point {
            f_r: x0[model.i_fr],
            s: shift.map(|i| x0[i]).unwrap_or(0.0),
        });
    }
    // the pulse terms need their angle: grid them after the frequencies (their columns
    // are left in at the start's angle: a wrong angle only weakens them)
    let xs: Vec<Vec<f64>> = pts.iter().map(|p| make(p, x0)).collect();
    let prof = eval(&xs, n0, &mut report.candidates);
    let mut kept = pick(&pts, &prof, opts.keep, step_r, step_s);
    let mut bases: Vec<Vec<f64>> = kept.iter().map(|_| x0.to_vec()).collect();
    report.stages = 1;
    // A drifting speed smears the longer windows' lines unless the drift is in the basis.
    // Each basin's drift options: the start's (measured before the fit at the start's speed,
    // or none) and, where it differs, the one measured at the basin's own speed; each
    // refinement stage scores both and keeps the better (the first window is too short for
    // the drift to matter). The start's speed can be an alias of a hint 10 % off, whose
    // segments give no drift (seed 100263) or a wrong one (seed 100135: +0.49 Hz/s against
    // the true −0.26); a basin's coarse speed can lock some segments onto a neighbouring
    // peak (seed 1016: −0.19 Hz/s there against the true +0.13 of the start).
    let i_drift = model.params.index("drift").filter(|&i| !fixed[i]);
    let drift_options: Vec<Vec<f64>> = kept
        .iter()
        .map(|(p, _)| {
            let Some(id) = i_drift else {
                return Vec::new();
            };
            let mut v = vec![x0[id]];
            if let Some((d, se, _, _)) = measure_drift(model, y, fs, p.f_r) {
                log::trace!(
                    "  search: drift at f_r {:.5} Hz: {d:.4e} ± {se:.1e} Hz/s",
                    p.f_r
                );
                if d.abs() > 4.0 * se && (d - x0[id]).abs() > 4.0 * se {
                    v.push(d);
                }
            }
            v
        })
        .collect();

    // Pulse angle and width: a coarse θ × κ grid, then two finer ones around the best point
    // (the pulse width 1/√κ can be narrower than the coarse step). Sets the pulse of `base`
    // and returns the best J with the next-best distinct angles of the coarse grid (a pulse's
    // J in θ_b has side minima where the comb's phases nearly line up again: LM starts there
    // too).
    // each effect with a pulse names its angle and width (Effect::pulse)
    let pulses: Vec<(usize, usize)> = model
        .effects
        .iter()
        .filter_map(|e| e.pulse())
        .filter_map(|(a, k)| Some((model.params.index(a)?, model.params.index(k)?)))
        .filter(|&(a, _)| !fixed[a])
        .collect();
    type Alt = (usize, usize, f64, f64);
    let pulse_grid = |p: &Point, base: &mut Vec<f64>, n: usize, count: &mut usize| {
        let mut j_best = f64::INFINITY;
        let mut alts: Vec<Alt> = Vec::new();
        for &(ia, ik) in &pulses {
            let kappas: Vec<f64> = if fixed[ik] {
                vec![f64::NAN]
            } else {
                vec![1.5, 4.0, 10.0, 25.0, 60.0]
            };
            // angles at most ~0.8 pulse widths (1/√κ) apart for each width, 16 at least: a
            // narrow pulse between two angles of a coarser grid is not seen at all (seed
            // 100296 of the long run, κ_b 48: every basin a wide pulse elsewhere)
            let angles_for = |kb: f64| -> usize {
                if kb.is_finite() {
                    ((2.0 * PI * kb.sqrt() / 1.25).ceil() as usize).max(16)
                } else {
                    16
                }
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
                        let mut x = make(p, base);
                        x[ia] = th;
                        if kb.is_finite() {
                            x[ik] = kb;
                        }
                        x
                    })
                    .collect();
                let pr = eval_in(&tied, &cands, n, count);
                let best = (0..pr.len())
                    .min_by(|&a, &b| pr[a].j.total_cmp(&pr[b].j))
                    .unwrap();
                let (th, kb) = grid[best];
                if round == 0 {
                    let mut order: Vec<usize> = (0..pr.len()).collect();
                    order.sort_by(|&a, &b| pr[a].j.total_cmp(&pr[b].j));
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
                base[ia] = th;
                if kb.is_finite() {
                    base[ik] = kb;
                }
                j_best = pr[best].j;
                if round == 0 {
                    step_a = 2.0 * PI / angles_for(kb) as f64;
                }
                step_a /= 3.0;
                grid = (-2..=2)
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
                    .collect();
            }
        }
        (j_best, alts)
    };
    // on the best basin of the first window (the others take its pick): the frequency
    // refinement below then sees the pulse's lines
    let mut alt_first: Vec<Alt> = Vec::new();
    if !pulses.is_empty() {
        let p = kept[0].0;
        let (j, alts) = pulse_grid(&p, &mut bases[0], n0, &mut report.candidates);
        kept[0].1 = j;
        alt_first = alts;
        let b0 = bases[0].clone();
        for b in bases.iter_mut().skip(1) {
            for &(ia, ik) in &pulses {
                b[ia] = b0[ia];
                b[ik] = b0[ik];
            }
        }
    }

    // One refinement of a basin on n samples: ±1 previous step (nr in f_r, ns in the carrier
    // shift) at half of it, moving f_r along f_mesh = z f_r + s; the best point and its J.
    let refine = |p: &Point, base: &[f64], nr: f64, ns: f64, n: usize, count: &mut usize| {
        let mut cands = Vec::new();
        let mut cpts = Vec::new();
        for i in -2i32..=2 {
            let s_range: Vec<i32> = if shift.is_some() {
                (-2..=2).collect()
            } else {
                vec![0]
            };
            for &j in &s_range {
                // move along f_mesh = z f_r + s: f_r step i, carrier step j
                let f_r = p.f_r + i as f64 * 0.5 * nr;
                let s = if shift.is_some() {
                    (p.s - z * i as f64 * 0.5 * nr + j as f64 * 0.5 * ns).clamp(0.0, s_hi)
                } else {
                    0.0
                };
                let q = Point { f_r, s };
                cpts.push(q);
                cands.push(make(&q, base));
            }
        }
        let pr = eval(&cands, n, count);
        let best = (0..pr.len())
            .min_by(|&a, &b| pr[a].j.total_cmp(&pr[b].j))
            .unwrap();
        (cpts[best], pr[best].j)
    };
    // Refinement: double the window, grid ±1 previous step at half of it.
    let (mut sr, mut ss) = (step_r, step_s);
    while t < opts.t_max.min(t_rec) * 0.999 && fr_free {
        t = (2.0 * t).min(t_rec).min(opts.t_max.max(t));
        let n = ((t * fs) as usize).min(y.len());
        let (nr, ns) = (sr, ss);
        sr *= 0.5;
        ss *= 0.5;
        let mut next = Vec::new();
        for (bi, (p, _)) in kept.iter().enumerate() {
            let (Some(id), true) = (i_drift, drift_options[bi].len() > 1) else {
                next.push(refine(p, &bases[bi], nr, ns, n, &mut report.candidates));
                continue;
            };
            let mut best: Option<((Point, f64), f64)> = None;
            for &d in &drift_options[bi] {
                let mut b = bases[bi].clone();
                b[id] = d;
                let r = refine(p, &b, nr, ns, n, &mut report.candidates);
                if best.as_ref().is_none_or(|(q, _)| r.1 < q.1) {
                    best = Some((r, d));
                }
            }
            let (r, d) = best.expect("two drift options");
            bases[bi][id] = d;
            next.push(r);
        }
        kept = next;
        report.stages += 1;
    }
    report.window_s = t;
    let n = ((t * fs) as usize).min(y.len());

    // The pulse again, at every kept basin on the last window: the first window spans a few
    // revolutions, too few to rank pulse angles reliably (a wrong pick there ended fits in a
    // pulse local minimum, κ_b at its bound); the next-best angles come from the best basin.
    let mut alt_pulses: Vec<Alt> = Vec::new();
    let mut alt_of = usize::MAX;
    if !pulses.is_empty() {
        let mut j_min = f64::INFINITY;
        for bi in 0..kept.len() {
            let p = kept[bi].0;
            let (j, alts) = pulse_grid(&p, &mut bases[bi], n, &mut report.candidates);
            kept[bi].1 = j;
            if j < j_min {
                j_min = j;
                alt_pulses = alts;
                alt_of = bi;
            }
        }
    }

    // A narrow pulse puts lines out to ±2.5√κ f_r around each carrier (b's harmonics fall as
    // e^(−k²/2κ)), further than the sidebands that set the f_r steps: they resolve f_r (at a
    // fixed carrier frequency) far better. Each basin gets extra stages on the last window,
    // halving the steps until the f_r step is a third of their basin; otherwise it is handed
    // to LM half a basin off along the f_r–√K_m valley, where LM crawls (k_km,m ∝ 1/K_m).
    if !pulses.is_empty() && shift.is_some() && fr_free {
        for bi in 0..kept.len() {
            let reach = pulses
                .iter()
                .map(|&(_, ik)| 2.5 * bases[bi][ik].max(1.0).sqrt())
                .fold(n_side, f64::max);
            let target = 1.0 / (12.0 * reach * t);
            let (mut br, mut bs) = (sr, ss);
            while br > target {
                kept[bi] = refine(&kept[bi].0, &bases[bi], br, bs, n, &mut report.candidates);
                br *= 0.5;
                bs *= 0.5;
                report.stages += 1;
            }
        }
    }

    // Clock axes (a fitted ratio to the shaft, a clock's own frequency): gridded at each
    // kept basin after the shaft, on windows from the last one up to 4× it, each candidate
    // scored with the whole model's amplitudes and phases solved ([`clock_profile`]).
    let excl: Vec<usize> = [Some(model.i_fr), model.params.index("drift"), basis.i_s]
        .into_iter()
        .flatten()
        .collect();
    let (clocks, notes) = clock_axes(model, x0, y.len(), fs, &excl);
    report.clock_notes = notes;
    if !clocks.is_empty() {
        let freq: Vec<usize> = excl
            .iter()
            .copied()
            .chain(clocks.iter().map(|a| a.i))
            .collect();
        let t_last = (4.0 * t).min(t_rec).max(t);
        let several = kept.len() > 1;
        for bi in 0..kept.len() {
            let mut xb = make(&kept[bi].0, &bases[bi]);
            let lines = search_clocks(
                model,
                &clocks,
                &mut xb,
                y,
                fs,
                &freq,
                t,
                t_last,
                &mut report.candidates,
            );
            for a in &clocks {
                bases[bi][a.i] = xb[a.i];
            }
            report.stages += 1;
            for l in lines {
                report.clock_notes.push(if several {
                    format!("{l} (basin {} of the shaft)", bi + 1)
                } else {
                    l
                });
            }
        }
    }

    // the first window's next-best angles too, where they are not already taken (each grid
    // misranks some records' angles; LM and the prune by J settle it)
    for a in alt_first {
        let best_th = bases.get(alt_of).map(|b| b[a.0]);
        let far = |th: f64| crate::model::wrap_angle(th - a.2).abs() > 0.6;
        if best_th.is_some_and(far) && alt_pulses.iter().all(|b| b.0 != a.0 || far(b.2)) {
            alt_pulses.push(a);
        }
    }

    // Read each basin back into model parameters (profile on the last window).
    let read_back = |mut x: Vec<f64>| -> Basin {
        let pr = profile_one(&tied, &x, &yc[..n], fs, 0);
        let r = Relaxed {
            basis: &tied,
            coef: pr.coef.clone(),
        };
        model.apply_relaxed(&r, &mut x);
        x[model.i_c0] += mean;
        Basin { x, j: pr.j }
    };
    let mut xs: Vec<Vec<f64>> = kept
        .iter()
        .zip(&bases)
        .map(|((p, _), base)| make(p, base))
        .collect();
    // the best basin with its pulse at the next-best angles (refined by LM, pruned by J)
    if let (Some((p, _)), Some(base)) = (kept.get(alt_of), bases.get(alt_of)) {
        for &(ia, ik, th, kb) in &alt_pulses {
            let mut x = make(p, base);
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
        || profile_one(&tied, x0, &yc[..n], fs, 0).j,
    );
    report.start_j = start_j;
    basins.sort_by(|a, b| a.j.total_cmp(&b.j));
    if log::log_enabled!(log::Level::Trace) {
        let get = |x: &[f64], k: &str| model.params.index(k).map_or(f64::NAN, |i| x[i]);
        log::trace!(
            "  search start: f_r {:.5} Hz, drift {:.4e} Hz/s, window {:.2} s",
            x0[model.i_fr],
            get(x0, "drift"),
            t
        );
        for (i, b) in basins.iter().enumerate() {
            log::trace!(
                "  search basin {}: profiled J {:.4e}, f_r {:.5} Hz, drift {:.4e} Hz/s, phi {:.3}, theta_b {:.3}, kappa_b {:.2}",
                i + 1,
                b.j,
                b.x[model.i_fr],
                get(&b.x, "drift"),
                get(&b.x, "phi"),
                get(&b.x, "theta_b"),
                get(&b.x, "kappa_b")
            );
        }
    }
    report.basins = basins;
    report.warnings = warnings.into_inner().unwrap();
    report.seconds = t_start.elapsed().as_secs_f64();
    report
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

/// A fitted clock parameter gridded as an axis of the search: a ratio r to the shaft
/// (`order(r)`) or an independent clock's frequency (`clock(f)`).
#[derive(Debug, Clone)]
struct ClockAxis {
    i: usize,
    /// Hz that the clock's highest line moves per unit of the parameter (H·s: H the highest
    /// order of the clock the model carries, s = f_r for a ratio, 1 for a frequency).
    rate: f64,
    /// Range searched (internal values; the clock parameters have no transform).
    lo: f64,
    hi: f64,
    /// Why the range is what it is (for the trace).
    width: String,
}

/// Samples per block of the clock tests.
const CLOCK_BLOCK: usize = crate::model::block::BLOCK;
/// A clock's column over the record's last block is at least this many times its first
/// block's (∂p/∂q ∝ t for a frequency or a ratio; ~1 for amplitudes, phases, widths).
const CLOCK_GROWTH: f64 = 8.0;
/// Share of ∂p/∂q / (2π t) that the other parameters' columns must explain for q to be a
/// clock of their lines (exact, to the drift's warp, for a clock's phase 2π·rate·q·t + ψ).
const CLOCK_EXPLAINED: f64 = 0.9;
/// Relative half-width of a clock axis's range around its start (±2 % of the clock's
/// frequency, whatever its order), at least [`CLOCK_BASINS`] basins of the whole record.
const CLOCK_REL_RANGE: f64 = 0.02;
const CLOCK_BASINS: f64 = 8.0;
/// Bounds of the file within this relative distance of the start are the range searched.
const CLOCK_STATED: f64 = 0.25;
/// Distinct minima of a clock axis's first stage refined on the longer windows.
const CLOCK_KEEP: usize = 3;
/// Samples a clock candidate is scored on (blocks spread over longer windows).
const CLOCK_SAMPLES: usize = 8 * CLOCK_BLOCK;
/// Most candidates of a clock axis's first stage (its window is shortened to stay below).
const CLOCK_MAX_STEPS: f64 = 120.0;

/// The free clock parameters of `model` at `x0` (all but `exclude`: f_r, drift, √K_m, which
/// the search grids itself) and the notes on parameters that look like clocks but cannot be
/// gridded. A parameter is a clock when its Jacobian column grows with t and equals
/// 2π t Σ_j rate_j ∂p/∂ψ_j over the other columns (its lines' phases ψ_j move at
/// rate_j Hz per unit of it); the rate of the axis is the largest rate_j of a phase
/// parameter (an angle) that carries a visible part of it.
fn clock_axes(
    model: &Model,
    x0: &[f64],
    n: usize,
    fs: f64,
    exclude: &[usize],
) -> (Vec<ClockAxis>, Vec<String>) {
    let mut notes = Vec::new();
    if n < 16 * CLOCK_BLOCK {
        return (Vec::new(), notes);
    }
    let specs = &model.params.specs;
    let fixed = model.params.fixed();
    let starts = Model::spread_blocks(n, CLOCK_BLOCK, 8);
    // (a clock's lines at zero amplitude have no column: the test sets every free zero of
    // a non-angle to a small value; the tests are ratios, free of the amplitudes' scale)
    let mut xt = x0.to_vec();
    for (i, s) in specs.iter().enumerate() {
        if !fixed[i] && !s.wrap && !exclude.contains(&i) && xt[i] == 0.0 {
            let scale = if s.upper.is_finite() && s.upper > 0.0 {
                s.upper.min(1e6)
            } else {
                1.0
            };
            xt[i] = 1e-3 * scale;
        }
    }
    let (_, cols) = model.jacobian_at(&xt, fs, &starts, CLOCK_BLOCK);
    let rms = |c: &[f64], b: usize| -> f64 {
        let s = &c[b * CLOCK_BLOCK..(b + 1) * CLOCK_BLOCK];
        (s.iter().map(|v| v * v).sum::<f64>() / s.len() as f64).sqrt()
    };
    let last = starts.len() - 1;
    let grows = |i: usize| rms(&cols[i], last) > CLOCK_GROWTH * rms(&cols[i], 0).max(1e-300);
    let free: Vec<usize> = (0..specs.len())
        .filter(|&i| !fixed[i] && !exclude.contains(&i))
        .collect();
    let cands: Vec<usize> = free
        .iter()
        .copied()
        .filter(|&i| {
            matches!(
                specs[i].transform,
                crate::model::params::Transform::Identity
            ) && !specs[i].wrap
                && grows(i)
        })
        .collect();
    let t: Vec<f64> = starts
        .iter()
        .flat_map(|&k0| (k0..k0 + CLOCK_BLOCK).map(move |k| k as f64 / fs))
        .collect();
    let mut out = Vec::new();
    for &q in &cands {
        // u = ∂p/∂q / (2π t) against the columns of every other free parameter
        let basis: Vec<usize> = free
            .iter()
            .copied()
            .filter(|&j| !cands.contains(&j))
            .collect();
        let u: Vec<f64> = cols[q]
            .iter()
            .zip(&t)
            .map(|(c, &tk)| if tk > 0.0 { c / (2.0 * PI * tk) } else { 0.0 })
            .collect();
        let p = basis.len();
        let mut g = vec![0.0; p * p];
        let mut b = vec![0.0; p];
        for (a, &ja) in basis.iter().enumerate() {
            b[a] = cols[ja].iter().zip(&u).map(|(x, y)| x * y).sum();
            for (c, &jc) in basis.iter().enumerate().skip(a) {
                let v: f64 = cols[ja].iter().zip(&cols[jc]).map(|(x, y)| x * y).sum();
                g[a * p + c] = v;
                g[c * p + a] = v;
            }
        }
        let uu: f64 = u.iter().map(|v| v * v).sum();
        let d = solve_psd(&g, &b, p);
        let explained = d.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>() / uu.max(1e-300);
        let rate = basis
            .iter()
            .zip(&d)
            .filter(|&(&j, &dj)| specs[j].wrap && dj * dj * g_diag(&g, p, &basis, j) > 0.01 * uu)
            .map(|(_, &dj)| dj.abs())
            .fold(0.0, f64::max);
        let name = &specs[q].name;
        if explained < CLOCK_EXPLAINED || rate <= 0.0 {
            notes.push(format!(
                "{name} grows with t but is no clock of the model's phases ({:.0} % of ∂p/∂{name} / 2πt explained): not searched",
                100.0 * explained
            ));
            continue;
        }
        let q0 = x0[q];
        let t_rec = n as f64 / fs;
        let (lower, upper) = (specs[q].lower, specs[q].upper);
        // bounds the file states around its start (within ±25 %) are the range; else ±2 %
        // of the start, at least CLOCK_BASINS basins of the record, inside the bounds
        let stated = q0 > 0.0
            && lower >= (1.0 - CLOCK_STATED) * q0
            && upper <= (1.0 + CLOCK_STATED) * q0
            && lower < q0
            && upper > q0;
        let (lo, hi, width) = if stated {
            (lower, upper, "the file's bounds".to_string())
        } else {
            let w_rel = CLOCK_REL_RANGE * q0.abs();
            let w_basin = CLOCK_BASINS / (3.0 * rate * t_rec);
            let w = w_rel.max(w_basin);
            let (lo, hi) = ((q0 - w).max(lower), (q0 + w).min(upper));
            let mut width = if w_rel >= w_basin {
                format!("±{:.0} % of its start", 100.0 * CLOCK_REL_RANGE)
            } else {
                format!("±{CLOCK_BASINS:.0} basins of the record")
            };
            if lo > q0 - w || hi < q0 + w {
                width.push_str(", within the file's bounds");
            }
            (lo, hi, width)
        };
        let width = format!("{width}; H·s = {rate:.4} Hz per unit");
        out.push(ClockAxis {
            i: q,
            rate,
            lo,
            hi,
            width,
        });
    }
    (out, notes)
}

/// Diagonal entry of parameter `j` in a Gram matrix over the parameters `basis`.
fn g_diag(g: &[f64], p: usize, basis: &[usize], j: usize) -> f64 {
    basis
        .iter()
        .position(|&k| k == j)
        .map_or(0.0, |a| g[a * p + a])
}

/// Profiled J of clock candidates `xs` on the window `y` (the record from its start, not
/// centred; at most [`CLOCK_SAMPLES`] of its samples, in blocks spread over it): min over
/// δ of ‖y − p(x) − J δ‖², J the model's f64 Jacobian columns of every free parameter
/// but the frequencies (`freq`: f_r, drift, √K_m and the clock axes), at x and again with
/// every angle a quarter turn on (the second set makes each line's pair complete whatever
/// its start amplitude and phase: A cos(x + ψ) and A cos(x + ψ + π/2) span cos x, sin x). Amplitudes, phases and modulation indices are solved per candidate,
/// a Gauss–Newton step of the whole model (exact for the linear parameters and line pairs,
/// first order in a phase modulation index).
fn clock_profile(model: &Model, xs: &[Vec<f64>], y: &[f64], fs: f64, freq: &[usize]) -> Vec<f64> {
    let specs = &model.params.specs;
    let fixed = model.params.fixed();
    let cols: Vec<usize> = (0..specs.len())
        .filter(|&i| !fixed[i] && !freq.contains(&i))
        .collect();
    let shifted: Vec<usize> = cols.iter().copied().filter(|&i| !specs[i].wrap).collect();
    let angles: Vec<usize> = cols.iter().copied().filter(|&i| specs[i].wrap).collect();
    let nc = cols.len() + shifted.len();
    let q = nc + 1;
    let np = model.n_params();
    let m_total = model.config.m_total();
    // every block of the window up to CLOCK_SAMPLES samples, else that many in blocks
    // spread over it (the window's span sets the resolution, the count the noise of J)
    let n_blocks = y.len().div_ceil(CLOCK_BLOCK);
    let starts: Vec<usize> = if n_blocks * CLOCK_BLOCK <= CLOCK_SAMPLES {
        (0..n_blocks).map(|b| b * CLOCK_BLOCK).collect()
    } else {
        Model::spread_blocks(y.len(), CLOCK_BLOCK, CLOCK_SAMPLES / CLOCK_BLOCK)
    };
    xs.par_iter()
        .map(|x| {
            let mut x2 = x.clone();
            for &i in &angles {
                x2[i] += 0.5 * PI;
            }
            let mut g = vec![0.0; q * q];
            let mut st = crate::model::BlockState::new(m_total, CLOCK_BLOCK);
            let mut st2 = crate::model::BlockState::new(m_total, CLOCK_BLOCK);
            let mut jac = crate::model::JacBlock::new(np, CLOCK_BLOCK);
            let mut jac2 = crate::model::JacBlock::new(np, CLOCK_BLOCK);
            let mut rows = vec![0.0; CLOCK_BLOCK * q];
            for &i0 in &starts {
                let len = (y.len() - i0).min(CLOCK_BLOCK);
                let b = crate::model::Block::new(model, x, fs, i0, len);
                model.eval_block(x, &b, &mut st);
                model.jacobian_block(x, &b, &st, &mut jac);
                let b2 = crate::model::Block::new(model, &x2, fs, i0, len);
                model.eval_block(&x2, &b2, &mut st2);
                model.jacobian_block(&x2, &b2, &st2, &mut jac2);
                for i in 0..len {
                    let r = &mut rows[i * q..(i + 1) * q];
                    for (o, &k) in cols.iter().enumerate() {
                        r[o] = jac.cols[k][i];
                    }
                    for (o, &k) in shifted.iter().enumerate() {
                        r[cols.len() + o] = jac2.cols[k][i];
                    }
                    r[q - 1] = y[i0 + i] - st.y[i];
                }
                // G += Rᵀ R (R: len × q, row-major)
                gram_into(&rows, len, q, 1.0, &mut g);
            }
            let mut gcc = vec![0.0; nc * nc];
            for a in 0..nc {
                gcc[a * nc..(a + 1) * nc].copy_from_slice(&g[a * q..a * q + nc]);
            }
            let b: Vec<f64> = (0..nc).map(|a| g[a * q + nc]).collect();
            let d = solve_psd(&gcc, &b, nc);
            let explained: f64 = d.iter().zip(&b).map(|(u, v)| u * v).sum();
            (g[q * q - 1] - explained).max(0.0)
        })
        .collect()
}

/// Grid the clock axes at one basin `x` (updated in place): each axis over its range on a
/// window `t0` (shortened so that the grid has at most [`CLOCK_MAX_STEPS`] steps) in steps
/// of a third of its basin, 1/(3·rate·T), then ±1 step at half of it on windows doubled up
/// to `t_last` around each of the first stage's [`CLOCK_KEEP`] best distinct minima, the
/// best of them kept; one axis after the other. Returns one trace line per axis.
#[allow(clippy::too_many_arguments)]
fn search_clocks(
    model: &Model,
    axes: &[ClockAxis],
    x: &mut [f64],
    y: &[f64],
    fs: f64,
    freq: &[usize],
    t0: f64,
    t_last: f64,
    count: &mut usize,
) -> Vec<String> {
    let mut lines = Vec::new();
    for a in axes {
        let start = x[a.i];
        let span = a.hi - a.lo;
        let mut t = t0.min(CLOCK_MAX_STEPS / (3.0 * a.rate * span.max(1e-300)));
        let mut step = 1.0 / (3.0 * a.rate * t);
        let k = ((span / step).ceil() as usize).max(2);
        let grid: Vec<f64> = (0..=k).map(|j| a.lo + span * j as f64 / k as f64).collect();
        let n = ((t * fs) as usize).min(y.len());
        let with = |v: f64| {
            let mut c = x.to_vec();
            c[a.i] = v;
            c
        };
        let xs: Vec<Vec<f64>> = grid.iter().map(|&v| with(v)).collect();
        *count += xs.len();
        let js = clock_profile(model, &xs, &y[..n], fs, freq);
        // the CLOCK_KEEP best distinct minima (more than two steps apart), each refined
        let mut order: Vec<usize> = (0..js.len()).collect();
        order.sort_by(|&p, &q| js[p].total_cmp(&js[q]));
        let mut kept: Vec<(f64, f64)> = Vec::new();
        for i in order {
            if kept.iter().all(|&(v, _)| (v - grid[i]).abs() > 2.0 * step) {
                kept.push((grid[i], js[i]));
            }
            if kept.len() >= CLOCK_KEEP {
                break;
            }
        }
        let first = (t, k + 1);
        let mut stages = 1;
        while t < t_last * 0.999 {
            t = (2.0 * t).min(t_last);
            let n = ((t * fs) as usize).min(y.len());
            let mut xs = Vec::new();
            let mut vs = Vec::new();
            for &(b, _) in &kept {
                for i in -2i32..=2 {
                    let v = (b + i as f64 * 0.5 * step).clamp(a.lo, a.hi);
                    vs.push(v);
                    xs.push(with(v));
                }
            }
            step *= 0.5;
            *count += xs.len();
            let js = clock_profile(model, &xs, &y[..n], fs, freq);
            kept = vs
                .chunks(5)
                .zip(js.chunks(5))
                .map(|(v, j)| {
                    let bi = (0..j.len()).min_by(|&p, &q| j[p].total_cmp(&j[q])).unwrap();
                    (v[bi], j[bi])
                })
                .collect();
            stages += 1;
        }
        let (best, j_best) = kept
            .iter()
            .copied()
            .min_by(|p, q| p.1.total_cmp(&q.1))
            .expect("a clock grid has points");
        x[a.i] = best;
        let spec = &model.params.specs[a.i];
        lines.push(format!(
            "global search: clock axis {} searched {:.6}–{:.6} {} ({}) from its start {:.6}: {} candidates on {:.2} s, then {} refinements of {} minima to {:.2} s; best {:.6} (profiled J {:.4e})",
            spec.name,
            spec.to_public(a.lo),
            spec.to_public(a.hi),
            spec.unit,
            a.width,
            spec.to_public(start),
            first.1,
            first.0,
            stages - 1,
            kept.len(),
            t,
            spec.to_public(best),
            j_best
        ));
    }
    lines
}
