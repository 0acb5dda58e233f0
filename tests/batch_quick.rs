use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;

#[test]
fn quick_cpu() {
    for eff in [&["rotation", "mesh"][..], FULL, &["rotation", "mesh", "speed_drift", "rev_pulse", "mesh_high", "clearance_gain"][..]] {
        let (model, x) = model_with_truth(eff, ModelConfig::default());
        let y = record(&model, &x, 100_001, 1);
        let cands = candidates(&model, &x, 6, 2);
        let r = reference_j(&model, &y, RIG_FS, &cands, true);
        let c = CpuBatch::new().evaluate(&model, &y, RIG_FS, &cands).unwrap();
        let g = pulsefit::gpu::GpuBatch::new(true).unwrap().evaluate(&model, &y, RIG_FS, &cands).unwrap();
        println!("{eff:?}\n ref {r:?}\n cpu {c:?}\n gpu {g:?}\n rel cpu {:e} gpu {:e}", max_rel(&c, &r), max_rel(&g, &r));
    }
}
