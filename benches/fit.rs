//! Bench: one full fit of a 30-s record (614,400 samples, 20.48 kHz) per preset, and the
//! residual / Jacobian evaluation rates of the f64 reference. Prints a table.
//! Run: `cargo bench --bench fit`.

use std::time::Instant;

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::fit::lm::LeastSquaresProblem;
use pulsefit::fit::problem::RecordProblem;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

fn main() {
    let fs = RIG_FS;
    let n = 614_400;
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
                screen: Some(pulsefit::batch::SharedBatch::Cpu),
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
}
