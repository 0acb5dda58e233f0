//! Bench: one full fit of a 30-s record (614,400 samples, 20.48 kHz) per preset, and the
//! residual / Jacobian evaluation rates of the f64 reference, then refitting many runs.
//! Prints tables. First: one model value + Jacobian evaluation of a 30-s record with each
//! effect's f64 path hand-written against the same effect from its description.
//! Run: `cargo bench --bench fit` (`PULSEFIT_BENCH_ONLY=descriptions` for that table alone).

use std::time::Instant;

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::fit::lm::LeastSquaresProblem;
use pulsefit::fit::problem::RecordProblem;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

fn main() {
    let fs = RIG_FS;
    let n = 614_400;
    descriptions(fs, n);
    if std::env::var("PULSEFIT_BENCH_ONLY").as_deref() == Ok("descriptions") {
        return;
    }
    let threads = rayon::current_num_threads();
    println!(
        "pulsefit fit bench: N = {n} samples ({:.0} s at {fs} Hz), {threads} rayon threads",
        n as f64 / fs
    );
    println!(
        "{:<10} {:>6} {:>10} {:>14} {:>18} {:>8} {:>12} {:>14} {:>14} {:>16}",
        "preset",
        "params",
        "fit [s]",
        "+screen [s]",
        "screen cands [s]",
        "LM iter",
        "rel_error",
        "rel (screen)",
        "cost [Msamp/s]",
        "Jacobian [Msamp/s]"
    );
    let mut lin_rows = Vec::new();
    for preset in [Preset::Healthy, Preset::Wear, Preset::Breakage] {
        let cfg = ModelConfig::default();
        let (model, x) = preset_model(preset, 17.5, cfg.clone()).unwrap();
        let y = synthesize(&model, &x, fs, n, RIG_NOISE_PA, 7);
        let mut fm = Model::new(&preset.effects(), cfg).unwrap();
        let reference = if preset == Preset::Wear {
            Some(model.params.to_public_map(&x))
        } else {
            None
        };
        let opts = FitOptions {
            f_r_hint: 17.5 * 1.01,
            reference,
            ..Default::default()
        };
        let t = Instant::now();
        let out = fit_samples(&mut fm, &y, fs, &opts);
        let fit_s = t.elapsed().as_secs_f64();
        // the same fit with the batch screen before each window (the CLI's default)
        let mut fs_model = Model::new(&preset.effects(), ModelConfig::default()).unwrap();
        let t = Instant::now();
        let screened = fit_samples(
            &mut fs_model,
            &y,
            fs,
            &FitOptions {
                screen: Some(pulsefit::backend::SharedBatch::Cpu),
                ..opts.clone()
            },
        );
        let screen_s = t.elapsed().as_secs_f64();
        let prob = RecordProblem::new(&fm, &y, fs);
        let reps = 5;
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(prob.cost(&out.x));
        }
        let cost_rate = (reps * n) as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        std::hint::black_box(prob.linearize(&out.x));
        let jac_rate = n as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        let lin = prob.linearize(&out.x);
        let jac_c_rate = n as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        let lin_h = prob.linearize_householder(&out.x);
        let jac_h_rate = n as f64 / t.elapsed().as_secs_f64();
        lin_rows.push((preset.name(), jac_c_rate, jac_h_rate, r_gap(&lin, &lin_h)));
        println!(
            "{:<10} {:>6} {:>10.2} {:>14.2} {:>18} {:>8} {:>12.4e} {:>14.4e} {:>14.2} {:>16.2}",
            preset.name(),
            out.result.n_free_params,
            fit_s,
            screen_s,
            format!(
                "{} in {:.2}",
                screened.result.screened, screened.result.screen_seconds
            ),
            out.result.iterations,
            out.result.rel_error,
            screened.result.rel_error,
            cost_rate / 1e6,
            jac_rate / 1e6
        );
    }
    println!();
    println!("linearization of the whole record at the fit (J, R and Qᵀr; Cholesky QR with its guard vs Householder)");
    println!(
        "{:<10} {:>22} {:>22} {:>8} {:>26}",
        "preset",
        "Cholesky QR [Msamp/s]",
        "Householder [Msamp/s]",
        "speedup",
        "max rel Δ std. error"
    );
    for (name, g, h, gap) in lin_rows {
        println!(
            "{name:<10} {:>22.2} {:>22.2} {:>8.2} {:>26.2e}",
            g / 1e6,
            h / 1e6,
            g / h,
            gap
        );
    }
    many_runs(fs, n);
}

/// Largest relative difference of the standard errors the two factors give (all parameters
/// free), the figure a user reads.
fn r_gap(a: &pulsefit::fit::lm::Linearization, b: &pulsefit::fit::lm::Linearization) -> f64 {
    use pulsefit::fit::lm::covariance;
    // the columns of held parameters are zero: leave them out
    let free: Vec<usize> = (0..a.n_params()).filter(|&j| b.r[(j, j)] != 0.0).collect();
    let (_, sa) = covariance(a, &free);
    let (_, sb) = covariance(b, &free);
    sa.iter()
        .zip(&sb)
        .map(|(x, y)| ((x - y) / y).abs())
        .fold(0.0f64, |w, v| if v.is_nan() { f64::NAN } else { w.max(v) })
}
/// Refitting many runs: R healthy 30-s records at speeds 1020–1080 rpm fitted as
/// `pulsefit fit DIR` does (records in parallel, one shared batch screen), against the same
/// fits one after the other.
fn many_runs(fs: f64, n: usize) {
    use pulsefit::backend::SharedBatch;
    use rayon::prelude::*;
    let r = 6;
    let cfg = ModelConfig::default();
    let records: Vec<(f64, Vec<f64>)> = (0..r)
        .into_par_iter()
        .map(|i| {
            let f_r = (1020.0 + 60.0 * i as f64 / (r - 1) as f64) / 60.0;
            let (model, x) = preset_model(Preset::Healthy, f_r, cfg.clone()).unwrap();
            (
                f_r,
                synthesize(&model, &x, fs, n, RIG_NOISE_PA, 50 + i as u64),
            )
        })
        .collect();
    let fit_one = |(f_r, y): &(f64, Vec<f64>)| {
        let mut m = Model::new(&Preset::Healthy.effects(), cfg.clone()).unwrap();
        let o = fit_samples(
            &mut m,
            y,
            fs,
            &FitOptions {
                f_r_hint: f_r * 1.01,
                screen: Some(SharedBatch::Cpu),
                ..Default::default()
            },
        );
        (o.result.params["f_r"] - f_r).abs()
    };
    let t = Instant::now();
    let worst_seq = records.iter().map(fit_one).fold(0.0, f64::max);
    let seq = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let worst_par = records.par_iter().map(fit_one).reduce(|| 0.0, f64::max);
    let par = t.elapsed().as_secs_f64();
    println!();
    println!(
        "many runs: {r} healthy records of {:.0} s (1020–1080 rpm), screen on the CPU path",
        n as f64 / fs
    );
    println!(
        "{:<24} {:>10} {:>14} {:>16}",
        "", "wall [s]", "records/min", "worst f_r error"
    );
    println!(
        "{:<24} {:>10.2} {:>14.1} {:>16.2e}",
        "one after the other",
        seq,
        60.0 * r as f64 / seq,
        worst_seq
    );
    println!(
        "{:<24} {:>10.2} {:>14.1} {:>16.2e}",
        "in parallel (CLI)",
        par,
        60.0 * r as f64 / par,
        worst_par
    );
}

/// Seconds for one value + Jacobian evaluation of the whole record, block by block on one
/// thread (what `RecordProblem::linearize` does per block before the TSQR); best of `reps`.
fn jac_seconds(model: &Model, x: &[f64], fs: f64, n: usize, reps: usize) -> f64 {
    use pulsefit::model::block::BLOCK;
    use pulsefit::model::{Block, BlockState, JacBlock};
    let mut st = BlockState::new(model.config.m_total(), BLOCK);
    let mut jac = JacBlock::new(model.n_params(), BLOCK);
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        let mut k = 0;
        let mut sink = 0.0;
        while k < n {
            let len = BLOCK.min(n - k);
            let b = Block::new(model, x, fs, k, len);
            model.eval_block(x, &b, &mut st);
            model.jacobian_block(x, &b, &st, &mut jac);
            sink += jac.cols[0][0] + st.y[0];
            k += len;
        }
        std::hint::black_box(sink);
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

/// The breakage fit's model (48 parameters; rotation, mesh, mesh_am, mesh_fm, breakage_shift,
/// breakage_pulse) and, for the other effects, rotation + mesh + the effect: the whole
/// record's value + Jacobian with the catalog's f64 code (hand-written; rev_pulse's is its
/// description) against the one effect (and then all) evaluated through `DescribedEffect`.
fn descriptions(fs: f64, n: usize) {
    use pulsefit::batch::testkit::model_with_truth;
    use pulsefit::model::effects::{effect_by_name, DescribedEffect};
    use pulsefit::model::Effect;
    let cfg = ModelConfig::default();
    // gen: the described effects' f64 from the compiled plan (GeneratedF64), else the tape
    let build = |names: &[&str], described: &[&str], gen: bool| -> Model {
        let effects: Vec<Box<dyn Effect>> = names
            .iter()
            .map(|e| {
                let hand = effect_by_name(e, &cfg).unwrap();
                if described.contains(e) {
                    let d = hand.description(&cfg).unwrap();
                    let de = if gen {
                        DescribedEffect::generated(e, d, &cfg)
                    } else {
                        DescribedEffect::new(e, d, &cfg)
                    };
                    Box::new(de.unwrap()) as Box<dyn Effect>
                } else {
                    hand
                }
            })
            .collect();
        Model::from_effects(effects, cfg.clone()).unwrap()
    };
    let map = |a: &Model, xa: &[f64], b: &Model| -> Vec<f64> {
        b.params
            .specs
            .iter()
            .map(|p| xa[a.params.idx(&p.name)])
            .collect()
    };
    println!("one value + Jacobian evaluation of the {n}-sample record, 1 thread (alternated, best of 5)");
    println!(
        "{:<16} {:<34} {:>10} {:>10} {:>8} {:>14} {:>8}",
        "effect", "model", "catalog [s]", "tape [s]", "ratio", "generated [s]", "ratio"
    );
    let breakage = Preset::Breakage.effects();
    let mut rows: Vec<(String, Vec<&str>, Vec<&str>)> = Vec::new();
    for e in pulsefit::model::CATALOG {
        if effect_by_name(e, &cfg).unwrap().description(&cfg).is_none() {
            continue; // speed_profile: no description
        }
        let names: Vec<&str> = if breakage.contains(e) {
            breakage.clone()
        } else {
            vec!["rotation", "mesh", e]
        };
        rows.push((e.to_string(), names, vec![e]));
    }
    rows.push(("(all)".into(), breakage.clone(), breakage.clone()));
    for (label, names, described) in rows {
        let (truth, xt) = model_with_truth(&names, cfg.clone());
        let hand = build(&names, &[], false);
        let desc = build(&names, &described, false);
        let gen = build(&names, &described, true);
        // alternated, best of 5 each: the three see the same load
        let (xh, xd) = (map(&truth, &xt, &hand), map(&truth, &xt, &desc));
        let xg = map(&truth, &xt, &gen);
        let (mut th, mut td, mut tg) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            th = th.min(jac_seconds(&hand, &xh, fs, n, 1));
            td = td.min(jac_seconds(&desc, &xd, fs, n, 1));
            tg = tg.min(jac_seconds(&gen, &xg, fs, n, 1));
        }
        let model = if names == breakage {
            format!("breakage ({} params)", hand.n_params())
        } else {
            format!("rotation+mesh+{label} ({})", hand.n_params())
        };
        println!(
            "{label:<16} {model:<34} {th:>10.3} {td:>10.3} {:>8.2} {tg:>14.3} {:>8.2}",
            td / th,
            tg / th
        );
    }
    println!();
}
