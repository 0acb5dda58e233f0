//! Probe of the global search on synthetic records (development aid): prints the basins.
use pulsefit::fit::global::{global_search, SearchOptions};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_model, synthesize, Preset, RIG_NOISE_PA};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = Preset::parse(args.get(1).map(|s| s.as_str()).unwrap_or("healthy")).unwrap();
    let off: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.04);
    let secs: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let f_r = 17.5;
    let fs = 20480.0;
    let cfg = ModelConfig::default();
    let (model, x) = preset_model(preset, f_r, cfg.clone()).unwrap();
    let y = synthesize(&model, &x, fs, (secs * fs) as usize, RIG_NOISE_PA, 1);
    let fm = Model::new(&preset.effects(), cfg).unwrap();
    let x0 = fm.defaults();
    let r = global_search(
        &fm,
        &y,
        fs,
        &x0,
        &SearchOptions::around(f_r * (1.0 + off), 0.1),
    );
    println!(
        "{} candidates, {} stages, window {:.3} s, {:.2} s",
        r.candidates, r.stages, r.window_s, r.seconds
    );
    for b in &r.basins {
        let p = fm.params.to_public_map(&b.x);
        println!("J {:.4e} f_r {:.5} k_m {:?} theta_b {:?} kappa_b {:?} a_h1 {:?} am1 {:?} beta1 {:?} phi {:?}", b.j, p["f_r"], p.get("k_m"), p.get("theta_b"), p.get("kappa_b"), p.get("a_h1"), p.get("am1"), p.get("beta1"), p.get("phi"));
    }
    let t = model.params.to_public_map(&x);
    println!(
        "truth f_r {} k_m {:?} theta_b {:?} kappa_b {:?} a_h1 {:?} am1 {:?} beta1 {:?} phi {:?}",
        t["f_r"],
        t.get("k_m"),
        t.get("theta_b"),
        t.get("kappa_b"),
        t.get("a_h1"),
        t.get("am1"),
        t.get("beta1"),
        t.get("phi")
    );
}
