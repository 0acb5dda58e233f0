//! One test per defect of issue 29's model files and formulas (each failed before the
//! checks of `model::spec`): through the binary, a one-effect model file added to
//! `rotation,mesh` on a 2-s record must exit 2 with one `error:` line naming the file, the
//! effect and the field, never an "internal error"; a fit whose cost is not finite is no
//! fit. Caps: docs/INPUT_LIMITS.md, "Model files".

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pulsefit"))
}

/// Run with a guard: a run past `limit` is killed and reported as a hang (the 3,000-term
/// model ran without end before the caps).
fn run_limited(args: &[&str], limit: Duration) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    let err_path = dir.path().join("stderr");
    let mut child = bin()
        .args(args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .expect("run pulsefit");
    let t0 = Instant::now();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code().unwrap_or(-1);
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: still running after {limit:?} (no cap, no refusal)");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    (code, std::fs::read_to_string(&err_path).unwrap_or_default())
}

fn run(args: &[&str]) -> (i32, String) {
    run_limited(args, Duration::from_secs(300))
}

/// Exit 2, one `error:` line holding every word; no caught panic.
fn refused(args: &[&str], words: &[&str]) -> String {
    let (code, err) = run_limited(args, Duration::from_secs(120));
    assert!(
        !err.contains("internal error") && !err.contains("panicked"),
        "{args:?}: {err}"
    );
    assert_eq!(code, 2, "{args:?}: exit {code}: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{args:?}: want one error line: {err}");
    for w in words {
        assert!(lines[0].contains(w), "{args:?}: {:?} lacks {w:?}", lines[0]);
    }
    lines[0].to_string()
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A 2-s healthy synthetic record in `d`.
fn record(d: &Path) -> PathBuf {
    let p = d.join("r.npy");
    let (code, err) = run(&[
        "synth",
        "--preset",
        "healthy",
        "--out",
        &s(&p),
        "--duration",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    p
}

/// A model file holding one `[[effect]]` named `u`.
fn effect_file(d: &Path, name: &str, term: &str, params: &str) -> PathBuf {
    let p = d.join(name);
    std::fs::write(
        &p,
        format!("[[effect]]\nname = \"u\"\nterm = \"{term}\"\nparams = [ {params} ]\n"),
    )
    .unwrap();
    p
}

/// `fit REC --model rotation,mesh,FILE` must be refused naming the file, `u` and `words`.
fn fit_refused(d: &Path, file: &Path, words: &[&str]) -> String {
    let r = record(d);
    let model = format!("rotation,mesh,{}", s(file));
    let json = d.join("out.json");
    let mut all = vec![file.file_name().unwrap().to_str().unwrap(), "effect 'u'"];
    all.extend(words);
    let line = refused(
        &[
            "fit",
            &s(&r),
            "--model",
            &model,
            "--json",
            &s(&json),
            "--backend",
            "cpu",
        ],
        &all,
    );
    assert!(!json.exists(), "a refused fit wrote {json:?}");
    line
}

#[test]
fn bounds_upside_down_are_refused_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    // without a default: 0.clamp(5, -5) was the caught panic "min > max"
    let f = effect_file(
        d.path(),
        "upside.toml",
        "a * cos(order(1))",
        r#"{ name = "a", unit = "Pa", lower = 5.0, upper = -5.0 }"#,
    );
    fit_refused(
        d.path(),
        &f,
        &["parameter 'a'", "'lower' = 5", "'upper' = -5"],
    );
}

#[test]
fn non_finite_bounds_and_defaults_outside_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = effect_file(
        d.path(),
        "nan.toml",
        "a * cos(order(1))",
        r#"{ name = "a", unit = "Pa", lower = nan, upper = 1.0 }"#,
    );
    fit_refused(
        d.path(),
        &f,
        &["parameter 'a'", "'lower' = NaN", "not finite"],
    );
    let f = effect_file(
        d.path(),
        "outside.toml",
        "a * cos(order(1))",
        r#"{ name = "a", unit = "Pa", lower = 1.0, upper = 2.0, default = 3.0 }"#,
    );
    fit_refused(d.path(), &f, &["parameter 'a'", "'default' = 3", "outside"]);
}

#[test]
fn a_parameter_named_like_a_catalog_one_is_refused() {
    let d = tempfile::tempdir().unwrap();
    for (name, by) in [
        ("f_r", "shaft frequency"),
        ("zeta1", "catalog effect 'mesh'"),
        ("c0", "mean pressure"),
    ] {
        let f = effect_file(
            d.path(),
            &format!("{name}.toml"),
            &format!("a * cos(order(1)) + {name} * cos(order(3))"),
            &format!(r#"{{ name = "a", unit = "Pa" }}, {{ name = "{name}", unit = "Pa" }}"#),
        );
        fit_refused(
            d.path(),
            &f,
            &[&format!("parameter '{name}'"), by, "unique"],
        );
    }
}

#[test]
fn a_parameter_declared_twice_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = effect_file(
        d.path(),
        "twice.toml",
        "a * cos(order(1))",
        r#"{ name = "a", unit = "Pa" }, { name = "a", unit = "Pa", default = 1.0 }"#,
    );
    fit_refused(d.path(), &f, &["parameter 'a'", "declared twice"]);
    // the same name in two user effects of one model
    let p = d.path().join("two.toml");
    std::fs::write(
        &p,
        "[[effect]]\nname = \"u\"\nterm = \"a * cos(order(1))\"\nparams = [ { name = \"a\", unit = \"Pa\" } ]\n\
         [[effect]]\nname = \"v\"\nterm = \"a * cos(order(2))\"\nparams = [ { name = \"a\", unit = \"Pa\" } ]\n",
    )
    .unwrap();
    let r = record(d.path());
    refused(
        &[
            "fit",
            &s(&r),
            "--model",
            &format!("rotation,mesh,{}", s(&p)),
            "--backend",
            "cpu",
        ],
        &["two.toml", "effect 'v'", "parameter 'a'", "effect 'u'"],
    );
}

#[test]
fn a_reserved_name_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = effect_file(
        d.path(),
        "reserved.toml",
        "a * cos(order(1))",
        r#"{ name = "a", unit = "Pa" }, { name = "t", unit = "s" }"#,
    );
    fit_refused(d.path(), &f, &["parameter 't'", "reserved"]);
}

#[test]
fn formulas_not_finite_at_their_start_are_refused_naming_term_and_parameters() {
    let d = tempfile::tempdir().unwrap();
    for (i, term) in [
        "a / (cos(order(1)) - cos(order(1)))",
        "a * exp(1000 * cos(order(1)))",
        "a * sqrt(-1 - cos(order(1))^2)",
    ]
    .iter()
    .enumerate()
    {
        let f = effect_file(
            d.path(),
            &format!("inf{i}.toml"),
            term,
            r#"{ name = "a", unit = "Pa", default = 1.0 }"#,
        );
        fit_refused(d.path(), &f, &["'term'", "not finite", "a = 1"]);
    }
    // a `terms` effect: the contribution is named
    let p = d.path().join("env.toml");
    std::fs::write(
        &p,
        "[[effect]]\nname = \"u\"\nterms = [ { target = \"envelope\", orders = [1, 2], formula = \"e{m} / (cos(2*theta_rot) - cos(2*theta_rot))\" } ]\n\
         params = [ { name = \"e{m}\", orders = [1, 2], unit = \"Pa\", default = 1.0 } ]\n",
    )
    .unwrap();
    fit_refused(
        d.path(),
        &p,
        &["'terms' #1 (envelope, m = 1)", "not finite", "e1 = 1"],
    );
}

#[test]
fn three_thousand_additive_terms_are_refused_before_the_fit() {
    let d = tempfile::tempdir().unwrap();
    let term: Vec<String> = (0..3000)
        .map(|i| format!("a*cos(order({}))", i % 60 + 1))
        .collect();
    let f = effect_file(
        d.path(),
        "big.toml",
        &term.join(" + "),
        r#"{ name = "a", unit = "Pa" }"#,
    );
    fit_refused(d.path(), &f, &["'term'", "3000 additive terms", "256"]);
}

#[test]
fn the_estimated_cost_of_a_model_is_capped() {
    // two effects of 250 terms with a parameter each: within the per-formula caps, above
    // the model's cost estimate
    let d = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for e in ["u", "v"] {
        let term: Vec<String> = (0..250)
            .map(|i| format!("{e}{i}*cos(order({}))", i % 60 + 1))
            .collect();
        let params: Vec<String> = (0..250)
            .map(|i| format!("{{ name = \"{e}{i}\", unit = \"Pa\" }}"))
            .collect();
        text += &format!(
            "[[effect]]\nname = \"{e}\"\nterm = \"{}\"\nparams = [ {} ]\n",
            term.join(" + "),
            params.join(", ")
        );
    }
    let p = d.path().join("costly.toml");
    std::fs::write(&p, text).unwrap();
    let r = record(d.path());
    refused(
        &[
            "fit",
            &s(&r),
            "--model",
            &format!("rotation,mesh,{}", s(&p)),
            "--backend",
            "cpu",
        ],
        &[
            "costly.toml",
            "effect 'v'",
            "estimated",
            "operations per sample",
            "50000",
        ],
    );
}

#[test]
fn a_family_member_at_a_non_finite_frequency_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("fam.toml");
    std::fs::write(
        &p,
        "[[family]]\nname = \"huge\"\nfreq = \"1e308*k*f_r\"\nk = [1, 2]\n",
    )
    .unwrap();
    let r = record(d.path());
    refused(
        &[
            "fit",
            &s(&r),
            "--model",
            &format!("rotation,mesh,{}", s(&p)),
            "--backend",
            "cpu",
        ],
        &[
            "fam.toml",
            "family 'huge'",
            "'freq'",
            "k = 1",
            "at most 100000 f_r",
        ],
    );
}

#[test]
fn a_fit_with_a_non_finite_cost_is_not_reported_as_a_fit() {
    // finite over the first revolution (where the start is checked), overflowing from
    // t ≈ 0.7 s on: J is not finite for any a; before, exit 0 and "rel error inf %"
    let d = tempfile::tempdir().unwrap();
    let f = effect_file(
        d.path(),
        "later.toml",
        "a * exp(1000 * t)",
        r#"{ name = "a", unit = "Pa", default = 1.0 }"#,
    );
    let r = record(d.path());
    let json = d.path().join("fit.json");
    let summary = d.path().join("fit.csv");
    let model = format!("rotation,mesh,{}", s(&f));
    let line = refused(
        &[
            "fit",
            &s(&r),
            "--model",
            &model,
            "--json",
            &s(&json),
            "--backend",
            "cpu",
        ],
        &["r.npy", "not finite", "no result"],
    );
    assert!(!json.exists(), "a failed fit wrote {json:?}: {line}");
    // two records (the fleet's path): the row says error, the JSON entry has no fit
    let r2 = d.path().join("r2.npy");
    std::fs::copy(&r, &r2).unwrap();
    std::fs::copy(d.path().join("r.toml"), d.path().join("r2.toml")).unwrap();
    let (code, err) = run(&[
        "fit",
        &s(&r),
        &s(&r2),
        "--model",
        &model,
        "--json",
        &s(&json),
        "--summary",
        &s(&summary),
        "--backend",
        "cpu",
    ]);
    assert_eq!(code, 2, "{err}");
    if json.exists() {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for e in v.as_array().unwrap() {
            assert!(e.get("error").is_some() && e.get("j").is_none(), "{e}");
        }
    }
}
