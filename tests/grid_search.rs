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

const EFFECTS: [&str; 7] = [
    "rotation",
    "mesh",
    "mesh_am",
    "mesh_fm",
    "clearance_gain",
    "breakage_shift",
    "breakage_pulse",
];

/// The breakage preset with wear (g_d 1.3) on `n` samples at `fs`, rig noise: the model,
/// the public truth, its internal vector and the record.
fn breakage_and_wear(
    cfg: &ModelConfig,
    fs: f64,
    n: usize,
    seed: u64,
) -> (Model, BTreeMap<String, f64>, Vec<f64>, Vec<f64>) {
    let model = Model::new(&EFFECTS, cfg.clone()).unwrap();
    let mut truth = preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m);
    truth.insert("g_d".into(), 1.3);
    let mut xt = model.defaults();
    model.params.set_from_public(&mut xt, &truth);
    let y = synthesize(&model, &xt, fs, n, RIG_NOISE_PA, seed);
    (model, truth, xt, y)
}

#[test]
fn grid_finds_true_cell_and_refines() {
    let fs = 20480.0;
    let n = (10.0 * fs) as usize;
    let cfg = ModelConfig::default();
    let (_, truth, _, y) = breakage_and_wear(&cfg, fs, n, 21);
    // the healthy reference holds A_mH (identifies g_d)
    let reference: BTreeMap<String, f64> = truth
        .iter()
        .filter(|(k, _)| k.starts_with("a_h"))
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let mut fm = Model::new(&EFFECTS, cfg.clone()).unwrap();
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

/// The default surface is a profile: per cell the jointly linear parameters are re-solved.
/// Checked: the model at the best cell's solved point has exactly the profiled J (the set is
/// affine, so the quadratic is exact), the profile lies below the slice at every cell, the
/// true cell wins, and the parameter classes are right (amplitudes re-solved; phases,
/// frequencies and pulse shape held; g_d held as a product when the carriers are free).
#[test]
fn profile_surface_is_exact_and_below_the_slice() {
    use pulsefit::fit::lm::LeastSquaresProblem;
    use pulsefit::fit::problem::RecordProblem;
    use pulsefit::grid::{profile::linear_set, profile_grid, Surface};
    let fs = 20480.0;
    let n = (4.0 * fs) as usize;
    let cfg = ModelConfig::default();
    let (model, _, xt, y) = breakage_and_wear(&cfg, fs, n, 5);

    // free carriers and a free gain: g_d × A_mH is a product, g_d (more partners) is held
    let free = linear_set(&model, &xt, fs, n, &[]);
    let names: Vec<&str> = free
        .idx
        .iter()
        .map(|&i| model.params.specs[i].name.as_str())
        .collect();
    let held: Vec<&str> = free
        .products
        .iter()
        .map(|&(i, _)| model.params.specs[i].name.as_str())
        .collect();
    assert_eq!(
        held,
        ["g_d"],
        "held as products: {held:?} (re-solved {names:?})"
    );
    for want in ["c0", "a_h1", "a_h6", "am1", "am6", "k_km1", "k_km6"] {
        assert!(names.contains(&want), "{want} not re-solved: {names:?}");
    }
    for not in ["f_r", "phi", "k_m", "theta_b", "kappa_b", "zeta1", "beta1"] {
        assert!(!names.contains(&not), "{not} re-solved: {names:?}");
    }

    // the amplitudes away from the truth: a slice sees them wrong, the profile solves them
    let mut fm = Model::new(&EFFECTS, cfg.clone()).unwrap();
    for s in fm.params.specs.iter_mut() {
        if s.name.starts_with("a_h") {
            s.fixed = true; // the healthy reference holds A_mH (identifies g_d)
        }
    }
    let mut base = xt.clone();
    for (k, s) in fm.params.specs.iter().enumerate() {
        if !s.fixed && (s.name.starts_with("am") || s.name.starts_with("k_km")) {
            base[k] *= 0.3;
        }
    }
    let axes = vec![
        Axis::parse("k_m=0.02:0.06:11").unwrap(),
        Axis::parse("g_d=1.2:1.4:5").unwrap(),
    ];
    let g = profile_grid(&fm, &y, fs, &base, &axes, 2, &|_, _| {}).unwrap();
    assert_eq!(g.surface, Surface::Profile);
    assert!(g.resolved.iter().any(|r| r == "am1") && !g.resolved.iter().any(|r| r == "g_d"));
    let best = &g.values[g.best_index];
    assert!(
        (best[0] - 0.04).abs() < 1e-9 && (best[1] - 1.3).abs() < 1e-9,
        "profile best cell {best:?}, truth k_m 0.04, g_d 1.3"
    );
    // exact: the model at the solved point of the best cell has the profiled J
    let prob = RecordProblem::new(&fm, &y, fs);
    let j_model = prob.cost(&g.best_x[0]);
    let j_prof = g.j[g.best_index];
    assert!(
        (j_model - j_prof).abs() <= 1e-8 * j_model,
        "model J {j_model:e} at the solved point vs profiled J {j_prof:e}"
    );
    // and at the noise floor there (the linear parameters recovered from 0.3× their truth)
    let floor = n as f64 * RIG_NOISE_PA * RIG_NOISE_PA;
    assert!(
        j_prof < 1.05 * floor,
        "best profiled J {j_prof:e}, floor {floor:e}"
    );
    // below the slice at every cell (the slice's f32 batch J within 1e-4 of f64)
    let s = evaluate_grid(
        &fm,
        &y,
        fs,
        &base,
        &axes,
        &mut CpuBatch::new(),
        1,
        &|_, _| {},
    )
    .unwrap();
    for c in 0..g.j.len() {
        assert!(
            g.j[c] <= s.j[c] * (1.0 + 1e-4),
            "cell {:?}: profile {:e} above slice {:e}",
            g.values[c],
            g.j[c],
            s.j[c]
        );
    }
    assert!(
        s.j[g.best_index] > 1.5 * j_prof,
        "the slice at the true cell should suffer from the wrong amplitudes: slice {:e}, profile {:e}",
        s.j[g.best_index],
        j_prof
    );
}
