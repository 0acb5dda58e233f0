//! The decimated long windows (src/fit/decimate.rs) give the full-rate fit: on a 6-s record
//! of the breakage preset (48 parameters, the last two windows decimated), every parameter
//! of the decimated fit is within 0.05 standard errors of the full-rate fit's, the standard
//! errors agree within 1 %, J (full-rate in both) within 1e-6 relative, and the decimated fit
//! is at J ≤ J(truth) with every parameter within 4 standard errors of the truth.

use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::fit::lm::LeastSquaresProblem;
use pulsefit::fit::problem::RecordProblem;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

#[test]
fn decimated_long_windows_match_the_full_rate_fit() {
    let (truth_model, x) = preset_model(Preset::Breakage, 17.5, ModelConfig::default()).unwrap();
    let n = (6.0 * RIG_FS) as usize;
    let y = synthesize(&truth_model, &x, RIG_FS, n, RIG_NOISE_PA, 77);
    let j_truth = RecordProblem::new(&truth_model, &y, RIG_FS).cost(&x);
    let fit = |decimate: bool| {
        let mut m = Model::new(&Preset::Breakage.effects(), ModelConfig::default()).unwrap();
        fit_samples(
            &mut m,
            &y,
            RIG_FS,
            &FitOptions {
                f_r_hint: 17.5 * 1.03,
                decimate,
                ..Default::default()
            },
        )
        .result
    };
    let (dec, full) = (fit(true), fit(false));
    assert!(dec.decimation >= 2, "the 6-s window ran at the full rate");
    assert_eq!(full.decimation, 1);
    assert!(dec.converged && full.converged);
    eprintln!(
        "J decimated (by {}) {:.9e}, full rate {:.9e}, truth {:.9e} Pa²",
        dec.decimation, dec.j, full.j, j_truth
    );
    assert!(
        (dec.j - full.j).abs() <= 1e-6 * full.j,
        "J {} vs {}",
        dec.j,
        full.j
    );
    assert!(dec.j <= j_truth, "decimated fit above J(truth)");
    let truth = truth_model.params.to_public_map(&x);
    let mut diffs: Vec<(f64, String)> = Vec::new();
    let mut worst = (0.0f64, String::new());
    for (name, v) in &full.params {
        let se = full.stderr[name];
        if se == 0.0 {
            continue;
        }
        let d = (dec.params[name] - v).abs() / se;
        diffs.push((d, name.clone()));
        if d > worst.0 {
            worst = (d, name.clone());
        }
        let ratio = dec.stderr[name] / se;
        assert!((ratio - 1.0).abs() < 0.01, "{name}: stderr ratio {ratio}");
        let z = (dec.params[name] - truth[name]).abs() / dec.stderr[name];
        assert!(z < 4.0, "{name}: {z:.2} standard errors from the truth");
    }
    diffs.sort_by(|a, b| b.0.total_cmp(&a.0));
    eprintln!("largest differences (SE): {:?}", &diffs[..6]);
    assert!(worst.0 < 0.05, "{} differs by {:.3} SE", worst.1, worst.0);
}
