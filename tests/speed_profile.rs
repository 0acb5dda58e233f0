//! A speed that varies (issue 25 item 2): records synthesised with a TRUE shaft speed that is
//! not in `speed_profile`'s basis (a tanh run-up of +20 %, a tanh slow-down of −15 %, a
//! sinusoidal fluctuation of ±2 %; the revolutions in closed form, f64), on rigs of other
//! tooth counts and speeds, fitted from the nameplate speed with
//! `rotation,mesh,mesh_am,mesh_fm,speed_profile` to the noise floor (rel error ≤ 1.10 × the
//! noise's share), on the CPU and the GPU batch screen; the nominal model without the profile
//! stays above the floor. What is compared of the profile: the mean speed over each segment
//! between knots, (rev(t_j) − rev(t_{j−1})) / h, fitted against the truth's, within 4
//! standard errors (the covariance σ̂² (JᵀJ)⁻¹ of the free parameters at the fit, propagated
//! to those means). The batch J at the fit (CPU tiles, GPU) equals the f64 reference.

mod common;

use std::f64::consts::TAU;

use pulsefit::batch::testkit::{max_rel, reference_j, TOL};
use pulsefit::batch::{BatchEvaluator, CpuBatch};
use pulsefit::fit::driver::{fit_samples, FitOptions, FitOutcome};
use pulsefit::model::effects::speed_profile_fns::hat_integral;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, Preset};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const FLOOR_FACTOR: f64 = 1.10;
const NOISE: f64 = 1000.0;
const NOMINAL: &str = "rotation,mesh,mesh_am,mesh_fm";
const PROFILED: &str = "rotation,mesh,mesh_am,mesh_fm,speed_profile";

/// A true speed: its revolutions since t = 0 (closed form) and its speed, Hz.
#[derive(Clone, Copy, Debug)]
enum Truth {
    /// f0 (1 + r (1 + tanh((t − T/2)/τ)) / 2): a change by r over the record, τ = T/6.
    Tanh { f0: f64, r: f64, t_rec: f64 },
    /// f0 (1 + ε sin 2π f_v t).
    Sine { f0: f64, eps: f64, f_v: f64 },
    /// f0 + a t: a linear run-up.
    Linear { f0: f64, a: f64 },
    /// f0 + 3 c t²: a motor start's cubic revolutions f0 t + c t³.
    Cubic { f0: f64, c: f64 },
}

impl Truth {
    fn rev(&self, t: f64) -> f64 {
        match *self {
            Truth::Tanh { f0, r, t_rec } => {
                let (c, tau) = (0.5 * t_rec, t_rec / 6.0);
                // ∫ tanh((t − c)/τ) = τ ln cosh((t − c)/τ)
                let lc = |u: f64| u.abs() + (-2.0 * u.abs()).exp().ln_1p() - std::f64::consts::LN_2;
                f0 * t + 0.5 * r * f0 * (t + tau * (lc((t - c) / tau) - lc(-c / tau)))
            }
            Truth::Sine { f0, eps, f_v } => {
                f0 * t + f0 * eps * (1.0 - (TAU * f_v * t).cos()) / (TAU * f_v)
            }
            Truth::Linear { f0, a } => f0 * t + 0.5 * a * t * t,
            Truth::Cubic { f0, c } => f0 * t + c * t * t * t,
        }
    }
    fn speed(&self, t: f64) -> f64 {
        match *self {
            Truth::Tanh { f0, r, t_rec } => {
                f0 * (1.0 + 0.5 * r * (1.0 + ((t - 0.5 * t_rec) / (t_rec / 6.0)).tanh()))
            }
            Truth::Sine { f0, eps, f_v } => f0 * (1.0 + eps * (TAU * f_v * t).sin()),
            Truth::Linear { f0, a } => f0 + a * t,
            Truth::Cubic { f0, c } => f0 + 3.0 * c * t * t,
        }
    }
}

struct Case {
    cfg: ModelConfig,
    fs: f64,
    secs: f64,
    truth: Truth,
    /// The nameplate speed the fit is given, Hz.
    nameplate: f64,
    seed: u64,
}

/// The healthy preset (AM and FM included) on the shaft angle of the true speed: Eq. 12's
/// terms see the shaft only through θ_rot, so each sample is the model at that sample's
/// revolutions (f_r set per sample so that f_r k / f_s is them), plus white noise.
fn record(c: &Case) -> (Vec<f64>, f64) {
    let model = Model::new(&NOMINAL.split(',').collect::<Vec<_>>(), c.cfg.clone()).unwrap();
    let mut x = model.defaults();
    model.params.set_from_public(
        &mut x,
        &preset_params(Preset::Healthy, c.nameplate, c.cfg.nl, c.cfg.m),
    );
    let n = (c.secs * c.fs) as usize;
    let mut rng = rand::rngs::StdRng::seed_from_u64(c.seed);
    let nd = Normal::new(0.0, NOISE).unwrap();
    let mut y = vec![0.0; n];
    let mut one = [0.0];
    for (k, v) in y.iter_mut().enumerate() {
        let t = k as f64 / c.fs;
        x[model.i_fr] = if k == 0 {
            c.truth.speed(0.0)
        } else {
            c.truth.rev(t) / t
        };
        model.eval_range(&x, c.fs, k, &mut one);
        *v = one[0] + nd.sample(&mut rng);
    }
    let mean = y.iter().sum::<f64>() / n as f64;
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    (y, NOISE * NOISE / var)
}

/// Every available backend as the batch screen: the CPU, and the GPU where there is one
/// (a missing adapter fails under PULSEFIT_REQUIRE_GPU=1).
fn backends() -> Vec<(&'static str, pulsefit::backend::SharedBatch)> {
    let mut b = vec![("cpu", pulsefit::backend::SharedBatch::Cpu)];
    if let Some(g) = common::test_gpu() {
        b.push(("gpu", pulsefit::backend::SharedBatch::gpu(g)));
    }
    b
}

/// The fitted and true mean speeds over each segment and the former's standard errors.
fn segment_means(
    model: &Model,
    fit: &FitOutcome,
    y: &[f64],
    fs: f64,
    truth: Truth,
) -> Vec<(f64, f64, f64)> {
    let x = &fit.x;
    let p = &model.params;
    let (span, kk) = (x[p.idx("sp_span")], x[p.idx("sp_knots")].round() as usize);
    let h = span / kk as f64;
    // the covariance of the free parameters at the fit: σ̂² (JᵀJ)⁻¹
    let free: Vec<usize> = (0..model.n_params())
        .filter(|&i| !p.specs[i].fixed)
        .collect();
    let (vals, cols) = model.jacobian_at(x, fs, &[0], y.len());
    let rss: f64 = vals.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
    let s2 = rss / (y.len() - free.len()) as f64;
    let nf = free.len();
    let jtj = nalgebra::DMatrix::from_fn(nf, nf, |a, b| {
        cols[free[a]]
            .iter()
            .zip(&cols[free[b]])
            .map(|(u, v)| u * v)
            .sum::<f64>()
    });
    let cov = jtj.try_inverse().expect("JᵀJ invertible") * s2;
    let pos = |i: usize| free.iter().position(|&f| f == i);
    let rev_fit = |t: f64| {
        x[model.i_fr] * t
            + (1..=kk)
                .map(|j| x[p.idx(&format!("sp{j}"))] * hat_integral(j, kk, h, t))
                .sum::<f64>()
    };
    (1..=kk)
        .map(|s| {
            let (t0, t1) = ((s - 1) as f64 * h, s as f64 * h);
            let fitted = (rev_fit(t1) - rev_fit(t0)) / h;
            let want = (truth.rev(t1) - truth.rev(t0)) / h;
            // gradient of the segment mean in the free parameters
            let mut g = nalgebra::DVector::zeros(nf);
            if let Some(a) = pos(model.i_fr) {
                g[a] = 1.0;
            }
            for j in 1..=kk {
                if let Some(a) = pos(p.idx(&format!("sp{j}"))) {
                    g[a] = (hat_integral(j, kk, h, t1) - hat_integral(j, kk, h, t0)) / h;
                }
            }
            let se = (g.transpose() * &cov * &g)[(0, 0)].sqrt();
            (fitted, want, se)
        })
        .collect()
}

fn check(c: &Case) {
    let (y, noise_rel) = record(c);
    let bound = FLOOR_FACTOR * noise_rel;
    let names = |s: &str| s.split(',').map(String::from).collect::<Vec<_>>();
    let build = |s: &str| {
        let n = names(s);
        Model::new(
            &n.iter().map(String::as_str).collect::<Vec<_>>(),
            c.cfg.clone(),
        )
        .unwrap()
    };
    let opts = FitOptions {
        f_r_hint: c.nameplate,
        ..FitOptions::default()
    };
    let mut m0 = build(NOMINAL);
    let fit0 = fit_samples(&mut m0, &y, c.fs, &opts);
    eprintln!(
        "{:?}: nominal rel error {:.4e} (floor {noise_rel:.4e})",
        c.truth, fit0.result.rel_error
    );
    assert!(
        fit0.result.rel_error > 2.0 * noise_rel,
        "nominal {:.4e} vs floor {noise_rel:.4e}: the speed change hides nothing",
        fit0.result.rel_error
    );
    for (name, screen) in backends() {
        let mut m1 = build(PROFILED);
        let o = FitOptions {
            screen: Some(screen.clone()),
            ..opts.clone()
        };
        let fit = fit_samples(&mut m1, &y, c.fs, &o);
        let r = &fit.result;
        eprintln!(
            "{name} {:?}: profiled rel error {:.4e} (bound {bound:.4e}), K {}, {} | {}",
            c.truth,
            r.rel_error,
            r.params["sp_knots"],
            r.backend_detail,
            r.warnings.join(" | ")
        );
        assert!(
            r.rel_error <= bound,
            "{name}: rel error {:.4e} vs {bound:.4e}",
            r.rel_error
        );
        let mut worst: f64 = 0.0;
        for (s, (fit_v, want, se)) in segment_means(&m1, &fit, &y, c.fs, c.truth)
            .into_iter()
            .enumerate()
        {
            eprintln!(
                "  segment {}: {fit_v:.5} ± {se:.1e} Hz (truth {want:.5})",
                s + 1
            );
            assert!(
                se > 0.0 && se.is_finite(),
                "segment {} has no standard error",
                s + 1
            );
            worst = worst.max((fit_v - want).abs() / se);
        }
        eprintln!("  worst segment mean {worst:.2} σ");
        assert!(
            worst <= 4.0,
            "{name}: a segment's mean speed {worst:.2} σ off the truth"
        );
        // the batch J at the fit equals the f64 reference (the profile's phase words exact)
        let jr = reference_j(&m1, &y, c.fs, &fit.x);
        let jc = CpuBatch::new().evaluate(&m1, &y, c.fs, &fit.x).unwrap();
        assert!(max_rel(&jc, &jr) < TOL, "CPU tiles J {jc:?} vs f64 {jr:?}");
        if let pulsefit::backend::SharedBatch::Gpu(g) = &screen {
            let j = g.lock().unwrap().evaluate(&m1, &y, c.fs, &fit.x).unwrap();
            assert!(max_rel(&j, &jr) < TOL, "GPU J {j:?} vs f64 {jr:?}");
        }
    }
}

fn cfg(teeth: u32, nl: usize, m: usize) -> ModelConfig {
    ModelConfig {
        teeth,
        nl,
        m,
        m_high: m,
    }
}

/// A run-up of 20 % over 3 s on a 12-tooth rig at 20 Hz.
fn run_up() -> Case {
    Case {
        cfg: cfg(12, 4, 4),
        fs: 8192.0,
        secs: 3.0,
        truth: Truth::Tanh {
            f0: 20.0,
            r: 0.2,
            t_rec: 3.0,
        },
        nameplate: 20.0,
        seed: 11,
    }
}

#[test]
fn run_up_of_20_percent_fits_to_the_floor() {
    check(&run_up());
}

/// A short cubic run-up, +12 % in 2 s (30 revolutions) on a 19-tooth rig at 15 Hz: BIC
/// takes 24 segments of about 1.3 revolutions, and the phase readings stop a revolution
/// from the end. The last knot is then extrapolated from its neighbours for the start
/// (before, least squares put it at 0.2 Hz for a true 1.8 Hz, and LM ended at 15 × the
/// floor).
#[test]
fn short_cubic_run_up_fits_to_the_floor() {
    check(&Case {
        cfg: cfg(19, 4, 4),
        fs: 20480.0,
        secs: 2.0,
        truth: Truth::Cubic { f0: 15.0, c: 0.15 },
        nameplate: 15.0,
        seed: 62,
    });
}

/// A slow-down of 15 % over 2 s on a 9-tooth rig at 35 Hz.
fn slow_down() -> Case {
    Case {
        cfg: cfg(9, 4, 4),
        fs: 8192.0,
        secs: 2.0,
        truth: Truth::Tanh {
            f0: 35.0,
            r: -0.15,
            t_rec: 2.0,
        },
        nameplate: 35.0,
        seed: 12,
    }
}

#[test]
fn slow_down_of_15_percent_fits_to_the_floor() {
    check(&slow_down());
}

#[test]
fn fluctuating_speed_fits_to_the_floor() {
    check(&Case {
        cfg: cfg(17, 4, 3),
        fs: 8192.0,
        secs: 2.5,
        truth: Truth::Sine {
            f0: 12.0,
            eps: 0.02,
            f_v: 0.8,
        },
        nameplate: 12.0,
        seed: 13,
    });
}

/// With a tachometer's revolution times the profile starts from them (the fit's notes say
/// so) and the fit reaches the floor: the run-up of +20 % on a 15-tooth rig at 28 Hz.
#[test]
fn tachometer_revolutions_start_the_profile() {
    let c = Case {
        cfg: cfg(15, 4, 3),
        fs: 8192.0,
        secs: 2.0,
        truth: Truth::Tanh {
            f0: 28.0,
            r: 0.2,
            t_rec: 2.0,
        },
        nameplate: 28.0,
        seed: 14,
    };
    let (y, noise_rel) = record(&c);
    // the revolution start times: rev(t) = k by bisection
    let t_end = c.secs;
    let mut revs = Vec::new();
    let mut k = 1.0;
    while c.truth.rev(t_end) > k {
        let (mut a, mut b) = (0.0, t_end);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if c.truth.rev(m) < k {
                a = m;
            } else {
                b = m;
            }
        }
        revs.push(0.5 * (a + b));
        k += 1.0;
    }
    let mut m = Model::new(&PROFILED.split(',').collect::<Vec<_>>(), c.cfg.clone()).unwrap();
    let opts = FitOptions {
        f_r_hint: revs.len() as f64 / (revs[revs.len() - 1] - revs[0]) * (revs.len() - 1) as f64
            / revs.len() as f64,
        tach: true,
        tach_revs: Some(revs.clone()),
        ..FitOptions::default()
    };
    let fit = fit_samples(&mut m, &y, c.fs, &opts);
    let r = &fit.result;
    eprintln!(
        "tach: rel error {:.4e} (floor {noise_rel:.4e}) | {}",
        r.rel_error,
        r.warnings.join(" | ")
    );
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("speed profile started from the tachometer's")),
        "no tachometer start in {:?}",
        r.warnings
    );
    assert!(
        r.rel_error <= FLOOR_FACTOR * noise_rel,
        "rel error {:.4e}",
        r.rel_error
    );
}

/// The batch path against the f64 reference on a 20-s record with 24 segments (the phase
/// words at large k, a slow-down and a run-up between knots, the segment past the span):
/// random candidates near and far, on the CPU tiles and the GPU, relative J within TOL.
#[test]
fn batch_j_equals_the_f64_reference_on_a_long_profiled_record() {
    use pulsefit::batch::testkit::{candidates, model_with_truth};
    let c = cfg(12, 6, 6);
    let (model, mut x) = model_with_truth(
        &["rotation", "mesh", "mesh_am", "mesh_fm", "speed_profile"],
        c,
    );
    let p = &model.params;
    x[p.idx("sp_span")] = 18.0;
    x[p.idx("sp_knots")] = 24.0;
    for j in 1..=24 {
        x[p.idx(&format!("sp{j}"))] = 2.0 * (0.7 * j as f64).sin() + 0.1 * j as f64;
    }
    let fs = pulsefit::synth::RIG_FS;
    let y = pulsefit::synth::synthesize(&model, &x, fs, (20.0 * fs) as usize, NOISE, 5);
    let cands = candidates(&model, &x, 16, 6);
    let jr = reference_j(&model, &y, fs, &cands);
    let jc = CpuBatch::new().evaluate(&model, &y, fs, &cands).unwrap();
    let dc = max_rel(&jc, &jr);
    eprintln!("cpu tiles vs f64: {dc:.2e}");
    assert!(dc < TOL, "CPU tiles vs f64 {dc:e}");
    if let Some(mut g) = common::test_gpu() {
        let jg = g.evaluate(&model, &y, fs, &cands).unwrap();
        let dg = max_rel(&jg, &jr);
        eprintln!("gpu ({}) vs f64: {dg:.2e}", g.name());
        assert!(dg < TOL, "GPU vs f64 {dg:e}");
        assert!(
            g.fallen_back().is_none(),
            "GPU fell back: {:?}",
            g.warnings()
        );
    }
}

/// A clock at a real ratio to the shaft beside the profile (an additive formula term, a
/// belt's phase modulation of the carriers): the batch layout refuses each, naming why (its
/// cycles would be packed from a quadratic revolution count), and the f64 model evaluates.
#[test]
fn a_ratio_clock_on_a_profiled_shaft_is_refused_by_the_batch_layout() {
    let files = [
        r#"
[[effect]]
name = "out_shaft"
term = "g1 * cos(order(r_o) + w1)"
params = [
  { name = "r_o", unit = "1", lower = 0.1, upper = 0.9, default = 0.4 },
  { name = "g1", unit = "Pa", default = 100.0 },
  { name = "w1", unit = "rad", default = 0.0 },
]
"#,
        r#"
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
"#,
    ];
    let dir = tempfile::tempdir().unwrap();
    for (i, text) in files.iter().enumerate() {
        let file = dir.path().join(format!("clock{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let spec = format!("rotation,mesh,speed_profile,{}", file.display());
        let model = pulsefit::model::spec::parse_spec(&spec, &ModelConfig::default())
            .unwrap_or_else(|e| panic!("model file: {e}"));
        let mut x = model.defaults();
        x[model.params.idx("sp_span")] = 0.5;
        x[model.params.idx("sp1")] = 0.2;
        let y = vec![0.0; 4096];
        let err = CpuBatch::new()
            .evaluate(&model, &y, 8192.0, &x)
            .unwrap_err()
            .to_string();
        eprintln!("{err}");
        assert!(
            err.contains("real ratio") && err.contains("speed_profile"),
            "{err}"
        );
        assert!(reference_j(&model, &y, 8192.0, &x)[0].is_finite());
    }
}

/// Heavier rigs (ignored; results recorded in the branch's report): a long 8-s run-up at
/// 40 Hz on 13 teeth with six mesh orders (fails: 1.21 × the floor at K = 24, the knot cap),
/// a slow-down at 10 Hz over 6 s (passes, CPU and GPU), a fluctuation at 1 Hz over 4 s (fails:
/// 1.94 × the floor, six segments per period at the cap).
#[test]
#[ignore]
fn heavy_long_run_up_at_40_hz() {
    check(&Case {
        cfg: cfg(13, 6, 6),
        fs: 20480.0,
        secs: 8.0,
        truth: Truth::Tanh {
            f0: 40.0,
            r: 0.2,
            t_rec: 8.0,
        },
        nameplate: 40.0,
        seed: 21,
    });
}

#[test]
#[ignore]
fn heavy_slow_down_at_10_hz() {
    check(&Case {
        cfg: cfg(11, 6, 5),
        fs: 8192.0,
        secs: 6.0,
        truth: Truth::Tanh {
            f0: 10.0,
            r: -0.15,
            t_rec: 6.0,
        },
        nameplate: 10.0,
        seed: 22,
    });
}

#[test]
#[ignore]
fn heavy_fluctuation_at_1_hz() {
    check(&Case {
        cfg: cfg(14, 5, 4),
        fs: 8192.0,
        secs: 4.0,
        truth: Truth::Sine {
            f0: 25.0,
            eps: 0.02,
            f_v: 1.0,
        },
        nameplate: 25.0,
        seed: 23,
    });
}

/// Diagnose names the profile (issue 26 item 1: "lines smeared or split around every order"):
/// the nominal fit of a run-up or a slow-down is far above the floor, and the best suggestion
/// is `speed_profile`, whose whole-record refit reaches the floor.
fn diagnose_names_the_profile(c: &Case) {
    use pulsefit::diagnose::{diagnose, DiagnoseOptions};
    let (y, noise_rel) = record(c);
    let opts = FitOptions {
        f_r_hint: c.nameplate,
        ..FitOptions::default()
    };
    let mut m0 = Model::new(&NOMINAL.split(',').collect::<Vec<_>>(), c.cfg.clone()).unwrap();
    let fit0 = fit_samples(&mut m0, &y, c.fs, &opts);
    let d = diagnose(
        &y,
        c.fs,
        NOMINAL,
        &c.cfg,
        &fit0,
        &DiagnoseOptions {
            fit: opts,
            proposal_dir: Some(std::env::temp_dir().join(format!("pulsefit-sp-{}", c.seed))),
            ..DiagnoseOptions::default()
        },
    )
    .unwrap();
    eprintln!(
        "{:?}: nominal {:.4e} (floor {noise_rel:.4e}): {}",
        c.truth, fit0.result.rel_error, d.summary
    );
    for s in &d.tried {
        eprintln!(
            "  tried {:<15} rel {:.4e} ΔBIC {:.1} full {} | {}",
            s.effect, s.rel_error_after, s.delta_bic, s.full_refit, s.evidence
        );
    }
    let best = d.suggestions.first().expect("a suggestion");
    assert_eq!(best.effect, "speed_profile", "{}", d.summary);
    assert!(best.full_refit && best.delta_bic < 0.0);
    assert!(
        best.rel_error_after <= FLOOR_FACTOR * noise_rel,
        "after {:.4e} vs floor {noise_rel:.4e}",
        best.rel_error_after
    );
}

#[test]
fn diagnose_names_a_run_up() {
    diagnose_names_the_profile(&Case {
        cfg: cfg(11, 4, 4),
        fs: 8192.0,
        secs: 3.0,
        truth: Truth::Tanh {
            f0: 24.0,
            r: 0.2,
            t_rec: 3.0,
        },
        nameplate: 24.0,
        seed: 21,
    });
}

#[test]
fn diagnose_names_a_slow_down() {
    diagnose_names_the_profile(&Case {
        cfg: cfg(14, 4, 3),
        fs: 8192.0,
        secs: 2.5,
        truth: Truth::Tanh {
            f0: 31.0,
            r: -0.15,
            t_rec: 2.5,
        },
        nameplate: 31.0,
        seed: 22,
    });
}

/// The case's record, the profiled model's effect names, the options (the nameplate as the
/// hint) and the profiled fit from them.
fn profiled_fit(c: &Case) -> (Vec<f64>, Vec<&'static str>, FitOptions, FitOutcome) {
    let (y, _) = record(c);
    let names: Vec<&str> = PROFILED.split(',').collect();
    let opts = FitOptions {
        f_r_hint: c.nameplate,
        ..FitOptions::default()
    };
    let mut m1 = Model::new(&names, c.cfg.clone()).unwrap();
    let fit = fit_samples(&mut m1, &y, c.fs, &opts);
    (y, names, opts, fit)
}

/// A fit started from a previous profiled fit (`--from`, a walk's next step) holds the
/// knots past that fit's K at 0, as the profile's own start does: K = 4 given, 20 knots
/// fewer free than with 24. Before, sp_{K+1}…sp24 stayed free there: their columns are
/// zero, BIC counted them and the Jacobian was singular.
#[test]
fn a_refit_from_a_profiled_fit_holds_the_knots_past_k() {
    use pulsefit::model::effects::KNOTS_MAX;
    let c = slow_down();
    let (y, names, opts, first) = profiled_fit(&c);
    let k1 = first.result.params["sp_knots"].round() as usize;
    // the previous fit's profile cut to K = 4 (its knots past 4 left as they were)
    let kk = 4;
    assert!(k1 > kk, "K {k1}");
    let mut from = first.result.params.clone();
    from.insert("sp_knots".into(), kk as f64);
    let mut m2 = Model::new(&names, c.cfg.clone()).unwrap();
    let again = fit_samples(
        &mut m2,
        &y,
        c.fs,
        &FitOptions {
            from: Some(from),
            ..opts.clone()
        },
    );
    eprintln!(
        "K {k1}: {} free; K {kk} from it: {} free",
        first.result.n_free_params, again.result.n_free_params
    );
    assert_eq!(
        again.result.n_free_params + (k1 - kk),
        first.result.n_free_params
    );
    for j in kk + 1..=KNOTS_MAX {
        let name = format!("sp{j}");
        assert_eq!(again.result.params[&name], 0.0, "{name}");
        assert!(again.result.fixed.contains(&name), "{name} not held");
    }
}

/// A linear run-up, +12 % in 2 s on a 19-tooth rig at 15 Hz (noise seed `seed`).
fn linear_run_up(seed: u64) -> Case {
    Case {
        cfg: cfg(19, 4, 4),
        fs: 8192.0,
        secs: 2.0,
        truth: Truth::Linear { f0: 15.0, a: 0.9 },
        nameplate: 15.0,
        seed,
    }
}

/// The diagnosis of a profiled fit scores every candidate against that fit's own BIC: its
/// free-parameter count is the fit's (the knots past K held), not a fresh model's with all
/// 24 knots free. Before, the baseline's penalty was (24 − K)·ln n too high, so that effects
/// whose refits removed nothing (speed_drift, mesh_high beside the profile) "paid" by about
/// 240 and a walk added them.
#[test]
fn diagnose_of_a_profiled_fit_counts_its_held_knots() {
    use pulsefit::diagnose::{diagnose, DiagnoseOptions};
    let c = linear_run_up(14);
    let (y, _, opts, fit) = profiled_fit(&c);
    let k = fit.result.params["sp_knots"].round() as usize;
    assert!(
        k < pulsefit::model::effects::KNOTS_MAX,
        "K {k}: no knot held"
    );
    let d = diagnose(
        &y,
        c.fs,
        PROFILED,
        &c.cfg,
        &fit,
        &DiagnoseOptions {
            fit: opts,
            proposal_dir: Some(std::env::temp_dir().join("pulsefit-sp-held")),
            ..DiagnoseOptions::default()
        },
    )
    .unwrap();
    eprintln!("K {k}, {} free: {}", fit.result.n_free_params, d.summary);
    let tol = 1e-9 * fit.result.bic.abs();
    assert!(
        (d.bic - fit.result.bic).abs() < tol,
        "diagnosis' baseline BIC {} vs the fit's {}",
        d.bic,
        fit.result.bic
    );
    for (s, r) in d.tried.iter().zip(&d.refits) {
        eprintln!(
            "  tried {:<15} ΔBIC {:.1} (+{} parameters, full {})",
            s.effect, s.delta_bic, s.params_added, s.full_refit
        );
        if s.full_refit {
            assert!(
                (s.delta_bic - (r.bic - fit.result.bic)).abs() < tol,
                "{}: ΔBIC {} vs its refit's {}",
                s.effect,
                s.delta_bic,
                r.bic - fit.result.bic
            );
            assert_eq!(
                s.params_added,
                r.n_free_params - fit.result.n_free_params,
                "{}",
                s.effect
            );
        }
    }
}

/// An effect added beside a profiled fit starts in the angle domain of that fit's profile:
/// `mesh_fm` added to a linear run-up's `rotation,mesh,mesh_am,speed_profile` fit (the
/// diagnosis' trial, a walk's next step) refits to the floor. Before, its β_m started from
/// the record's own spectrum, where the run-up smears the sidebands, and LM ended far off
/// (66.8 % from 0.49 % on such a record).
#[test]
fn mesh_fm_added_beside_a_profile_refits_to_the_floor() {
    let c = linear_run_up(15);
    let (y, noise_rel) = record(&c);
    let opts = FitOptions {
        f_r_hint: c.nameplate,
        ..FitOptions::default()
    };
    let without: Vec<&str> = vec!["rotation", "mesh", "mesh_am", "speed_profile"];
    let mut m0 = Model::new(&without, c.cfg.clone()).unwrap();
    let first = fit_samples(&mut m0, &y, c.fs, &opts);
    assert!(
        first.result.rel_error > 1.05 * noise_rel,
        "without mesh_fm {:.4e} vs floor {noise_rel:.4e}: FM hides nothing",
        first.result.rel_error
    );
    let names: Vec<&str> = PROFILED.split(',').collect();
    let mut m1 = Model::new(&names, c.cfg.clone()).unwrap();
    let again = fit_samples(
        &mut m1,
        &y,
        c.fs,
        &FitOptions {
            from: Some(first.result.params.clone()),
            ..opts.clone()
        },
    );
    eprintln!(
        "without mesh_fm {:.4e}, with it from there {:.4e} (floor {noise_rel:.4e}), {} iterations",
        first.result.rel_error, again.result.rel_error, again.result.iterations
    );
    assert!(
        again.result.rel_error <= FLOOR_FACTOR * noise_rel,
        "with mesh_fm {:.4e} vs bound {:.4e}",
        again.result.rel_error,
        FLOOR_FACTOR * noise_rel
    );
}

/// The diagnosis of a profiled fit reads the residual's shaft-locked lines at uniform
/// revolutions, where the run-up does not smear them, and a steady clock's in Hz: a linear
/// run-up (AM and FM in the truth) fitted with `rotation,mesh,speed_profile`, plus mains hum
/// at 59.93 Hz and its second harmonic. Every strong line listed is then either at a whole
/// order (the missing sidebands m f_z ± f_r, read in the angle domain) or at the hum's Hz
/// (read in time). Before, the lines were read in Hz only, and the sidebands' smear was
/// listed as lines at fractional orders ("14.9053 f_r").
#[test]
fn diagnose_of_a_profiled_fit_reads_orders_at_uniform_revolutions() {
    use pulsefit::diagnose::{diagnose, DiagnoseOptions, LineDomain};
    let c = linear_run_up(16);
    let (mut y, _) = record(&c);
    let hum = [(59.93, 900.0), (2.0 * 59.93, 600.0)];
    for (k, v) in y.iter_mut().enumerate() {
        let t = k as f64 / c.fs;
        *v += hum
            .iter()
            .map(|&(f, a)| a * (TAU * f * t).cos())
            .sum::<f64>();
    }
    let spec = "rotation,mesh,speed_profile";
    let opts = FitOptions {
        f_r_hint: c.nameplate,
        ..FitOptions::default()
    };
    let mut m = Model::new(&spec.split(',').collect::<Vec<_>>(), c.cfg.clone()).unwrap();
    let fit = fit_samples(&mut m, &y, c.fs, &opts);
    let d = diagnose(
        &y,
        c.fs,
        spec,
        &c.cfg,
        &fit,
        &DiagnoseOptions {
            fit: opts,
            proposal_dir: Some(std::env::temp_dir().join("pulsefit-sp-orders")),
            ..DiagnoseOptions::default()
        },
    )
    .unwrap();
    eprintln!("{}", d.summary);
    for l in &d.lines {
        eprintln!(
            "  {:>10.4} Hz {:>9.4} f_r {:?} snr {:.0} {}",
            l.freq_hz, l.order_fr, l.domain, l.snr, l.name
        );
    }
    let z = c.cfg.teeth as f64;
    let strong: Vec<_> = d.lines.iter().filter(|l| l.snr > 100.0).collect();
    for l in &strong {
        let whole = (l.order_fr - l.order_fr.round()).abs() < 0.01;
        let at_hum = hum.iter().any(|&(f, _)| (l.freq_hz - f).abs() < 0.05);
        match l.domain {
            LineDomain::Angle => assert!(whole, "angle line at {:.4} f_r", l.order_fr),
            LineDomain::Time => assert!(at_hum, "time line at {:.4} Hz", l.freq_hz),
        }
    }
    for &(f, _) in &hum {
        assert!(
            strong
                .iter()
                .any(|l| l.domain == LineDomain::Time && (l.freq_hz - f).abs() < 0.05),
            "the hum at {f} Hz not listed in time"
        );
    }
    // the missing sidebands m f_z ± f_r of every mesh order
    for m in 1..=c.cfg.m {
        for s in [-1.0, 1.0] {
            let q = m as f64 * z + s;
            assert!(
                strong
                    .iter()
                    .any(|l| l.domain == LineDomain::Angle && (l.order_fr - q).abs() < 0.01),
                "sideband {m} f_z {s:+} f_r not read at uniform revolutions"
            );
        }
    }
}
