//! Clocks beyond the shaft's integer orders, written by a user as formula effects in a model
//! file: a belt's phase modulation of every mesh carrier at a non-integer (fitted) ratio to
//! the shaft, mains hum at its own fitted frequency with harmonics, and a second pump with
//! its own speed and tooth count. Each is hidden in a record; the nominal fit stays above the
//! noise floor; the model file added to it (as `--add`) brings the refit to the floor
//! (rel error ≤ 1.10 × the noise's share), the fitted ratio or frequency within 4 standard
//! errors of the truth, with the batch screen on the CPU and on the GPU, whose J at the fit
//! equals the f64 reference (the clock's phases reduced exactly on both).

mod common;

use std::collections::BTreeMap;

use pulsefit::batch::testkit::{max_rel, reference_j, TOL};
use pulsefit::batch::{BatchEvaluator, CpuBatch};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::{add_effect, parse_spec};
use pulsefit::model::ModelConfig;
use pulsefit::synth::{preset_params, synthesize, Preset};

const FS: f64 = 20480.0;
const NOISE: f64 = 1000.0;
/// The issue's bound: rel error at most 1.10 × the noise floor.
const FLOOR_FACTOR: f64 = 1.10;

/// A record of `base` (the healthy preset without AM/FM) plus the model file `text` at
/// `truth`, `secs` long; the file stays while the value lives.
struct Hidden {
    _dir: tempfile::TempDir,
    spec: String,
    y: Vec<f64>,
    noise_rel: f64,
}

fn hidden(text: &str, name: &str, truth: &[(&str, f64)], secs: f64, seed: u64) -> Hidden {
    let cfg = ModelConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let spec = file.to_str().unwrap().to_string();
    let gen = parse_spec(&format!("rotation,mesh,{spec}"), &cfg).unwrap();
    let mut v = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    v.retain(|k, _| !k.starts_with("am") && !k.starts_with("beta"));
    for &(k, x) in truth {
        v.insert(k.into(), x);
    }
    let mut x = gen.defaults();
    let unknown = gen.params.set_from_public(&mut x, &v);
    assert!(
        unknown.iter().all(|u| u == "phi"),
        "truth names the model lacks: {unknown:?}"
    );
    for &(k, want) in truth {
        let i = gen
            .params
            .index(k)
            .unwrap_or_else(|| panic!("{k} not in the model"));
        assert!((x[i] - want).abs() < 1e-12, "{k} not set");
    }
    let n = (secs * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    Hidden {
        _dir: dir,
        spec,
        y,
        noise_rel: NOISE * NOISE / var,
    }
}

use common::test_backends as backends;

/// The nominal fit stays above the floor; the file added and refitted from `starts`
/// reaches it on each backend with `checked` within 4 SE, and the batch J at the fit equals
/// the f64 reference.
fn loop_closes(h: &Hidden, starts: &[(&str, f64)], truth: &[(&str, f64)], checked: &[&str]) {
    let cfg = ModelConfig::default();
    let base = "rotation,mesh";
    let mut m0 = parse_spec(base, &cfg).unwrap();
    let fit0 = fit_samples(&mut m0, &h.y, FS, &FitOptions::default());
    assert!(
        fit0.result.rel_error > 2.0 * h.noise_rel,
        "nominal {:.4e} vs noise {:.4e}: nothing hidden",
        fit0.result.rel_error,
        h.noise_rel
    );
    let spec2 = add_effect(base, &h.spec);
    let mut from: BTreeMap<String, f64> = fit0.result.params.clone();
    for &(k, v) in starts {
        from.insert(k.to_string(), v);
    }
    for (name, screen) in backends() {
        let mut m1 = parse_spec(&spec2, &cfg).unwrap();
        let opts = FitOptions {
            from: Some(from.clone()),
            screen: Some(screen.clone()),
            ..FitOptions::default()
        };
        let fit1 = fit_samples(&mut m1, &h.y, FS, &opts);
        let r = &fit1.result;
        let bound = FLOOR_FACTOR * h.noise_rel;
        eprintln!(
            "{name}: nominal {:.4e}, with the clock {:.4e} (floor {:.4e}), {}",
            fit0.result.rel_error, r.rel_error, h.noise_rel, r.backend_detail
        );
        assert!(
            r.rel_error <= bound,
            "{name}: error {:.4e} vs {bound:.4e}",
            r.rel_error
        );
        for &(k, v) in truth.iter().filter(|(k, _)| checked.contains(k)) {
            let (mut e, se) = (r.params[k], r.stderr[k]);
            if ["a", "b", "g", "h"].iter().any(|p| k.starts_with(p)) {
                // a line's amplitude and phase are defined up to (−A, ψ + π)
                e = e.abs();
            }
            eprintln!("{name}: {k} = {e} ± {se} (truth {v})");
            assert!(
                se > 0.0 && se.is_finite(),
                "{name}: {k} has no standard error"
            );
            assert!(
                (e - v).abs() <= 4.0 * se,
                "{name}: {k} = {e} ± {se}, truth {v}"
            );
        }
        let jr = reference_j(&m1, &h.y, FS, &fit1.x);
        if let pulsefit::backend::SharedBatch::Gpu(g) = &screen {
            let j = g.lock().unwrap().evaluate(&m1, &h.y, FS, &fit1.x).unwrap();
            assert!(max_rel(&j, &jr) < TOL, "GPU J {j:?} vs f64 {jr:?}");
        }
        let j = CpuBatch::new().evaluate(&m1, &h.y, FS, &fit1.x).unwrap();
        assert!(max_rel(&j, &jr) < TOL, "CPU J {j:?} vs f64 {jr:?}");
    }
}

/// A belt (or coupling) at a non-integer ratio r_b to the pump shaft phase-modulates every
/// mesh carrier with an index ∝ order: sidebands at m f_z ± k r_b f_r.
const BELT_FILE: &str = r#"
[[effect]]
name = "belt_pm"
terms = [
  { target = "phase", orders = [1, 6], formula = "{m} * beta_b * sin(order(r_b) + chi_b)" },
]
params = [
  { name = "beta_b", unit = "rad", lower = -2.0, upper = 2.0, default = 0.01 },
  { name = "r_b", unit = "1", lower = 0.2, upper = 0.6, default = 0.37 },
  { name = "chi_b", unit = "rad", default = 0.0 },
]
"#;

#[test]
fn belt_phase_modulation_at_a_fitted_ratio() {
    let truth = [("beta_b", 0.06), ("r_b", 0.3697), ("chi_b", 0.9)];
    let h = hidden(BELT_FILE, "belt_pm", &truth, 4.0, 41);
    // the start a user reads off the sideband spacing (6.47 Hz / 17.5 Hz), to 2e-3
    loop_closes(
        &h,
        &[("beta_b", 0.01), ("r_b", 0.371), ("chi_b", 0.0)],
        &truth,
        &["beta_b", "r_b"],
    );
}

/// Mains hum: an independent clock at f_e (fitted from the nameplate 50 Hz) with its
/// harmonics 2, 3 and 5, nothing to do with the shaft.
const MAINS_FILE: &str = r#"
[[effect]]
name = "mains"
term = "h1 * cos(clock(f_e) + p1) + h2 * cos(2 * clock(f_e) + p2) + h3 * cos(3 * clock(f_e) + p3) + h5 * cos(5 * clock(f_e) + p5)"
params = [
  { name = "f_e", unit = "Hz", lower = 45.0, upper = 65.0, default = 50.0 },
  { name = "h1", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "p1", unit = "rad", default = 0.0 },
  { name = "h2", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "p2", unit = "rad", default = 0.0 },
  { name = "h3", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "p3", unit = "rad", default = 0.0 },
  { name = "h5", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "p5", unit = "rad", default = 0.0 },
]
"#;

/// The internal parameters of `model` at the healthy preset without AM/FM (as [`hidden`]
/// builds its records) and `truth`.
fn truth_of(model: &pulsefit::model::Model, truth: &[(&str, f64)]) -> Vec<f64> {
    let cfg = &model.config;
    let mut v = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    v.retain(|k, _| !k.starts_with("am") && !k.starts_with("beta"));
    for &(k, x) in truth {
        v.insert(k.into(), x);
    }
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &v);
    x
}

/// The hum of the mains tests: 50.013 Hz, harmonics 1, 2, 3, 5.
const MAINS_TRUTH: [(&str, f64); 9] = [
    ("f_e", 50.013),
    ("h1", 1500.0),
    ("p1", 0.3),
    ("h2", 900.0),
    ("p2", -1.2),
    ("h3", 1100.0),
    ("p3", 2.0),
    ("h5", 600.0),
    ("p5", -0.4),
];

#[test]
fn mains_hum_at_a_fitted_frequency() {
    let truth = MAINS_TRUTH;
    let h = hidden(MAINS_FILE, "mains", &truth, 4.0, 43);
    loop_closes(
        &h,
        &[
            ("f_e", 50.0),
            ("h1", 100.0),
            ("h2", 100.0),
            ("h3", 100.0),
            ("h5", 100.0),
        ],
        &truth,
        &["f_e", "h1", "h3"],
    );
}

/// A second pump on the same line: its own shaft f_2 (its rotational lines 1, 2) and its
/// own 11 teeth (mesh lines at 11 f_2 and 22 f_2), at no ratio to the first pump.
const PUMP2_FILE: &str = r#"
[[effect]]
name = "pump2"
term = "b1 * cos(clock(f_2) + q1) + b2 * cos(2 * clock(f_2) + q2) + bz * cos(11 * clock(f_2) + qz) + bz2 * cos(22 * clock(f_2) + qz2)"
params = [
  { name = "f_2", unit = "Hz", lower = 5.0, upper = 60.0, default = 21.0 },
  { name = "b1", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "q1", unit = "rad", default = 0.0 },
  { name = "b2", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "q2", unit = "rad", default = 0.0 },
  { name = "bz", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "qz", unit = "rad", default = 0.0 },
  { name = "bz2", unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "qz2", unit = "rad", default = 0.0 },
]
"#;

#[test]
fn second_pump_with_its_own_speed_and_teeth() {
    let truth = [
        ("f_2", 21.337),
        ("b1", 1200.0),
        ("q1", 1.0),
        ("b2", 700.0),
        ("q2", 0.2),
        ("bz", 5000.0),
        ("qz", -2.2),
        ("bz2", 2000.0),
        ("qz2", 0.6),
    ];
    let h = hidden(PUMP2_FILE, "pump2", &truth, 4.0, 47);
    // the start from the second pump's mesh line at 234.7 Hz / 11 teeth, to 1e-3 Hz · 11
    loop_closes(
        &h,
        &[
            ("f_2", 21.336),
            ("b1", 100.0),
            ("b2", 100.0),
            ("bz", 100.0),
            ("bz2", 100.0),
        ],
        &truth,
        &["f_2", "bz"],
    );
}

/// The clocks' phases are reduced exactly on the batch paths over a 30-s record, with a
/// speed drift warping the shaft (a ratio follows the warped shaft): CPU tile and GPU J of
/// random candidates equal the f64 reference (TOL).
#[test]
fn clock_phases_exact_over_a_long_record_with_drift() {
    let cfg = ModelConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let mut specs = Vec::new();
    for (name, text) in [("belt_pm", BELT_FILE), ("mains", MAINS_FILE)] {
        let f = dir.path().join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        specs.push(f.to_str().unwrap().to_string());
    }
    // a ratio in an additive term too (an output shaft's once-per-turn line)
    let f = dir.path().join("out.toml");
    std::fs::write(
        &f,
        r#"
[[effect]]
name = "out_shaft"
term = "g1 * cos(order(r_o) + w1) + g2 * cos(theta_rot * r_o * 2 + w2)"
params = [
  { name = "r_o", unit = "1", lower = 0.1, upper = 0.9, default = 0.4 },
  { name = "g1", unit = "Pa", default = 0.0 },
  { name = "w1", unit = "rad", default = 0.0 },
  { name = "g2", unit = "Pa", default = 0.0 },
  { name = "w2", unit = "rad", default = 0.0 },
]
"#,
    )
    .unwrap();
    specs.push(f.to_str().unwrap().to_string());
    let spec = format!("rotation,mesh,speed_drift,{}", specs.join(","));
    let m = parse_spec(&spec, &cfg).unwrap();
    let mut v = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    for (k, x) in [
        ("drift", 0.013),
        ("beta_b", 0.05),
        ("r_b", 0.3697),
        ("chi_b", 0.4),
        ("f_e", 50.013),
        ("h1", 1500.0),
        ("h3", 800.0),
        ("h5", 500.0),
        ("p5", 1.0),
        ("r_o", 0.41237),
        ("g1", 2500.0),
        ("w1", 0.2),
        ("g2", 1300.0),
        ("w2", -0.7),
    ] {
        v.insert(k.into(), x);
    }
    let mut x0 = m.defaults();
    m.params.set_from_public(&mut x0, &v);
    let n = (30.0 * FS) as usize;
    let y = synthesize(&m, &x0, FS, n, NOISE, 5);
    let np = m.n_params();
    let mut cands = Vec::new();
    for c in 0..4 {
        let mut x = x0.clone();
        for (k, dv) in [
            ("r_b", 1e-5),
            ("f_e", 2e-4),
            ("r_o", -3e-5),
            ("drift", 1e-4),
        ] {
            x[m.params.index(k).unwrap()] += dv * c as f64;
        }
        cands.extend_from_slice(&x);
    }
    assert_eq!(cands.len(), 4 * np);
    let jr = reference_j(&m, &y, FS, &cands);
    // the candidates differ: J grows away from the truth
    assert!(jr[3] > 1.5 * jr[0], "J {jr:?}");
    let jc = CpuBatch::new().evaluate(&m, &y, FS, &cands).unwrap();
    eprintln!("cpu {:e}", max_rel(&jc, &jr));
    assert!(max_rel(&jc, &jr) < TOL, "CPU J {jc:?} vs f64 {jr:?}");
    if let Some(mut g) = common::test_gpu() {
        let jg = g.evaluate(&m, &y, FS, &cands).unwrap();
        eprintln!("gpu {:e}", max_rel(&jg, &jr));
        assert!(max_rel(&jg, &jr) < TOL, "GPU J {jg:?} vs f64 {jr:?}");
    }
}

/// The checker's rules for clocks: a sample-dependent ratio or frequency, t times a
/// shaft phase inside cos, and t in exp are refused with their position; real ratios and
/// clocks are accepted.
#[test]
fn clock_formulas_checked() {
    use pulsefit::model::expr::Expr;
    let names: Vec<String> = ["a", "r", "f"].iter().map(|s| s.to_string()).collect();
    for ok in [
        "a * cos(order(0.37))",
        "a * cos(order(r) + 2 * clock(f))",
        "a * sin(theta_rot * r - clock(50))",
        "a * cos(2 * pi * f * t + mesh_phase(1))",
        "a * pulse(order(r), 4)",
    ] {
        assert!(
            Expr::new(ok, &names, 9).is_ok(),
            "{ok}: {:?}",
            Expr::new(ok, &names, 9).err()
        );
    }
    for (bad, want) in [
        (
            "a * cos(order(cos(theta_rot)))",
            "must not depend on the sample",
        ),
        ("a * cos(clock(t))", "must not depend on the sample"),
        ("a * cos(t * cos(order(1)))", "reduced exactly only as c1"),
        ("a * cos(exp(t))", "reduced exactly only as c1"),
        (
            "a * cos(order(1) * cos(order(2)))",
            "multiple of a phase must be free of the sample",
        ),
    ] {
        let e = Expr::new(bad, &names, 9).unwrap_err();
        assert!(e.to_string().contains(want), "{bad}: {e}");
    }
}

/// A formula's clock lines are columns of the relaxed basis (`basis::derive`): mains hum's
/// four harmonics at h·f_e become four clock pairs, so the search's profiled J solves their
/// amplitudes and phases per candidate. On a 2-s record of `rotation,mesh` plus the mains
/// file: J at the true f_e is the noise's (the basis spans the truth), one basin off
/// (f_e ± 1/T) the hum is unexplained, and the GPU's profiled J equals the CPU's (1e-5, the
/// bound of `global_search::gpu_profile_matches_cpu`).
#[test]
fn clock_lines_in_the_relaxed_basis() {
    use pulsefit::batch::profile::{profile_cpu_at, subset};
    use pulsefit::model::basis::{Basis, Term};
    let truth = MAINS_TRUTH;
    let secs = 2.0;
    let h = hidden(MAINS_FILE, "mains", &truth, secs, 44);
    let cfg = ModelConfig::default();
    let model = parse_spec(&format!("rotation,mesh,{}", h.spec), &cfg).unwrap();
    let basis = Basis::new(&model, FS, 18.0);
    let i_f = model.params.idx("f_e");
    let clocks: Vec<_> = basis
        .terms
        .iter()
        .filter_map(|t| match t {
            Term::Clock(c) => Some(c.rate.expect("a fitted frequency")),
            _ => None,
        })
        .collect();
    assert_eq!(
        clocks
            .iter()
            .map(|&(i, k)| (i, k.round() as i32))
            .collect::<Vec<_>>(),
        vec![(i_f, 1), (i_f, 2), (i_f, 3), (i_f, 5)],
        "the hum's harmonics as clock pairs"
    );
    let x = truth_of(&model, &truth);
    let np = model.n_params();
    let df = 1.0 / secs;
    let mut cands = Vec::new();
    for d in [0.0, df, -df, 0.3 * df] {
        let mut c = x.clone();
        c[i_f] += d;
        cands.extend(c);
    }
    let mean = h.y.iter().sum::<f64>() / h.y.len() as f64;
    let yc: Vec<f64> = h.y.iter().map(|v| v - mean).collect();
    let ks = subset(
        yc.len(),
        8192,
        (FS / (2.2 * basis.max_freq(18.0, 0.0))) as usize,
    );
    let cpu = profile_cpu_at(&basis, &cands, np, &yc, FS, &ks);
    let noise_j = NOISE * NOISE * ks.len() as f64;
    eprintln!(
        "J: truth {:.4e}, ±1/T {:.4e} {:.4e}, +0.3/T {:.4e}; noise {noise_j:.4e}",
        cpu[0].j, cpu[1].j, cpu[2].j, cpu[3].j
    );
    assert!(
        (cpu[0].j / noise_j - 1.0).abs() < 0.05,
        "J at the truth {:.4e} vs the noise's {noise_j:.4e}",
        cpu[0].j
    );
    for p in &cpu[1..3] {
        assert!(p.j > 1.5 * cpu[0].j, "one basin off: {:.4e}", p.j);
    }
    assert!(cpu[3].j > cpu[0].j, "0.3 of a basin off: {:.4e}", cpu[3].j);
    let Some(mut g) = common::test_gpu() else {
        return;
    };
    let gpu = g.profile(&basis, &cands, np, &yc, FS, &ks).unwrap();
    for (i, (a, b)) in cpu.iter().zip(&gpu).enumerate() {
        let rel = (a.j - b.j).abs() / a.j;
        eprintln!(
            "candidate {i}: J cpu {:.9e} gpu {:.9e} rel {rel:.2e}",
            a.j, b.j
        );
        assert!(rel < 1e-5, "candidate {i}: {rel:e}");
    }
}

/// A grid over a formula's fitted clock frequency is a profile grid on the basis engine
/// (the hum's amplitudes and phases re-solved per cell, on the CPU and the GPU): f_e over
/// ±2 bins of a 2-s mains record, its best cell within one cell of the truth, the same J on
/// both backends to 1e-5.
#[test]
fn a_grid_over_a_clock_frequency_re_solves_its_lines() {
    use pulsefit::grid::engine::{basis_grid, Samples};
    use pulsefit::grid::Axis;
    let secs = 2.0;
    let h = hidden(MAINS_FILE, "mains", &MAINS_TRUTH, secs, 45);
    let cfg = ModelConfig::default();
    let model = parse_spec(&format!("rotation,mesh,{}", h.spec), &cfg).unwrap();
    let mut x = truth_of(&model, &MAINS_TRUTH);
    // the start's amplitudes far off: the cells re-solve them
    for a in ["h1", "h2", "h3", "h5"] {
        x[model.params.idx(a)] = 10.0;
    }
    let (lo, hi, count) = (50.013 - 1.0, 50.013 + 1.0, 41);
    let axes = [Axis {
        name: "f_e".into(),
        lo,
        hi,
        count,
        unit: None,
    }];
    let mut js = Vec::new();
    for (name, be) in backends() {
        let g = basis_grid(
            &model,
            &h.y,
            FS,
            &x,
            &axes,
            &be,
            Samples::Auto,
            1,
            &|_, _| {},
        )
        .unwrap()
        .expect("a clock frequency is a basis axis");
        let best = g.values[g.best_index][0];
        eprintln!(
            "{name}: best f_e {best} (rel error {:.4e}, floor {:.4e}), engine {}",
            g.rel_error[g.best_index], h.noise_rel, g.engine
        );
        assert!(
            (best - 50.013).abs() <= (hi - lo) / (count - 1) as f64,
            "{name}: {best}"
        );
        assert!(g.rel_error[g.best_index] < 1.10 * h.noise_rel, "{name}");
        js.push(g.j);
    }
    for w in js.windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            assert!((a - b).abs() <= 1e-5 * a, "CPU J {a} vs GPU J {b}");
        }
    }
}
