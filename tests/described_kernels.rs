//! The batch kernels generated from each catalog effect's description
//! (`DescribedEffect::batch_part`, src/model/kernel/described/) against the catalog's
//! kernels: the batch J of the same candidates (near and far from the truth) with the
//! catalog part and with the generated one, on the CPU tile path and on the GPU (wgpu;
//! lavapipe in CI), relative difference below the agreement tests' 1e-5
//! (batch::testkit::TOL); the generated J also against the f64 reference for a few
//! candidates, on both paths. Where the catalog effect has no hand kernel any more (its
//! batch part is generated from its description, `GeneratedKernels`), the first
//! comparison is of the generated kernel with itself and the f64 reference is the check,
//! as in tests/batch_agreement.rs and tests/gpu_agreement.rs. A term the f32
//! kernels cannot evaluate accurately (raw t in a phase beyond c1 t + c2 t²) is refused,
//! naming the term. Without an adapter the GPU test skips, unless PULSEFIT_REQUIRE_GPU=1
//! (then it fails).

mod common;

use common::test_gpu;
use pulsefit::batch::testkit::{candidates, max_rel, model_with_truth, record, TOL};
use pulsefit::batch::{reference_j, BatchError, BatchEvaluator, CpuBatch};
use pulsefit::model::effects::{effect_by_name, DescribedEffect, Description, Target};
use pulsefit::model::{Effect, Model, ModelConfig, CATALOG};
use pulsefit::synth::RIG_FS;

/// Candidates per model: a few hundred.
const N_CAND: usize = 240;
/// Samples of the many-candidate records (2 s), and of the long record (30 s).
const N_SHORT: usize = 40_960;
const N_LONG: usize = 614_400;

/// The model of `names`, the effects in `described` built from their descriptions (and
/// so with the generated batch parts).
fn build(names: &[&str], described: &[&str], cfg: &ModelConfig) -> Model {
    let effects: Vec<Box<dyn Effect>> = names
        .iter()
        .map(|n| {
            let hand = effect_by_name(n, cfg).unwrap();
            if described.contains(n) {
                let d = hand
                    .description(cfg)
                    .expect("catalog effect has a description");
                let e = DescribedEffect::new(n, d, cfg).unwrap();
                assert!(e.kernels().is_ok(), "{n}: {:?}", e.kernels().err());
                Box::new(e) as Box<dyn Effect>
            } else {
                hand
            }
        })
        .collect();
    Model::from_effects(effects, cfg.clone()).unwrap()
}

/// Row-major candidates of model `a` re-ordered by parameter name for model `b`.
fn map_cands(a: &Model, ca: &[f64], b: &Model) -> Vec<f64> {
    ca.chunks(a.n_params())
        .flat_map(|x| {
            b.params
                .specs
                .iter()
                .map(|p| x[a.params.idx(&p.name)])
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The effect sets: each catalog effect from its description in the nominal model (with
/// mesh for the carrier users), and in the whole catalog; then the whole catalog described.
fn cases() -> Vec<(Vec<&'static str>, Vec<&'static str>)> {
    let mut v = Vec::new();
    for e in described() {
        let mut names = vec!["rotation", "mesh"];
        if !names.contains(&e) {
            names.push(e);
        }
        v.push((names, vec![e]));
        v.push((CATALOG.to_vec(), vec![e]));
    }
    v.push((CATALOG.to_vec(), described()));
    v
}

/// The catalog effects written as descriptions: all but speed_profile (piecewise in t, not
/// one expression; its hand kernels run in the whole-catalog models here all the same).
fn described() -> Vec<&'static str> {
    let cfg = ModelConfig::default();
    let (with, without): (Vec<&str>, Vec<&str>) = CATALOG
        .iter()
        .partition(|n| effect_by_name(n, &cfg).unwrap().description(&cfg).is_some());
    assert_eq!(
        without,
        ["speed_profile"],
        "catalog effects without a description"
    );
    with
}

struct Case {
    hand: Model,
    gen: Model,
    y: Vec<f64>,
    ch: Vec<f64>,
    cg: Vec<f64>,
}

fn case(names: &[&str], described: &[&str], n: usize, n_cand: usize, seed: u64) -> Case {
    let cfg = ModelConfig::default();
    let (truth, xt) = model_with_truth(names, cfg.clone());
    let y = record(&truth, &xt, n, seed);
    let ct = candidates(&truth, &xt, n_cand, seed + 1);
    let hand = build(names, &[], &cfg);
    let gen = build(names, described, &cfg);
    let ch = map_cands(&truth, &ct, &hand);
    let cg = map_cands(&truth, &ct, &gen);
    Case {
        hand,
        gen,
        y,
        ch,
        cg,
    }
}

/// Generated vs hand on `eval` (CPU or GPU), then generated vs the f64 reference for the
/// first two candidates; the worst relative differences (gen/hand, gen/reference).
fn compare(
    eval: &mut dyn BatchEvaluator,
    c: &Case,
    label: &str,
    with_reference: bool,
) -> (f64, f64) {
    let jh = eval.evaluate(&c.hand, &c.y, RIG_FS, &c.ch).unwrap();
    let jg = eval.evaluate(&c.gen, &c.y, RIG_FS, &c.cg).unwrap();
    assert_eq!(jh.len(), jg.len());
    let d = max_rel(&jg, &jh);
    assert!(
        d < TOL,
        "{label}: generated vs hand kernels {d:e}\n gen {:?}\n hand {:?}",
        &jg[..4],
        &jh[..4]
    );
    let mut dr = 0.0;
    if with_reference {
        let np = c.gen.n_params();
        let r = reference_j(&c.gen, &c.y, RIG_FS, &c.cg[..2 * np], true);
        dr = max_rel(&jg[..2], &r);
        assert!(dr < TOL, "{label}: generated vs f64 reference {dr:e}");
    }
    (d, dr)
}

#[test]
fn generated_kernels_equal_the_hand_kernels_on_the_cpu() {
    let mut cpu = CpuBatch::new();
    let (mut worst, mut worst_r) = (0.0f64, 0.0f64);
    for (i, (names, described)) in cases().iter().enumerate() {
        let c = case(names, described, N_SHORT, N_CAND, 700 + 2 * i as u64);
        let (d, dr) = compare(
            &mut cpu,
            &c,
            &format!("cpu {described:?} in {names:?}"),
            true,
        );
        eprintln!(
            "cpu {described:?} in {} effects: gen/hand {d:.2e}, gen/ref {dr:.2e}",
            names.len()
        );
        worst = worst.max(d);
        worst_r = worst_r.max(dr);
    }
    // the whole catalog described on a 30-s record: the exact phases at t = 30 s
    let c = case(CATALOG, &described(), N_LONG, 8, 900);
    let (d, dr) = compare(&mut cpu, &c, "cpu catalog, 30 s", true);
    eprintln!("cpu whole catalog described, 30 s: gen/hand {d:.2e}, gen/ref {dr:.2e}");
    eprintln!(
        "cpu worst: gen/hand {:.2e}, gen/ref {:.2e}",
        worst.max(d),
        worst_r.max(dr)
    );
}

#[test]
fn generated_kernels_equal_the_hand_kernels_on_the_gpu() {
    let Some(mut g) = test_gpu() else { return };
    eprintln!("adapter: {}", g.name());
    let mut worst = 0.0f64;
    for (i, (names, described)) in cases().iter().enumerate() {
        let c = case(names, described, N_SHORT, N_CAND, 1700 + 2 * i as u64);
        let (d, _) = compare(&mut g, &c, &format!("gpu {described:?} in {names:?}"), true);
        assert!(
            g.fallen_back().is_none(),
            "GPU fell back: {:?}",
            g.warnings()
        );
        eprintln!(
            "gpu {described:?} in {} effects: gen/hand {d:.2e}",
            names.len()
        );
        worst = worst.max(d);
    }
    let c = case(CATALOG, &described(), N_LONG, 8, 1900);
    let (d, dr) = compare(&mut g, &c, "gpu catalog, 30 s", true);
    assert!(
        g.fallen_back().is_none(),
        "GPU fell back: {:?}",
        g.warnings()
    );
    eprintln!("gpu whole catalog described, 30 s: gen/hand {d:.2e}, gen/ref {dr:.2e}");
    eprintln!("gpu worst gen/hand {:.2e}", worst.max(d));
}

/// The generated kernels are the description's: a changed description changes the batch J
/// (the comparison above can fail).
#[test]
fn a_changed_description_changes_the_batch_j() {
    let cfg = ModelConfig::default();
    let names = ["rotation", "mesh", "breakage_shift"];
    let (truth, xt) = model_with_truth(&names, cfg.clone());
    let y = record(&truth, &xt, N_SHORT, 5);
    let ct = candidates(&truth, &xt, 16, 6);
    let hand = build(&names, &[], &cfg);
    let jh = CpuBatch::new()
        .evaluate(&hand, &y, RIG_FS, &map_cands(&truth, &ct, &hand))
        .unwrap();
    let shift = effect_by_name("breakage_shift", &cfg).unwrap();
    let params = shift.params(&cfg);
    // the shift of carrier m 1 % larger than Eq. 4's
    let d = Description::new(params).term(
        Target::Phase,
        Some((1, cfg.m_total())),
        "2 * pi * 1.01 * {m} * k_m * t",
    );
    let e = DescribedEffect::new("breakage_shift", d, &cfg).unwrap();
    let effects: Vec<Box<dyn Effect>> = vec![
        effect_by_name("rotation", &cfg).unwrap(),
        effect_by_name("mesh", &cfg).unwrap(),
        Box::new(e),
    ];
    let wrong = Model::from_effects(effects, cfg).unwrap();
    let jw = CpuBatch::new()
        .evaluate(&wrong, &y, RIG_FS, &map_cands(&truth, &ct, &wrong))
        .unwrap();
    let d = max_rel(&jw, &jh);
    assert!(
        d > 100.0 * TOL,
        "a 1 % different shift moved J by only {d:e}"
    );
}

/// Raw t in a phase is generated only as c1 t + c2 t² (exact fixed point); anything else
/// is refused with the term in the message, and the batch evaluator refuses the model.
#[test]
fn a_phase_f32_cannot_reduce_is_refused_naming_the_term() {
    let cfg = ModelConfig::default();
    let params = effect_by_name("breakage_shift", &cfg).unwrap().params(&cfg);
    for (target, formula) in [
        (Target::Phase, "2 * pi * {m} * k_m * t^3"),
        (Target::Phase, "{m} * k_m * t * cos(theta_rot)"),
        (Target::Phase, "{m} * sqrt(k_m * t)"),
        (Target::Warp, "k_m * t^3"),
    ] {
        let orders = (target == Target::Phase).then_some((1, cfg.m_total()));
        let d = Description::new(params.clone()).term(target, orders, formula);
        let e = DescribedEffect::new("shift_t", d, &cfg).unwrap();
        let msg = e
            .kernels()
            .err()
            .unwrap_or_else(|| panic!("{formula}: generated"));
        let shown = formula.replace("{m}", "1");
        assert!(
            msg.contains(&shown) && msg.contains("shift_t") && msg.contains("t²"),
            "{formula}: {msg}"
        );
        let mut effects: Vec<Box<dyn Effect>> = vec![
            effect_by_name("rotation", &cfg).unwrap(),
            effect_by_name("mesh", &cfg).unwrap(),
        ];
        effects.push(Box::new(e));
        let m = Model::from_effects(effects, cfg.clone()).unwrap();
        let x = m.defaults();
        let r = CpuBatch::new().evaluate(&m, &vec![0.0; 1000], RIG_FS, &x);
        assert!(
            matches!(r, Err(BatchError::Unsupported(ref n)) if n == "shift_t"),
            "{r:?}"
        );
    }
}
