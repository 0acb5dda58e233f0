//! The profile grid on the profiled batch engine (src/grid/engine.rs) against a slow f64
//! reference, cell by cell, on the CPU path and on the GPU: the reference builds every
//! cell's basis columns over every sample of a short record, solves the tied least squares
//! from their Gram matrix and sums the residual (y − v·u − Φc)² itself, where the engine
//! takes the lattice moments, the shared pulse columns, one Gram per group of cells with the
//! linear axis moved to the right-hand side, or the GPU's f32 Gram and residual.

use pulsefit::backend::SharedBatch;
use pulsefit::batch::profile::{gram_direct_at, solve_basis};
use pulsefit::batch::BackendKind;
use pulsefit::grid::engine::{basis_grid, Samples};
use pulsefit::grid::Axis;
use pulsefit::model::basis::{Basis, Term};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset, RIG_NOISE_PA};

const EFFECTS: [&str; 6] = [
    "rotation",
    "mesh",
    "mesh_am",
    "mesh_fm",
    "breakage_shift",
    "breakage_pulse",
];

fn backends() -> Vec<(&'static str, SharedBatch)> {
    let mut v = vec![("cpu", SharedBatch::Cpu)];
    match SharedBatch::select(BackendKind::Gpu) {
        Ok((g, _)) => v.push(("gpu", g)),
        Err(e) => {
            assert!(
                std::env::var_os("PULSEFIT_REQUIRE_GPU").is_none(),
                "PULSEFIT_REQUIRE_GPU set but no GPU adapter: {e}"
            );
            eprintln!("profile_grid: GPU skipped ({e})");
        }
    }
    v
}

/// The breakage preset on `secs` of rig noise: model, truth (internal), record.
fn record(secs: f64, seed: u64) -> (Model, Vec<f64>, Vec<f64>, f64) {
    let fs = 20480.0;
    let cfg = ModelConfig::default();
    let model = Model::new(&EFFECTS, cfg.clone()).unwrap();
    let mut xt = model.defaults();
    model.params.set_from_public(
        &mut xt,
        &preset_params(Preset::Breakage, 17.5, cfg.nl, cfg.m),
    );
    let y = synthesize(&model, &xt, fs, (secs * fs) as usize, RIG_NOISE_PA, seed);
    (model, xt, y, fs)
}

/// The slow reference of one cell: the tied basis's columns over every sample, a linear
/// axis `k_km{m}` = v moved to the right-hand side along carrier m's phase of the free
/// solve (v·K_m times the pulse pair), J = Σ (y' − Φc)².
fn reference_j(model: &Model, x: &[f64], y: &[f64], fs: f64, k_km: Option<(u32, f64)>) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let ks: Vec<usize> = (0..y.len()).collect();
    let relaxed = Basis::new(model, fs, x[model.i_fr]);
    let solve = |b: &Basis, yv: &[f64]| -> f64 {
        let tied = b.with_ties(None);
        let (g, bv, _) = gram_direct_at(&tied, x, yv, fs, &ks);
        let c = solve_basis(&tied, &g, &bv);
        let p = tied.n_cols;
        let mut row = vec![0.0; p];
        let mut j = 0.0;
        for (i, &k) in ks.iter().enumerate() {
            tied.columns_at(x, fs, &[k], &mut row);
            let f: f64 = row.iter().zip(&c).map(|(a, b)| a * b).sum();
            j += (yv[i] - f) * (yv[i] - f);
        }
        j
    };
    let Some((m, v)) = k_km else {
        return solve(&relaxed, &yc);
    };
    // the free solve's carrier phase ζ_m
    let tied = relaxed.with_ties(None);
    let (g, bv, _) = gram_direct_at(&tied, x, &yc, fs, &ks);
    let c = solve_basis(&tied, &g, &bv);
    let jc = relaxed.find(&Term::Line { m, n: 0 }).unwrap();
    let o = relaxed.offset[jc];
    let zeta = (-c[o + 1]).atan2(c[o]);
    let jp = relaxed
        .terms
        .iter()
        .position(|t| matches!(t, Term::PulseLine { m: q, .. } if *q == m))
        .unwrap();
    let is = model.params.idx("k_m");
    let u = v * x[is] * x[is];
    let (hc, hd) = (u * zeta.cos(), -u * zeta.sin());
    let pulse = Basis {
        terms: vec![relaxed.terms[jp].clone()],
        offset: vec![0],
        n_cols: 2,
        ties: None,
        ..relaxed.clone()
    };
    let mut pc = vec![0.0; 2 * ks.len()];
    pulse.columns_at(x, fs, &ks, &mut pc);
    let y2: Vec<f64> = yc
        .iter()
        .enumerate()
        .map(|(i, v)| v - hc * pc[2 * i] - hd * pc[2 * i + 1])
        .collect();
    let mut terms = relaxed.terms.clone();
    terms.remove(jp);
    let mut offset = Vec::new();
    let mut n_cols = 0;
    for t in &terms {
        offset.push(n_cols);
        n_cols += t.width();
    }
    let red = Basis {
        terms,
        offset,
        n_cols,
        ties: None,
        ..relaxed.clone()
    };
    solve(&red, &y2)
}

fn check(
    model: &Model,
    xt: &[f64],
    y: &[f64],
    fs: f64,
    axes: &[Axis],
    lin: Option<u32>,
    what: &str,
) {
    // the reference at every cell (public axis values → internal)
    let g0 = basis_grid(
        model,
        y,
        fs,
        xt,
        axes,
        &SharedBatch::Cpu,
        Samples::All,
        1,
        &|_, _| {},
    )
    .unwrap()
    .expect("basis axes");
    assert_eq!(g0.samples, y.len(), "{what}: every sample");
    let refs: Vec<f64> = g0
        .values
        .iter()
        .map(|v| {
            let mut x = xt.to_vec();
            let mut kv = None;
            for (a, val) in axes.iter().zip(v) {
                let i = model.params.idx(&a.name);
                if let Some(m) = lin.filter(|m| a.name == format!("k_km{m}")) {
                    kv = Some((m, *val));
                } else {
                    x[i] = model.params.specs[i].to_internal(*val);
                }
            }
            reference_j(model, &x, y, fs, kv)
        })
        .collect();
    for (name, be) in backends() {
        let g = basis_grid(model, y, fs, xt, axes, &be, Samples::All, 1, &|_, _| {})
            .unwrap()
            .expect("basis axes");
        let mut worst: f64 = 0.0;
        for (c, (j, r)) in g.j.iter().zip(&refs).enumerate() {
            let rel = (j - r).abs() / r;
            worst = worst.max(rel);
            assert!(
                rel <= 1e-6,
                "{what} on {name}: cell {:?}: J {j:e} against the reference {r:e} ({rel:.2e})",
                g.values[c]
            );
        }
        eprintln!(
            "{what} on {name}: {} cells, worst relative difference {worst:.2e}",
            g.j.len()
        );
        assert!(g.warnings.is_empty(), "{what} on {name}: {:?}", g.warnings);
    }
}

/// Two nonlinear axes (k_m × κ_b: a pulse grid per k_m, the shared-column path), θ_b × κ_b,
/// and a nonlinear × linear grid (k_m × k_km1, k_km1 moved to the right-hand side), each
/// cell against the slow f64 reference, CPU and GPU; the truth's cell is the best.
#[test]
fn profile_grid_matches_the_f64_reference_cell_by_cell() {
    let (model, xt, y, fs) = record(0.5, 3);
    check(
        &model,
        &xt,
        &y,
        fs,
        &[
            Axis::parse("k_m=0.03:0.05:5").unwrap(),
            Axis::parse("kappa_b=4:12:5").unwrap(),
        ],
        None,
        "k_m × kappa_b",
    );
    check(
        &model,
        &xt,
        &y,
        fs,
        &[
            Axis::parse("theta_b=0.5:1.7:4").unwrap(),
            Axis::parse("kappa_b=4:12:3").unwrap(),
        ],
        None,
        "theta_b × kappa_b",
    );
    check(
        &model,
        &xt,
        &y,
        fs,
        &[
            Axis::parse("k_m=0.03:0.05:3").unwrap(),
            Axis::parse("k_km1=25000:75000:5").unwrap(),
        ],
        Some(1),
        "k_m × k_km1",
    );
}

/// On a longer record the surface's minimum is at the truth's cell for a nonlinear and a
/// linear axis, on the automatic sample count (a subset) as on every sample; an axis that
/// is not a basis quantity (beta1) is refused to the caller (None), which takes the
/// model's own profile.
#[test]
fn profile_grid_finds_the_true_cell() {
    let (model, xt, y, fs) = record(4.0, 11);
    let axes = [
        Axis::parse("k_m=0.03:0.05:9").unwrap(),
        Axis::parse("k_km1=30000:70000:9").unwrap(),
    ];
    for samples in [Samples::All, Samples::Max(20000)] {
        let g = basis_grid(
            &model,
            &y,
            fs,
            &xt,
            &axes,
            &SharedBatch::Cpu,
            samples,
            2,
            &|_, _| {},
        )
        .unwrap()
        .unwrap();
        let best = &g.values[g.best_index];
        assert!(
            (best[0] - 0.04).abs() < 1e-9 && (best[1] - 50000.0).abs() < 1e-6,
            "{samples:?}: best cell {best:?} (truth k_m 0.04, k_km1 50000)"
        );
        // the best start carries the cell's values and the re-solved amplitudes
        let x = &g.best_x[0];
        let a1 = x[model.params.idx("a_h1")];
        assert!(
            (a1 - xt[model.params.idx("a_h1")]).abs() < 0.01 * xt[model.params.idx("a_h1")],
            "a_h1 read back {a1}"
        );
    }
    let beta = [Axis::parse("beta1=0:0.1:3").unwrap()];
    assert!(basis_grid(
        &model,
        &y,
        fs,
        &xt,
        &beta,
        &SharedBatch::Cpu,
        Samples::All,
        1,
        &|_, _| {}
    )
    .unwrap()
    .is_none());
}
