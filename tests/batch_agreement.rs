//! CPU batch evaluator vs the f64 reference (Model::eval_range, Σ (y − p)² in f64):
//! relative J difference below 1e-5 for candidates near and far from the truth.

use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchError, BatchEvaluator, CpuBatch};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::RIG_FS;

fn check(effects: &[&str], n: usize, n_cand: usize, seed: u64) -> f64 {
    let (model, x) = model_with_truth(effects, ModelConfig::default());
    let y = record(&model, &x, n, seed);
    let cands = candidates(&model, &x, n_cand, seed + 1);
    let r = reference_j(&model, &y, RIG_FS, &cands, true);
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    assert_eq!(c.len(), n_cand);
    let e = max_rel(&c, &r);
    assert!(
        e < TOL,
        "{effects:?} n={n}: cpu vs reference {e:e}\n cpu {c:?}\n ref {r:?}"
    );
    e
}

#[test]
fn every_combination_short_odd_records() {
    let combos = all_combinations();
    assert!(combos.len() > 500, "{}", combos.len());
    let mut worst: f64 = 0.0;
    for (i, eff) in combos.iter().enumerate() {
        worst = worst.max(check(
            eff,
            if i % 2 == 0 { 1_001 } else { 4_097 },
            5,
            i as u64,
        ));
    }
    eprintln!(
        "{} combinations: worst relative difference {worst:e}",
        combos.len()
    );
}

#[test]
fn key_combinations_full_30s() {
    for (i, eff) in key_combinations().iter().enumerate() {
        let e = check(eff, 614_400, 4, 100 + i as u64);
        eprintln!("{eff:?}: {e:e}");
    }
}

#[test]
fn full_model_odd_length() {
    check(FULL, 614_399, 5, 7);
    check(FULL, 1_001, 9, 8);
}

#[test]
fn bad_input_is_an_error() {
    let model = Model::new(FULL, ModelConfig::default()).unwrap();
    let y = vec![0.0; 100];
    let x = vec![0.0; model.n_params() + 1];
    assert!(matches!(
        CpuBatch::new().evaluate(&model, &y, RIG_FS, &x),
        Err(BatchError::Input(_))
    ));
    // no candidates: an empty answer
    assert!(CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &[])
        .unwrap()
        .is_empty());
}

/// Several records at once (different lengths): J summed per candidate,
/// equal to the f64 reference's sum.
#[test]
fn several_records_sum() {
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y1 = record(&model, &x, 30_001, 41);
    let y2 = record(&model, &x, 12_345, 42);
    let cands = candidates(&model, &x, 4, 43);
    let j = CpuBatch::new()
        .evaluate_records(&model, &[(&y1, RIG_FS), (&y2, RIG_FS)], &cands)
        .unwrap();
    let r1 = reference_j(&model, &y1, RIG_FS, &cands, true);
    let r2 = reference_j(&model, &y2, RIG_FS, &cands, true);
    let r: Vec<f64> = r1.iter().zip(&r2).map(|(a, b)| a + b).collect();
    assert!(max_rel(&j, &r) < TOL, "{j:?} vs {r:?}");
    assert!(matches!(
        CpuBatch::new().evaluate_records(&model, &[], &cands),
        Err(BatchError::Input(_))
    ));
}
