//! Batch evaluation of models with user-defined line families (`[[family]]`, the
//! `line_family` effect): CPU batch and GPU J against the f64 reference, relative difference
//! below 1e-5, for integer and non-integer orders of f_r (7.5 f_r + k f_r and
//! m·16 f_r + k f_r/3), with and without speed_drift, on a 30-s 20.48 kHz record and on odd
//! lengths, for random candidates near and far from the truth. Without a GPU adapter the
//! GPU tests skip, unless PULSEFIT_REQUIRE_GPU=1.

mod common;

use common::test_gpu;
use pulsefit::batch::testkit::*;
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch, Layout};
use pulsefit::model::spec::{build_model, parse_model_file};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, Preset, RIG_FS};

const FAMILIES: &str = "[[family]]\nname = \"half\"\nfreq = \"7.5*f_r + k*f_r\"\nk = [-2, 2]\n\
[[family]]\nname = \"third\"\nfreq = \"m*16*f_r + k*f_r/3\"\nm = [1, 2]\nk = [-1, 1]\n";

/// rotation + mesh (+ speed_drift) + the two families, with every family member nonzero.
fn family_model(drift: bool) -> (Model, Vec<f64>) {
    let cfg = ModelConfig::default();
    let effects = if drift {
        "effects = [\"rotation\", \"mesh\", \"speed_drift\"]\n"
    } else {
        "effects = [\"rotation\", \"mesh\"]\n"
    };
    let parts = parse_model_file(&format!("{effects}{FAMILIES}")).unwrap();
    let model = build_model(&parts, &cfg).unwrap();
    let mut p = preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m_total());
    for j in 1..=5 {
        p.insert(format!("half_a{j}"), 300.0 + 100.0 * j as f64);
        p.insert(format!("half_p{j}"), 0.5 * j as f64);
    }
    for j in 1..=6 {
        p.insert(format!("third_a{j}"), 900.0 - 100.0 * j as f64);
        p.insert(format!("third_p{j}"), -0.4 * j as f64);
    }
    if drift {
        p.insert("drift".into(), 0.004);
    }
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &p);
    for j in 1..=5 {
        assert!(model.params.index(&format!("half_a{j}")).is_some());
    }
    for j in 1..=6 {
        assert!(model.params.index(&format!("third_a{j}")).is_some());
    }
    (model, x)
}

struct Case {
    model: Model,
    y: Vec<f64>,
    cands: Vec<f64>,
    r: Vec<f64>,
}

fn case(drift: bool, n: usize, n_cand: usize, seed: u64) -> Case {
    let (model, x) = family_model(drift);
    let y = record(&model, &x, n, seed);
    let cands = candidates(&model, &x, n_cand, seed + 1);
    let r = reference_j(&model, &y, RIG_FS, &cands, true);
    Case { model, y, cands, r }
}

fn cpu_check(c: &Case, what: &str) -> f64 {
    let j = CpuBatch::new()
        .evaluate(&c.model, &c.y, RIG_FS, &c.cands)
        .unwrap();
    assert_eq!(j.len(), c.r.len());
    let e = max_rel(&j, &c.r);
    eprintln!("{what}: cpu vs reference {e:e}");
    assert!(
        e < TOL,
        "{what}: cpu vs reference {e:e}\n cpu {j:?}\n ref {:?}",
        c.r
    );
    e
}

fn gpu_check(g: &mut pulsefit::gpu::GpuBatch, c: &Case, what: &str) -> f64 {
    let j = g.evaluate(&c.model, &c.y, RIG_FS, &c.cands).unwrap();
    assert!(
        g.fallen_back().is_none(),
        "GPU fell back: {:?}",
        g.warnings()
    );
    assert_eq!(j.len(), c.r.len());
    let e = max_rel(&j, &c.r);
    eprintln!("{what}: gpu vs reference {e:e}");
    assert!(
        e < TOL,
        "{what}: gpu vs reference {e:e}\n gpu {j:?}\n ref {:?}",
        c.r
    );
    e
}

#[test]
fn family_has_a_batch_part() {
    for drift in [false, true] {
        let (model, _) = family_model(drift);
        let l = Layout::new(&model).expect("every effect batch-evaluable");
        // 11 members × (hi, lo, ψ, A [, d2, d1, d0])
        let fam: usize = l
            .parts
            .iter()
            .zip(&model.effects)
            .filter(|(_, e)| e.name() == "half" || e.name() == "third")
            .map(|((_, p), _)| p.words)
            .sum();
        assert_eq!(fam, 11 * if drift { 7 } else { 4 });
    }
}

#[test]
fn cpu_family_30s_and_odd() {
    for (i, drift) in [false, true].into_iter().enumerate() {
        let s = 10 * i as u64;
        cpu_check(
            &case(drift, 614_400, 6, 1 + s),
            &format!("drift={drift} 30 s"),
        );
        cpu_check(
            &case(drift, 614_399, 5, 3 + s),
            &format!("drift={drift} 614399"),
        );
        cpu_check(
            &case(drift, 1_001, 7, 5 + s),
            &format!("drift={drift} 1001"),
        );
    }
}

#[test]
fn gpu_family_30s_and_odd() {
    let Some(mut g) = test_gpu() else { return };
    eprintln!("adapter: {}", g.name());
    for (i, drift) in [false, true].into_iter().enumerate() {
        let s = 10 * i as u64;
        for (n, nc, seed) in [(614_400, 6, 1 + s), (614_399, 5, 3 + s), (1_001, 7, 5 + s)] {
            let c = case(drift, n, nc, seed);
            let what = format!("drift={drift} n={n}");
            gpu_check(&mut g, &c, &what);
            cpu_check(&c, &what);
        }
    }
}
