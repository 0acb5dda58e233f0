use pulsefit::fit::driver::{fit_samples, FitOptions};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::{preset_params, synthesize, Preset};
use std::time::Instant;

#[test]
#[ignore]
fn probe_fit_time() {
    let cfg = ModelConfig::default();
    for secs in [5.0, 10.0] {
        let gen = Model::new(&["rotation", "mesh", "mesh_am"], cfg.clone()).unwrap();
        let mut x = gen.defaults();
        gen.params.set_from_public(&mut x, &preset_params(Preset::Healthy, 17.5, 6, 6));
        let fs = 20480.0;
        let y = synthesize(&gen, &x, fs, (secs * fs) as usize, 1000.0, 1);
        let mut m = Model::new(&["rotation", "mesh"], cfg.clone()).unwrap();
        let t = Instant::now();
        let f = fit_samples(&mut m, &y, fs, &FitOptions::default());
        eprintln!("{secs} s nominal: rel {:.4e} in {:.2} s", f.result.rel_error, t.elapsed().as_secs_f64());
        let mut m2 = Model::new(&["rotation", "mesh", "mesh_am"], cfg.clone()).unwrap();
        let t = Instant::now();
        let f2 = fit_samples(&mut m2, &y, fs, &FitOptions { from: Some(f.result.params.clone()), ..Default::default() });
        eprintln!("{secs} s +am from: rel {:.4e} in {:.2} s it {}", f2.result.rel_error, t.elapsed().as_secs_f64(), f2.result.iterations);
    }
}
