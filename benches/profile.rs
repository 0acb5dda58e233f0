//! Bench: throughput of the profiled evaluation (variable projection, MODEL.md §5; what the
//! global search scores candidates by) beside the plain batch J, on the CPU path and on the
//! GPU (lavapipe here: a software adapter), and what one global search of a 30-s record
//! evaluates per second.
//!
//! Profiled J costs P² per sample on the GPU (the Gram matrix of the P relaxed columns) and
//! on the CPU the product of the lattice moments' two tables (`batch/lattice.rs`; the
//! "columns' Gram" column is the CPU's Gram from the columns themselves, as before it), plain
//! J a few operations per line: candidate-samples per second are not comparable between the
//! two, the table gives both so that the price of profiling is visible.
//!
//! A pulse grid (candidates that differ only in θ_b, κ_b: the search's pulse stages) has its
//! own column: the CPU path then recomputes only the pulse rows of the Gram
//! (`profile_pulses`), the GPU the whole Gram as for any candidates.
//!
//! Run: `cargo bench --bench profile` (`PULSEFIT_BENCH_NO_GPU=1` skips the GPU rows).

use std::time::Instant;

use pulsefit::backend::SharedBatch;
use pulsefit::batch::profile::{gram_direct_at, solve_psd, subset};
use pulsefit::batch::BackendKind;
use pulsefit::fit::driver::hint_range;
use pulsefit::fit::global::{global_search, SearchOptions};
use pulsefit::model::basis::Basis;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

/// Candidates per timed call (profiled; the plain J gets many more, it is cheap).
const C_PROFILE: usize = 96;
const C_PLAIN: usize = 4096;

fn main() {
    let fs = RIG_FS;
    let n = 614_400;
    let f_r = 17.5;
    let mut backends = vec![("cpu", SharedBatch::Cpu)];
    if std::env::var_os("PULSEFIT_BENCH_NO_GPU").is_none() {
        match SharedBatch::select(BackendKind::Gpu) {
            Ok((g, why)) => {
                println!("GPU: {why}");
                backends.push(("gpu", g));
            }
            Err(e) => println!("GPU: none ({e}); GPU rows left out"),
        }
    }
    println!(
        "pulsefit profile bench: 30-s records at {fs} Hz, {} rayon threads; candidate-samples per second (best of 3)",
        rayon::current_num_threads()
    );
    println!(
        "{:<10} {:>7} {:>9} {:>8} {:>10} {:>22} {:>22} {:>22} {:>22}",
        "preset",
        "backend",
        "columns",
        "samples",
        "cands",
        "profiled [cand-samp/s]",
        "columns' Gram [c-s/s]",
        "pulse grid [cand-samp/s]",
        "plain J [cand-samp/s]"
    );
    let mut searches = Vec::new();
    for preset in [Preset::Healthy, Preset::Breakage] {
        let cfg = ModelConfig::default();
        let (model, x) = preset_model(preset, f_r, cfg.clone()).unwrap();
        let y = synthesize(&model, &x, fs, n, RIG_NOISE_PA, 7);
        let mean = y.iter().sum::<f64>() / n as f64;
        let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
        let np = model.n_params();
        let (lo, hi) = hint_range(f_r);
        let basis = Basis::new(&model, fs, hi);
        // the search's sample subset on its last (1-s) window
        let max_samples = (48 * basis.n_cols).max(2048);
        let d_max = (fs / (2.2 * basis.max_freq(hi, 0.5 * lo))).floor().max(1.0) as usize;
        let ks = subset(fs as usize, max_samples, d_max);
        let cands = |c: usize| -> Vec<f64> {
            let mut v = Vec::with_capacity(c * np);
            for i in 0..c {
                let mut xi = x.clone();
                xi[model.i_fr] = lo + (hi - lo) * i as f64 / c as f64;
                v.extend(xi);
            }
            v
        };
        let cp = cands(C_PROFILE);
        let cj = cands(C_PLAIN);
        // a pulse grid at one speed (θ_b × κ_b), where the model has a pulse
        let pulse = model
            .params
            .index("theta_b")
            .zip(model.params.index("kappa_b"));
        let cg: Option<Vec<f64>> = pulse.map(|(it, ik)| {
            let mut v = Vec::with_capacity(C_PROFILE * np);
            for i in 0..C_PROFILE {
                let mut xi = x.clone();
                xi[it] = -3.1 + 6.2 * (i / 4) as f64 / (C_PROFILE / 4) as f64;
                xi[ik] = [1.5, 4.0, 10.0, 25.0][i % 4];
                v.extend(xi);
            }
            v
        });
        // plain J over as many contiguous samples as the profile's subset
        let rec = &y[..ks.len()];
        for (name, b) in &backends {
            let mut t_prof = f64::INFINITY;
            let mut t_plain = f64::INFINITY;
            let mut t_grid = f64::INFINITY;
            for _ in 0..3 {
                if let Some(cg) = &cg {
                    let t = Instant::now();
                    let (v, _) = b.profile(&basis, cg, np, &yc, fs, &ks);
                    t_grid = t_grid.min(t.elapsed().as_secs_f64());
                    assert_eq!(v.len(), C_PROFILE);
                }
                let t = Instant::now();
                let (v, w) = b.profile(&basis, &cp, np, &yc, fs, &ks);
                t_prof = t_prof.min(t.elapsed().as_secs_f64());
                assert_eq!(v.len(), C_PROFILE);
                if let Some(w) = w {
                    println!("  warning: {w}");
                }
                let t = Instant::now();
                let j = b.evaluate(&model, rec, fs, &cj).unwrap();
                t_plain = t_plain.min(t.elapsed().as_secs_f64());
                assert_eq!(j.len(), C_PLAIN);
            }
            // the CPU's Gram from the columns (what the lattice replaced), solved alike
            let direct = if *name == "cpu" {
                use rayon::prelude::*;
                let ys: Vec<f64> = ks.iter().map(|&k| yc[k]).collect();
                let mut t_dir = f64::INFINITY;
                for _ in 0..3 {
                    let t = Instant::now();
                    let v: Vec<f64> = cp
                        .par_chunks_exact(np)
                        .map(|xc| {
                            let (g, bv, yy) = gram_direct_at(&basis, xc, &ys, fs, &ks);
                            let c = solve_psd(&g, &bv, basis.n_cols);
                            yy - c.iter().zip(&bv).map(|(c, b)| c * b).sum::<f64>()
                        })
                        .collect();
                    t_dir = t_dir.min(t.elapsed().as_secs_f64());
                    assert_eq!(v.len(), C_PROFILE);
                }
                format!("{:.3e}", (C_PROFILE * ks.len()) as f64 / t_dir)
            } else {
                "-".into()
            };
            let grid = if cg.is_some() {
                format!("{:.3e}", (C_PROFILE * ks.len()) as f64 / t_grid)
            } else {
                "-".into()
            };
            println!(
                "{:<10} {:>7} {:>9} {:>8} {:>10} {:>22.3e} {:>22} {:>22} {:>22.3e}",
                preset.name(),
                name,
                basis.n_cols,
                ks.len(),
                C_PROFILE,
                (C_PROFILE * ks.len()) as f64 / t_prof,
                direct,
                grid,
                (C_PLAIN * ks.len()) as f64 / t_plain
            );
        }
        // one global search of the 30-s record from a hint 1 % off, as a fit runs it
        let fm = Model::new(&preset.effects(), cfg).unwrap();
        let mut x0 = fm.defaults();
        let _ = pulsefit::fit::start::start_values(&fm, &y, fs, f_r * 1.01, true, &mut x0);
        for (name, b) in &backends {
            let (lo, hi) = hint_range(f_r * 1.01);
            let so = SearchOptions {
                f_r_lo: lo,
                f_r_hi: hi,
                backend: Some(b.clone()),
                ..SearchOptions::around(f_r * 1.01, 0.1)
            };
            let rep = global_search(&fm, &y, fs, &x0, &so);
            searches.push((
                preset.name(),
                *name,
                rep.candidates,
                rep.seconds,
                rep.stages,
                rep.basins.first().map(|b| b.x[fm.i_fr]).unwrap_or(f64::NAN),
            ));
        }
    }
    println!();
    println!("one global search of the 30-s record (hint 1 % high, f_r range ±10 %):");
    println!(
        "{:<10} {:>7} {:>11} {:>9} {:>7} {:>14} {:>16}",
        "preset", "backend", "candidates", "time [s]", "stages", "cands/s", "best f_r [Hz]"
    );
    for (p, b, c, s, st, fr) in searches {
        println!(
            "{:<10} {:>7} {:>11} {:>9.2} {:>7} {:>14.0} {:>16.6}",
            p,
            b,
            c,
            s,
            st,
            c as f64 / s,
            fr
        );
    }
}
