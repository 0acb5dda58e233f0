//! Effects written as formulas (src/model/expr, FormulaEffect): the description of
//! `rev_pulse` against its hand-written terms, derivatives and tile kernel; formula errors
//! with positions; and a user effect from a model file that no catalog effect covers —
//! hidden in a record, left unexplained by `diagnose`, then added and recovered.

mod common;

use std::collections::BTreeMap;

use pulsefit::batch::testkit::{self, max_rel, reference_j, TOL};
use pulsefit::batch::{BatchEvaluator, CpuBatch};
use pulsefit::diagnose::{diagnose, DiagnoseOptions};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::effects::{effect_by_name, pulse_mean, FormulaEffect, SignatureFamily};
use pulsefit::model::expr::{Expr, Ph, L};
use pulsefit::model::spec::parse_spec;
use pulsefit::model::{
    Block, BlockState, Effect, JacBlock, Model, ModelConfig, ParamSpec, ParamTable,
};
use pulsefit::synth::{preset_params, synthesize, Preset};

const FS: f64 = 20480.0;
const NOISE: f64 = 1000.0;

fn names(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// `rev_pulse` as a description (the same parameters as the catalog's).
fn rev_pulse_description(cfg: &ModelConfig) -> FormulaEffect {
    FormulaEffect::new(
        "rev_pulse_f",
        "a_rp * pulse(theta_rot - theta_rp, kappa_rp)",
        vec![
            ParamSpec::new("a_rp", "Pa", -1e12, 1e12, 0.0),
            ParamSpec::angle("theta_rp"),
            ParamSpec::new("kappa_rp", "1", 1.0, 400.0, 20.0),
        ],
        &[],
        cfg,
    )
    .unwrap()
}

/// The hand-written f64 terms and Jacobian of `rev_pulse` before it became a description
/// (src/model/effects/rev_pulse.rs at fbc7b82), kept here as the reference.
#[derive(Default)]
struct HandRevPulse {
    i_a: usize,
    i_t: usize,
    i_k: usize,
}

impl Effect for HandRevPulse {
    fn name(&self) -> &str {
        "rev_pulse_hand"
    }
    fn describe(&self) -> String {
        String::new()
    }
    fn params(&self, _cfg: &ModelConfig) -> Vec<ParamSpec> {
        vec![
            ParamSpec::new("a_rp", "Pa", -1e12, 1e12, 0.0),
            ParamSpec::angle("theta_rp"),
            ParamSpec::new("kappa_rp", "1", 1.0, 400.0, 20.0),
        ]
    }
    fn bind(&mut self, p: &ParamTable) {
        self.i_a = p.idx("a_rp");
        self.i_t = p.idx("theta_rp");
        self.i_k = p.idx("kappa_rp");
    }
    fn add_terms(&self, b: &Block, x: &[f64], st: &mut BlockState) {
        let (a, t0, k) = (x[self.i_a], x[self.i_t], x[self.i_k]);
        let (mean, _) = pulse_mean(k);
        for i in 0..b.len {
            let arg = std::f64::consts::TAU * b.rot_cyc[i] - t0;
            st.y[i] += a * ((k * (arg.cos() - 1.0)).exp() - mean);
        }
    }
    fn add_jacobian(&self, b: &Block, x: &[f64], _st: &BlockState, jac: &mut JacBlock) {
        let (a, t0, k) = (x[self.i_a], x[self.i_t], x[self.i_k]);
        let (mean, dmean) = pulse_mean(k);
        for i in 0..b.len {
            let (s, c) = (std::f64::consts::TAU * b.rot_cyc[i] - t0).sin_cos();
            let e = (k * (c - 1.0)).exp();
            let db_dx = -k * s * e;
            jac.cols[self.i_a][i] += e - mean;
            jac.cols[self.i_t][i] -= a * db_dx;
            jac.cols[self.i_k][i] += a * ((c - 1.0) * e - dmean);
            jac.drot[i] += a * db_dx;
        }
    }
    fn signature(&self, _cfg: &ModelConfig) -> Vec<SignatureFamily> {
        Vec::new()
    }
}

fn model_of(base: &[&str], extra: Box<dyn Effect>, cfg: &ModelConfig) -> Model {
    let mut effects: Vec<Box<dyn Effect>> = base
        .iter()
        .map(|n| effect_by_name(n, cfg).unwrap())
        .collect();
    effects.push(extra);
    Model::from_effects(effects, cfg.clone()).unwrap()
}

/// x of model `b` from x of model `a` by parameter name.
fn map_x(a: &Model, xa: &[f64], b: &Model) -> Vec<f64> {
    b.params
        .specs
        .iter()
        .map(|p| xa[a.params.idx(&p.name)])
        .collect()
}

fn block_jac(m: &Model, x: &[f64], k0: usize, len: usize) -> (Vec<f64>, JacBlock) {
    let b = Block::new(m, x, FS, k0, len);
    let mut st = BlockState::new(m.config.m_total(), len);
    m.eval_block(x, &b, &mut st);
    let mut jac = JacBlock::new(m.n_params(), len);
    m.jacobian_block(x, &b, &st, &mut jac);
    (st.y[..len].to_vec(), jac)
}

fn col_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

#[test]
fn formula_errors_have_positions() {
    let p = names(&["a", "f"]);
    // t in a phase only as c1·t + c2·t² (a clock); a phase times the sample is no phase
    let e = Expr::new("a * cos(2*pi*f*t*cos(order(1)))", &p, 12).unwrap_err();
    assert_eq!(e.col, 9, "{e}");
    assert!(e.msg.contains("c1·t + c2·t²"), "{e}");
    let e = Expr::new("a * cos(cos(order(1))*theta_rot)", &p, 12).unwrap_err();
    assert_eq!(e.col, 9, "{e}");
    assert!(e.msg.contains("free of the sample"), "{e}");
    let e = Expr::new("a +* 2", &p, 12).unwrap_err();
    assert_eq!((e.line, e.col), (1, 4), "{e}");
    let e = Expr::new("a *\n  bogus", &p, 12).unwrap_err();
    assert_eq!((e.line, e.col), (2, 3), "{e}");
    assert!(
        e.to_string()
            .starts_with("line 2, column 3: unknown name 'bogus'"),
        "{e}"
    );
    let e = Expr::new("exp(theta_rot)", &p, 12).unwrap_err();
    assert!(e.msg.contains("phase"), "{e}");
    assert!(Expr::new("theta_rot", &p, 12).is_err());
    // through a model file: one message naming the effect, the term and the column
    let bad = r#"
effects = ["rotation", "mesh"]
[[effect]]
name = "oops"
term = "a * cos(order(3) + psi) * kapa"
params = [ { name = "a", unit = "Pa" }, { name = "psi", unit = "rad" } ]
"#;
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, bad).unwrap();
    let err = parse_spec(f.to_str().unwrap(), &ModelConfig::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("effect 'oops'") && msg.contains("column 27: unknown name 'kapa'"),
        "{msg}"
    );
}

#[test]
fn linearity_and_exact_phases() {
    let p = names(&["a", "b", "th", "k"]);
    let e = Expr::new("a*pulse(theta_rot - th, k) + b*cos(order(2))", &p, 12).unwrap();
    assert_eq!(e.linear(), vec![true, true, false, false]);
    let e = Expr::new("a*b*cos(order(2))", &p, 12).unwrap();
    assert_eq!(e.linear(), vec![true, false, false, false]);
    let e = Expr::new("a^2 + b/k + exp(th)*a", &p, 12).unwrap();
    assert_eq!(e.linear(), vec![false, true, false, false]);
    let p = names(&["psi"]);
    let e = Expr::new("cos(2*mesh_phase(2) - order(3) + psi)", &p, 12).unwrap();
    assert!(
        matches!(
            e.lower().body,
            L::Cos(
                Ph {
                    mult: 45,
                    clock: None
                },
                _
            )
        ),
        "{:?}",
        e.lower().body
    );
    let e = Expr::new("cos(line(1, -2) - theta_rot)", &p, 12).unwrap();
    assert!(
        matches!(
            e.lower().body,
            L::Cos(
                Ph {
                    mult: 9,
                    clock: None
                },
                _
            )
        ),
        "{:?}",
        e.lower().body
    );
    let cfg = ModelConfig::default();
    let rp = rev_pulse_description(&cfg);
    assert_eq!(rp.linear(), &[true, false, false]);
}

/// The description of rev_pulse gives the hand-written f64 terms and derivatives (with a
/// drift warp, so that ∂/∂θ_rot reaches f_r and the drift), late in a 30-s record.
#[test]
fn rev_pulse_description_matches_hand_written() {
    let cfg = ModelConfig::default();
    let base = ["rotation", "mesh", "speed_drift"];
    let ma = model_of(&base, Box::new(HandRevPulse::default()), &cfg);
    // the catalog's rev_pulse (now its description) and the description as a user effect
    let mb = Model::new(
        &["rotation", "mesh", "speed_drift", "rev_pulse"],
        cfg.clone(),
    )
    .unwrap();
    let mc = model_of(&base, Box::new(rev_pulse_description(&cfg)), &cfg);
    let (_, mut xa) = testkit::model_with_truth(
        &["rotation", "mesh", "speed_drift", "rev_pulse"],
        cfg.clone(),
    );
    // model_with_truth orders by its own model: remap to ma by name
    let mt = Model::new(
        &["rotation", "mesh", "speed_drift", "rev_pulse"],
        cfg.clone(),
    )
    .unwrap();
    xa = map_x(&mt, &xa, &ma);
    xa[ma.params.idx("kappa_rp")] = 17.0;
    for mb in [&mb, &mc] {
        let xb = map_x(&ma, &xa, mb);
        for k0 in [0usize, (29.5 * FS) as usize] {
            let (ya, ja) = block_jac(&ma, &xa, k0, 1024);
            let (yb, jb) = block_jac(mb, &xb, k0, 1024);
            assert!(col_rel(&yb, &ya) < 1e-12, "value {}", col_rel(&yb, &ya));
            for (i, p) in ma.params.specs.iter().enumerate() {
                let r = col_rel(&jb.cols[mb.params.idx(&p.name)], &ja.cols[i]);
                assert!(r < 1e-9, "∂p/∂{} differs: {r:e}", p.name);
            }
        }
    }
}

/// Derivatives of a user term against central finite differences.
#[test]
fn user_term_derivatives_vs_finite_differences() {
    let cfg = ModelConfig::default();
    let e = FormulaEffect::new(
        "burst2",
        "a_b * exp(kappa_b*(cos(theta - theta_0) - 1)) * sin(mesh_phase(2) + psi_b) + c_t * exp(-t/tau) * cos(order(5))",
        vec![
            ParamSpec::new("a_b", "Pa", -1e9, 1e9, 0.0),
            ParamSpec::angle("theta_0"),
            ParamSpec::new("kappa_b", "1", 1.0, 400.0, 10.0),
            ParamSpec::angle("psi_b"),
            ParamSpec::new("c_t", "Pa", -1e9, 1e9, 0.0),
            ParamSpec::new("tau", "s", 0.1, 100.0, 1.0),
        ],
        &[],
        &cfg,
    )
    .unwrap();
    assert_eq!(e.linear(), &[true, false, false, false, true, false, false]);
    let m = model_of(&["rotation", "mesh", "speed_drift"], Box::new(e), &cfg);
    let (mt, xt) = testkit::model_with_truth(&["rotation", "mesh", "speed_drift"], cfg.clone());
    let mut x = m.defaults();
    for (i, p) in m.params.specs.iter().enumerate() {
        if let Some(j) = mt.params.index(&p.name) {
            x[i] = xt[j];
        }
    }
    for (n, v) in [
        ("a_b", 2500.0),
        ("theta_0", 0.9),
        ("kappa_b", 9.0),
        ("psi_b", 0.4),
        ("c_t", 1500.0),
        ("tau", 3.0),
        ("phi", 0.3),
    ] {
        x[m.params.idx(n)] = v;
    }
    let (k0, len) = ((12.0 * FS) as usize, 512);
    let (_, jac) = block_jac(&m, &x, k0, len);
    for (i, p) in m.params.specs.iter().enumerate() {
        if p.fixed {
            continue;
        }
        // f_r: the phase derivative is large late in the record (curvature of the FD)
        let h = if p.name == "f_r" {
            1e-8
        } else {
            1e-6 * x[i].abs().max(1.0)
        };
        let (mut yp, mut ym) = (vec![0.0; len], vec![0.0; len]);
        let mut xp = x.clone();
        xp[i] += h;
        m.eval_range(&xp, FS, k0, &mut yp);
        xp[i] = x[i] - h;
        m.eval_range(&xp, FS, k0, &mut ym);
        let fd: Vec<f64> = yp
            .iter()
            .zip(&ym)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect();
        let r = col_rel(&jac.cols[i], &fd);
        assert!(
            r < 2e-4,
            "∂p/∂{}: rel {r:e} against finite differences",
            p.name
        );
    }
}

/// CPU batch J: the description's tile program against the hand-tuned rev_pulse kernel
/// and both against the f64 reference, on a full 30-s record.
#[test]
fn rev_pulse_description_batch_agrees() {
    let cfg = ModelConfig::default();
    let ma = Model::new(&["rotation", "mesh", "rev_pulse"], cfg.clone()).unwrap();
    let (_, xt) = testkit::model_with_truth(&["rotation", "mesh", "rev_pulse"], cfg.clone());
    let mb = model_of(
        &["rotation", "mesh"],
        Box::new(rev_pulse_description(&cfg)),
        &cfg,
    );
    let n = (30.0 * FS) as usize;
    let y = testkit::record(&ma, &xt, n, 7);
    let ca = testkit::candidates(&ma, &xt, 8, 3);
    let cb: Vec<f64> = ca
        .chunks(ma.n_params())
        .flat_map(|c| map_x(&ma, c, &mb))
        .collect();
    let ja = CpuBatch::new().evaluate(&ma, &y, FS, &ca).unwrap();
    let jb = CpuBatch::new().evaluate(&mb, &y, FS, &cb).unwrap();
    let jr = reference_j(&mb, &y, FS, &cb);
    assert!(
        max_rel(&jb, &jr) < TOL,
        "description vs f64: {:e}",
        max_rel(&jb, &jr)
    );
    assert!(
        max_rel(&jb, &ja) < TOL,
        "description vs hand kernel: {:e}",
        max_rel(&jb, &ja)
    );
    if let Some(mut g) = common::test_gpu() {
        let jg = g.evaluate(&mb, &y, FS, &cb).unwrap();
        assert!(
            max_rel(&jg, &jr) < TOL,
            "GPU description vs f64: {:e}",
            max_rel(&jg, &jr)
        );
    }
}

const BURST_FILE: &str = r#"
# a once-per-revolution burst on the second mesh harmonic (an add-on file: no 'effects')
[[effect]]
name = "burst2"
term = "a_b * pulse(theta_rot - theta_0, kappa_b) * cos(mesh_phase(2) + psi_b)"
params = [
  { name = "a_b", unit = "Pa", lower = -1e9, upper = 1e9, default = 0.0 },
  { name = "theta_0", unit = "rad", default = 0.8 },
  { name = "kappa_b", unit = "1", lower = 1.0, upper = 400.0, default = 8.0 },
  { name = "psi_b", unit = "rad", default = 1.5 },
]
"#;

const TRUTH: [(&str, f64); 4] = [
    ("a_b", 12000.0),
    ("theta_0", 1.1),
    ("kappa_b", 6.0),
    // ζ_2 of the healthy preset + π/2: in quadrature with the carrier, which the catalog's
    // envelope pulse (breakage_pulse) cannot produce
    ("psi_b", 1.77),
];

/// A 4-s record of rotation + mesh (the healthy preset's values) + the user effect of the
/// model file `text` at `truth`, noise NOISE; the file stays while the value lives.
struct Hidden {
    _dir: tempfile::TempDir,
    spec: String,
    y: Vec<f64>,
    /// Noise variance / record variance: the rel error of a perfect fit.
    noise_rel: f64,
    /// Truth names the model did not take (the preset's for absent effects).
    unknown: Vec<String>,
}

fn hidden(text: &str, effect: &str, truth_of_effect: &[(&str, f64)], seed: u64) -> Hidden {
    let cfg = ModelConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join(format!("{effect}.toml"));
    std::fs::write(&file, text).unwrap();
    let spec = file.to_str().unwrap().to_string();
    let gen = parse_spec(&format!("rotation,mesh,{spec}"), &cfg).unwrap();
    assert!(gen.has(effect));
    let mut truth = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    truth.retain(|k, _| !k.starts_with("am") && !k.starts_with("beta"));
    for &(k, v) in truth_of_effect {
        truth.insert(k.into(), v);
    }
    let mut x = gen.defaults();
    let unknown = gen.params.set_from_public(&mut x, &truth);
    let n = (4.0 * FS) as usize;
    let y = synthesize(&gen, &x, FS, n, NOISE, seed);
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    Hidden {
        _dir: dir,
        spec,
        y,
        noise_rel: NOISE * NOISE / var,
        unknown,
    }
}

/// The user effect hidden in a record: diagnose leaves its comb around 2 f_z unexplained;
/// the model file's effect brings the refit to the noise floor on the CPU and the GPU, its
/// parameters within 4 standard errors; GPU and CPU J of the user term agree.
#[test]
fn user_effect_from_model_file_is_recovered() {
    let cfg = ModelConfig::default();
    let h = hidden(BURST_FILE, "burst2", &TRUTH, 21);
    assert!(
        h.unknown
            .iter()
            .all(|u| u == "phi" || u.starts_with("a_") || u.starts_with("k")),
        "{:?}",
        h.unknown
    );
    let (spec, y, noise_rel) = (h.spec.clone(), h.y.clone(), h.noise_rel);

    // 1. the nominal fit and the diagnosis: the burst's lines stay unexplained
    let base = "rotation,mesh";
    let mut m0 = parse_spec(base, &cfg).unwrap();
    let fit0 = fit_samples(&mut m0, &y, FS, &FitOptions::default());
    let diag = diagnose(&y, FS, base, &cfg, &fit0, &DiagnoseOptions::default()).unwrap();
    eprintln!("{}", diag.summary);
    let z = cfg.teeth as f64;
    let near_burst = diag
        .unexplained
        .iter()
        .filter(|u| (2..=8).any(|k| ((u.order_fr - 2.0 * z).abs() - k as f64).abs() < 0.05))
        .count();
    assert!(near_burst >= 3, "unexplained: {:?}", diag.unexplained);
    for s in &diag.suggestions {
        assert!(
            s.rel_error_after > 1.5 * noise_rel,
            "{} explains it: {}",
            s.effect,
            s.rel_error_after
        );
    }
    assert!(fit0.result.rel_error > 1.5 * noise_rel);

    // 2. the model file's effect added to the nominal fit (as `--add burst.toml`)
    let spec2 = pulsefit::model::spec::add_effect(base, &spec);
    let mut from = fit0.result.params.clone();
    for (k, v) in [
        ("theta_0", 0.8),
        ("kappa_b", 8.0),
        ("psi_b", 1.5),
        ("a_b", 0.0),
    ] {
        from.insert(k.to_string(), v);
    }
    refit_on_each_backend(
        &spec2,
        &cfg,
        &y,
        &from,
        &TRUTH,
        |k| k.starts_with("theta") || k.starts_with("psi"),
        1.5 * noise_rel,
    );
}

/// Refit `spec2` from `from` with the batch screen on the CPU and, when there is one, the
/// GPU: the error reaches `max_rel_error`, every parameter of `truth` is within 4 standard
/// errors (`is_angle` ones wrapped), and the batch J at the fit equals the f64 reference on
/// both backends (the user term on the GPU when the screen is the GPU).
fn refit_on_each_backend(
    spec2: &str,
    cfg: &ModelConfig,
    y: &[f64],
    from: &BTreeMap<String, f64>,
    truth: &[(&str, f64)],
    is_angle: fn(&str) -> bool,
    max_rel_error: f64,
) {
    let mut backends: Vec<(&str, Option<pulsefit::backend::SharedBatch>)> =
        vec![("cpu", Some(pulsefit::backend::SharedBatch::Cpu))];
    if let Some(g) = common::test_gpu() {
        backends.push(("gpu", Some(pulsefit::backend::SharedBatch::gpu(g))));
    }
    for (name, screen) in backends {
        let mut m1 = parse_spec(spec2, cfg).unwrap();
        let opts = FitOptions {
            from: Some(from.clone()),
            screen: screen.clone(),
            ..FitOptions::default()
        };
        let fit1 = fit_samples(&mut m1, y, FS, &opts);
        let r = &fit1.result;
        eprintln!(
            "{name}: rel {:.4e} (bound {max_rel_error:.4e}), backend {}",
            r.rel_error, r.backend_detail
        );
        assert!(
            r.rel_error <= max_rel_error,
            "{name}: error {:.4e} vs {max_rel_error:.4e}",
            r.rel_error
        );
        for &(k, v) in truth {
            let (e, se) = (r.params[k], r.stderr[k]);
            let d = if is_angle(k) {
                pulsefit::model::wrap_angle(e - v)
            } else {
                e - v
            };
            assert!(d.abs() <= 4.0 * se, "{name}: {k} = {e} ± {se}, truth {v}");
        }
        let jr = reference_j(&m1, y, FS, &fit1.x);
        if let Some(pulsefit::backend::SharedBatch::Gpu(g)) = &screen {
            let j = g.lock().unwrap().evaluate(&m1, y, FS, &fit1.x).unwrap();
            assert!(max_rel(&j, &jr) < TOL, "GPU J {j:?} vs f64 {jr:?}");
        }
        let j = CpuBatch::new().evaluate(&m1, y, FS, &fit1.x).unwrap();
        assert!(max_rel(&j, &jr) < TOL, "CPU J {j:?} vs f64 {jr:?}");
    }
}

const TWICE_FILE: &str = r#"
# twice per revolution, carriers 1 and 2 (an elliptic gear): their envelopes and phases
[[effect]]
name = "twice_mod"
terms = [
  { target = "envelope", orders = [1, 2], formula = "e{m} * cos(2*theta_rot + chi)" },
  { target = "phase", orders = [1, 2], formula = "b{m} * sin(2*theta_rot + chi)" },
]
params = [
  { name = "e{m}", orders = [1, 2], unit = "Pa", lower = -1e6, upper = 1e6, default = 0.0 },
  { name = "b{m}", orders = [1, 2], unit = "rad", lower = -1.0, upper = 1.0, default = 0.0 },
  { name = "chi", unit = "rad", default = 0.0 },
]
"#;

const TWICE_TRUTH: [(&str, f64); 5] = [
    ("e1", 2500.0),
    ("e2", 900.0),
    ("b1", 0.04),
    ("b2", 0.08),
    ("chi", 0.6),
];

/// A user effect that modulates the carriers (envelope and phase targets, several orders,
/// parameters per order from `{m}`), written only in a model file: hidden in a record, the
/// nominal fit stays above the noise floor; added to the nominal fit (as `--add`), the
/// refit reaches the floor with its parameters within 4 standard errors, with the batch
/// screen on the CPU and on the GPU, whose J at the fit equals the f64 reference.
#[test]
fn user_modulation_effect_from_model_file_is_recovered() {
    let cfg = ModelConfig::default();
    let h = hidden(TWICE_FILE, "twice_mod", &TWICE_TRUTH, 23);
    let (spec, y, noise_rel) = (h.spec.clone(), h.y.clone(), h.noise_rel);

    let base = "rotation,mesh";
    let mut m0 = parse_spec(base, &cfg).unwrap();
    let fit0 = fit_samples(&mut m0, &y, FS, &FitOptions::default());
    assert!(
        fit0.result.rel_error > 2.0 * noise_rel,
        "nominal {:.4e} vs noise {noise_rel:.4e}",
        fit0.result.rel_error
    );
    let spec2 = pulsefit::model::spec::add_effect(base, &spec);
    refit_on_each_backend(
        &spec2,
        &cfg,
        &y,
        &fit0.result.params,
        &TWICE_TRUTH,
        |k| k == "chi",
        1.05 * noise_rel,
    );
}

/// Model-file mistakes in the `terms` form are one clear message each.
#[test]
fn user_terms_errors_are_clear() {
    let cfg = ModelConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            r#"[[effect]]
name = "u"
terms = [ { target = "envelope", formula = "a * cos(theta)" } ]
params = [ { name = "a" } ]"#,
            "need 'orders'",
        ),
        (
            r#"[[effect]]
name = "u"
terms = [ { target = "wobble", formula = "a" } ]
params = [ { name = "a" } ]"#,
            "'target' must be additive, envelope, phase, gain or warp (got 'wobble')",
        ),
        (
            r#"[[effect]]
name = "u"
terms = [ { target = "envelope", orders = [1, 2], formula = "a{m} * cos(theta)" } ]
params = [ { name = "a{m}" } ]"#,
            "a name with {m} needs 'orders = [lo, hi]'",
        ),
        (
            r#"[[effect]]
name = "u"
term = "a"
terms = [ { target = "additive", formula = "a" } ]
params = [ { name = "a" } ]"#,
            "not both",
        ),
        (
            r#"[[effect]]
name = "u"
terms = [ { target = "phase", orders = [1, 1], formula = "a * cos(2*pi*t*cos(theta_rot))" } ]
params = [ { name = "a", unit = "rad" } ]"#,
            "effect 'u'",
        ),
    ];
    for (i, (text, want)) in cases.iter().enumerate() {
        let file = dir.path().join(format!("u{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let err = parse_spec(&format!("rotation,mesh,{}", file.display()), &cfg)
            .err()
            .unwrap_or_else(|| panic!("case {i} accepted"))
            .to_string();
        eprintln!("case {i}: {err}");
        assert!(err.contains(want), "case {i}: {err}");
        assert!(!err.contains('\n'), "case {i}: one line: {err}");
    }
}
