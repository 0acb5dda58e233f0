//! The analytic Jacobian of every effect agrees with central finite differences.

use pulsefit::model::{Block, BlockState, JacBlock, Model, ModelConfig};
use pulsefit::synth::{preset_params, Preset};

fn check(effects: &[&str]) {
    let cfg = ModelConfig {
        nl: 4,
        m: 3,
        teeth: 9,
        m_high: 5,
    };
    let mut model = Model::new(effects, cfg.clone()).unwrap();
    // φ is held where only the pulse sees it (degenerate with θ_b); its derivative is
    // checked all the same
    if let Some(i) = model.params.index("phi") {
        model.params.specs[i].fixed = false;
    }
    let mut x = model.defaults();
    model.params.set_from_public(
        &mut x,
        &preset_params(Preset::Breakage, 23.1, cfg.nl, cfg.m),
    );
    // make every parameter matter
    for (i, p) in model.params.specs.iter().enumerate() {
        match p.name.as_str() {
            "g_d" => x[i] = 1.2,
            "drift" => x[i] = 0.01,
            "a_rp" => x[i] = 800.0,
            "theta_rp" => x[i] = 0.4,
            "k_m" => x[i] = 0.3,
            n if n.starts_with("a_h") && x[i] == 0.0 => x[i] = 900.0,
            _ => {}
        }
    }
    model
        .params
        .specs
        .iter()
        .for_each(|p| assert!(!p.fixed || p.name == "k_m"));
    let fs = 5000.0;
    let k0 = 41_000; // late samples: phase terms large
    let len = 64;
    let b = Block::new(&model, &x, fs, k0, len);
    let mut st = BlockState::new(cfg.m_total(), len);
    model.eval_block(&x, &b, &mut st);
    let mut jac = JacBlock::new(model.n_params(), len);
    model.jacobian_block(&x, &b, &st, &mut jac);
    for (j, p) in model.params.specs.iter().enumerate() {
        if p.fixed {
            continue;
        }
        // steps small against each parameter's phase leverage (f_r and drift multiply t)
        let rel = if p.name == "f_r" || p.name == "drift" {
            1e-8
        } else {
            1e-4
        };
        let h = rel * x[j].abs().max(0.1);
        let eval = |v: f64| {
            let mut xx = x.clone();
            xx[j] = v;
            let bb = Block::new(&model, &xx, fs, k0, len);
            let mut s = BlockState::new(cfg.m_total(), len);
            model.eval_block(&xx, &bb, &mut s);
            s.y[..len].to_vec()
        };
        // Richardson-extrapolated central differences (error O(h⁴)).
        let d = |h: f64| -> Vec<f64> {
            let (yp, ym) = (eval(x[j] + h), eval(x[j] - h));
            yp.iter()
                .zip(&ym)
                .map(|(a, b)| (a - b) / (2.0 * h))
                .collect()
        };
        let (d1, d2) = (d(h), d(h / 2.0));
        let scale = jac.cols[j][..len]
            .iter()
            .map(|v| v.abs())
            .fold(1e-9, f64::max);
        for i in 0..len {
            let fd = (4.0 * d2[i] - d1[i]) / 3.0;
            let an = jac.cols[j][i];
            assert!(
                (fd - an).abs() <= 1e-6 * scale + 1e-11 * 6e5 / h,
                "{effects:?}: d/d{} at sample {i}: analytic {an}, finite difference {fd}",
                p.name
            );
        }
    }
}

#[test]
fn jacobian_eq12_full() {
    check(&[
        "rotation",
        "mesh",
        "mesh_am",
        "mesh_fm",
        "clearance_gain",
        "breakage_shift",
        "breakage_pulse",
    ]);
}

#[test]
fn jacobian_catalog_beyond_eq12() {
    check(&[
        "rotation",
        "mesh",
        "mesh_high",
        "mesh_fm",
        "speed_drift",
        "rev_pulse",
    ]);
    check(&["rotation", "mesh", "breakage_pulse"]);
}
