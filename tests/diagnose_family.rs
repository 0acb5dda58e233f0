//! A line family outside the catalog (7.5 f_r ± k f_r) is reported unexplained with the
//! right orders and a family hint; the model-file family brings the error to the noise
//! floor. Also: the line_family Jacobian against central differences.

use pulsefit::diagnose::{diagnose, DiagnoseOptions};
use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::spec::{add_effect, parse_spec};
use pulsefit::model::{Block, BlockState, JacBlock, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset};

const FAMILY: &str = "effects = [\"rotation\", \"mesh\"]\n[[family]]\nname = \"extra\"\nfreq = \"7.5*f_r + k*f_r\"\nk = [-2, 2]\n";

#[test]
fn custom_family_unexplained_then_fitted() {
    let cfg = ModelConfig::default();
    let fs = 20480.0;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pump.toml");
    std::fs::write(&file, FAMILY).unwrap();
    let fspec = file.to_str().unwrap().to_string();
    let gen = parse_spec(&fspec, &cfg).unwrap();
    let mut x = gen.defaults();
    let mut p = preset_params(Preset::Healthy, 17.5, cfg.nl, cfg.m);
    for j in 1..=5 {
        p.insert(format!("extra_a{j}"), 300.0 + 100.0 * j as f64);
        p.insert(format!("extra_p{j}"), 0.5 * j as f64);
    }
    gen.params.set_from_public(&mut x, &p);
    let n = (8.0 * fs) as usize;
    let y = synthesize(&gen, &x, fs, n, 1000.0, 31);
    let mean = y.iter().sum::<f64>() / n as f64;
    let noise_rel = 1e6 / (y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64);

    let spec = "rotation,mesh";
    let mut m0 = parse_spec(spec, &cfg).unwrap();
    let f0 = fit_samples(&mut m0, &y, fs, &FitOptions::default());
    // with proposals on, the family is one structure: harmonics of f_r/2, a member at 1/2
    // of the shaft, whose refit explains the lines
    let dir = tempfile::tempdir().unwrap();
    let dp = diagnose(
        &y,
        fs,
        spec,
        &cfg,
        &f0,
        &DiagnoseOptions {
            proposal_dir: Some(dir.path().to_path_buf()),
            ..DiagnoseOptions::default()
        },
    )
    .unwrap();
    eprintln!("with proposals: {}", dp.summary);
    let best = dp.suggestions.first().expect("a proposal");
    let p = best.proposal.as_ref().expect("the best is a proposal");
    assert_eq!(p.kind, "member", "{}", p.belief);
    assert!((p.spacing_hz / 17.5 - 0.5).abs() < 1e-3, "{}", p.belief);
    assert!(best.lines_explained >= 4, "{best:?}");
    assert!(
        best.rel_error_after <= 1.10 * noise_rel,
        "{} vs {noise_rel}",
        best.rel_error_after
    );
    // the catalog alone (proposals off): the lines unexplained, with a family hint
    let d = diagnose(
        &y,
        fs,
        spec,
        &cfg,
        &f0,
        &DiagnoseOptions {
            propose: false,
            ..DiagnoseOptions::default()
        },
    )
    .unwrap();
    eprintln!("{}", d.summary);
    for u in &d.unexplained {
        eprintln!(
            "  {:<12} {:>9.3} Hz order {:.4} amp {:.1}",
            u.name, u.freq_hz, u.order_fr, u.amplitude_pa
        );
    }
    for h in &d.family_hints {
        eprintln!("{h}");
    }
    assert!(
        d.suggestions.is_empty(),
        "suggested {:?}",
        d.suggestions.iter().map(|s| &s.effect).collect::<Vec<_>>()
    );
    for (j, o) in [5.5, 6.5, 7.5, 8.5, 9.5].iter().enumerate() {
        let u = d
            .unexplained
            .iter()
            .find(|u| (u.order_fr - o).abs() < 0.01)
            .unwrap_or_else(|| panic!("order {o} not reported"));
        let a = 300.0 + 100.0 * (j + 1) as f64;
        assert!(
            (u.amplitude_pa - a).abs() < 0.1 * a,
            "order {o}: amplitude {} vs {a}",
            u.amplitude_pa
        );
        assert!((u.order_fz - o / 12.0).abs() < 1e-3);
    }
    assert_eq!(d.unexplained.len(), 5, "{:?}", d.unexplained);
    assert!(
        d.family_hints
            .iter()
            .any(|h| h.contains("freq = \"7.5*f_r + k*f_r\"") && h.contains("k = [-2, 2]")),
        "{:?}",
        d.family_hints
    );

    // the model file with the family (as --model FILE), started from the nominal fit
    let mut m1 = parse_spec(&fspec, &cfg).unwrap();
    let f1 = fit_samples(
        &mut m1,
        &y,
        fs,
        &FitOptions {
            from: Some(f0.result.params.clone()),
            ..Default::default()
        },
    );
    eprintln!(
        "with family: rel {:.4e} (noise {:.4e}), before {:.4e}",
        f1.result.rel_error, noise_rel, f0.result.rel_error
    );
    assert!(f1.result.rel_error <= 1.5 * noise_rel);
    assert!(
        (f1.result.params["extra_a3"] - 600.0).abs() < 30.0,
        "{}",
        f1.result.params["extra_a3"]
    );
    // `--add` onto a model file
    let s2 = add_effect(&fspec, "mesh_am");
    assert!(parse_spec(&s2, &cfg).unwrap().has("mesh_am"));
    assert_eq!(add_effect(&fspec, "extra"), fspec);
}

#[test]
fn line_family_jacobian() {
    let cfg = ModelConfig {
        nl: 2,
        m: 2,
        teeth: 9,
        m_high: 3,
    };
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("m.toml");
    std::fs::write(&file, "effects = [\"rotation\", \"speed_drift\"]\n[[family]]\nname = \"f\"\nfreq = \"m*f_z + k*f_r/3\"\nm = [1, 2]\nk = [-1, 1]\n").unwrap();
    let model = parse_spec(file.to_str().unwrap(), &cfg).unwrap();
    assert_eq!(model.params.index("f_a6").is_some(), true);
    let mut x = model.defaults();
    for (i, p) in model.params.specs.iter().enumerate() {
        x[i] = match p.name.as_str() {
            "f_r" => 23.1,
            "drift" => 0.01,
            n if n.starts_with("f_a") => 500.0 + i as f64,
            n if n.starts_with("f_p") => 0.3 * i as f64,
            _ => x[i],
        };
    }
    let (fs, k0, len) = (5000.0, 41_000, 64);
    let b = Block::new(&model, &x, fs, k0, len);
    let mut st = BlockState::new(cfg.m_total(), len);
    model.eval_block(&x, &b, &mut st);
    let mut jac = JacBlock::new(model.n_params(), len);
    model.jacobian_block(&x, &b, &st, &mut jac);
    for (j, p) in model.params.specs.iter().enumerate() {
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
        let (a, bm) = (eval(x[j] + h), eval(x[j] - h));
        let scale = jac.cols[j][..len]
            .iter()
            .map(|v| v.abs())
            .fold(1e-9, f64::max);
        for i in 0..len {
            let fd = (a[i] - bm[i]) / (2.0 * h);
            assert!(
                (fd - jac.cols[j][i]).abs() <= 1e-4 * scale + 1e-6,
                "{}: sample {i}: fd {fd} vs {}",
                p.name,
                jac.cols[j][i]
            );
        }
    }
}
