//! Profile likelihood (src/sensitivity/likelihood.rs `profile_likelihood`): the likelihood-ratio
//! interval differs from the Jacobian's ±SE where it must (a small carrier shift, k_m a
//! fraction of a standard error above its bound 0: ±SE runs below the bound, the LR interval
//! stays above it and is lopsided) and agrees where it should (a well-determined line amplitude, a_h1).

use pulsefit::fit::lm::levenberg_marquardt;
use pulsefit::fit::problem::{lm_options, RecordProblem};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::sensitivity::profile_likelihood;
use pulsefit::synth::{preset_params, synthesize, Preset};

#[test]
fn lr_interval_differs_at_a_bound_and_agrees_for_a_linear_amplitude() {
    // 2.1 s of a 17-tooth rig at 10 Hz, 12 dB, √K_m = 0.017 Hz (issue 27 item 4's record)
    let fs = 20480.0;
    let cfg = ModelConfig {
        teeth: 17,
        ..Default::default()
    };
    let model = Model::new(&Preset::Breakage.effects(), cfg.clone()).unwrap();
    let mut truth = preset_params(Preset::Breakage, 10.0, cfg.nl, cfg.m);
    let k_true = 0.017f64 * 0.017;
    truth.insert("k_m".into(), k_true);
    for m in 1..=cfg.m {
        let k = format!("k_km{m}");
        let v = truth[&k] * 0.04 / k_true;
        truth.insert(k, v);
    }
    let mut xt = model.defaults();
    model.params.set_from_public(&mut xt, &truth);
    let n = (2.1 * fs) as usize;
    let clean = synthesize(&model, &xt, fs, n, 0.0, 0);
    let mean = clean.iter().sum::<f64>() / n as f64;
    let power = clean.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let y = synthesize(&model, &xt, fs, n, (power / 10f64.powf(1.2)).sqrt(), 3);
    // the optimum: LM from the truth
    let prob = RecordProblem::new(&model, &y, fs);
    let fit = levenberg_marquardt(&prob, &xt, &lm_options(&model, 200));
    let lr = profile_likelihood(
        &model,
        &y,
        fs,
        &fit.x,
        &["k_m".to_string(), "a_h1".to_string()],
    )
    .unwrap();
    for p in &lr {
        eprintln!(
            "{}: {:e} ± {:e}; LR 68 % {:?}, 95 % {:?} (bound {:?}); ±SE 95 % {:?}; {:?}",
            p.name, p.value, p.stderr, p.lr68, p.lr95, p.at_bound, p.se95, p.disagree
        );
        // the profile is 0 at the optimum and rises on both sides (or meets a bound)
        assert!(
            p.lr68.0 <= p.value && p.value <= p.lr68.1,
            "{}: {p:?}",
            p.name
        );
        assert!(
            p.lr95.0 <= p.lr68.0 && p.lr68.1 <= p.lr95.1,
            "{}: {p:?}",
            p.name
        );
    }
    let k = &lr[0];
    assert!(
        k.se95.0 < 0.0,
        "the record must put k_m within 1.96 SE of 0 ({:e} ± {:e})",
        k.value,
        k.stderr
    );
    // the LR interval stays inside the bound and is lopsided (the pulse k_km,m K_m needs
    // k_km,m ∝ 1/K_m as K_m → 0: the profile rises steeply there), ±SE runs below 0
    assert!(
        k.lr95.0 >= 0.0 && k.lr95.0 < k.value,
        "k_m: LR 95 % {:?}",
        k.lr95
    );
    let z = 1.959964 * k.stderr;
    assert!(
        (k.lr95.0 - k.se95.0).abs() > 0.25 * z && (k.lr95.1 - k.se95.1).abs() > 0.25 * z,
        "k_m: LR 95 % {:?} against ±SE {:?}",
        k.lr95,
        k.se95
    );
    assert_eq!(k.disagree.as_deref(), Some("bound"));
    let a = &lr[1];
    assert_eq!(a.disagree, None, "a_h1: {a:?}");
    let z = 1.959964 * a.stderr;
    for (l, s) in [(a.lr95.0, a.se95.0), (a.lr95.1, a.se95.1)] {
        assert!(
            (l - s).abs() < 0.05 * z,
            "a_h1: LR end {l} against ±SE end {s} (1.96 SE = {z})"
        );
    }
}
