use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;
use std::time::Instant;
#[test]
#[ignore]
fn probe() {
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &x, 614_400, 1);
    let cands = candidates(&model, &x, 64, 2);
    let mut c = CpuBatch::new();
    c.evaluate(&model, &y, RIG_FS, &cands[..model.n_params()]).unwrap();
    let t = Instant::now();
    c.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    let dt = t.elapsed().as_secs_f64();
    println!("cpu {:.3e} cand-samples/s", 64.0 * 614400.0 / dt);
    let t = Instant::now();
    reference_j(&model, &y, RIG_FS, &cands[..model.n_params()], false);
    println!("ref {:.3e}", 614400.0 / t.elapsed().as_secs_f64());
    let mut g = pulsefit::gpu::GpuBatch::new(true).unwrap();
    g.evaluate(&model, &y, RIG_FS, &cands[..model.n_params()]).unwrap();
    let t = Instant::now();
    g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
    println!("gpu {:.3e}", 64.0 * 614400.0 / t.elapsed().as_secs_f64());
}
