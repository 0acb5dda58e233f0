//! A 10-minute record (12,288,000 samples at 20.48 kHz): exact phases over the whole record
//! on the GPU and the CPU path, against the f64 reference (a few candidates).

mod common;

use common::test_gpu;
use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;

#[test]
fn ten_minute_record() {
    let mut effects = FULL.to_vec();
    effects.push("speed_drift");
    let (model, x) = model_with_truth(&effects, ModelConfig::default());
    let n = 12_288_000;
    let y = record(&model, &x, n, 21);
    let cands = candidates(&model, &x, 3, 22);
    let r = reference_j(&model, &y, RIG_FS, &cands, true);
    let c = CpuBatch::new()
        .evaluate(&model, &y, RIG_FS, &cands)
        .unwrap();
    let ec = max_rel(&c, &r);
    eprintln!("10 min: cpu vs reference {ec:e}\n ref {r:?}\n cpu {c:?}");
    assert!(ec < TOL, "cpu vs reference {ec:e}");
    if let Some(mut g) = test_gpu() {
        let gv = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
        assert!(g.fallen_back().is_none());
        let eg = max_rel(&gv, &r);
        eprintln!(" gpu {gv:?}: gpu vs reference {eg:e}");
        assert!(eg < TOL, "gpu vs reference {eg:e}");
    }
}
