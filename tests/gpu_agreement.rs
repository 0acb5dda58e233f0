//! GPU batch evaluator vs the CPU batch evaluator vs the f64 reference: relative J
//! difference below 1e-5 for random candidates near and far from the truth. Without an
//! adapter the tests skip, unless PULSEFIT_REQUIRE_GPU=1 (CI, lavapipe): then they fail.

mod common;

use common::test_gpu;
use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::gpu::GpuBatch;
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;

fn check(g: &mut GpuBatch, effects: &[&str], n: usize, n_cand: usize, seed: u64) -> (f64, f64) {
    let (model, x) = model_with_truth(effects, ModelConfig::default());
    let y = record(&model, &x, n, seed);
    let cands = candidates(&model, &x, n_cand, seed + 1);
    let r = reference_j(&model, &y, RIG_FS, &cands, true);
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    let gv = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    assert_eq!(gv.len(), n_cand);
    assert!(
        g.fallen_back().is_none(),
        "GPU fell back: {:?}",
        g.warnings()
    );
    let (eg, ec, egc) = (max_rel(&gv, &r), max_rel(&c, &r), max_rel(&gv, &c));
    assert!(
        eg < TOL,
        "{effects:?} n={n}: gpu vs reference {eg:e}\n gpu {gv:?}\n ref {r:?}"
    );
    assert!(ec < TOL, "{effects:?} n={n}: cpu vs reference {ec:e}");
    assert!(egc < TOL, "{effects:?} n={n}: gpu vs cpu {egc:e}");
    (eg, ec)
}

#[test]
fn gpu_key_combinations_full_30s() {
    let Some(mut g) = test_gpu() else { return };
    eprintln!("adapter: {}", g.name());
    for (i, eff) in key_combinations().iter().enumerate() {
        let (eg, ec) = check(&mut g, eff, 614_400, 4, 200 + i as u64);
        eprintln!("{eff:?}: gpu {eg:e} cpu {ec:e}");
    }
}

#[test]
fn gpu_every_combination_short_odd_records() {
    let Some(mut g) = test_gpu() else { return };
    let combos = all_combinations();
    let mut worst: f64 = 0.0;
    for (i, eff) in combos.iter().enumerate() {
        let (eg, _) = check(
            &mut g,
            eff,
            if i % 2 == 0 { 1_001 } else { 4_097 },
            4,
            300 + i as u64,
        );
        worst = worst.max(eg);
    }
    eprintln!(
        "{} combinations: worst gpu relative difference {worst:e}",
        combos.len()
    );
}

#[test]
fn gpu_odd_lengths() {
    let Some(mut g) = test_gpu() else { return };
    check(&mut g, FULL, 614_399, 6, 11);
    check(&mut g, FULL, 1_001, 6, 12);
    check(
        &mut g,
        &["rotation", "mesh", "mesh_high", "speed_drift", "rev_pulse"],
        257,
        3,
        13,
    );
}

#[test]
fn gpu_many_candidates_split_in_sub_batches() {
    let Some(mut g) = test_gpu() else { return };
    g.set_sub_batch(7);
    let (eg, _) = check(&mut g, FULL, 20_000, 23, 14);
    eprintln!("23 candidates in sub-batches of 7: {eg:e}");
}

/// Every combination on full 30-s records: GPU against the CPU batch path for three random
/// candidates each, and against the f64 reference for the first (the reference is the slow
/// part; the CPU path is checked against it for every candidate elsewhere).
#[test]
fn gpu_every_combination_full_30s() {
    let Some(mut g) = test_gpu() else { return };
    let combos = all_combinations();
    let (mut worst_c, mut worst_r): (f64, f64) = (0.0, 0.0);
    for (i, eff) in combos.iter().enumerate() {
        let seed = 400 + i as u64;
        let (model, x) = model_with_truth(eff, ModelConfig::default());
        let y = record(&model, &x, 614_400, seed);
        let cands = candidates(&model, &x, 3, seed + 1);
        let gv = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
        let c = CpuBatch::new()
            .evaluate(&model, &y, RIG_FS, &cands)
            .unwrap();
        let r = reference_j(&model, &y, RIG_FS, &cands[..model.n_params()], true);
        assert!(
            g.fallen_back().is_none(),
            "GPU fell back: {:?}",
            g.warnings()
        );
        assert_eq!(
            (gv.len(), c.len()),
            (3, 3),
            "{eff:?}: every candidate evaluated"
        );
        let (egc, eg) = (max_rel(&gv, &c), max_rel(&gv[..1], &r));
        assert!(
            egc < TOL,
            "{eff:?}: gpu vs cpu {egc:e}\n gpu {gv:?}\n cpu {c:?}"
        );
        assert!(eg < TOL, "{eff:?}: gpu vs reference {eg:e}");
        worst_c = worst_c.max(egc);
        worst_r = worst_r.max(eg);
    }
    eprintln!(
        "{} combinations on 614,400 samples: worst gpu/cpu {worst_c:e}, gpu/reference {worst_r:e}",
        combos.len()
    );
}

/// A large batch (tiles longer than the smallest, fewer partials) agrees with the CPU path
/// for every candidate and with the reference for the first few.
#[test]
fn gpu_large_batch_large_tiles() {
    let Some(mut g) = test_gpu() else { return };
    assert!(pulsefit::gpu::tile_for(1024, 614_400) > pulsefit::gpu::GPU_TILE);
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &x, 614_400, 31);
    let cands = candidates(&model, &x, 1024, 32);
    let gv = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    let np = model.n_params();
    let r = reference_j(&model, &y, RIG_FS, &cands[..3 * np], true);
    let (egc, eg) = (max_rel(&gv, &c), max_rel(&gv[..3], &r));
    eprintln!("1024 candidates: gpu vs cpu {egc:e}, gpu vs reference (3) {eg:e}");
    assert!(egc < TOL && eg < TOL, "{egc:e} {eg:e}");
}
