//! The CPU batch kernels on each SIMD level (`cpu_kernel!`: scalar, AVX2 + FMA, AVX-512),
//! forced in turn: every level gives the scalar level's J to the bit (the same IEEE
//! operations in the same order), and each is within the batch tests' 1e-5 of the f64
//! reference. A level this CPU lacks is skipped with a message (never silently). One test
//! in its own binary: the level is process-wide.

use pulsefit::batch::cpu::{detected_simd, force_simd, SimdLevel};
use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::model::ModelConfig;
use pulsefit::synth::RIG_FS;

#[test]
fn every_simd_level_gives_the_scalar_bits() {
    let mut cases: Vec<Vec<&str>> = key_combinations();
    cases.push(FULL.to_vec());
    let mut checked = Vec::new();
    for want in [SimdLevel::Avx2, SimdLevel::Avx512] {
        if want > detected_simd() {
            eprintln!(
                "simd_levels: SKIPPED {}: this CPU lacks it (widest here: {})",
                want.name(),
                detected_simd().name()
            );
            continue;
        }
        for (i, eff) in cases.iter().enumerate() {
            let (model, x) = model_with_truth(eff, ModelConfig::default());
            // odd lengths: partial tiles and the residual sum's tail
            let n = if i % 2 == 0 { 20_001 } else { 4_097 };
            let y = record(&model, &x, n, 40 + i as u64);
            let cands = candidates(&model, &x, 6, 41 + i as u64);
            assert_eq!(force_simd(Some(SimdLevel::Scalar)), SimdLevel::Scalar);
            let mut cpu = CpuBatch::new();
            assert!(cpu.name().contains("scalar"), "{}", cpu.name());
            let j0 = cpu.evaluate(&model, &y, RIG_FS, &cands).unwrap();
            assert_eq!(force_simd(Some(want)), want);
            assert!(cpu.name().contains(want.name()), "{}", cpu.name());
            let j1 = cpu.evaluate(&model, &y, RIG_FS, &cands).unwrap();
            for (a, b) in j0.iter().zip(&j1) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{eff:?} n={n}: {} J {b:e} vs scalar {a:e}",
                    want.name()
                );
            }
            let r = reference_j(&model, &y, RIG_FS, &cands, true);
            let e = max_rel(&j1, &r);
            assert!(e < TOL, "{eff:?} n={n}: {} vs reference {e:e}", want.name());
        }
        checked.push(want.name());
    }
    force_simd(None);
    eprintln!(
        "simd_levels: {} checked against scalar on {} models",
        checked.join(", "),
        cases.len()
    );
}
