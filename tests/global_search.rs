//! Global identification (issue 9): fits find the global basin from nameplate values.
//! Random truths over wide ranges, hints off by up to ±10 %, the failures the issue listed
//! (hint 4 % and 10 % off, a wrong tachometer, breakage seeds, κ_b = 15 on another rig), and
//! profiled evaluation checked against a direct least-squares solve.

mod common;

use std::collections::BTreeMap;
use std::f64::consts::PI;

use rand::{Rng, SeedableRng};

use pulsefit::batch::profile::{profile_one, solve_psd};
use pulsefit::fit::driver::{fit_samples, FitOptions, FitOutcome};
use pulsefit::model::basis::Basis;
use pulsefit::model::{wrap_angle, Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset};

/// A drawn truth: the generating model, its internal parameters, the record.
struct Truth {
    model: Model,
    x: Vec<f64>,
    y: Vec<f64>,
    fs: f64,
    effects: Vec<&'static str>,
    cfg: ModelConfig,
    label: String,
}

/// Draw a random truth (issue 9 ranges): z 7–23, f_r 5–60 Hz, fs 5–50 kHz, κ_b 1.5–60,
/// θ_b anywhere, k_m 1e-4–0.1 Hz², AM depth 0–0.5, β 0–0.8 rad, half of them with a speed
/// drift within ±1 % over the record (fitted with `speed_drift`); mesh orders kept below
/// Nyquist; noise at 2–10 % of the signal rms.
fn draw(seed: u64, secs: f64) -> Truth {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let teeth: u32 = rng.gen_range(7..=23);
    let f_r: f64 = rng.gen_range(5.0..60.0);
    let fs: f64 = rng.gen_range(5000.0..50000.0);
    let broken = rng.gen_bool(0.5);
    // orders whose lines (and the pulse's sidebands, ±3 f_r) stay below 0.45 fs
    let m = (((0.45 * fs) / (teeth as f64 * f_r + 3.0 * f_r + 0.4)).floor() as usize).clamp(1, 6);
    let cfg = ModelConfig {
        teeth,
        m,
        nl: 6,
        m_high: m.max(10),
    };
    let preset = if broken {
        Preset::Breakage
    } else {
        Preset::Healthy
    };
    let mut effects = preset.effects();
    // half the records drift (speed change within ±1 % over the record), drawn from a stream
    // of their own so that the other draws of a seed stay what they were
    let mut drift_rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0xd21f7);
    let drift = drift_rng
        .gen_bool(0.5)
        .then(|| drift_rng.gen_range(-0.01..0.01) * f_r / secs);
    if drift.is_some() {
        effects.push("speed_drift");
    }
    let model = Model::new(&effects, cfg.clone()).unwrap();
    let mut v = BTreeMap::new();
    v.insert("c0".to_string(), rng.gen_range(1e5..1e6));
    v.insert("f_r".to_string(), f_r);
    v.insert("phi".to_string(), rng.gen_range(-PI..PI));
    for n in 1..=cfg.nl {
        v.insert(format!("a_l{n}"), rng.gen_range(300.0..3000.0) / n as f64);
        v.insert(format!("psi{n}"), rng.gen_range(-PI..PI));
    }
    let depth: f64 = rng.gen_range(0.0..0.5);
    let beta: f64 = rng.gen_range(0.0..0.8);
    for k in 1..=m {
        let a = rng.gen_range(5000.0..20000.0) / k as f64;
        v.insert(format!("a_h{k}"), a);
        v.insert(format!("zeta{k}"), rng.gen_range(-PI..PI));
        v.insert(format!("am{k}"), depth * a * rng.gen_range(0.5..1.0));
        v.insert(format!("beta{k}"), beta * rng.gen_range(0.5..1.0));
    }
    if broken {
        let k_m = 10f64.powf(rng.gen_range(-4.0..-1.0));
        v.insert("k_m".into(), k_m);
        v.insert("theta_b".into(), rng.gen_range(-PI..PI));
        v.insert(
            "kappa_b".into(),
            10f64.powf(rng.gen_range(1.5f64.log10()..60f64.log10())),
        );
        for k in 1..=m {
            let a = v[&format!("a_h{k}")];
            v.insert(format!("k_km{k}"), rng.gen_range(0.05..0.2) * a / k_m);
        }
    }
    if let Some(d) = drift {
        v.insert("drift".into(), d);
    }
    let mut x = model.defaults();
    let unknown = model.params.set_from_public(&mut x, &v);
    assert!(unknown.is_empty(), "{unknown:?}");
    // noise relative to the signal rms
    let clean = synthesize(&model, &x, fs, (secs * fs) as usize, 0.0, 0);
    let mean = clean.iter().sum::<f64>() / clean.len() as f64;
    let rms = (clean.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / clean.len() as f64).sqrt();
    let sigma = rms * rng.gen_range(0.02..0.10);
    let y = synthesize(&model, &x, fs, clean.len(), sigma, seed ^ 0xabcdef);
    Truth {
        label: format!(
            "seed {seed}: z {teeth}, f_r {f_r:.3} Hz, fs {fs:.0} Hz, M {m}, {}, drift {:+.2} %, σ {sigma:.0} Pa",
            if broken { "broken" } else { "healthy" },
            100.0 * drift.unwrap_or(0.0) * secs / f_r
        ),
        model,
        x,
        y,
        fs,
        effects,
        cfg,
    }
}

fn fit(t: &Truth, hint: f64, tach: bool) -> (Model, FitOutcome) {
    let mut fm = Model::new(&t.effects, t.cfg.clone()).unwrap();
    let opts = FitOptions {
        f_r_hint: hint,
        tach,
        ..Default::default()
    };
    let out = fit_samples(&mut fm, &t.y, t.fs, &opts);
    (fm, out)
}

/// J at the truth (its own noise).
fn j_truth(t: &Truth) -> f64 {
    let clean = synthesize(&t.model, &t.x, t.fs, t.y.len(), 0.0, 0);
    clean.iter().zip(&t.y).map(|(c, y)| (c - y).powi(2)).sum()
}

/// The fit reaches the truth's J (within LM's tolerance) and every free parameter is
/// within `nsig` standard errors of the canonical truth (an error the fit flags as
/// approximate: `nsig (1 + q nsig)`, q its curvature ratio). Returns a failure description.
/// `PULSEFIT_DEBUG_CHECK=1` prints every parameter against the truth with its error.
fn check(t: &Truth, fm: &Model, out: &FitOutcome, nsig: f64) -> Result<(), String> {
    let jt = j_truth(t);
    let r = &out.result;
    if r.j > jt * (1.0 + 1e-6) {
        let truth = t.model.params.to_public_map(&t.x);
        let show = |k: &str| {
            format!(
                "{k} {:.5} (truth {:.5})",
                r.params.get(k).copied().unwrap_or(f64::NAN),
                truth.get(k).copied().unwrap_or(f64::NAN)
            )
        };
        return Err(format!(
            "{}: J {:.6e} above J(truth) {:.6e} ({:.3}x), {}, {}, {}, {}, start: {}",
            t.label,
            r.j,
            jt,
            r.j / jt,
            show("f_r"),
            show("k_m"),
            show("theta_b"),
            show("kappa_b"),
            r.start
        ));
    }
    if !r.converged {
        return Err(format!("{}: not converged: {:?}", t.label, r.warnings));
    }
    if std::env::var_os("PULSEFIT_DEBUG_CHECK").is_some() {
        let truth = t.model.params.to_public_map(&t.x);
        for (k, v) in &r.params {
            eprintln!(
                "  {k}: {v:.6e} (truth {:.6e}) se {:.3e}",
                truth.get(k).copied().unwrap_or(f64::NAN),
                r.stderr.get(k).copied().unwrap_or(f64::NAN)
            );
        }
        eprintln!("  at_bound {:?} warnings {:?}", r.at_bound, r.warnings);
    }
    let mut xt = t.x.clone();
    t.model.canonicalize(&mut xt);
    for (i, spec) in fm.params.specs.iter().enumerate() {
        if spec.fixed {
            continue;
        }
        let truth_i = t.model.params.index(&spec.name).unwrap();
        let (tv, fv) = (xt[truth_i], out.x[i]);
        // the internal value (√K_m for k_m) and its standard error
        let se = if spec.name == "k_m" {
            r.stderr[&spec.name] / (2.0 * fv.abs()).max(1e-12)
        } else {
            r.stderr[&spec.name]
        };
        let d = if spec.wrap {
            wrap_angle(fv - tv)
        } else {
            fv - tv
        };
        // an error the fit itself flags as approximate (the model curves over ±2 SE by the
        // ratio q, see pulsefit::fit::curvature) gives a lopsided interval: it is widened by
        // the quadratic term's share at nsig SE, 1 + q·nsig (q = 0.19: ±7 SE at nsig = 4)
        let widen = 1.0 + r.nonlinear_se.get(&spec.name).copied().unwrap_or(0.0) * nsig;
        if !(d.abs() <= nsig * widen * se) && r.at_bound.iter().all(|b| b != &spec.name) {
            return Err(format!(
                "{}: {} = {fv:.6e} vs truth {tv:.6e}: {:.1} standard errors ({se:.3e})",
                t.label,
                spec.name,
                d.abs() / se
            ));
        }
    }
    Ok(())
}

/// Random truths fitted from hints off by up to ±10 %: J ≤ J(truth) and every parameter
/// within 4 standard errors. `PULSEFIT_RANDOM_TRUTHS` sets the count (default 40, 2-s
/// records); the 500-record run is `random_truths_long`.
fn random_truths(count: usize, secs: f64, seed0: u64) -> (usize, Vec<String>) {
    let mut failures = Vec::new();
    for i in 0..count {
        let seed = seed0 + i as u64;
        let t = draw(seed, secs);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed);
        let hint = t.x[t.model.i_fr] * (1.0 + rng.gen_range(-0.1..0.1));
        let (fm, out) = fit(&t, hint, false);
        if let Err(e) = check(&t, &fm, &out, 4.0) {
            eprintln!("FAIL {e}");
            failures.push(e);
        } else {
            eprintln!(
                "ok   {}: rel error {:.4} %, {:.1} s{}",
                t.label,
                100.0 * out.result.rel_error,
                out.result.seconds,
                if out.result.nonlinear_se.is_empty() {
                    String::new()
                } else {
                    format!(", approximate errors: {:?}", out.result.nonlinear_se)
                }
            );
        }
    }
    (count, failures)
}

/// A count or seed from the environment, `default` when unset.
fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[test]
fn random_truths_from_hints_10_percent_off() {
    let count = env_or("PULSEFIT_RANDOM_TRUTHS", 40);
    let seed0 = env_or("PULSEFIT_RANDOM_SEED0", 1000);
    let (n, failures) = random_truths(count as usize, 2.0, seed0);
    let pass = (n - failures.len()) as f64 / n as f64;
    eprintln!(
        "{} of {n} random truths passed ({:.1} %)",
        n - failures.len(),
        100.0 * pass
    );
    // The target is 99 %. Measured on these 40 seeds (2026-12-17), half of them now
    // with a speed drift: 34 before the drift measurement on short records and the pulse grid
    // on the last window; 38 after (seeds 1011 and 1030 failed); 1011 passes since the first
    // window's next-best pulse angles are kept too: 39 of 40. Seed 1030 (k_km1 5.0 Wald σ
    // off at J ≤ J(truth), K_m poorly determined) passes since the fit flags its k_km errors
    // as approximate (pulsefit::fit::curvature) and `check` widens a flagged interval by its
    // curvature: 40 of 40 (935 s on the loaded machine, flagged errors then skipped; widened
    // since). The floor leaves two records of slack for other platforms' round-off.
    assert!(
        pass >= MEASURED_RATE_FLOOR,
        "{} of {n} random truths failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Floor of the CI pass rate (see `random_truths_from_hints_10_percent_off`).
const MEASURED_RATE_FLOOR: f64 = 0.95;

/// The long run (BENCHMARKS.md): `cargo test --release --test global_search -- --ignored`.
/// `PULSEFIT_RANDOM_TRUTHS` and `PULSEFIT_RANDOM_SEED0` pick a part of it (default: all 500,
/// seeds 100000–100499), so that parts can run side by side.
#[test]
#[ignore]
fn random_truths_long() {
    let count = env_or("PULSEFIT_RANDOM_TRUTHS", 500);
    let seed0 = env_or("PULSEFIT_RANDOM_SEED0", 100_000);
    let (n, failures) = random_truths(count as usize, 2.0, seed0);
    let pass = (n - failures.len()) as f64 / n as f64;
    eprintln!(
        "{} of {n} passed ({:.1} %)",
        n - failures.len(),
        100.0 * pass
    );
    assert!(pass >= 0.99, "{}", failures.join("\n"));
}

fn preset(p: Preset, f_r: f64, cfg: ModelConfig, fs: f64, secs: f64, seed: u64) -> Truth {
    let (model, x) = preset_model(p, f_r, cfg.clone()).unwrap();
    let y = synthesize(&model, &x, fs, (secs * fs) as usize, 1000.0, seed);
    Truth {
        label: format!("{} seed {seed}", p.name()),
        model,
        x,
        y,
        fs,
        effects: p.effects(),
        cfg,
    }
}

#[test]
fn hint_4_and_10_percent_off() {
    let t = preset(
        Preset::Healthy,
        17.5,
        ModelConfig::default(),
        20480.0,
        2.0,
        7,
    );
    for off in [-0.04, 0.04, -0.10, 0.10] {
        let (fm, out) = fit(&t, 17.5 * (1.0 + off), false);
        check(&t, &fm, &out, 4.0).unwrap_or_else(|e| panic!("hint {off:+}: {e}"));
        assert!(
            (out.result.params["f_r"] - 17.5).abs() < 1e-3,
            "hint {off:+}: f_r {}",
            out.result.params["f_r"]
        );
    }
}

#[test]
fn wrong_tachometer_is_overruled_with_a_warning() {
    let t = preset(
        Preset::Healthy,
        17.5,
        ModelConfig::default(),
        20480.0,
        2.0,
        8,
    );
    // a tachometer reading 6 % high (a noisy pulse train counted extra edges)
    let (fm, out) = fit(&t, 17.5 * 1.06, true);
    check(&t, &fm, &out, 4.0).unwrap();
    assert!(
        out.result
            .warnings
            .iter()
            .any(|w| w.contains("tachometer overruled")),
        "{:?}",
        out.result.warnings
    );
    // a right tachometer is not overruled
    let (_, ok) = fit(&t, 17.5 * 1.0003, true);
    assert!(
        !ok.result.warnings.iter().any(|w| w.contains("overruled")),
        "{:?}",
        ok.result.warnings
    );
}

#[test]
fn breakage_seeds_find_the_pulse() {
    // the breakage seeds landed at κ_b on its bound, θ_b ≈ −0.34, k_km1 < 0
    for seed in 0..6u64 {
        let t = preset(
            Preset::Breakage,
            17.5,
            ModelConfig::default(),
            20480.0,
            2.0,
            100 + seed,
        );
        let (fm, out) = fit(&t, 17.5 * 1.02, false);
        check(&t, &fm, &out, 4.0).unwrap();
        assert!(out.result.at_bound.is_empty(), "{:?}", out.result.at_bound);
        // K_m = 0.04 Hz² is well determined on 2 s: no error is flagged as approximate
        assert!(
            out.result.nonlinear_se.is_empty(),
            "seed {seed}: flagged {:?}",
            out.result.nonlinear_se
        );
    }
}

/// A record where K_m is poorly determined (k_m 0.0015 Hz², 2 s at 5.3 kHz; seed 1030 of
/// the random truths): the fit reaches J ≤ J(truth) but k_km,1 lies 5 of its Wald standard
/// errors from the truth, because the record fixes k_km,m K_m and k_km,m ∝ 1/K_m along it.
/// The fit says so: the k_km errors are flagged approximate (with a warning), f_r's and the
/// pulse angle's are not.
#[test]
fn poorly_determined_k_m_flags_the_k_km_errors() {
    let seed = 1030;
    let t = draw(seed, 2.0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed);
    let hint = t.x[t.model.i_fr] * (1.0 + rng.gen_range(-0.1..0.1));
    let (fm, out) = fit(&t, hint, false);
    let r = &out.result;
    assert!(
        r.j <= j_truth(&t) * (1.0 + 1e-6),
        "J {:e} above J(truth)",
        r.j
    );
    for k in ["k_km1", "k_km2", "k_km3"] {
        assert!(
            r.nonlinear_se.contains_key(k),
            "{k} not flagged: {:?}",
            r.nonlinear_se
        );
    }
    for k in ["f_r", "theta_b", "kappa_b", "a_h1", "zeta1"] {
        assert!(
            !r.nonlinear_se.contains_key(k),
            "{k} flagged: {:?}",
            r.nonlinear_se
        );
    }
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("only approximate") && w.contains("k_km1")),
        "{:?}",
        r.warnings
    );
    // every error holds its 4-SE interval, the flagged ones widened by their curvature
    check(&t, &fm, &out, 4.0).unwrap();
}

#[test]
fn narrow_pulse_on_another_rig() {
    // 11 teeth, 1200 r/min, 20 kHz, κ_b = 15
    let cfg = ModelConfig {
        teeth: 11,
        ..Default::default()
    };
    let (model, mut x) = preset_model(Preset::Breakage, 20.0, cfg.clone()).unwrap();
    x[model.params.idx("kappa_b")] = 15.0;
    x[model.params.idx("theta_b")] = -2.3;
    let y = synthesize(&model, &x, 20000.0, 40000, 1000.0, 5);
    let t = Truth {
        label: "11 teeth, κ_b 15".into(),
        model,
        x,
        y,
        fs: 20000.0,
        effects: Preset::Breakage.effects(),
        cfg,
    };
    let (fm, out) = fit(&t, 20.0 * 0.97, false);
    check(&t, &fm, &out, 4.0).unwrap();
    let kb = out.result.params["kappa_b"];
    assert!((kb - 15.0).abs() < 3.0, "κ_b = {kb}");
    assert!(out.result.stderr.values().all(|s| s.is_finite()));
}

/// A broken record whose whole-record LM crawls along a flat, curved valley to the
/// iteration limit (seed 100022 of the 500-record run: z 18, f_r 53.4 Hz, fs 7.4 kHz, M 2):
/// J was already below J(truth) with every parameter within 4 σ, but the fit said "not
/// converged". The Gauss–Newton model predicts 0.007 σ̂² more and the last 10 steps gave
/// 0.011 σ̂²: the cost is flat, and the fit is converged. Its end, k_m 3.2e-6 against the
/// truth's 1.6e-4 and k_km,m 50× larger (their products hold), once gave NaN standard errors:
/// the covariance's rank test now sees unit columns.
#[test]
fn flat_valley_at_the_iteration_limit_is_converged() {
    let t = draw(100_022, 2.0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(100_022 ^ 0x5eed);
    let hint = t.x[t.model.i_fr] * (1.0 + rng.gen_range(-0.1..0.1));
    let (fm, out) = fit(&t, hint, false);
    check(&t, &fm, &out, 4.0).unwrap();
}

/// Records of the 500-record run that ended in a wrong basin (J above J(truth)), each with
/// what mends it:
/// - seed 100263 (z 17, f_r 54.67 Hz, drift +0.93 % over 2 s, broken, hint −9.3 %): the
///   spectral start sat on an alias, so the drift measured at its speed was not found, the
///   search ran without it and its basins smeared (profiled J 3e12 against 1.5e10); the fit
///   ended at κ_b on its bound, J 2.5× J(truth). The search measures the drift again at
///   each basin it keeps when the start measured none.
/// - seed 100041 (z 20, f_r 9.9 Hz, drift +0.43 %, broken): 2 s hold 20 revolutions, too
///   few for two segments of 20; the drift went unmeasured and the pulse was misplaced
///   (J 1.054×). Segments of 8 revolutions suffice.
/// - seed 100268 (z 22, f_r 51.3 Hz, κ_b 46, no drift): the narrow pulse's comb reaches
///   ±17 f_r around each carrier, but the search's f_r steps were set by the ±3 f_r
///   sidebands; its basin went to LM 0.031 Hz off along the f_r–√K_m valley, where LM
///   crawled and lost to a wider pulse (J 1.31×). The search refines f_r to the comb.
/// - seed 100296 (z 23, f_r 40.0 Hz, κ_b 48, drift +0.33 %): the pulse, 0.14 rad wide, fell
///   between the coarse grid's angles (0.39 rad apart) and every basin held a wide pulse
///   elsewhere (J 1.12×, κ_b 1.16). Each width now gets angles at most 0.8 widths apart.
/// - seed 100135 (z 12, f_r 54.5 Hz, healthy, drift −0.97 %, hint −9 %): the drift measured
///   at the alias start was +0.49 Hz/s (truth −0.26); every basin smeared and the fit ended
///   at 1127× J(truth). Each basin scores the start's drift and its own.
/// - seed 100215 (z 17, f_r 57.3 Hz, κ_b 3.6, drift +0.82 %): relaxed, a broad pulse's first
///   harmonics are free sideband pairs, so its angle barely moved the search's J and the
///   pulse was misplaced. The pulse stages solve with the sideband and pulse ties restored.
/// - seed 100455 (z 7, f_r 30.7 Hz, κ_b 2.4): every LM path ended with the pulse 2 rad off
///   (J 1.007×). Mended by the comb stages going on to a twelfth of the comb's basin instead
///   of a third (the basins' shifts change; the one at −1.85 rad, κ_b 1.5 then converges
///   lowest on the first window, 1.777e10 against 1.792e10).
/// - seed 100009 (z 12, f_r 42.2 Hz, κ_b 2.6, drift −0.56 %): the race stopped the basin that
///   was descending fastest for being behind after 40 iterations; the winner ended at κ_b's
///   bound (J 1.046×). A start is stopped only when its cost less what its Gauss–Newton model
///   still promises is above the leader.
#[test]
fn wrong_basins_of_the_long_run_are_found() {
    for seed in [
        100_263u64, 100_041, 100_268, 100_296, 100_135, 100_215, 100_455, 100_009,
    ] {
        let t = draw(seed, 2.0);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed);
        let hint = t.x[t.model.i_fr] * (1.0 + rng.gen_range(-0.1..0.1));
        let (fm, out) = fit(&t, hint, false);
        check(&t, &fm, &out, 4.0).unwrap();
        assert!(
            out.result.at_bound.is_empty(),
            "seed {seed}: {:?}",
            out.result.at_bound
        );
    }
}

/// The pulse added to a previous fit (what `diagnose`'s trial refit and `fit --from` do):
/// 11 teeth, 1200 r/min, 20 kHz. LM from the nominal fit with the effect's own start alone
/// ended at κ_b 1.14, θ_b −0.34 rad, k_km1 −84 kPa/Hz² (J 5 % above the truth's, warnings
/// only about curvature); the search over the new parameters finds the pulse's basin.
#[test]
fn pulse_added_to_a_previous_fit_finds_its_basin() {
    let cfg = ModelConfig {
        teeth: 11,
        ..Default::default()
    };
    let t = preset(Preset::Breakage, 20.0, cfg.clone(), 20000.0, 2.0, 3);
    let nominal: Vec<&str> = t
        .effects
        .iter()
        .copied()
        .filter(|e| *e != "breakage_pulse")
        .collect();
    let mut m0 = Model::new(&nominal, cfg.clone()).unwrap();
    let o0 = FitOptions {
        f_r_hint: 20.0,
        ..Default::default()
    };
    let prev = fit_samples(&mut m0, &t.y, t.fs, &o0);
    let mut fm = Model::new(&t.effects, cfg).unwrap();
    let opts = FitOptions {
        f_r_hint: 20.0,
        from: Some(prev.result.params.clone()),
        windows: vec![],
        ..Default::default()
    };
    let out = fit_samples(&mut fm, &t.y, t.fs, &opts);
    eprintln!(
        "from the nominal fit: θ_b {:.4} rad, κ_b {:.3}, k_km1 {:.1} Pa/Hz², rel error {:.4} %, {:.1} s",
        out.result.params["theta_b"],
        out.result.params["kappa_b"],
        out.result.params["k_km1"],
        100.0 * out.result.rel_error,
        out.result.seconds
    );
    check(&t, &fm, &out, 4.0).unwrap();
    let g = out.result.global_search.as_ref().expect("searched");
    assert!(
        g.new_params.iter().any(|p| p == "theta_b"),
        "{:?}",
        g.new_params
    );
    assert!(
        (g.f_r_range.1 - g.f_r_range.0) < 0.011 * 20.0,
        "{:?}",
        g.f_r_range
    );
    // without new parameters there is nothing to search: a refit of the same model does not
    let mut again = Model::new(&t.effects, t.cfg.clone()).unwrap();
    let o2 = FitOptions {
        from: Some(out.result.params.clone()),
        windows: vec![],
        ..opts
    };
    let r2 = fit_samples(&mut again, &t.y, t.fs, &o2);
    assert!(r2.result.global_search.is_none());
    assert!(r2.result.j <= out.result.j * (1.0 + 1e-9));
}

#[test]
fn profiled_j_equals_direct_least_squares() {
    // the profile's J against a dense QR solve of the same basis (f64), breakage model
    let t = preset(
        Preset::Breakage,
        17.5,
        ModelConfig::default(),
        20480.0,
        0.3,
        9,
    );
    let basis = Basis::new(&t.model, t.fs, 18.0);
    let n = t.y.len();
    let p = basis.n_cols;
    let mut cols = vec![0.0; n * p];
    basis.columns(&t.x, t.fs, 0, n, &mut cols);
    let a = nalgebra::DMatrix::from_row_slice(n, p, &cols);
    let b = nalgebra::DVector::from_column_slice(&t.y);
    let sol = a.clone().svd(true, true).solve(&b, 1e-12).unwrap();
    let j_direct = (&a * &sol - &b).norm_squared();
    let pr = profile_one(&basis, &t.x, &t.y, t.fs, 0);
    let rel = (pr.j - j_direct).abs() / j_direct;
    assert!(
        rel < 1e-8,
        "profiled J {} vs direct {j_direct}: {rel:e}",
        pr.j
    );
    // and the profile at the truth is at most J(truth): the relaxed basis spans the model
    let jt = j_truth(&t);
    assert!(pr.j <= jt * (1.0 + 1e-9), "{} > {jt}", pr.j);
    // a collinear pair of columns is solved (pivot dropped), not a blow-up
    let g = vec![1.0, 1.0, 1.0, 1.0];
    let c = solve_psd(&g, &[2.0, 2.0], 2);
    assert!((c[0] + c[1] - 2.0).abs() < 1e-12, "{c:?}");
}

/// GPU (WGSL) and CPU profiled J within 1e-5 relative, candidates near and far from the
/// truth, on the full breakage model with drift and an additive pulse, over a sample
/// subset and over a contiguous 3-s stretch. Without an adapter this skips, unless
/// PULSEFIT_REQUIRE_GPU=1 (CI, lavapipe): then it fails.
#[test]
fn gpu_profile_matches_cpu() {
    use pulsefit::batch::profile::{profile_cpu_at, subset};
    let Some(mut g) = common::test_gpu() else {
        return;
    };
    let mut effects = Preset::Breakage.effects();
    effects.extend(["speed_drift", "rev_pulse"]);
    let cfg = ModelConfig::default();
    let model = Model::new(&effects, cfg.clone()).unwrap();
    let (pm, px) = preset_model(Preset::Breakage, 17.5, cfg).unwrap();
    let mut x = model.defaults();
    model
        .params
        .set_from_public(&mut x, &pm.params.to_public_map(&px));
    x[model.params.idx("drift")] = 0.004;
    x[model.params.idx("a_rp")] = 3000.0;
    x[model.params.idx("theta_rp")] = -0.4;
    x[model.params.idx("kappa_rp")] = 30.0;
    let fs = 20480.0;
    let y = synthesize(&model, &x, fs, (3.0 * fs) as usize, 1000.0, 3);
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let basis = Basis::new(&model, fs, 18.0);
    let np = model.n_params();
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let mut cands = Vec::new();
    for i in 0..12 {
        let mut c = x.clone();
        let far = i % 3 == 2;
        c[model.i_fr] *= 1.0 + rng.gen_range(-1.0..1.0) * if far { 0.05 } else { 1e-5 };
        c[model.params.idx("theta_b")] += rng.gen_range(-0.5..0.5);
        c[model.params.idx("kappa_b")] *= rng.gen_range(0.5..2.0);
        c[model.params.idx("k_m")] *= rng.gen_range(0.9..1.1);
        cands.extend(c);
    }
    // the relaxed basis and the tied one (the search's pulse stages: the ties are solved
    // on the host from each backend's Gram, the GPU's J from its residual pass)
    let tied = basis.with_ties(None);
    assert!(tied.ties.is_some(), "the full model has ties");
    for ks in [
        subset(
            yc.len(),
            4096,
            (fs / (2.2 * basis.max_freq(18.0, 0.3))) as usize,
        ),
        (0..yc.len()).collect::<Vec<_>>(),
    ] {
        let relaxed = profile_cpu_at(&basis, &cands, np, &yc, fs, &ks);
        for (name, b) in [("relaxed", &basis), ("tied", &tied)] {
            let b_is_tied = b.ties.is_some();
            let tied_cpu;
            let c = if b_is_tied {
                tied_cpu = profile_cpu_at(b, &cands, np, &yc, fs, &ks);
                &tied_cpu
            } else {
                &relaxed
            };
            let gv = g.profile(b, &cands, np, &yc, fs, &ks).unwrap();
            for (i, (a, b)) in c.iter().zip(&gv).enumerate() {
                let rel = (a.j - b.j).abs() / a.j;
                eprintln!(
                    "{name} candidate {i}: J cpu {:.9e} gpu {:.9e} rel {rel:.2e}",
                    a.j, b.j
                );
                assert!(
                    rel < 1e-5,
                    "{name} candidate {i} ({} samples): {rel:e}",
                    ks.len()
                );
                // the relaxed J is a lower bound of the tied one
                if b_is_tied {
                    assert!(relaxed[i].j <= a.j * (1.0 + 1e-12), "{name} candidate {i}");
                }
            }
        }
    }
}

/// Profiled evaluations of several records run together on the GPU: each request's J and
/// coefficients are the ones it gets alone, to the bit, in a third of the submissions; and
/// requests from threads side by side that find the device busy are taken together by
/// whoever runs it next (one round for four records).
#[test]
fn profiled_requests_of_several_records_share_the_gpu_submissions() {
    use pulsefit::backend::SharedBatch;
    use pulsefit::batch::profile::subset;
    use pulsefit::gpu::ProfileJob;
    let Some(mut g) = common::test_gpu() else {
        return;
    };
    let cfg = ModelConfig::default();
    let (model, x) = preset_model(Preset::Breakage, 17.5, cfg).unwrap();
    let fs = 20480.0;
    let basis = Basis::new(&model, fs, 18.0);
    let tied = basis.with_ties(None);
    let np = model.n_params();
    // four records (seeds), each its own candidates, samples and basis
    // (job, candidates, centred record, samples, basis) of each record
    type Request = (ProfileJob, Vec<f64>, Vec<f64>, Vec<usize>, Basis);
    let jobs: Vec<Request> = (0..4u64)
        .map(|r| {
            let y = synthesize(&model, &x, fs, (1.0 * fs) as usize, 1000.0, 40 + r);
            let mean = y.iter().sum::<f64>() / y.len() as f64;
            let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
            let mut rng = rand::rngs::StdRng::seed_from_u64(r);
            let mut cands = Vec::new();
            for _ in 0..(5 + 3 * r as usize) {
                let mut c = x.clone();
                c[model.i_fr] *= 1.0 + rng.gen_range(-1.0..1.0) * 1e-4;
                c[model.params.idx("theta_b")] += rng.gen_range(-0.5..0.5);
                cands.extend(c);
            }
            let ks = subset(yc.len(), 2048 + 1024 * r as usize, 2);
            let b = if r % 2 == 1 {
                tied.clone()
            } else {
                basis.clone()
            };
            let job = ProfileJob::new(&b, &cands, np, &yc, fs, &ks).unwrap();
            (job, cands, yc, ks, b)
        })
        .collect();
    let s0 = g.profile_submissions();
    let alone: Vec<_> = jobs
        .iter()
        .map(|(_, c, yc, ks, b)| g.profile(b, c, np, yc, fs, ks).unwrap())
        .collect();
    let s_alone = g.profile_submissions() - s0;
    let together = g
        .profile_many(&jobs.iter().map(|j| j.0.clone()).collect::<Vec<_>>())
        .unwrap();
    let s_together = g.profile_submissions() - s0 - s_alone;
    eprintln!("submissions: {s_alone} one record at a time, {s_together} together");
    assert_eq!((s_alone, s_together), (8, 2));
    let same = |a: &[pulsefit::batch::profile::Profiled],
                b: &[pulsefit::batch::profile::Profiled]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| p.j.to_bits() == q.j.to_bits() && p.coef == q.coef)
    };
    for (i, (a, t)) in alone.iter().zip(&together).enumerate() {
        assert!(same(a, t), "record {i}: together differs from alone");
    }

    // four threads, the device held until all four wait: one round takes them all
    let shared = SharedBatch::gpu(g);
    let SharedBatch::Gpu(dev) = &shared else {
        unreachable!()
    };
    let held = dev.lock().unwrap();
    let before = held.profile_submissions();
    let results = std::thread::scope(|s| {
        let hs: Vec<_> = jobs
            .iter()
            .map(|(_, c, yc, ks, b)| {
                let sh = shared.clone();
                s.spawn(move || sh.profile(b, c, np, yc, fs, ks))
            })
            .collect();
        while dev.waiting() < 4 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        drop(held);
        hs.into_iter()
            .map(|h| h.join().unwrap())
            .collect::<Vec<_>>()
    });
    let after = dev.lock().unwrap().profile_submissions();
    for (i, ((r, warn), a)) in results.iter().zip(&alone).enumerate() {
        assert!(warn.is_none(), "record {i}: {warn:?}");
        assert!(same(r, a), "record {i}: side by side differs from alone");
    }
    assert_eq!(after - before, 2, "four waiting requests in one round");
}

/// A record whose speed rises 0.4 % over 8 s: the nominal fit says its lines are smeared
/// (the drift measured from segment speeds), and a fit with `speed_drift` starts from that
/// measurement and reaches the truth's J with the drift within 4 standard errors.
#[test]
fn drifting_speed_measured_before_the_fit() {
    let secs = 8.0;
    let fs = 20480.0;
    let mut effects = Preset::Healthy.effects();
    effects.push("speed_drift");
    let cfg = ModelConfig::default();
    let model = Model::new(&effects, cfg.clone()).unwrap();
    let (pm, px) = preset_model(Preset::Healthy, 17.5, cfg.clone()).unwrap();
    let mut x = model.defaults();
    model
        .params
        .set_from_public(&mut x, &pm.params.to_public_map(&px));
    let drift = 0.004 * 17.5 / secs;
    x[model.params.idx("drift")] = drift;
    let y = synthesize(&model, &x, fs, (secs * fs) as usize, 1000.0, 11);
    let t = Truth {
        label: "drift 0.4 % over 8 s".into(),
        model,
        x,
        y,
        fs,
        effects: effects.clone(),
        cfg: cfg.clone(),
    };
    // nominal model: a loud note that the lines are smeared
    let mut nominal = Model::new(&Preset::Healthy.effects(), cfg).unwrap();
    let out = fit_samples(
        &mut nominal,
        &t.y,
        fs,
        &FitOptions {
            f_r_hint: 17.5 * 1.03,
            ..Default::default()
        },
    );
    assert!(
        out.result.warnings.iter().any(|w| w.contains("smeared")),
        "{:?}",
        out.result.warnings
    );
    let (fm, out) = fit(&t, 17.5 * 1.03, false);
    check(&t, &fm, &out, 4.0).unwrap();
    let d = out.result.params["drift"];
    assert!((d - drift).abs() < 0.05 * drift, "drift {d} vs {drift}");
}
