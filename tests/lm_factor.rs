//! The Cholesky QR of a record's Jacobian chunks (`Linearization::from_rows_cholesky_qr`) against
//! Householder QR: the same Gauss–Newton step and standard errors on a real record problem,
//! and the guard that hands an ill-conditioned chunk to Householder.

use pulsefit::fit::lm::{covariance, LeastSquaresProblem, Linearization};
use pulsefit::fit::problem::RecordProblem;
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_FS, RIG_NOISE_PA};

/// Full breakage model (48 parameters) on a 6-s record, at a point 1e-4 off the truth in
/// f_r (so the residual is not noise only): the step and the standard errors from the
/// Cholesky-QR factor equal Householder's within 1e-7 relative.
#[test]
fn cholesky_qr_matches_householder_on_a_record() {
    let (model, mut x) = preset_model(Preset::Breakage, 17.5, ModelConfig::default()).unwrap();
    let y = synthesize(&model, &x, RIG_FS, (6.0 * RIG_FS) as usize, RIG_NOISE_PA, 3);
    x[model.i_fr] *= 1.0 + 1e-4;
    let fm = Model::new(&Preset::Breakage.effects(), ModelConfig::default()).unwrap();
    let prob = RecordProblem::new(&fm, &y, RIG_FS);
    let (g, h) = (prob.linearize(&x), prob.linearize_householder(&x));
    assert_eq!(g.n_obs, h.n_obs);
    // bit-identical factors would mean the Gram guard refused every chunk
    assert!(g.r != h.r, "the Cholesky-QR path was not taken");
    assert!((g.cost - h.cost).abs() <= 1e-12 * h.cost);
    // Gauss–Newton steps (λ = 0 would need R invertible: a small damping keeps it defined)
    let d: Vec<f64> = (0..h.n_params()).map(|j| h.r.column(j).norm()).collect();
    let (sg, sh) = (g.damped_step(1e-12, &d), h.damped_step(1e-12, &d));
    let rel = (&sg - &sh).norm() / sh.norm();
    assert!(rel < 1e-7, "step differs by {rel:.2e} relative");
    let free: Vec<usize> = (0..h.n_params()).filter(|&j| h.r[(j, j)] != 0.0).collect();
    let (_, eg) = covariance(&g, &free);
    let (_, eh) = covariance(&h, &free);
    for &j in &free {
        let r = (eg[j] - eh[j]).abs() / eh[j];
        assert!(
            r < 1e-7,
            "std. error of {} differs by {r:.2e}",
            fm.params.specs[j].name
        );
    }
}

/// Two columns equal up to 1e-6: the Gram guard refuses the chunk, `from_rows` falls back to
/// Householder and still gives the least-squares solution of the well-posed direction.
#[test]
fn ill_conditioned_chunk_goes_to_householder() {
    let n = 400;
    let p = 3;
    let mut rows = vec![0.0; n * p];
    let mut resid = vec![0.0; n];
    for i in 0..n {
        let t = i as f64 / n as f64;
        rows[i * p] = 1.0;
        rows[i * p + 1] = t;
        rows[i * p + 2] = t * (1.0 + 1e-6 * (7.0 * t).sin());
        resid[i] = 0.3 - 2.0 * t + 1e-3 * (13.0 * t).cos();
    }
    assert!(Linearization::from_rows_gram(&rows, &resid, p).is_none());
    let a = Linearization::from_rows_cholesky_qr(&rows, &resid, p);
    let b = Linearization::from_rows_householder(&rows, &resid, p);
    assert_eq!(a.r, b.r);
    assert_eq!(a.qtr, b.qtr);
    // and a well-conditioned one is taken by the Gram path, with RᵀR = JᵀJ
    for i in 0..n {
        let t = i as f64 / n as f64;
        rows[i * p + 2] = (5.0 * t).cos();
    }
    let g = Linearization::from_rows_gram(&rows, &resid, p).expect("well conditioned");
    let h = Linearization::from_rows_householder(&rows, &resid, p);
    let (gg, hh) = (g.r.tr_mul(&g.r), h.r.tr_mul(&h.r));
    assert!((&gg - &hh).norm() <= 1e-12 * hh.norm());
    assert!((g.gradient() - h.gradient()).norm() <= 1e-12 * h.gradient().norm());
}
