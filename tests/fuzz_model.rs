//! Property tests ("fuzzing" on stable Rust) of the model-file surfaces of issue 29, as
//! tests/fuzz_inputs.rs does for the record readers: the formula parser and checker (random
//! token strings and random expression trees, as a user effect's `term` and as `terms`
//! contributions), parameter tables (bounds, defaults, names) and whole model files
//! (mutations of valid ones). Every case must give a built model within the caps, finite
//! at its start over a revolution, or a clean one-line refusal, never a panic.
//!
//! CI runs `CI_CASES` per property; the long run (`cargo test --release --test fuzz_model
//! -- --ignored`) runs `LONG_CASES` = 10,000 each (result in docs/INPUT_LIMITS.md).

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use pulsefit::model::spec::{build_model, parse_model_file};
use pulsefit::model::ModelConfig;

const CI_CASES: u32 = 300;
const LONG_CASES: u32 = 10_000;

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..Config::default()
    })
}

fn cfg() -> ModelConfig {
    ModelConfig {
        nl: 6,
        m: 6,
        teeth: 12,
        m_high: 10,
    }
}

thread_local! {
    /// Cases that built a model, on this test's thread (the runner runs here).
    static ACCEPTED: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

/// Build a model file's text; the property: no panic, and either a model whose user
/// effects are finite at the start values over a revolution (evaluated here through the
/// model, independently of the checker) or a one-line refusal.

fn check(text: &str) -> Result<(), TestCaseError> {
    let c = cfg();
    let r = std::panic::catch_unwind(|| {
        parse_model_file(text).map(|parts| build_model(&parts, &c).map_err(|e| e.to_string()))
    });
    let built = match r {
        Err(_) => return Err(TestCaseError::fail(format!("panic on {text:?}"))),
        Ok(Err(e)) | Ok(Ok(Err(e))) => {
            prop_assert!(!e.is_empty() && !e.contains('\n'), "not one line: {e:?}");
            return Ok(());
        }
        Ok(Ok(Ok(m))) => m,
    };
    // one revolution at the default speed, 64 samples: what the checker promised
    let x = built.defaults();
    let f_r = 17.5;
    let mut y = vec![0.0; 64];
    built.eval_range(&x, 64.0 * f_r, 0, &mut y);
    prop_assert!(
        y.iter().all(|v| v.is_finite()),
        "accepted but not finite at its start: {text:?}"
    );
    ACCEPTED.with(|a| a.set(a.get() + 1));
    Ok(())
}

// ---------------------------------------------------------------- formulas

fn token() -> impl Strategy<Value = String> {
    prop::sample::select(vec![
        "a",
        "b",
        "phi",
        "t",
        "theta",
        "theta_rot",
        "pi",
        "gain",
        "nosuch",
        "cos(",
        "sin(",
        "exp(",
        "sqrt(",
        "pulse(",
        "order(",
        "mesh_phase(",
        "line(",
        "(",
        ")",
        ",",
        "+",
        "-",
        "*",
        "/",
        "^",
        "1",
        "2",
        "0",
        "-1",
        "0.5",
        "1e308",
        "1e-308",
        "1000",
        "3",
        "64",
        "100000",
        "1e9",
    ])
    .prop_map(String::from)
}

fn token_string() -> impl Strategy<Value = String> {
    prop::collection::vec(token(), 0..40).prop_map(|v| v.join(" "))
}

/// Random well-formed expressions: they reach the checker's later stages and the
/// evaluation more often than token soup.
fn tree() -> impl Strategy<Value = String> {
    let leaf = prop::sample::select(vec![
        "a",
        "b",
        "t",
        "pi",
        "1",
        "0",
        "2.5",
        "1e300",
        "-3",
        "cos(order(1))",
        "sin(mesh_phase(2))",
        "cos(line(1, -1) + b)",
        "cos(theta_rot)",
        "cos(theta)",
    ])
    .prop_map(String::from);
    leaf.prop_recursive(5, 64, 4, |inner| {
        prop_oneof![
            (
                inner.clone(),
                inner.clone(),
                prop::sample::select(vec!["+", "-", "*", "/"])
            )
                .prop_map(|(l, r, op)| format!("({l} {op} {r})")),
            (inner.clone(), prop::sample::select(vec![2, 3, -1, 0, 7]))
                .prop_map(|(e, n)| format!("({e})^{n}")),
            inner.clone().prop_map(|e| format!("exp({e})")),
            inner.clone().prop_map(|e| format!("sqrt({e})")),
            inner.clone().prop_map(|e| format!("cos(order(2) + {e})")),
            inner
                .clone()
                .prop_map(|e| format!("pulse(theta_rot - a, 5 + {e})")),
            inner.prop_map(|e| format!("-{e}")),
        ]
    })
}

fn bound() -> impl Strategy<Value = String> {
    prop::sample::select(vec![
        "",
        "",
        "",
        ", lower = -1.0",
        ", lower = 5.0, upper = -5.0",
        ", lower = nan",
        ", upper = inf",
        ", lower = 0.0, upper = 0.0",
        ", default = 1e308",
        ", default = 2.0",
        ", lower = 1.0",
        ", lower = -1e300, upper = 1e300, default = 1e299",
        ", default = 1.0",
    ])
    .prop_map(String::from)
}

fn term_file(term: &str, ba: &str, bb: &str) -> String {
    let term = term.replace('\\', "").replace('"', "");
    format!(
        "effects = [\"rotation\", \"mesh\"]\n[[effect]]\nname = \"u\"\nterm = \"{term}\"\nparams = [\n  {{ name = \"a\", unit = \"Pa\"{ba} }},\n  {{ name = \"b\", unit = \"rad\"{bb} }},\n]\n"
    )
}

fn terms_file(formula: &str, target: &str, ba: &str) -> String {
    let f = formula.replace('\\', "").replace('"', "");
    let orders = if target == "envelope" || target == "phase" {
        "orders = [1, 2], "
    } else {
        ""
    };
    format!(
        "effects = [\"rotation\", \"mesh\"]\n[[effect]]\nname = \"u\"\nterms = [ {{ target = \"{target}\", {orders}formula = \"{f}\" }} ]\nparams = [\n  {{ name = \"a\", unit = \"Pa\"{ba} }},\n  {{ name = \"b\", unit = \"rad\" }},\n  {{ name = \"phi\", unit = \"rad\" }},\n]\n"
    )
}

fn formula_property(cases: u32) {
    let input = (
        prop_oneof![token_string(), tree()],
        bound(),
        bound(),
        prop::sample::select(vec![
            "term", "additive", "envelope", "phase", "gain", "warp",
        ]),
    );
    let ran = std::sync::atomic::AtomicU32::new(0);
    runner(cases)
        .run(&input, |(f, ba, bb, target)| {
            ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let text = if target == "term" {
                term_file(&f, &ba, &bb)
            } else {
                terms_file(&f, target, &ba)
            };
            check(&text)
        })
        .unwrap();
    assert!(ran.into_inner() >= cases);
    let acc = ACCEPTED.with(|a| a.replace(0));
    eprintln!("formulas: {cases} cases, {acc} built");
    // not vacuous: the random trees reach the built models
    assert!(acc >= cases / 20, "only {acc} of {cases} built");
}

#[test]
fn formulas_build_or_are_refused_cleanly() {
    formula_property(CI_CASES);
}

#[test]
#[ignore = "long run: 10,000 cases (docs/INPUT_LIMITS.md)"]
fn formulas_build_or_are_refused_cleanly_long() {
    formula_property(LONG_CASES);
}

// ---------------------------------------------------------------- model files

const SEEDS: &[&str] = &[
    include_str!("../examples/burst2.toml"),
    include_str!("../examples/twice_mod.toml"),
    "effects = [\"rotation\", \"mesh\"]\n[[family]]\nname = \"side\"\nfreq = \"m*9*f_r + k*f_r\"\nm = [1, 3]\nk = [-2, 2]\n",
    "[[effect]]\nname = \"w\"\nterm = \"a1*cos(order(3)) + a2*cos(order(5)) + b*sin(order(3))\"\nparams = [ { name = \"a{m}\", orders = [1, 2], unit = \"Pa\" }, { name = \"b\", unit = \"Pa\", lower = -1.0, upper = 1.0, default = 0.5, linear = true } ]\n",
];

fn mutated_text() -> impl Strategy<Value = String> {
    const TEXT: &[u8] = b"0123456789.,;=[]{}\"'# \n-eE+naNinf_abmk(){}*/";
    (
        prop::sample::select(SEEDS.to_vec()),
        prop::collection::vec((any::<usize>(), any::<u8>(), 0u8..4), 1..6),
    )
        .prop_map(|(seed, ops)| {
            let mut b = seed.as_bytes().to_vec();
            for (pos, byte, kind) in ops {
                if b.is_empty() {
                    b.push(byte);
                    continue;
                }
                let i = pos % b.len();
                match kind {
                    0 => b[i] = TEXT[byte as usize % TEXT.len()],
                    1 => b.truncate(i),
                    2 => b.insert(i, TEXT[byte as usize % TEXT.len()]),
                    _ => {
                        // a duplicated line: names and parameters declared twice
                        let s = b[..i]
                            .iter()
                            .rposition(|&c| c == b'\n')
                            .map_or(0, |p| p + 1);
                        let e = b[i..]
                            .iter()
                            .position(|&c| c == b'\n')
                            .map_or(b.len(), |p| i + p + 1);
                        let line = b[s..e].to_vec();
                        b.splice(e..e, line);
                    }
                }
            }
            String::from_utf8_lossy(&b).into_owned()
        })
}

fn model_file_property(cases: u32) {
    let ran = std::sync::atomic::AtomicU32::new(0);
    runner(cases)
        .run(&mutated_text(), |text| {
            ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            check(&text)
        })
        .unwrap();
    assert!(ran.into_inner() >= cases);
    let acc = ACCEPTED.with(|a| a.replace(0));
    eprintln!("model files: {cases} cases, {acc} built");
    assert!(acc >= cases / 20, "only {acc} of {cases} built");
}

#[test]
fn model_files_build_or_are_refused_cleanly() {
    model_file_property(CI_CASES);
}

#[test]
#[ignore = "long run: 10,000 cases (docs/INPUT_LIMITS.md)"]
fn model_files_build_or_are_refused_cleanly_long() {
    model_file_property(LONG_CASES);
}

/// The seeds themselves build (the fuzzing starts from valid files), and the caps hold for
/// a large model the checker must still accept.
#[test]
fn seeds_build_and_a_large_model_within_the_caps_is_accepted() {
    for s in SEEDS {
        let parts = parse_model_file(s).unwrap();
        let mut parts = parts;
        if parts.effects.is_empty() {
            parts.effects = vec!["rotation".into(), "mesh".into()];
        }
        build_model(&parts, &cfg()).unwrap_or_else(|e| panic!("{s}: {e}"));
    }
    // a TOML syntax error is one line (found by the fuzzing: toml's messages span lines)
    for bad in [
        "[[effect]]\nname = {",
        "effects = [\"rotation\"\n",
        "x = 'a",
    ] {
        let e = parse_model_file(bad).unwrap_err();
        assert!(!e.contains('\n') && e.starts_with("TOML"), "{e:?}");
    }
    // each contribution finite, their sum on the carriers not (found by the formula fuzzing)
    let text = "effects = [\"rotation\", \"mesh\"]\n[[effect]]\nname = \"u\"\nterms = [ { target = \"envelope\", orders = [1, 2], formula = \"1e308\" } ]\nparams = [ { name = \"a\", unit = \"Pa\" } ]\n";
    let e = build_model(&parse_model_file(text).unwrap(), &cfg())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("effect 'u'") && e.contains("not finite") && e.contains("overflows"),
        "{e}"
    );
    // 200 additive terms of one parameter each: within every cap
    let term: Vec<String> = (0..200)
        .map(|i| format!("a{i}*cos(order({}))", i % 60 + 1))
        .collect();
    let params: Vec<String> = (0..200)
        .map(|i| format!("{{ name = \"a{i}\", unit = \"Pa\" }}"))
        .collect();
    let text = format!(
        "effects = [\"rotation\"]\n[[effect]]\nname = \"u\"\nterm = \"{}\"\nparams = [ {} ]\n",
        term.join(" + "),
        params.join(", ")
    );
    let m = build_model(&parse_model_file(&text).unwrap(), &cfg()).unwrap();
    let names = m.params.names();
    assert!(
        (0..200).all(|i| names.contains(&format!("a{i}"))),
        "{names:?}"
    );
}
