//! The clock stage of the search: every fitted clock parameter of a model file (a ratio in
//! `order(r)`, a frequency in `clock(f)`; read off the model's Jacobian, [`clock_axes`],
//! after the model's formulas say a free parameter can be one at all, [`may_be_clock`]) is
//! gridded at each kept basin over its stated bounds or ±2 % of its start, each candidate
//! scored with the whole model's amplitudes and phases solved: by the profiled evaluation on
//! the search's backend (CPU or GPU) where the relaxed basis holds the clock's lines (an
//! additive formula's lines, a modulation's first sidebands: `basis::derive`), else by the
//! model's Gauss–Newton step in f64 on the CPU ([`clock_profile`]: a formula that is no sum
//! of lines, a clock in a warp).

use std::f64::consts::PI;

use rayon::prelude::*;

use super::frame::Frame;
use super::shaft::Kept;
use super::SearchReport;
use crate::batch::profile::{gram_into, solve_psd};
use crate::model::basis::Term;
use crate::model::expr::S;
use crate::model::Model;

/// Clock axes (a fitted ratio to the shaft, a clock's own frequency): gridded at each kept
/// basin after the shaft, on windows from the last one up to 4× it, each candidate scored
/// with the whole model's amplitudes and phases solved ([`clock_profile`]).
pub(super) fn stage(f: &Frame, k: &mut Kept, report: &mut SearchReport) {
    let model = f.model;
    let excl: Vec<usize> = [Some(model.i_fr), model.params.index("drift"), f.basis.i_s]
        .into_iter()
        .flatten()
        .collect();
    let (clocks, notes) = clock_axes(model, f.x0, f.y.len(), f.fs, &excl);
    report.clock_notes = notes;
    if clocks.is_empty() {
        return;
    }
    let freq: Vec<usize> = excl
        .iter()
        .copied()
        .chain(clocks.iter().map(|a| a.i))
        .collect();
    let t = k.t;
    let t_last = (4.0 * t).min(f.t_rec).max(t);
    let several = k.kept.len() > 1;
    // where the relaxed basis holds every line the clocks move (an additive formula's
    // lines, a modulation's first sidebands: `basis::derive`), each candidate is scored by
    // the profiled evaluation on the search's backend (CPU or GPU); else by the model's own
    // Gauss–Newton step in f64
    let in_basis = clocks.iter().all(|a| {
        f.basis
            .terms
            .iter()
            .any(|t| matches!(t, Term::Clock(c) if c.reads(a.i)))
    });
    let score = |xs: &[Vec<f64>], n: usize| -> Vec<f64> {
        if in_basis {
            let mut unused = 0;
            f.eval(xs, n, &mut unused).iter().map(|p| p.j).collect()
        } else {
            clock_profile(model, xs, &f.y[..n], f.fs, &freq)
        }
    };
    report.clock_notes.push(if in_basis {
        "clock candidates scored on the relaxed basis (amplitudes and phases solved per candidate, on the search's backend)".into()
    } else {
        "clock candidates scored by the model's Gauss–Newton step on the CPU (a clock the relaxed basis does not hold: a formula that is not a sum of lines, a clock in a warp)".into()
    });
    for bi in 0..k.kept.len() {
        let mut xb = f.make(&k.kept[bi].0, &k.bases[bi]);
        let lines = search_clocks(
            &clocks,
            &mut xb,
            f.y.len(),
            f.fs,
            &score,
            (t, t_last),
            &mut report.candidates,
            &model.params.specs,
        );
        for a in &clocks {
            k.bases[bi][a.i] = xb[a.i];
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

/// Whether a free parameter of `model` (but `exclude`) can be a clock at all: one read in
/// the ratio of an `order(q)` or multiplying (dividing) t, as in `clock(f)` = 2π f t, in
/// some formula of the model's effects. Catalog effects with integer orders never qualify
/// (their lines are multiples of θ_rot); an effect without a description of formulas (a
/// model file's, the speed profile) may hold one, and its parameters take the Jacobian test.
fn may_be_clock(model: &Model, exclude: &[usize]) -> bool {
    let fixed = model.params.fixed();
    let free = |name: &str| {
        model
            .params
            .index(name)
            .is_some_and(|i| !fixed[i] && !exclude.contains(&i))
    };
    // an effect without a formula may hide a clock
    model.formulas().into_iter().any(|f| {
        let Some(exprs) = f else {
            return true;
        };
        exprs.iter().any(|ex| {
            let mut ps = Vec::new();
            clock_params(&ex.body, &mut ps);
            ps.iter()
                .any(|&p| ex.params.get(p).is_some_and(|name| free(name)))
        })
    })
}

/// The local parameters `s` reads as a clock's rate: in a ratio of θ_rot, or in a factor
/// (or divisor) of t outside any cos/sin (2π f t, t / T).
fn clock_params(s: &S, out: &mut Vec<usize>) {
    s.visit(&mut |s| match s {
        S::Ratio(q) => {
            q.params_read(out);
            false
        }
        S::Mul(a, b) | S::Div(a, b) => {
            if b.timed() && !a.timed() {
                a.params_read(out);
            }
            if a.timed() && !b.timed() {
                b.params_read(out);
            }
            true
        }
        _ => true,
    });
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

/// The profiled J of clock candidates on a record's first n samples.
type Score<'a> = dyn Fn(&[Vec<f64>], usize) -> Vec<f64> + 'a;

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
/// parameter (an angle) that carries a visible part of it. The Jacobian (8 blocks of the
/// whole model) is only computed where the formulas allow a clock ([`may_be_clock`]).
fn clock_axes(
    model: &Model,
    x0: &[f64],
    n: usize,
    fs: f64,
    exclude: &[usize],
) -> (Vec<ClockAxis>, Vec<String>) {
    let mut notes = Vec::new();
    if n < 16 * CLOCK_BLOCK || !may_be_clock(model, exclude) {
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
        let (explained, rate) = clock_rate(model, &cols, &t, q, &basis);
        let name = &specs[q].name;
        if explained < CLOCK_EXPLAINED || rate <= 0.0 {
            notes.push(format!(
                "{name} grows with t but is no clock of the model's phases ({:.0} % of ∂p/∂{name} / 2πt explained): not searched",
                100.0 * explained
            ));
            continue;
        }
        out.push(axis(model, x0[q], q, rate, n as f64 / fs));
    }
    (out, notes)
}

/// How much of u = ∂p/∂q / (2π t) the columns of `basis` explain (least squares), and the
/// largest rate of an angle among them that carries a visible part of it.
fn clock_rate(
    model: &Model,
    cols: &[Vec<f64>],
    t: &[f64],
    q: usize,
    basis: &[usize],
) -> (f64, f64) {
    let specs = &model.params.specs;
    let u: Vec<f64> = cols[q]
        .iter()
        .zip(t)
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
        .filter(|&(&j, &dj)| specs[j].wrap && dj * dj * g_diag(&g, p, basis, j) > 0.01 * uu)
        .map(|(_, &dj)| dj.abs())
        .fold(0.0, f64::max);
    (explained, rate)
}

/// The axis of clock parameter `q` (start `q0`, `rate` Hz per unit) on a record of `t_rec`
/// s: bounds the file states around its start (within ±25 %) are the range; else ±2 % of
/// the start, at least CLOCK_BASINS basins of the record, inside the bounds.
fn axis(model: &Model, q0: f64, q: usize, rate: f64, t_rec: f64) -> ClockAxis {
    let specs = &model.params.specs;
    let (lower, upper) = (specs[q].lower, specs[q].upper);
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
    ClockAxis {
        i: q,
        rate,
        lo,
        hi,
        width,
    }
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
    axes: &[ClockAxis],
    x: &mut [f64],
    n_rec: usize,
    fs: f64,
    score: &Score,
    (t0, t_last): (f64, f64),
    count: &mut usize,
    specs: &[crate::model::ParamSpec],
) -> Vec<String> {
    let mut lines = Vec::new();
    for a in axes {
        let start = x[a.i];
        let span = a.hi - a.lo;
        let mut t = t0.min(CLOCK_MAX_STEPS / (3.0 * a.rate * span.max(1e-300)));
        let mut step = 1.0 / (3.0 * a.rate * t);
        let k = ((span / step).ceil() as usize).max(2);
        let grid: Vec<f64> = (0..=k).map(|j| a.lo + span * j as f64 / k as f64).collect();
        let n = ((t * fs) as usize).min(n_rec);
        let with = |v: f64| {
            let mut c = x.to_vec();
            c[a.i] = v;
            c
        };
        let xs: Vec<Vec<f64>> = grid.iter().map(|&v| with(v)).collect();
        *count += xs.len();
        let js = score(&xs, n);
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
            let n = ((t * fs) as usize).min(n_rec);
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
            let js = score(&xs, n);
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
        let spec = &specs[a.i];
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::expr::Expr;
    use crate::model::ModelConfig;

    /// The local parameters a formula reads as a clock's rate.
    fn rates(src: &str, names: &[&str]) -> Vec<String> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let e = Expr::new(src, &names, 9).unwrap();
        let mut ps = Vec::new();
        clock_params(&e.body, &mut ps);
        ps.sort_unstable();
        ps.dedup();
        ps.into_iter().map(|i| names[i].clone()).collect()
    }

    #[test]
    fn formulas_name_their_clocks_and_catalog_models_have_none() {
        // a clock's frequency, a ratio to the shaft, a rate of raw t: the rate parameter only
        assert_eq!(
            rates("g * cos(clock(f_h) + s)", &["g", "f_h", "s"]),
            ["f_h"]
        );
        assert_eq!(
            rates("a * cos(order(r_x) + c)", &["a", "r_x", "c"]),
            ["r_x"]
        );
        assert_eq!(
            rates("a * cos(2 * pi * k * t + c)", &["a", "k", "c"]),
            ["k"]
        );
        // integer orders and mesh phases are no clocks
        assert!(rates("a * cos(order(3) + c)", &["a", "c"]).is_empty());
        assert!(rates("a * cos(mesh_phase(2) + c)", &["a", "c"]).is_empty());
        let mut names = crate::model::nominal_effects();
        names.extend(["breakage_shift", "breakage_pulse", "speed_drift"]);
        let m = Model::new(&names, ModelConfig::default()).unwrap();
        let excl: Vec<usize> = [
            Some(m.i_fr),
            m.params.index("drift"),
            m.effects.iter().find_map(|e| e.mesh_shift_param()),
        ]
        .into_iter()
        .flatten()
        .collect();
        assert!(!may_be_clock(&m, &excl));
        // without the exclusions the shift's and the drift's rates of t count
        assert!(may_be_clock(&m, &[m.i_fr]));
    }
}
