//! A grid over k_m and g_d on a synthesized breakage + wear record finds the true cell on
//! every available backend, and the LM refinement of the best cells lands within the core's
//! recovery tolerances (k_m 2 %, g_d 1 %).

use std::collections::BTreeMap;

use pulsefit::batch::{BatchEvaluator, CpuBatch};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::grid::{evaluate_grid, refine, Axis};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset, RIG_NOISE_PA};

fn backends() -> Vec<Box<dyn BatchEvaluator>> {
    let mut v: Vec<Box<dyn BatchEvaluator>> = vec![Box::new(CpuBatch::new())];
    match pulsefit::gpu::GpuBatch::new(true) {
        Ok(g) => v.push(Box::new(g)),
        Err(e) => {
            assert!(
                std::env::var_os("PULSEFIT_REQUIRE_GPU").is_none(),
                "PULSEFIT_REQUIRE_GPU set but no GPU adapter: {e}"
            );
            eprintln!("grid_search: GPU skipped ({e})");
        }
    }
    v
}

#[test]
fn grid_finds_true_cell_and_refines() {
    let fs = 20480.0;
    let n = (10.0 * fs) as usize;
    let cfg = ModelConfig::default();
    let effects = [
        "rotation",
        "mesh",
        "mesh_am",
        "mesh_fm",
        "clearance_gain",
        "breakage_shift",
        "breakage_pulse",
    ];
    let model = Model::new(&effects, cfg.clone()).unwrap();
    let mut truth = preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m);
    truth.insert("g_d".into(), 1.3);
    let mut xt = model.defaults();
    model.params.set_from_public(&mut xt, &truth);
    let y = synthesize(&model, &xt, fs, n, RIG_NOISE_PA, 21);
    // the healthy reference holds A_mH (identifies g_d)
    let reference: BTreeMap<String, f64> = truth
        .iter()
        .filter(|(k, _)| k.starts_with("a_h"))
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let mut fm = Model::new(&effects, cfg).unwrap();
    let start = fit_samples(
        &mut fm,
        &y,
        fs,
        &FitOptions {
            f_r_hint: 17.4,
            reference: Some(reference),
            ..Default::default()
        },
    );
    // move the fault parameters away: the grid must find them again
    let mut base = start.x.clone();
    base[fm.params.idx("k_m")] = 0.1;
    base[fm.params.idx("g_d")] = 1.0;
    let axes = vec![
        Axis::parse("k_m=0.02:0.06:21").unwrap(),
        Axis::parse("g_d=1.2:1.4:11").unwrap(),
    ];
    for mut be in backends() {
        let g = evaluate_grid(&fm, &y, fs, &base, &axes, be.as_mut(), 3, &|_, _| {}).unwrap();
        let best = &g.values[g.best_index];
        assert!(
            (best[0] - 0.04).abs() < 1e-9 && (best[1] - 1.3).abs() < 1e-9,
            "{}: best cell {best:?}, truth k_m 0.04, g_d 1.3",
            be.name()
        );
        let (x, _, _, _) = refine(&fm, &y, fs, &g.best_x);
        let p = fm.params.to_public_map(&x);
        assert!(
            (p["k_m"] - 0.04).abs() / 0.04 < 0.02,
            "{}: refined k_m {}",
            be.name(),
            p["k_m"]
        );
        assert!(
            (p["g_d"] - 1.3).abs() / 1.3 < 0.01,
            "{}: refined g_d {}",
            be.name(),
            p["g_d"]
        );
        assert!(
            (p["f_r"] - 17.5).abs() < 1e-4,
            "{}: refined f_r {}",
            be.name(),
            p["f_r"]
        );
        eprintln!(
            "{}: best cell {best:?}, refined k_m {:.6}, g_d {:.6}",
            be.name(),
            p["k_m"],
            p["g_d"]
        );
    }
}
