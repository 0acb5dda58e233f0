//! Every catalog effect written once as a description (`Effect::description`: parameters +
//! contributions with targets, src/model/effects/description.rs): its f64 value and Jacobian
//! through the description (`DescribedEffect`, forward-mode Tape + the carrier chain rule)
//! against the hand-written code and against central finite differences, on the breakage
//! preset's parameters with every effect active, at two tooth counts and at both ends of a
//! 30-s record; the linear parameters derived from the description against what each
//! effect reads back from the relaxed basis; and the derived spectral signatures against
//! the hand ones.

use std::collections::BTreeSet;

use pulsefit::batch::testkit::model_with_truth;
use pulsefit::model::basis::{Basis, Relaxed, Term};
use pulsefit::model::effects::{effect_by_name, DescribedEffect, Linearity, SignatureKind};
use pulsefit::model::{Block, BlockState, Effect, JacBlock, Model, ModelConfig, CATALOG};

const FS: f64 = 20480.0;
/// Samples of a 30-s record.
const N: usize = 614_400;

fn configs() -> Vec<ModelConfig> {
    [9, 12]
        .into_iter()
        .map(|teeth| ModelConfig {
            teeth,
            ..ModelConfig::default()
        })
        .collect()
}

/// The catalog in its stage order (mesh first among the carrier users), less the one
/// effect that is not one expression (speed_profile: piecewise in t, checked in
/// tests/speed_profile.rs and in the batch tests instead).
fn all_effects() -> Vec<&'static str> {
    let cfg = ModelConfig::default();
    let (with, without): (Vec<&str>, Vec<&str>) = CATALOG
        .iter()
        .partition(|n| effect_by_name(n, &cfg).unwrap().description(&cfg).is_some());
    assert_eq!(
        without,
        ["speed_profile"],
        "catalog effects without a description"
    );
    with
}

/// The model of `names`, the effects in `described` built from their descriptions.
fn build(names: &[&str], described: &[&str], cfg: &ModelConfig) -> Model {
    let effects: Vec<Box<dyn Effect>> = names
        .iter()
        .map(|n| {
            let hand = effect_by_name(n, cfg).unwrap();
            if described.contains(n) {
                let d = hand
                    .description(cfg)
                    .expect("catalog effect has a description");
                Box::new(DescribedEffect::new(n, d, cfg).unwrap()) as Box<dyn Effect>
            } else {
                hand
            }
        })
        .collect();
    let mut model = Model::from_effects(effects, cfg.clone()).unwrap();
    // the hand model holds φ where only the pulse sees it (degenerate with θ_b); the
    // derivatives are compared all the same
    if let Some(i) = model.params.index("phi") {
        model.params.specs[i].fixed = false;
    }
    model
}

/// x of model `b` from x of model `a` by parameter name.
fn map_x(a: &Model, xa: &[f64], b: &Model) -> Vec<f64> {
    b.params
        .specs
        .iter()
        .map(|p| xa[a.params.idx(&p.name)])
        .collect()
}

/// Value and Jacobian (columns by parameter name order of `m`) on one block.
fn block_jac(m: &Model, x: &[f64], k0: usize, len: usize) -> (Vec<f64>, JacBlock) {
    let b = Block::new(m, x, FS, k0, len);
    let mut st = BlockState::new(m.config.m_total(), len);
    m.eval_block(x, &b, &mut st);
    let mut jac = JacBlock::new(m.n_params(), len);
    m.jacobian_block(x, &b, &st, &mut jac);
    (st.y[..len].to_vec(), jac)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |s, x| s.max(x.abs()))
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Blocks: the start and the end of a 30-s record (t up to 30 s in every phase).
const BLOCKS: [(usize, usize); 2] = [(0, 512), (N - 512, 512)];

/// Hand model against the model with `described` from descriptions: values to `tol_y`
/// relative to max |p − c0|, every Jacobian column to `tol_j` relative to its max.
fn compare(names: &[&str], described: &[&str], cfg: &ModelConfig, tol_y: f64, tol_j: f64) {
    let (truth, xt) = model_with_truth(names, cfg.clone());
    let hand = build(names, &[], cfg);
    let desc = build(names, described, cfg);
    let xh = map_x(&truth, &xt, &hand);
    let xd = map_x(&truth, &xt, &desc);
    let c0 = xt[truth.i_c0];
    for (k0, len) in BLOCKS {
        let (yh, jh) = block_jac(&hand, &xh, k0, len);
        let (yd, jd) = block_jac(&desc, &xd, k0, len);
        let ac: Vec<f64> = yh.iter().map(|v| v - c0).collect();
        let scale = max_abs(&ac);
        let dy = max_diff(&yh, &yd) / scale;
        assert!(
            dy < tol_y,
            "{names:?} described {described:?} z={} k0={k0}: value rel {dy:e}",
            cfg.teeth
        );
        for (i, p) in hand.params.specs.iter().enumerate() {
            let j = desc.params.idx(&p.name);
            let (ch, cd) = (&jh.cols[i][..len], &jd.cols[j][..len]);
            let s = max_abs(ch).max(max_abs(cd));
            if s == 0.0 {
                continue;
            }
            let r = max_diff(ch, cd) / s;
            assert!(
                r < tol_j,
                "{names:?} described {described:?} z={} k0={k0}: ∂p/∂{} rel {r:e} (scale {s:e})",
                cfg.teeth,
                p.name
            );
        }
    }
}

/// Each catalog effect alone from its description (the rest hand-written: the mixing of
/// the two, e.g. a described gain with the hand carriers), and the whole catalog from
/// descriptions, equal the hand-written model.
#[test]
fn described_effects_equal_the_hand_code() {
    let all = all_effects();
    for cfg in configs() {
        for e in &all {
            // measured: values 3e-14, columns 1.2e-13 (breakage_shift's 2π m s t summed in
            // rad where the hand code reduces m s k / fs in cycles; a_h8, ζ_8 at t = 30 s)
            compare(&all, &[e], &cfg, 1e-12, 1e-12);
        }
        compare(&all, &all, &cfg, 1e-12, 1e-12);
    }
}

/// The same with only the nominal model around one effect (so that no other effect hides
/// a wrong chain rule, e.g. the gain without a hand clearance_gain).
#[test]
fn each_described_effect_in_a_small_model_equals_the_hand_code() {
    for cfg in configs() {
        for e in all_effects() {
            let mut names = vec!["rotation", "mesh"];
            if !names.contains(&e) {
                names.push(e);
            }
            compare(&names, &[e], &cfg, 1e-12, 1e-12);
        }
    }
}

/// The description's Jacobian against central differences of the description's value,
/// every free parameter, at both ends of the record.
#[test]
fn described_jacobian_equals_finite_differences() {
    let all = all_effects();
    for cfg in configs() {
        let (truth, xt) = model_with_truth(&all, cfg.clone());
        let desc = build(&all, &all, &cfg);
        let x = map_x(&truth, &xt, &desc);
        // one revolution (1170 samples at 17.5 Hz) so that the pulses are inside
        for (k0, len) in [(0, 1200), (N - 1200, 1200)] {
            let (y, jac) = block_jac(&desc, &x, k0, len);
            let y_scale = max_abs(&y);
            for (i, p) in desc.params.specs.iter().enumerate() {
                if p.fixed {
                    continue;
                }
                // f_r and drift move every phase by up to 2π t m z ∂f: a smaller step
                let rel = if p.name == "f_r" || p.name == "drift" {
                    1e-9
                } else {
                    1e-7
                };
                let h = rel * x[i].abs().max(1.0);
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[i] += h;
                xm[i] -= h;
                let mut yp = vec![0.0; len];
                let mut ym = vec![0.0; len];
                desc.eval_range(&xp, FS, k0, &mut yp);
                desc.eval_range(&xm, FS, k0, &mut ym);
                let fd: Vec<f64> = yp
                    .iter()
                    .zip(&ym)
                    .map(|(a, b)| (a - b) / (2.0 * h))
                    .collect();
                let col = &jac.cols[i][..len];
                let s = max_abs(col).max(max_abs(&fd));
                // truncation (relative, h² of the phase sensitivity) + round-off of y/h
                let tol = 1e-4 * s + 20.0 * f64::EPSILON * y_scale / h;
                let d = max_diff(col, &fd);
                assert!(
                    d <= tol,
                    "z={} k0={k0}: ∂p/∂{} off by {d:e} (scale {s:e}, tol {tol:e})",
                    cfg.teeth,
                    p.name
                );
                assert!(
                    tol < 1e-3 * s,
                    "∂p/∂{} (scale {s:e}) not resolved by the differences (tol {tol:e})",
                    p.name
                );
            }
        }
    }
}

/// The parameters each effect reads back from solved relaxed-basis coefficients are the
/// ones its description makes linear (exactly, as a cos/sin pair, or to first order in a
/// carrier phase); the ones it leaves as they are are the description's nonlinear ones,
/// and include every nonlinear slot of its relaxed terms.
#[test]
fn linear_parameters_come_from_the_description() {
    let all = all_effects();
    let cfg = ModelConfig {
        teeth: 9,
        ..ModelConfig::default()
    };
    let (model, x0) = model_with_truth(&all, cfg.clone());
    let basis = Basis::new(&model, FS, 25.0);
    let coef: Vec<f64> = (0..basis.n_cols)
        .map(|i| 500.0 + 137.0 * ((i as f64) * 0.91).sin())
        .collect();
    let r = Relaxed {
        basis: &basis,
        coef,
    };
    let terms_of = |e: &dyn Effect| e.relaxed_terms(&model.config, &model.params);
    for e in &model.effects {
        let desc = e.description(&cfg).unwrap();
        let lin = desc.linearity(&cfg).unwrap();
        let names: Vec<&str> = desc.params.iter().map(|p| p.name.as_str()).collect();
        // clearance_gain reads g_d back only against held A_mH (a reference fit)
        let fixed: Vec<bool> = model
            .params
            .specs
            .iter()
            .map(|p| e.name() == "clearance_gain" && p.name.starts_with("a_h"))
            .collect();
        let mut x = x0.clone();
        e.from_relaxed(&r, &mut x, &fixed);
        let read: BTreeSet<&str> = names
            .iter()
            .copied()
            .filter(|n| {
                let i = model.params.idx(n);
                x[i] != x0[i]
            })
            .collect();
        let nonlinear: BTreeSet<&str> = names
            .iter()
            .zip(&lin)
            .filter(|(_, l)| **l == Linearity::Nonlinear)
            .map(|(n, _)| *n)
            .collect();
        for n in &read {
            let l = lin[names.iter().position(|m| m == n).unwrap()];
            assert_ne!(
                l,
                Linearity::Nonlinear,
                "{}: reads back {n}, nonlinear in its description",
                e.name()
            );
        }
        for t in terms_of(e.as_ref()) {
            if let Term::Pulse { i_theta, i_kappa }
            | Term::PulseLine {
                i_theta, i_kappa, ..
            } = t
            {
                for i in [i_theta, i_kappa] {
                    let n = model.params.specs[i].name.as_str();
                    assert!(
                        nonlinear.contains(n),
                        "{}: relaxed term holds {n}, linear in its description",
                        e.name()
                    );
                }
            }
        }
        if read.is_empty() {
            // no relaxed read-back: the basis holds all its parameters (k_m of the shift, drift)
            assert!(terms_of(e.as_ref()).is_empty(), "{}", e.name());
            continue;
        }
        let held: BTreeSet<&str> = names
            .iter()
            .copied()
            .filter(|n| !read.contains(n))
            .collect();
        assert_eq!(
            held,
            nonlinear,
            "{}: held by the relaxed read-back vs nonlinear in the description ({lin:?})",
            e.name()
        );
    }
}

/// rev_pulse's description classes agree with the formula's own `Expr::linear`.
#[test]
fn rev_pulse_linearity_matches_the_formula() {
    let cfg = ModelConfig::default();
    let e = effect_by_name("rev_pulse", &cfg).unwrap();
    let lin = e.description(&cfg).unwrap().linearity(&cfg).unwrap();
    assert_eq!(
        lin,
        vec![
            Linearity::Linear,
            Linearity::Nonlinear,
            Linearity::Nonlinear
        ]
    );
}

/// Line frequencies (in f_r) of a signature family.
fn lines_of(f: &pulsefit::model::SignatureFamily, z: i32) -> BTreeSet<i32> {
    let mut s = BTreeSet::new();
    for m in f.m_lo..=f.m_hi {
        for k in f.k_lo..=f.k_hi {
            s.insert(m * z + k);
        }
    }
    s
}

/// Derived signatures: the same lines as the hand ones where those are exact (rotation,
/// mesh, mesh_high, mesh_am), the same mesh orders and centre lines where the hand
/// signature is a chosen comb width (pulses, FM); none derived where there are no new
/// lines (gain, shift, drift).
#[test]
fn signatures_derived_from_descriptions() {
    for cfg in configs() {
        let z = cfg.teeth as i32;
        for name in all_effects() {
            let e = effect_by_name(name, &cfg).unwrap();
            let hand = e.signature(&cfg);
            let derived = e.description(&cfg).unwrap().signature(&cfg);
            let hand_lines: BTreeSet<i32> = hand.iter().flat_map(|f| lines_of(f, z)).collect();
            match name {
                "rotation" | "mesh" | "mesh_high" | "mesh_am" => {
                    let d: BTreeSet<i32> = derived
                        .unwrap()
                        .iter()
                        .flat_map(|f| lines_of(f, z))
                        .collect();
                    let h: BTreeSet<i32> = hand_lines.into_iter().filter(|&q| q != 0).collect();
                    let d: BTreeSet<i32> = d.into_iter().filter(|&q| q != 0).collect();
                    assert_eq!(d, h, "{name} z={z}");
                }
                "breakage_pulse" | "mesh_fm" | "rev_pulse" => {
                    let d = derived.unwrap();
                    assert!(d.iter().all(|f| f.kind == SignatureKind::Lines), "{name}");
                    let (dm, hm) = (
                        (
                            d.iter().map(|f| f.m_lo).min(),
                            d.iter().map(|f| f.m_hi).max(),
                        ),
                        (
                            hand.iter().map(|f| f.m_lo).min(),
                            hand.iter().map(|f| f.m_hi).max(),
                        ),
                    );
                    assert_eq!(dm, hm, "{name} z={z}: mesh orders");
                    // the first lines of each comb are hand lines
                    let d_lines: BTreeSet<i32> = d.iter().flat_map(|f| lines_of(f, z)).collect();
                    for f in &hand {
                        for m in f.m_lo..=f.m_hi {
                            for k in [-1, 1] {
                                let q = m * z + k;
                                if q > 0 && hand_lines.contains(&q) {
                                    assert!(d_lines.contains(&q), "{name} z={z}: {q} f_r");
                                }
                            }
                        }
                    }
                }
                _ => {
                    assert!(derived.is_none(), "{name}: {derived:?}");
                    assert!(
                        hand.iter().all(|f| f.kind != SignatureKind::Lines),
                        "{name}"
                    );
                }
            }
        }
    }
}

/// The carrier orders a described effect reports equal the hand effect's (the spectral
/// start, the screen and diagnose read them), for every catalog effect.
#[test]
fn described_carrier_orders_equal_the_hand_ones() {
    for cfg in configs() {
        for name in all_effects() {
            let hand = effect_by_name(name, &cfg).unwrap();
            let d = DescribedEffect::new(name, hand.description(&cfg).unwrap(), &cfg).unwrap();
            assert_eq!(
                d.carrier_orders(),
                hand.carrier_orders(),
                "{name} z={}",
                cfg.teeth
            );
        }
    }
}

/// Model-file formulas of the shapes users write (a belt's PM and AM at a fitted ratio, a
/// clock's harmonics, a wobble warp of the shaft, a pulse in t): the compiled plan
/// (`DescribedEffect::generated`, what model files use) equals the tape
/// (`DescribedEffect::new`) in value and every Jacobian column, at both ends of a 30-s record.
#[test]
fn user_formulas_compiled_equal_the_tape() {
    use pulsefit::model::effects::{Description, Target};
    use pulsefit::model::ParamSpec;
    let p = |n: &str, unit: &'static str, v: f64| ParamSpec::new(n, unit, -1e12, 1e12, v);
    let cases: Vec<(&str, Description)> = vec![
        (
            "belt_pm",
            Description::new(vec![
                p("beta_x", "rad", 0.15),
                p("r_x", "1", 0.4123),
                p("chi_x", "rad", 0.4),
            ])
            .term(
                Target::Phase,
                Some((1, 6)),
                "{m} * beta_x * sin(order(r_x) + chi_x)",
            ),
        ),
        (
            "belt_am",
            Description::new(vec![
                p("mu_x", "Pa", 1500.0),
                p("r_x", "1", 0.58),
                p("chi_x", "rad", 1.0),
            ])
            .term(
                Target::Envelope,
                Some((1, 6)),
                "mu_x * cos(order(r_x) + chi_x)",
            ),
        ),
        (
            "hum",
            Description::new(vec![
                p("f_h", "Hz", 50.02),
                p("g1", "Pa", 600.0),
                p("s1", "rad", 0.3),
                p("g3", "Pa", 900.0),
                p("s3", "rad", 1.0),
            ])
            .term(
                Target::Additive,
                None,
                "g1 * cos(clock(f_h) + s1) + g3 * cos(3 * clock(f_h) + s3)",
            ),
        ),
        (
            "wobble",
            Description::new(vec![
                p("f_w", "Hz", 1.7),
                p("wa", "rev", 0.005),
                p("wb", "rev", -0.004),
            ])
            .term(
                Target::Warp,
                None,
                "wa * cos(clock(f_w)) + wb * sin(clock(f_w))",
            ),
        ),
        (
            "burst",
            Description::new(vec![
                p("bk", "Pa", 800.0),
                p("kb", "1", 12.0),
                p("tb", "rad", 0.7),
            ])
            .term(
                Target::Additive,
                None,
                "bk * pulse(theta_rot - tb, kb) * exp(-0.01 * t)",
            ),
        ),
    ];
    for cfg in configs() {
        for (name, d) in &cases {
            let build = |gen: bool| -> Model {
                let mut effects: Vec<Box<dyn Effect>> = ["rotation", "mesh", "mesh_am"]
                    .iter()
                    .map(|n| effect_by_name(n, &cfg).unwrap())
                    .collect();
                let e = if gen {
                    DescribedEffect::generated(name, d.clone(), &cfg)
                } else {
                    DescribedEffect::new(name, d.clone(), &cfg)
                };
                effects.push(Box::new(e.unwrap()));
                Model::from_effects(effects, cfg.clone()).unwrap()
            };
            let (tape, plan) = (build(false), build(true));
            let (truth, xt) = model_with_truth(&["rotation", "mesh", "mesh_am"], cfg.clone());
            let mut x = tape.defaults();
            for (i, s) in tape.params.specs.iter().enumerate() {
                if let Some(j) = truth.params.index(&s.name) {
                    x[i] = xt[j];
                }
            }
            for (k0, len) in BLOCKS {
                let (ya, ja) = block_jac(&tape, &x, k0, len);
                let (yb, jb) = block_jac(&plan, &x, k0, len);
                let c0 = x[tape.i_c0];
                let scale = max_abs(&ya.iter().map(|v| v - c0).collect::<Vec<_>>());
                let dy = max_diff(&ya, &yb) / scale;
                assert!(
                    dy < 1e-10,
                    "{name} z={} k0={k0}: value rel {dy:e}",
                    cfg.teeth
                );
                for (i, s) in tape.params.specs.iter().enumerate() {
                    let (ca, cb) = (&ja.cols[i][..len], &jb.cols[i][..len]);
                    let m = max_abs(ca).max(max_abs(cb));
                    if m == 0.0 {
                        continue;
                    }
                    let r = max_diff(ca, cb) / m;
                    assert!(
                        r < 1e-9,
                        "{name} z={} k0={k0}: ∂p/∂{} rel {r:e} (scale {m:e})",
                        cfg.teeth,
                        s.name
                    );
                }
            }
        }
    }
}
