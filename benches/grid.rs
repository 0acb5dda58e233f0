//! Bench: profile grids on the profiled batch engine (src/grid/engine.rs) on a synthesized
//! 30-s breakage record (the README's model): the README's 21 × 11 k_m × k_km1 surface
//! (automatic sample count and every sample), a 100 × 100 grid over two nonlinear axes
//! (k_m × κ_b), and, for the A/B, the model's own profile surface (`--surface model`, the
//! surface before the engine) of the 21 × 11 grid.
//!
//! Run: `cargo bench --bench grid` (`PULSEFIT_BENCH_NO_MODEL=1` skips the slow A/B row).

use std::time::Instant;

use pulsefit::backend::SharedBatch;
use pulsefit::grid::engine::{basis_grid, Samples};
use pulsefit::grid::{profile_grid, Axis};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

fn main() {
    let fs = RIG_FS;
    let cfg = ModelConfig::default();
    let effects = Preset::Breakage.effects();
    let model = Model::new(&effects, cfg.clone()).unwrap();
    let mut x = model.defaults();
    model.params.set_from_public(
        &mut x,
        &preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m),
    );
    let y = synthesize(&model, &x, fs, 614_400, RIG_NOISE_PA, 7);
    println!(
        "pulsefit grid bench: 30-s breakage record, {} rayon threads (best of 3)",
        rayon::current_num_threads()
    );
    let readme = [
        Axis::parse("k_m=0.02:0.06:21").unwrap(),
        Axis::parse("k_km1=0:100000:11").unwrap(),
    ];
    let big = [
        Axis::parse("k_m=0.02:0.06:100").unwrap(),
        Axis::parse("kappa_b=2:20:100").unwrap(),
    ];
    let time = |f: &dyn Fn() -> (usize, usize)| -> (f64, usize, usize) {
        let mut best = f64::INFINITY;
        let mut out = (0, 0);
        for _ in 0..3 {
            let t0 = Instant::now();
            out = f();
            best = best.min(t0.elapsed().as_secs_f64());
        }
        (best, out.0, out.1)
    };
    let engine = |axes: &[Axis], s: Samples| {
        let g = basis_grid(
            &model,
            &y,
            fs,
            &x,
            axes,
            &SharedBatch::Cpu,
            s,
            1,
            &|_, _| {},
        )
        .unwrap()
        .unwrap();
        (g.j.len(), g.samples)
    };
    for (what, axes, s) in [
        ("21 x 11 k_m x k_km1, auto", &readme[..], Samples::Auto),
        ("21 x 11 k_m x k_km1, all", &readme[..], Samples::All),
        ("100 x 100 k_m x kappa_b, auto", &big[..], Samples::Auto),
    ] {
        let (t, cells, n) = time(&|| engine(axes, s));
        println!("{what:<34} {cells:>6} cells x {n:>6} samples: {t:.3} s");
    }
    if std::env::var_os("PULSEFIT_BENCH_NO_MODEL").is_none() {
        let t0 = Instant::now();
        let g = profile_grid(&model, &y, fs, &x, &readme, 1, &|_, _| {}).unwrap();
        println!(
            "{:<34} {:>6} cells x {:>6} samples: {:.3} s (once)",
            "21 x 11, model's own profile",
            g.j.len(),
            y.len(),
            t0.elapsed().as_secs_f64()
        );
    }
}
