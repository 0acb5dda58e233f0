//! Batch-evaluator bench: candidate-samples per second of the GPU path, the CPU path and a
//! plain single-threaded scalar loop (the f64 reference), full model, N = 614,400.
//!
//!   cargo bench --bench batch              C ∈ {256, 1024, 4096, 16384}
//!   cargo bench --bench batch -- --quick   fewer C (and fewer on a software adapter)
//!   PULSEFIT_BENCH_C=256,1024              explicit C list
//!   PULSEFIT_BENCH_GPU_C=256               explicit C list for the GPU path
//!   PULSEFIT_BENCH_ONLY=described          hand vs description-generated kernels only
//!                                          (C = 256, or the first of PULSEFIT_BENCH_C)
//!   PULSEFIT_BENCH_ONLY=simd               the CPU path on each SIMD level the CPU has
//!                                          (scalar, avx2, avx512; C = 256 or the first
//!                                          of PULSEFIT_BENCH_C), each against its limit
//!                                          (lanes × FMA ports × 2 × clock / ops; 512-bit
//!                                          vectors count one port on AMD Zen 4)
//!   PULSEFIT_BENCH_ROWS=mesh,all           (described) only these rows
//!   PULSEFIT_BENCH_REPS=5                  (described) timed runs per side (3)
//!   PULSEFIT_BENCH_NO_GPU=1                no GPU path (a software adapter is slow)
//!   PULSEFIT_SIMD=scalar|avx2|avx512       the CPU path's level (default: the widest)

use std::time::Instant;

use pulsefit::batch::testkit::{candidates, model_with_truth, record, FULL};
use pulsefit::batch::{reference_j, BatchEvaluator, CpuBatch};
use pulsefit::gpu::{is_software, GpuBatch};
use pulsefit::model::{Model, ModelConfig};
use pulsefit::synth::RIG_FS;

const N: usize = 614_400;

/// CPU seconds (user + system) of this process, from /proc/self/stat (clock ticks of 1/100 s).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn c_list(var: &str, default: &[usize]) -> Vec<usize> {
    match std::env::var(var) {
        Ok(s) => s.split(',').filter_map(|v| v.trim().parse().ok()).collect(),
        Err(_) => default.to_vec(),
    }
}

/// Operations per sample of the batch kernel (f32/int ops, an FMA counted as 2), and
/// transcendental calls per sample on the GPU (the CPU path calls none: polynomials),
/// counted from the kernels in src/batch/cpu.rs and the effects' parts.
fn ops_per_sample(model: &Model) -> (usize, usize) {
    let cfg = &model.config;
    let carriers = if model.has("mesh") { cfg.m } else { 0 }
        + if model.has("mesh_high") {
            cfg.m_high - cfg.m
        } else {
            0
        };
    let mut ops = 4 + 25 + 6 + 3; // phase64, sincos θ_rot, rotation by φ, residual²
    let mut tr = 2; // sin, cos of θ_rot
    ops += carriers * 32; // carrier: rad→u32 (9), u32 add, cos polynomial (16), env fma (2), mesh (4)
    tr += carriers;
    for e in model.effect_names() {
        match e.as_str() {
            "rotation" => ops += 10 * cfg.nl - 6,
            "mesh_am" => ops += 2 * cfg.m,
            "mesh_fm" => ops += 3 * cfg.m,
            "breakage_shift" => ops += 4 + 2 * carriers,
            "breakage_pulse" => {
                ops += 22 + 2 * cfg.m;
                tr += 1
            }
            "rev_pulse" => {
                ops += 24;
                tr += 1
            }
            "speed_drift" => ops += 12,
            _ => {}
        }
    }
    (ops, tr)
}

/// (cores, SIMD f32 lanes of the CPU kernel, lanes of the widest ISA, clock GHz, how).
fn machine() -> (usize, usize, usize, f64, String) {
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let mhz = info
        .lines()
        .find(|l| l.starts_with("cpu MHz"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    let flags = info.lines().find(|l| l.starts_with("flags")).unwrap_or("");
    let kernel = pulsefit::batch::cpu::simd_level().lanes();
    let widest = if flags.contains(" avx512f") {
        16
    } else {
        kernel
    };
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("?")
        .trim()
        .to_string();
    (cores, kernel, widest, mhz / 1000.0, model)
}

fn main() {
    if std::env::var("PULSEFIT_BENCH_ONLY").is_ok_and(|v| v == "described") {
        described_vs_hand();
        return;
    }
    if std::env::var("PULSEFIT_BENCH_ONLY").is_ok_and(|v| v == "simd") {
        simd_levels();
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let quick =
        args.iter().any(|a| a == "--quick") || std::env::var("PULSEFIT_BENCH_QUICK").is_ok();
    let (model, truth) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &truth, N, 7);
    let np = model.n_params();

    let full: &[usize] = &[256, 1024, 4096, 16384];
    let cpu_c = c_list("PULSEFIT_BENCH_C", if quick { &full[..3] } else { full });
    let mut gpu = if no_gpu() {
        None
    } else {
        GpuBatch::new(true).ok()
    };
    let soft = gpu.as_ref().is_some_and(|g| is_software(g.adapter_info()));
    let gpu_default: &[usize] = if soft && quick {
        &full[..2]
    } else if quick {
        &full[..3]
    } else {
        full
    };
    let gpu_c = c_list("PULSEFIT_BENCH_GPU_C", gpu_default);
    let adapter = match &gpu {
        Some(g) => format!(
            "{} ({:?}, {:?})",
            g.adapter_info().name,
            g.adapter_info().device_type,
            g.adapter_info().backend
        ),
        None => "none".into(),
    };

    let (ops, tr) = ops_per_sample(&model);
    let (cores, lanes, widest, ghz, cpu_name) = machine();
    // peak: 2 FMA ports × 2 flops per FMA per lane per cycle
    let peak_kernel = cores as f64 * lanes as f64 * 2.0 * fma_ports(lanes) * ghz * 1e9;
    let peak_widest = cores as f64 * widest as f64 * 2.0 * fma_ports(widest) * ghz * 1e9;
    println!(
        "pulsefit batch bench: model {} (NL={}, M={}), N = {N}, {np} parameters",
        FULL.join("+"),
        model.config.nl,
        model.config.m
    );
    println!("CPU: {cpu_name}, {cores} cores @ {ghz:.2} GHz (/proc/cpuinfo 'cpu MHz'), kernel SIMD {lanes} f32 lanes (widest ISA {widest})");
    println!("GPU adapter: {adapter}");
    println!("ops/sample (kernel count, FMA = 2): {ops}; GPU transcendental calls/sample: {tr} (CPU: 0, polynomials)");
    println!(
        "arithmetic limit: cores × lanes × FMA ports ({}) × 2 flops × clock = {:.2e} op/s (kernel ISA) → {:.2e} cand-samples/s; {:.2e} op/s with the widest ISA → {:.2e}",
        fma_ports_why(),
        peak_kernel,
        peak_kernel / ops as f64,
        peak_widest,
        peak_widest / ops as f64
    );
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at start: {}", load.trim());

    // scalar: the f64 reference on one thread, 2 candidates
    let c2 = candidates(&model, &truth, 2, 11);
    let t = Instant::now();
    let _ = reference_j(&model, &y, RIG_FS, &c2, false);
    let scalar = 2.0 * N as f64 / t.elapsed().as_secs_f64();

    let mut cpu = CpuBatch::new();
    let _ = cpu.evaluate(&model, &y, RIG_FS, &c2[..np]);
    if let Some(g) = gpu.as_mut() {
        let _ = g.evaluate(&model, &y, RIG_FS, &c2[..np]); // compile + upload
    }
    println!();
    println!("| C | GPU cand-samples/s | CPU cand-samples/s (wall) | CPU per core-second | CPU per core / limit per core | scalar f64 (1 thread) | GPU/scalar | CPU/scalar | GPU/CPU |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let limit_per_core = peak_kernel / ops as f64 / cores as f64;
    let all: Vec<usize> = {
        let mut v: Vec<usize> = cpu_c.iter().chain(gpu_c.iter()).copied().collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    for &c in &all {
        let cands = candidates(&model, &truth, c, 100 + c as u64);
        let work = c as f64 * N as f64;
        let (mut cpu_rate, mut cpu_core) = (f64::NAN, f64::NAN);
        if cpu_c.contains(&c) {
            let (t0, u0) = (Instant::now(), cpu_seconds());
            let _ = cpu.evaluate(&model, &y, RIG_FS, &cands).unwrap();
            let (dt, du) = (t0.elapsed().as_secs_f64(), cpu_seconds() - u0);
            cpu_rate = work / dt;
            cpu_core = work / du.max(0.01);
        }
        let mut gpu_rate = f64::NAN;
        if let (Some(g), true) = (gpu.as_mut(), gpu_c.contains(&c)) {
            let t0 = Instant::now();
            let _ = g.evaluate(&model, &y, RIG_FS, &cands).unwrap();
            gpu_rate = work / t0.elapsed().as_secs_f64();
        }
        let f = |v: f64| {
            if v.is_nan() {
                "–".to_string()
            } else {
                format!("{v:.3e}")
            }
        };
        let r = |a: f64, b: f64| {
            if a.is_nan() || b.is_nan() {
                "–".to_string()
            } else {
                format!("{:.1}", a / b)
            }
        };
        println!(
            "| {c} | {} | {} | {} | {} | {} | {} | {} | {} |",
            f(gpu_rate),
            f(cpu_rate),
            f(cpu_core),
            if cpu_core.is_nan() {
                "–".to_string()
            } else {
                format!("{:.0} %", 100.0 * cpu_core / limit_per_core)
            },
            f(scalar),
            r(gpu_rate, scalar),
            r(cpu_rate, scalar),
            r(gpu_rate, cpu_rate)
        );
    }
    kernel_vs_description(&mut cpu, &y);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("\nload average at end: {} (other jobs share these cores: the per-core-second column is the load-independent one)", load.trim());
}

/// rev_pulse's hand-tuned tile kernel against its description's generated tile program
/// (rotation+mesh+rev_pulse, C = 256): does the hand kernel pay?
fn kernel_vs_description(cpu: &mut CpuBatch, y: &[f64]) {
    use pulsefit::model::effects::{effect_by_name, FormulaEffect, RevPulse};
    use pulsefit::model::Effect;
    let cfg = ModelConfig::default();
    let (hand, truth) = model_with_truth(&["rotation", "mesh", "rev_pulse"], cfg.clone());
    let specs = RevPulse::new(&cfg).params(&cfg);
    let desc = FormulaEffect::new("rev_pulse_f", RevPulse::TERM, specs, &[], &cfg).unwrap();
    let effects: Vec<Box<dyn Effect>> = vec![
        effect_by_name("rotation", &cfg).unwrap(),
        effect_by_name("mesh", &cfg).unwrap(),
        Box::new(desc),
    ];
    let gen = Model::from_effects(effects, cfg).unwrap();
    let c = 256;
    let ch = candidates(&hand, &truth, c, 5);
    // the same candidates by parameter name
    let cg: Vec<f64> = ch
        .chunks(hand.n_params())
        .flat_map(|x| {
            gen.params
                .specs
                .iter()
                .map(|p| x[hand.params.idx(&p.name)])
                .collect::<Vec<_>>()
        })
        .collect();
    println!(
        "\n| rotation+mesh+rev_pulse, C = {c} | CPU cand-samples per core-second |\n|---|---:|"
    );
    for (name, m, cands) in [
        ("hand-tuned kernel", &hand, &ch),
        ("description (tile program)", &gen, &cg),
    ] {
        let _ = cpu.evaluate(m, y, RIG_FS, &cands[..m.n_params()]);
        let u0 = cpu_seconds();
        let _ = cpu.evaluate(m, y, RIG_FS, cands).unwrap();
        let du = cpu_seconds() - u0;
        println!(
            "| {name} | {:.3e} |",
            c as f64 * y.len() as f64 / du.max(0.01)
        );
    }
}

/// The model of `names` with `described` built from their descriptions (generated kernels).
fn with_described(names: &[&str], described: &[&str], cfg: &ModelConfig) -> Model {
    use pulsefit::model::effects::{effect_by_name, DescribedEffect};
    use pulsefit::model::Effect;
    let effects: Vec<Box<dyn Effect>> = names
        .iter()
        .map(|n| {
            let hand = effect_by_name(n, cfg).unwrap();
            // speed_profile (piecewise in t) has no description: its hand kernels stay
            match hand.description(cfg).filter(|_| described.contains(n)) {
                Some(d) => Box::new(DescribedEffect::new(n, d, cfg).unwrap()) as Box<dyn Effect>,
                None => hand,
            }
        })
        .collect();
    Model::from_effects(effects, cfg.clone()).unwrap()
}

/// The catalog's kernels against the kernels generated from the descriptions, N = 614,400:
/// the full model (one effect generated at a time, then all), then the whole catalog for
/// the effects the full model lacks; CPU per core-second and the GPU adapter (wall). Which
/// hand kernels still pay; an effect whose catalog kernel is already the generated one
/// (`GeneratedKernels`) compares the generated kernel with itself.
fn described_vs_hand() {
    let c = c_list("PULSEFIT_BENCH_C", &[256])[0];
    let mut gpu = GpuBatch::new(true).ok();
    let adapter = gpu.as_ref().map_or("none".to_string(), |g| {
        format!("{} ({:?})", g.adapter_info().name, g.adapter_info().backend)
    });
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "described vs hand kernels: N = {N}, C = {c}; GPU adapter: {adapter}; load average at start: {}",
        load.trim()
    );
    let catalog = pulsefit::model::CATALOG;
    let others: Vec<&str> = catalog
        .iter()
        .copied()
        .filter(|e| !FULL.contains(e))
        .collect();
    described_rows(&mut gpu, FULL, FULL, c);
    described_rows(&mut gpu, catalog, &others, c);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("\nload average at end: {}", load.trim());
}

/// Timed runs per row, backend and side (hand, generated; the best is reported):
/// PULSEFIT_BENCH_REPS, 3 by default.
fn reps() -> usize {
    c_list("PULSEFIT_BENCH_REPS", &[3])[0].max(1)
}

/// The rows asked for (PULSEFIT_BENCH_ROWS=rotation,mesh,all: those effects generated
/// alone, `all` the row with every effect generated); every row without it.
fn row_wanted(label: &str) -> bool {
    match std::env::var("PULSEFIT_BENCH_ROWS") {
        Ok(v) => v.split(',').any(|r| {
            let r = r.trim();
            label == format!("{r} generated") || (r == "all" && label == "all generated")
        }),
        Err(_) => true,
    }
}

/// Candidate-samples per second of `m` on `eval` (`cpu`: per CPU-second of this process,
/// else wall), one timed run.
fn rate(eval: &mut dyn BatchEvaluator, m: &Model, y: &[f64], cands: &[f64], cpu: bool) -> f64 {
    let work = (cands.len() / m.n_params()) as f64 * y.len() as f64;
    let (t0, u0) = (Instant::now(), cpu_seconds());
    let _ = eval.evaluate(m, y, RIG_FS, cands).unwrap();
    let (dt, du) = (t0.elapsed().as_secs_f64(), cpu_seconds() - u0);
    if cpu {
        work / du.max(0.01)
    } else {
        work / dt
    }
}

/// One table: model `names` with each of `each` generated alone, then all generated;
/// each row against the all-hand model in the same row, runs alternated hand, generated,
/// hand, … (REPS each, best kept) so that a change of the shared machine's load between
/// rows does not enter the ratio.
fn described_rows(gpu: &mut Option<GpuBatch>, names: &[&str], each: &[&str], c: usize) {
    let cfg = ModelConfig::default();
    let (truth, xt) = model_with_truth(names, cfg.clone());
    let y = record(&truth, &xt, N, 7);
    let ct = candidates(&truth, &xt, c, 21);
    println!("\nmodel {}:", names.join("+"));
    let mut rows: Vec<(String, Vec<&str>)> = Vec::new();
    for &e in each {
        rows.push((format!("{e} generated"), vec![e]));
    }
    rows.push(("all generated".into(), names.to_vec()));
    println!("\n| kernels | CPU hand per core-second | CPU generated per core-second | GPU hand | GPU generated | CPU vs hand | GPU vs hand |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let hand = with_described(names, &[], &cfg);
    let mut cpu = CpuBatch::new();
    let cands_of = |m: &Model| -> Vec<f64> {
        ct.chunks(truth.n_params())
            .flat_map(|x| {
                m.params
                    .specs
                    .iter()
                    .map(|p| x[truth.params.idx(&p.name)])
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let ch = cands_of(&hand);
    for (label, described) in &rows {
        if !row_wanted(label) {
            continue;
        }
        let m = with_described(names, described, &cfg);
        let cg = cands_of(&m);
        let (nh, ng) = (hand.n_params(), m.n_params());
        let _ = cpu.evaluate(&hand, &y, RIG_FS, &ch[..nh]).unwrap();
        let _ = cpu.evaluate(&m, &y, RIG_FS, &cg[..ng]).unwrap();
        let (mut ch_best, mut cg_best) = (0.0f64, 0.0f64);
        for _ in 0..reps() {
            ch_best = ch_best.max(rate(&mut cpu, &hand, &y, &ch, true));
            cg_best = cg_best.max(rate(&mut cpu, &m, &y, &cg, true));
        }
        let (mut gh_best, mut gg_best) = (f64::NAN, f64::NAN);
        if let Some(g) = gpu.as_mut() {
            // compile + upload
            let _ = g.evaluate(&hand, &y, RIG_FS, &ch[..nh]).unwrap();
            let _ = g.evaluate(&m, &y, RIG_FS, &cg[..ng]).unwrap();
            (gh_best, gg_best) = (0.0, 0.0);
            for _ in 0..reps() {
                gh_best = gh_best.max(rate(g, &hand, &y, &ch, false));
                gg_best = gg_best.max(rate(g, &m, &y, &cg, false));
            }
        }
        let f = |v: f64| {
            if v.is_nan() {
                "–".to_string()
            } else {
                format!("{v:.3e}")
            }
        };
        let r = |a: f64, b: f64| {
            if a.is_nan() || b.is_nan() {
                "–".to_string()
            } else {
                format!("{:.2}", a / b)
            }
        };
        println!(
            "| {label} | {} | {} | {} | {} | {} | {} |",
            f(ch_best),
            f(cg_best),
            f(gh_best),
            f(gg_best),
            r(cg_best, ch_best),
            r(gg_best, gh_best)
        );
    }
}

/// FMA issue ports for vectors of `lanes` f32: 2, except 512-bit vectors on AMD Zen 4
/// (family 25), which runs them on its two 256-bit pipes together (one a cycle).
fn fma_ports(lanes: usize) -> f64 {
    if lanes >= 16 && zen4() {
        1.0
    } else {
        2.0
    }
}

fn fma_ports_why() -> &'static str {
    if zen4() {
        "2; 1 for 512-bit vectors on this Zen 4, whose 256-bit pipes run them in pairs"
    } else {
        "2"
    }
}

/// AMD family 25 (Zen 3/4; only Zen 4 has AVX-512).
fn zen4() -> bool {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |k: &str| {
        info.lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split(':').nth(1))
            .map(|v| v.trim().to_string())
            .unwrap_or_default()
    };
    field("vendor_id") == "AuthenticAMD" && field("cpu family") == "25"
}

fn no_gpu() -> bool {
    std::env::var("PULSEFIT_BENCH_NO_GPU").is_ok_and(|v| v == "1")
}

/// The CPU path on each SIMD level this CPU has (forced in turn), the full model, one C:
/// candidate-samples per core-second against that level's arithmetic limit per core
/// (lanes × 2 FMA ports × 2 flops × clock / ops per sample), and against AVX2.
fn simd_levels() {
    use pulsefit::batch::cpu::{detected_simd, force_simd, SimdLevel};
    let (model, truth) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &truth, N, 7);
    let c = c_list("PULSEFIT_BENCH_C", &[256])[0];
    let cands = candidates(&model, &truth, c, 100 + c as u64);
    let (ops, _) = ops_per_sample(&model);
    let (cores, _, _, ghz, cpu_name) = machine();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "SIMD levels: model {}, N = {N}, C = {c}; CPU: {cpu_name}, {cores} cores @ {ghz:.2} GHz; \
         {ops} ops/sample; widest level here: {}; FMA ports: {}; load average at start: {}",
        FULL.join("+"),
        detected_simd().name(),
        fma_ports_why(),
        load.trim()
    );
    println!("\n| level | f32 lanes | CPU cand-samples/s (wall) | CPU per core-second | limit per core (this level) | per core / limit | per core vs avx2 |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let mut cpu = CpuBatch::new();
    let mut avx2_core = f64::NAN;
    let mut j_first: Option<Vec<f64>> = None;
    for want in [SimdLevel::Scalar, SimdLevel::Avx2, SimdLevel::Avx512] {
        if want > detected_simd() {
            println!(
                "| {} | {} | – | – | – | – | (this CPU lacks it) |",
                want.name(),
                want.lanes()
            );
            continue;
        }
        let l = force_simd(Some(want));
        let _ = cpu.evaluate(&model, &y, RIG_FS, &cands[..model.n_params()]);
        // best of 3 by CPU time (other jobs share the cores); scalar once (its mul_add is a
        // libm call per sample: minutes a run)
        let (mut best_wall, mut best_core) = (0.0f64, 0.0f64);
        for _ in 0..if l == SimdLevel::Scalar { 1 } else { 3 } {
            let (t0, u0) = (Instant::now(), cpu_seconds());
            let j = cpu.evaluate(&model, &y, RIG_FS, &cands).unwrap();
            let (dt, du) = (t0.elapsed().as_secs_f64(), cpu_seconds() - u0);
            let work = c as f64 * N as f64;
            best_wall = best_wall.max(work / dt);
            best_core = best_core.max(work / du.max(0.01));
            match &j_first {
                None => j_first = Some(j),
                Some(j0) => assert!(
                    j0.iter().zip(&j).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{}: J differs from the first level's",
                    l.name()
                ),
            }
        }
        if l == SimdLevel::Avx2 {
            avx2_core = best_core;
        }
        let limit = l.lanes() as f64 * 2.0 * fma_ports(l.lanes()) * ghz * 1e9 / ops as f64;
        println!(
            "| {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.0} % | {} |",
            l.name(),
            l.lanes(),
            best_wall,
            best_core,
            limit,
            100.0 * best_core / limit,
            if avx2_core.is_nan() {
                "–".to_string()
            } else {
                format!("{:.2}×", best_core / avx2_core)
            }
        );
    }
    force_simd(None);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "\nJ equal to the bit on every level; load average at end: {}",
        load.trim()
    );
}
