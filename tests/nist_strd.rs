//! Validation of `pulsefit::fit::lm` on the 27 NIST StRD nonlinear regression problems
//! (`/work/shared/data/nist-strd`, see its README.md), from both certified starting points,
//! plus a unit test of the TSQR merge.
//!
//! Derivatives are analytic (checked against central differences in `jacobians_match_fd`).
//! Run: `cargo test --release --test nist_strd -- --nocapture` for the table.

use std::f64::consts::PI;
use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use pulsefit::fit::lm::{levenberg_marquardt, LeastSquaresProblem, Linearization, LmOptions};

// ---------------------------------------------------------------------------------------------
// Data files

struct Dataset {
    name: String,
    start1: Vec<f64>,
    start2: Vec<f64>,
    cert: Vec<f64>,
    cert_sd: Vec<f64>,
    cert_rss: f64,
    /// One row per observation: [y, x] or, for Nelson, [y, x1, x2].
    rows: Vec<Vec<f64>>,
}

fn data_dir() -> PathBuf {
    std::env::var_os("NIST_STRD_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            // ../shared beside the checkout (CI and here), else the workplace's copy
            let rel = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/nist-strd");
            if rel.exists() {
                rel
            } else {
                PathBuf::from("/work/shared/data/nist-strd")
            }
        })
}

fn load(name: &str) -> Dataset {
    let path = data_dir().join(format!("{name}.dat"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let lines: Vec<&str> = text.lines().collect();
    let (mut s1, mut s2, mut c, mut sd) = (vec![], vec![], vec![], vec![]);
    // Parameter rows: lines 41..40+p, `bK = start1 start2 certified sd`.
    for line in &lines[40..] {
        let t = line.trim_start();
        if !t.starts_with('b') || !t.contains('=') {
            break;
        }
        let nums: Vec<f64> = t
            .split('=')
            .nth(1)
            .unwrap()
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(nums.len(), 4, "{name}: bad parameter row {line:?}");
        s1.push(nums[0]);
        s2.push(nums[1]);
        c.push(nums[2]);
        sd.push(nums[3]);
    }
    let rss_line = lines
        .iter()
        .find(|l| l.contains("Residual Sum of Squares:"))
        .unwrap();
    let cert_rss: f64 = rss_line.split(':').nth(1).unwrap().trim().parse().unwrap();
    let rows: Vec<Vec<f64>> = lines[60..]
        .iter()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    Dataset {
        name: name.into(),
        start1: s1,
        start2: s2,
        cert: c,
        cert_sd: sd,
        cert_rss,
        rows,
    }
}

// ---------------------------------------------------------------------------------------------
// Models: f(b, x) and ∂f/∂b (analytic). `x` is the row without y.

type ModelFn = fn(&[f64], &[f64], &mut [f64]) -> f64;

fn misra1a(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[1] * x).exp();
    g[0] = 1.0 - e;
    g[1] = b[0] * x * e;
    b[0] * (1.0 - e)
}
fn chwirut(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[0] * x).exp();
    let d = b[1] + b[2] * x;
    g[0] = -x * e / d;
    g[1] = -e / (d * d);
    g[2] = -x * e / (d * d);
    e / d
}
fn lanczos(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let mut f = 0.0;
    for k in 0..3 {
        let e = (-b[2 * k + 1] * x).exp();
        g[2 * k] = e;
        g[2 * k + 1] = -b[2 * k] * x * e;
        f += b[2 * k] * e;
    }
    f
}
fn gauss(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[1] * x).exp();
    g[0] = e;
    g[1] = -b[0] * x * e;
    let mut f = b[0] * e;
    for (a, c, w) in [(2usize, 3usize, 4usize), (5, 6, 7)] {
        let u = x - b[c];
        let gg = (-u * u / (b[w] * b[w])).exp();
        g[a] = gg;
        g[c] = b[a] * gg * 2.0 * u / (b[w] * b[w]);
        g[w] = b[a] * gg * 2.0 * u * u / (b[w] * b[w] * b[w]);
        f += b[a] * gg;
    }
    f
}
fn danwood(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let xp = x.powf(b[1]);
    g[0] = xp;
    g[1] = b[0] * xp * x.ln();
    b[0] * xp
}
fn misra1b(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + b[1] * x / 2.0;
    g[0] = 1.0 - u.powi(-2);
    g[1] = b[0] * x * u.powi(-3);
    b[0] * (1.0 - u.powi(-2))
}
/// (b1 + b2 x + … + b_{nn} x^{nn-1}) / (1 + b_{nn+1} x + … ), nn numerator coefficients.
fn rational(b: &[f64], x: f64, nn: usize, g: &mut [f64]) -> f64 {
    let nd = b.len() - nn;
    let (mut num, mut den, mut xp) = (0.0, 1.0, 1.0);
    for k in 0..nn {
        num += b[k] * xp;
        xp *= x;
    }
    let mut xp = x;
    for k in 0..nd {
        den += b[nn + k] * xp;
        xp *= x;
    }
    let mut xp = 1.0;
    for gk in g.iter_mut().take(nn) {
        *gk = xp / den;
        xp *= x;
    }
    let mut xp = x;
    for k in 0..nd {
        g[nn + k] = -num * xp / (den * den);
        xp *= x;
    }
    num / den
}
fn kirby2(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    rational(b, x[0], 3, g)
}
fn hahn1(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    rational(b, x[0], 4, g)
}
fn nelson(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let e = (-b[2] * x[1]).exp();
    g[0] = 1.0;
    g[1] = -x[0] * e;
    g[2] = b[1] * x[0] * x[1] * e;
    b[0] - b[1] * x[0] * e
}
fn mgh17(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e4 = (-x * b[3]).exp();
    let e5 = (-x * b[4]).exp();
    g[0] = 1.0;
    g[1] = e4;
    g[2] = e5;
    g[3] = -b[1] * x * e4;
    g[4] = -b[2] * x * e5;
    b[0] + b[1] * e4 + b[2] * e5
}
fn misra1c(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + 2.0 * b[1] * x;
    let s = u.sqrt();
    g[0] = 1.0 - 1.0 / s;
    g[1] = b[0] * x / (u * s);
    b[0] * (1.0 - 1.0 / s)
}
fn misra1d(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + b[1] * x;
    g[0] = b[1] * x / u;
    g[1] = b[0] * x / (u * u);
    b[0] * b[1] * x / u
}
fn roszman1(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = x - b[3];
    let q = u * u + b[2] * b[2];
    g[0] = 1.0;
    g[1] = -x;
    g[2] = -u / (PI * q);
    g[3] = -b[2] / (PI * q);
    b[0] - b[1] * x - (b[2] / u).atan() / PI
}
fn enso(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let a0 = 2.0 * PI * x / 12.0;
    g[0] = 1.0;
    g[1] = a0.cos();
    g[2] = a0.sin();
    let mut f = b[0] + b[1] * a0.cos() + b[2] * a0.sin();
    for (per, c, s) in [(3usize, 4usize, 5usize), (6, 7, 8)] {
        let a = 2.0 * PI * x / b[per];
        let (sa, ca) = a.sin_cos();
        g[c] = ca;
        g[s] = sa;
        g[per] = (-b[c] * sa + b[s] * ca) * (-a / b[per]);
        f += b[c] * ca + b[s] * sa;
    }
    f
}
fn mgh09(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let n = x * x + x * b[1];
    let d = x * x + x * b[2] + b[3];
    g[0] = n / d;
    g[1] = b[0] * x / d;
    g[2] = -b[0] * n * x / (d * d);
    g[3] = -b[0] * n / (d * d);
    b[0] * n / d
}
fn rat42(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (b[1] - b[2] * x).exp();
    let u = 1.0 + e;
    g[0] = 1.0 / u;
    g[1] = -b[0] * e / (u * u);
    g[2] = b[0] * x * e / (u * u);
    b[0] / u
}
fn mgh10(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let w = x + b[2];
    let e = (b[1] / w).exp();
    g[0] = e;
    g[1] = b[0] * e / w;
    g[2] = -b[0] * e * b[1] / (w * w);
    b[0] * e
}
fn eckerle4(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let z = (x - b[2]) / b[1];
    let e = (-0.5 * z * z).exp();
    g[0] = e / b[1];
    g[1] = b[0] * e * (z * z - 1.0) / (b[1] * b[1]);
    g[2] = b[0] * e * z / (b[1] * b[1]);
    b[0] / b[1] * e
}
fn rat43(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (b[1] - b[2] * x).exp();
    let u = 1.0 + e;
    let w = u.powf(-1.0 / b[3]);
    g[0] = w;
    g[1] = -b[0] / b[3] * w / u * e;
    g[2] = b[0] / b[3] * w / u * e * x;
    g[3] = b[0] * w * u.ln() / (b[3] * b[3]);
    b[0] * w
}
fn bennett5(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = b[1] + x;
    let w = u.powf(-1.0 / b[2]);
    g[0] = w;
    g[1] = -b[0] / b[2] * w / u;
    g[2] = b[0] * w * u.ln() / (b[2] * b[2]);
    b[0] * w
}

/// name → (model, residual taken in log y)
const PROBLEMS: &[(&str, ModelFn, bool)] = &[
    ("Misra1a", misra1a, false),
    ("Chwirut2", chwirut, false),
    ("Chwirut1", chwirut, false),
    ("Lanczos3", lanczos, false),
    ("Gauss1", gauss, false),
    ("Gauss2", gauss, false),
    ("DanWood", danwood, false),
    ("Misra1b", misra1b, false),
    ("Kirby2", kirby2, false),
    ("Hahn1", hahn1, false),
    ("Nelson", nelson, true),
    ("MGH17", mgh17, false),
    ("Lanczos1", lanczos, false),
    ("Lanczos2", lanczos, false),
    ("Gauss3", gauss, false),
    ("Misra1c", misra1c, false),
    ("Misra1d", misra1d, false),
    ("Roszman1", roszman1, false),
    ("ENSO", enso, false),
    ("MGH09", mgh09, false),
    ("Thurber", hahn1, false),
    ("BoxBOD", misra1a, false),
    ("Rat42", rat42, false),
    ("MGH10", mgh10, false),
    ("Eckerle4", eckerle4, false),
    ("Rat43", rat43, false),
    ("Bennett5", bennett5, false),
];

struct Nist {
    p: usize,
    model: ModelFn,
    /// (target, x…): target = y, or ln y for Nelson.
    obs: Vec<(f64, Vec<f64>)>,
}

impl Nist {
    fn new(ds: &Dataset, model: ModelFn, log_y: bool) -> Self {
        let obs = ds
            .rows
            .iter()
            .map(|r| (if log_y { r[0].ln() } else { r[0] }, r[1..].to_vec()))
            .collect();
        Nist {
            p: ds.cert.len(),
            model,
            obs,
        }
    }
}

impl LeastSquaresProblem for Nist {
    fn n_params(&self) -> usize {
        self.p
    }
    fn cost(&self, b: &[f64]) -> f64 {
        let mut g = vec![0.0; self.p];
        self.obs
            .iter()
            .map(|(t, x)| ((self.model)(b, x, &mut g) - t).powi(2))
            .sum()
    }
    fn linearize(&self, b: &[f64]) -> Linearization {
        let n = self.obs.len();
        let mut j = DMatrix::zeros(n, self.p);
        let mut r = DVector::zeros(n);
        let mut g = vec![0.0; self.p];
        for (i, (t, x)) in self.obs.iter().enumerate() {
            r[i] = (self.model)(b, x, &mut g) - t;
            for k in 0..self.p {
                j[(i, k)] = g[k];
            }
        }
        Linearization::from_dense(&j, &r)
    }
}

// ---------------------------------------------------------------------------------------------
// Scoring

fn lre(x: f64, c: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    let rel = if c != 0.0 {
        ((x - c) / c).abs()
    } else {
        x.abs()
    };
    if rel == 0.0 {
        11.0
    } else {
        (-rel.log10()).clamp(0.0, 11.0)
    }
}

fn min_lre(x: &[f64], c: &[f64]) -> f64 {
    x.iter()
        .zip(c)
        .map(|(a, b)| lre(*a, *b))
        .fold(11.0, f64::min)
}

/// The "best solver" protocol: tight tolerances, many iterations.
fn tight() -> LmOptions {
    // ftol = 0 means "at machine precision" (the solver clamps it to ε); with ftol = 1e-15 all
    // 54 pairs still pass, but ENSO start 1 stops at 6.6 digits instead of 8.
    LmOptions {
        max_iter: 20_000,
        ftol: 0.0,
        xtol: 1e-15,
        gtol: 0.0,
        ..LmOptions::default()
    }
}

/// Known-hard (problem, start) pairs allowed below LRE 6, each with the reason. Keep empty
/// unless a real attempt failed.
const KNOWN_HARD: &[(&str, usize, &str)] = &[];

struct Row {
    name: String,
    start: usize,
    lre_x: f64,
    lre_rss: f64,
    iters: usize,
    evals: usize,
    reason: String,
}

fn run_one(
    ds: &Dataset,
    model: ModelFn,
    log_y: bool,
    start: usize,
) -> (Row, pulsefit::fit::lm::LmResult) {
    let prob = Nist::new(ds, model, log_y);
    let x0 = if start == 1 { &ds.start1 } else { &ds.start2 };
    let res = levenberg_marquardt(&prob, x0, &tight());
    let row = Row {
        name: ds.name.clone(),
        start,
        lre_x: min_lre(&res.x, &ds.cert),
        lre_rss: lre(res.cost, ds.cert_rss),
        iters: res.iterations,
        evals: res.evaluations,
        reason: res.reason.clone(),
    };
    (row, res)
}

#[test]
fn nist_strd_all_problems_both_starts() {
    let mut rows = vec![];
    let mut failures = vec![];
    for &(name, model, log_y) in PROBLEMS {
        let ds = load(name);
        for start in [1, 2] {
            let (row, _res) = run_one(&ds, model, log_y, start);
            let hard = KNOWN_HARD.iter().any(|(n, s, _)| *n == name && *s == start);
            if row.lre_x < 6.0 && !hard {
                failures.push(format!("{name} start {start}: LRE {:.2}", row.lre_x));
            }
            rows.push(row);
        }
    }
    println!(
        "\n{:<10} {:>5} {:>8} {:>8} {:>7} {:>7}  reason",
        "problem", "start", "LRE(x)", "LRE(RSS)", "iters", "evals"
    );
    for r in &rows {
        let rss = if r.name == "Lanczos1" {
            "  (n/a)".to_string()
        } else {
            format!("{:8.2}", r.lre_rss)
        };
        println!(
            "{:<10} {:>5} {:>8.2} {:>8} {:>7} {:>7}  {}",
            r.name, r.start, r.lre_x, rss, r.iters, r.evals, r.reason
        );
    }
    let passed = rows.iter().filter(|r| r.lre_x >= 6.0).count();
    println!(
        "{passed}/{} (problem, start) pairs reach LRE >= 6",
        rows.len()
    );
    assert!(failures.is_empty(), "below LRE 6: {failures:?}");
}

/// The covariance: certified standard deviations reproduced to ≥ 3 digits.
#[test]
fn nist_strd_standard_deviations() {
    for name in [
        "Misra1a", "Chwirut2", "DanWood", "Kirby2", "ENSO", "Thurber", "Rat43", "Eckerle4",
    ] {
        let &(_, model, log_y) = PROBLEMS.iter().find(|p| p.0 == name).unwrap();
        let ds = load(name);
        let (_, res) = run_one(&ds, model, log_y, 2);
        assert!(res.covariance.is_some(), "{name}: no covariance");
        let l = min_lre(&res.stderr, &ds.cert_sd);
        println!("{name:<10} LRE(stderr) = {l:.2}");
        assert!(
            l >= 3.0,
            "{name}: stderr {:?} vs certified {:?}",
            res.stderr,
            ds.cert_sd
        );
    }
}

/// Analytic Jacobians agree with central differences at both starts and the certified point.
#[test]
fn jacobians_match_fd() {
    for &(name, model, _) in PROBLEMS {
        let ds = load(name);
        let p = ds.cert.len();
        for b in [&ds.start1, &ds.start2, &ds.cert] {
            for row in ds.rows.iter().step_by(7) {
                let x = &row[1..];
                let mut g = vec![0.0; p];
                let mut tmp = vec![0.0; p];
                model(b, x, &mut g);
                for k in 0..p {
                    let h = if b[k] != 0.0 { 1e-6 * b[k].abs() } else { 1e-8 };
                    let mut bp = b.clone();
                    let mut bm = b.clone();
                    bp[k] += h;
                    bm[k] -= h;
                    let fd = (model(&bp, x, &mut tmp) - model(&bm, x, &mut tmp)) / (2.0 * h);
                    let f = model(b, x, &mut tmp);
                    let scale = g[k].abs().max(fd.abs());
                    // relative truncation error, plus the rounding error of the difference
                    let tol = 1e-5 * scale + 1e-8 * (f.abs() + 1.0) / h;
                    assert!(
                        (fd - g[k]).abs() <= tol,
                        "{name} ∂f/∂b{} at {b:?}, x={x:?}: analytic {} fd {}",
                        k + 1,
                        g[k],
                        fd
                    );
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// TSQR merge

fn rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

#[test]
fn merge_matches_from_dense() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(12345);
    let (n, p) = (1000, 7);
    let j = DMatrix::from_fn(n, p, |_, k| rng.gen_range(-1.0..1.0) * (1.0 + k as f64));
    let r = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
    let dense = Linearization::from_dense(&j, &r);

    // Five uneven row-major chunks.
    let bounds = [0, 150, 420, 600, 777, 1000];
    let parts: Vec<Linearization> = bounds
        .windows(2)
        .map(|w| {
            let rows: Vec<f64> = (w[0]..w[1])
                .flat_map(|i| (0..p).map(move |k| (i, k)))
                .map(|(i, k)| j[(i, k)])
                .collect();
            let res: Vec<f64> = (w[0]..w[1]).map(|i| r[i]).collect();
            Linearization::from_rows(&rows, &res, p)
        })
        .collect();
    let merged = Linearization::merge(parts);
    assert_eq!(merged.n_obs, n);
    assert!((merged.cost - dense.cost).abs() <= 1e-12 * dense.cost);

    let jtj = j.tr_mul(&j);
    let rtr_d = dense.r.tr_mul(&dense.r);
    let rtr_m = merged.r.tr_mul(&merged.r);
    assert!(rel_err(&rtr_d, &jtj) < 1e-10, "dense RᵀR vs JᵀJ");
    assert!(rel_err(&rtr_m, &rtr_d) < 1e-10, "merged RᵀR vs dense");
    // Rᵀ Qᵀr = Jᵀ r for both.
    let jtr = DMatrix::from_column_slice(p, 1, j.tr_mul(&r).as_slice());
    let g_d = DMatrix::from_column_slice(p, 1, dense.gradient().as_slice());
    let g_m = DMatrix::from_column_slice(p, 1, merged.gradient().as_slice());
    assert!(rel_err(&g_d, &jtr) < 1e-10);
    assert!(rel_err(&g_m, &g_d) < 1e-10);

    // Same LM step.
    let d: Vec<f64> = (0..p).map(|k| j.column(k).norm()).collect();
    for lambda in [0.0, 1e-3, 1.0] {
        let sd = dense.damped_step(lambda, &d);
        let sm = merged.damped_step(lambda, &d);
        // reference: normal equations on this well-conditioned J
        let mut a = jtj.clone();
        for k in 0..p {
            a[(k, k)] += lambda * d[k] * d[k];
        }
        let reference = a.lu().solve(&(-j.tr_mul(&r))).unwrap();
        assert!(
            (&sd - &reference).norm() < 1e-10 * reference.norm(),
            "dense step λ={lambda}"
        );
        assert!(
            (&sm - &sd).norm() < 1e-10 * sd.norm(),
            "merged step λ={lambda}"
        );
    }

    // Parallel helper gives the same system.
    let par = Linearization::par_from_chunks(5, |c| {
        let (a, b) = (bounds[c], bounds[c + 1]);
        Linearization::from_dense(
            &j.rows(a, b - a).into_owned(),
            &r.rows(a, b - a).into_owned(),
        )
    });
    assert!(rel_err(&par.r.tr_mul(&par.r), &rtr_d) < 1e-10);
    // Fewer rows than parameters in a chunk is allowed.
    let tiny = Linearization::from_rows(&vec![1.0; 2 * p], &[1.0, 2.0], p);
    assert_eq!(tiny.r.nrows(), p);
}

/// Masks, bounds, no free parameters, NaN regions.
#[test]
fn fixed_bounds_and_edge_cases() {
    let &(_, model, _) = PROBLEMS.iter().find(|p| p.0 == "Misra1a").unwrap();
    let ds = load("Misra1a");
    let prob = Nist::new(&ds, model, false);
    // b1 fixed at its certified value: b2 goes to the certified one, b1 does not move.
    let o = LmOptions {
        fixed: Some(vec![true, false]),
        ..tight()
    };
    let res = levenberg_marquardt(&prob, &[ds.cert[0], ds.start1[1]], &o);
    assert_eq!(res.x[0], ds.cert[0]);
    assert!(lre(res.x[1], ds.cert[1]) > 6.0, "{res:?}");
    assert_eq!(res.stderr[0], 0.0);
    assert!(res.stderr[1] > 0.0);
    // Lower bound on b2 above its optimum: ends on the bound, b1 at its profile optimum.
    let lb = 1.1 * ds.cert[1];
    let o = LmOptions {
        lower: Some(vec![f64::NEG_INFINITY, lb]),
        ..tight()
    };
    let res = levenberg_marquardt(&prob, &ds.start1, &o);
    assert!(res.converged, "{res:?}");
    assert_eq!(res.x[1], lb);
    let o = LmOptions {
        fixed: Some(vec![false, true]),
        ..tight()
    };
    let prof = levenberg_marquardt(&prob, &[ds.start1[0], lb], &o);
    assert!(lre(res.x[0], prof.x[0]) > 8.0, "{res:?} vs {prof:?}");
    // Nothing free.
    let o = LmOptions {
        fixed: Some(vec![true, true]),
        ..tight()
    };
    let res = levenberg_marquardt(&prob, &ds.start1, &o);
    assert!(res.converged && res.x == ds.start1 && res.iterations == 0);
    // Bennett5 is NaN for b2 + x < 0 … start where big steps hit NaN: must still converge.
    let &(_, model, _) = PROBLEMS.iter().find(|p| p.0 == "Bennett5").unwrap();
    let ds = load("Bennett5");
    let prob = Nist::new(&ds, model, false);
    assert!(prob.cost(&[ds.start1[0], -100.0, ds.start1[2]]).is_nan());
    let res = levenberg_marquardt(&prob, &ds.start1, &tight());
    assert!(res.converged && res.cost.is_finite());
}
