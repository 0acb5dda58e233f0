//! A GPU failure mid-run finishes on the CPU with a warning, losing no candidate
//! (injected after the first sub-batch), and the backend selection says what it took.

mod common;

use common::test_gpu;
use pulsefit::backend::select_backend;
use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BackendKind, BatchEvaluator, CpuBatch};
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;

/// The shared backend of parallel fits: the device's part under the lock, the rest on the
/// CPU after it; fits on several threads at once, one of them losing the device.
#[test]
fn shared_backend_loses_no_candidate_across_threads() {
    use pulsefit::backend::SharedBatch;
    let Some(mut g) = test_gpu() else { return };
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &x, 20_001, 5);
    let cands = candidates(&model, &x, 9, 6);
    g.set_sub_batch(4);
    g.inject_failure_after(Some(2));
    let shared = SharedBatch::gpu(g);
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    let results: Vec<Vec<f64>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|_| s.spawn(|| shared.evaluate(&model, &y, RIG_FS, &cands).unwrap()))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for j in &results {
        assert_eq!(j.len(), 9, "no candidate lost");
        assert!(max_rel(j, &c) < TOL, "{j:?} vs {c:?}");
    }
    // the first call to reach the device loses it at its third sub-batch; the rest go to the CPU
    assert!(
        shared.name().contains("fell back to cpu"),
        "{}",
        shared.name()
    );
}

#[test]
fn failure_after_first_sub_batch_finishes_on_cpu() {
    let Some(mut g) = test_gpu() else { return };
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &x, 30_001, 3);
    let cands = candidates(&model, &x, 11, 4);
    g.set_sub_batch(4);
    g.inject_failure_after(Some(1));
    let j = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    assert_eq!(j.len(), 11, "no candidate lost");
    assert!(g.fallen_back().is_some());
    assert_eq!(g.warnings().len(), 1);
    assert!(
        g.warnings()[0].contains("finishing candidates 4..11 on the CPU"),
        "{}",
        g.warnings()[0]
    );
    assert!(g.name().contains("fell back to cpu"));
    let r = reference_j(&model, &y, RIG_FS, &cands, true);
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    assert!(max_rel(&j, &r) < TOL);
    // candidates 4.. came from the CPU path: identical to it
    assert_eq!(&j[4..], &c[4..]);
    // later calls stay on the CPU
    let j2 = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    assert_eq!(j2, c);
}

#[test]
fn select_backend_reports_choice() {
    let (cpu, why) = select_backend(BackendKind::Cpu).unwrap();
    assert!(cpu.name().starts_with("cpu"));
    assert!(why.contains("requested"));
    let (auto, why) = select_backend(BackendKind::Auto).unwrap();
    assert!(why.starts_with("backend "), "{why}");
    assert!(why.contains("auto"), "{why}");
    eprintln!("auto: {why} [{}]", auto.name());
    if test_gpu().is_some() {
        let (gpu, why) = select_backend(BackendKind::Gpu).unwrap();
        assert!(gpu.name().starts_with("gpu"), "{}", gpu.name());
        eprintln!("gpu: {why}");
    }
}
