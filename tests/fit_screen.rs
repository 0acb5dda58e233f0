//! The batch screen of the fit (src/fit/screen.rs): it settles a start the spectrum and a
//! tachometer disagree on by J instead of a fixed rule, it gives the same fit on the GPU
//! as on the CPU, and it does not worsen a fit whose start is already in the basin.

mod common;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use common::test_gpu;
use pulsefit::backend::SharedBatch;
use pulsefit::fit::driver::{fit_samples, FitOptions, FitOutcome};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

const F_R: f64 = 17.5;

fn record(preset: Preset, secs: f64, seed: u64) -> (Vec<f64>, BTreeMap<String, f64>) {
    let (model, mut x) = preset_model(preset, F_R, ModelConfig::default()).unwrap();
    let y = synthesize(
        &model,
        &x,
        RIG_FS,
        (secs * RIG_FS) as usize,
        RIG_NOISE_PA,
        seed,
    );
    model.canonicalize(&mut x);
    (y, model.params.to_public_map(&x))
}

fn fit(
    preset: Preset,
    y: &[f64],
    hint: f64,
    tach: bool,
    screen: Option<SharedBatch>,
) -> FitOutcome {
    let mut m = Model::new(&preset.effects(), ModelConfig::default()).unwrap();
    // the screen on its own: the global search (tests/global_search.rs) would find the
    // basin before it
    let opts = FitOptions {
        f_r_hint: hint,
        tach,
        screen,
        global: false,
        ..Default::default()
    };
    fit_samples(&mut m, y, RIG_FS, &opts)
}

fn show(what: &str, o: &FitOutcome, truth: &BTreeMap<String, f64>) {
    eprintln!(
        "{what}: f_r error {:.2e} Hz, rel error {:.4e}, {} candidates screened, {} moves, {:.1} s, start: {}",
        o.result.params["f_r"] - truth["f_r"],
        o.result.rel_error,
        o.result.screened,
        o.result.screen_moves,
        o.result.seconds,
        o.result.start
    );
}

/// A tachometer 0.3 Hz off (1.7 %: beyond the 1e-3 the start accepts a spectral
/// refinement within). Without the screen the fit starts at the tachometer's speed and ends
/// far from the truth; with it, J on the first window prefers the spectrum's start and the
/// fit reaches the noise floor of a fit started right.
#[test]
fn screen_settles_tachometer_against_spectrum() {
    let (y, truth) = record(Preset::Healthy, 4.0, 1);
    let right = fit(Preset::Healthy, &y, F_R, true, None);
    show("tachometer right, no screen", &right, &truth);
    let off = F_R + 0.3;
    let plain = fit(Preset::Healthy, &y, off, true, None);
    show("tachometer 0.3 Hz off, no screen", &plain, &truth);
    let screened = fit(Preset::Healthy, &y, off, true, Some(SharedBatch::Cpu));
    show("tachometer 0.3 Hz off, screen", &screened, &truth);
    let floor = right.result.rel_error;
    assert!(
        plain.result.rel_error > 5.0 * floor,
        "the bad start should fail without the screen (else this test shows nothing): {:e}",
        plain.result.rel_error
    );
    assert!((screened.result.params["f_r"] - truth["f_r"]).abs() < 1e-4);
    assert!(
        screened.result.rel_error < floor * (1.0 + 1e-6),
        "screened {:e} vs floor {floor:e}",
        screened.result.rel_error
    );
    assert!(screened.result.screen_moves >= 1);
    assert!(
        screened.result.start.starts_with("spectrum"),
        "{}",
        screened.result.start
    );
}

/// Where the start is right the screen keeps the fit. (Per window LM from the current point
/// always runs, so the screen cannot raise that window's J; over the windows the choices are
/// greedy, so a lower final J is expected here, not guaranteed in general.)
#[test]
fn screen_keeps_a_good_fit() {
    let (y, truth) = record(Preset::Breakage, 4.0, 2);
    let plain = fit(Preset::Breakage, &y, F_R, false, None);
    show("breakage, no screen", &plain, &truth);
    let screened = fit(Preset::Breakage, &y, F_R, false, Some(SharedBatch::Cpu));
    show("breakage, screen", &screened, &truth);
    assert!(
        screened.result.screened > 500,
        "{}",
        screened.result.screened
    );
    assert!(screened.result.rel_error <= plain.result.rel_error * (1.0 + 1e-6));
    // 4 s of record: the 30-s tolerance 1e-4 Hz scaled by T^-3/2 would be 2e-3
    assert!((screened.result.params["f_r"] - truth["f_r"]).abs() < 3e-4);
    let km = screened.result.params["k_m"];
    assert!(
        (km - truth["k_m"]).abs() < 0.02 * truth["k_m"],
        "k_m {km} vs {}",
        truth["k_m"]
    );
    assert_eq!(
        screened.result.backend, "cpu",
        "{}",
        screened.result.backend_detail
    );
    assert!(
        screened.result.backend_detail.starts_with("cpu ("),
        "{}",
        screened.result.backend_detail
    );
}

/// The same fit with the screen on the GPU (lavapipe in CI) and on the CPU: the screens
/// rank the same candidates (J agree to 1e-5), so the fits agree.
#[test]
fn screen_on_gpu_matches_cpu() {
    let Some(g) = test_gpu() else { return };
    let (y, truth) = record(Preset::Breakage, 4.0, 3);
    let gpu = SharedBatch::gpu(g);
    let c = fit(
        Preset::Breakage,
        &y,
        F_R + 0.3,
        true,
        Some(SharedBatch::Cpu),
    );
    show("cpu screen", &c, &truth);
    let g = fit(Preset::Breakage, &y, F_R + 0.3, true, Some(gpu));
    show("gpu screen", &g, &truth);
    // the short kind says the GPU ran the screen to the end (a fallback reads `cpu`)
    assert_eq!(g.result.backend, "gpu", "{}", g.result.backend_detail);
    assert!(
        g.result.backend_detail.starts_with("gpu")
            && !g.result.backend_detail.contains("fell back"),
        "{}",
        g.result.backend_detail
    );
    assert_eq!(g.result.screened, c.result.screened);
    assert_eq!(g.result.screen_moves, c.result.screen_moves);
    assert_eq!(g.result.start, c.result.start);
    let rel = (g.result.rel_error - c.result.rel_error).abs() / c.result.rel_error;
    assert!(
        rel < 1e-6,
        "rel error gpu {} cpu {}",
        g.result.rel_error,
        c.result.rel_error
    );
    for (k, &v) in &c.result.params {
        let d = (g.result.params[k] - v).abs();
        let se = c.result.stderr[k];
        assert!(
            d <= 1e-3 * se.max(1e-12) + 1e-9 * v.abs(),
            "{k}: gpu {} cpu {v} (se {se:e})",
            g.result.params[k]
        );
    }
    assert!((c.result.params["f_r"] - truth["f_r"]).abs() < 3e-4);
}

/// The screen's candidates stay inside the bounds, leave held parameters alone and are
/// distinct (no grid point clamped onto another), with and without the angles.
#[test]
fn candidates_respect_bounds_and_held_parameters() {
    use pulsefit::fit::screen::{candidates, Near};
    let (_, x) = preset_model(Preset::Breakage, F_R, ModelConfig::default()).unwrap();
    let mut m = Model::new(&Preset::Breakage.effects(), ModelConfig::default()).unwrap();
    let held = m.params.idx("phi");
    m.params.specs[held].fixed = true;
    for (t, near, min) in [
        (
            0.4,
            Near {
                t_prev: 0.1,
                angles: true,
                se: None,
            },
            200,
        ),
        (
            30.0,
            Near {
                t_prev: 6.4,
                angles: false,
                se: None,
            },
            30,
        ),
    ] {
        let cands = candidates(&m, &x, t, near);
        assert!(cands.len() >= min, "{} candidates", cands.len());
        assert_eq!(cands[0], x, "the first candidate is the current point");
        for c in &cands {
            for (i, s) in m.params.specs.iter().enumerate() {
                assert!(
                    c[i] >= s.lower && c[i] <= s.upper,
                    "{} = {} outside bounds",
                    s.name,
                    c[i]
                );
                if s.fixed {
                    assert_eq!(c[i], x[i], "held {} changed", s.name);
                }
            }
        }
        let mut keys: Vec<Vec<u64>> = cands
            .iter()
            .map(|c| c.iter().map(|v| v.to_bits()).collect())
            .collect();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), cands.len(), "duplicate candidates");
    }
}

/// With a healthy reference (A_mH held, g_d fitted), the spectrum's start that the screen
/// prefers to a wrong tachometer gets its own g_d start: g_d recovered.
#[test]
fn screen_with_reference_recovers_g_d() {
    let (y, truth) = record(Preset::Wear, 4.0, 4);
    let (hm, hx) = preset_model(Preset::Healthy, F_R, ModelConfig::default()).unwrap();
    let reference = hm.params.to_public_map(&hx);
    let mut m = Model::new(&Preset::Wear.effects(), ModelConfig::default()).unwrap();
    let o = fit_samples(
        &mut m,
        &y,
        RIG_FS,
        &FitOptions {
            f_r_hint: F_R + 0.3,
            tach: true,
            reference: Some(reference),
            screen: Some(SharedBatch::Cpu),
            global: false,
            ..Default::default()
        },
    );
    show("wear, tachometer 0.3 Hz off, reference, screen", &o, &truth);
    assert!(o.result.start.starts_with("spectrum"), "{}", o.result.start);
    let g = o.result.params["g_d"];
    assert!(
        (g - truth["g_d"]).abs() < 0.01 * truth["g_d"],
        "g_d {g} vs {}",
        truth["g_d"]
    );
}

/// A frequency axis the previous window's fit pins (5 of its standard errors inside half
/// the new window's lobe) is left out of the screen; errors as wide as the lobe keep the
/// grid, and the angles stay where they are asked for.
#[test]
fn pinned_frequency_axes_are_left_out() {
    use pulsefit::fit::screen::{candidates, Near, FREQ_SE_MARGIN};
    let (m, x) = preset_model(Preset::Breakage, F_R, ModelConfig::default()).unwrap();
    let t = 30.0;
    let near = |se: Option<(f64, f64)>, angles: bool| Near {
        t_prev: 6.4,
        angles,
        se,
    };
    let open = candidates(&m, &x, t, near(None, false)).len();
    assert!(open >= 30, "{open} candidates without errors");
    // half the lobe of f_r (rotational orders ≤ nl) and of f_z (mesh orders ≤ M)
    let half_r = 1.0 / (2.0 * m.config.nl as f64 * t);
    let half_z = 1.0 / (2.0 * m.config.m as f64 * t);
    let pinned = (0.9 * half_r / FREQ_SE_MARGIN, 0.9 * half_z / FREQ_SE_MARGIN);
    assert_eq!(candidates(&m, &x, t, near(Some(pinned), false)).len(), 1);
    // one axis loose: the grid stays
    let loose = (1.1 * half_r / FREQ_SE_MARGIN, pinned.1);
    assert_eq!(candidates(&m, &x, t, near(Some(loose), false)).len(), open);
    // pinned frequencies, angles asked for: only the angles
    let with_angles = candidates(&m, &x, t, near(Some(pinned), true)).len();
    let all = candidates(&m, &x, t, near(None, true)).len();
    assert_eq!(with_angles, all - (open - 1));
}

/// An observer that keeps the trace lines of the levels it asks for.
struct Collect {
    want: bool,
    lines: Mutex<Vec<String>>,
    asked: std::sync::atomic::AtomicUsize,
}

impl pulsefit::observe::Observer for Collect {
    fn tracing(&self, level: pulsefit::observe::Trace) -> bool {
        self.asked
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.want && level == pulsefit::observe::Trace::Fit
    }
    fn trace(&self, _level: pulsefit::observe::Trace, line: &str) {
        self.lines.lock().unwrap().push(line.to_string());
    }
}

/// The fit's stages trace through its observer (the library prints nothing): the global
/// search's basins and every window's LM run reach an observer that wants the fit's trace;
/// one that does not is asked, and gets no line.
#[test]
fn the_fit_traces_through_its_observer() {
    let (y, _) = record(Preset::Healthy, 1.0, 3);
    for want in [true, false] {
        let c = Arc::new(Collect {
            want,
            lines: Mutex::new(Vec::new()),
            asked: Default::default(),
        });
        let mut m = Model::new(&Preset::Healthy.effects(), ModelConfig::default()).unwrap();
        let opts = FitOptions {
            f_r_hint: F_R,
            screen: Some(SharedBatch::Cpu),
            obs: pulsefit::observe::Obs(c.clone()),
            ..Default::default()
        };
        let o = fit_samples(&mut m, &y, RIG_FS, &opts);
        assert!(o.result.rel_error.is_finite());
        let lines = c.lines.lock().unwrap();
        let asked = c.asked.load(std::sync::atomic::Ordering::Relaxed);
        assert!(asked > 0, "the stages ask whether a trace is wanted");
        if want {
            assert!(
                lines
                    .iter()
                    .any(|l| l.contains("search basin 1: profiled J")),
                "{lines:?}"
            );
            assert!(
                lines.iter().any(|l| l.contains("start(s), best")),
                "{lines:?}"
            );
        } else {
            assert!(lines.is_empty(), "{lines:?}");
        }
    }
}

/// Several records fitted side by side (`app::fit_many`) on one GPU: their searches' profiled
/// requests wait for the device together and run together, and each record's fit is the
/// one it gets alone, to the bit. On a pool of two workers for any core count, so that both
/// wait for the device at once (the holder's host solves then need a pool of their own).
#[test]
fn records_side_by_side_on_one_gpu_fit_as_alone() {
    use pulsefit::app::{fit_many, FitRequest, Orders};
    use pulsefit::records::LoadOptions;
    let Some(g) = test_gpu() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<std::path::PathBuf> = (0..4u64)
        .map(|s| {
            let (y, _) = record(Preset::Healthy, 1.0, 70 + s);
            let p = dir.path().join(format!("r{s}.npy"));
            pulsefit::records::write_npy_f64(&p, &y).unwrap();
            p
        })
        .collect();
    let opts = LoadOptions {
        fs: Some(RIG_FS),
        rpm: Some(1050.0),
        teeth: Some(12),
        ..Default::default()
    };
    let mut req = FitRequest::new("rotation,mesh,mesh_am,mesh_fm", &[], Orders::default());
    req.screen = Some(SharedBatch::gpu(g));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let together = pool.install(|| fit_many(&files, &opts, &req, &|_| {}));
    let alone: Vec<_> = files
        .iter()
        .map(|f| fit_many(std::slice::from_ref(f), &opts, &req, &|_| {}).remove(0))
        .collect();
    for ((f, t), (_, a)) in together.iter().zip(&alone) {
        let (t, a) = (t.as_ref().unwrap(), a.as_ref().unwrap());
        eprintln!(
            "{}: rel error {:.4e}, J {:.9e}",
            f.display(),
            t.rel_error,
            t.j
        );
        assert_eq!(
            t.j.to_bits(),
            a.j.to_bits(),
            "{}: side by side vs alone",
            f.display()
        );
        assert_eq!(t.params, a.params, "{}", f.display());
        assert!(t.rel_error < 0.01, "{}: {}", f.display(), t.rel_error);
    }
}
