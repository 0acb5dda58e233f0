//! Whole-command behaviour of the `pulsefit` binary: exit codes (0 success, 2 usage or bad
//! input, 1 internal failure, with a one-line cause and no panic), the JSON contract of INTERFACE.md, and the
//! synth → fit → reference workflow on short records.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pulsefit"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let o = bin().args(args).output().expect("run pulsefit");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn p(d: &Path, name: &str) -> String {
    let pb: PathBuf = d.join(name);
    pb.to_string_lossy().into_owned()
}

/// `synth --out run.npy --add run.toml`: the record's sidecar would be the model file it
/// reads. Refused (exit 2) before anything is written; the model file stays as it was.
#[test]
fn synth_refuses_a_sidecar_over_its_model_file() {
    let d = tmp();
    let model = p(d.path(), "run.toml");
    let text = "[[effect]]\nname = \"runlin\"\nterms = [ { target = \"warp\", formula = \"c2 * t^2\" } ]\nparams = [ { name = \"c2\", unit = \"rev\", default = 0.0 } ]\n";
    std::fs::write(&model, text).unwrap();
    let out = p(d.path(), "run.npy");
    let (code, _, err) = run(&[
        "synth",
        "--preset",
        "healthy",
        "--duration",
        "0.5",
        "--out",
        &out,
        "--add",
        &model,
        "--set",
        "c2=0.4",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is also an input (--add"), "{err}");
    assert_eq!(std::fs::read_to_string(&model).unwrap(), text);
    assert!(!Path::new(&out).exists(), "the record was written");
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        vec!["fit"],
        vec!["nosuchcommand"],
        vec!["synth", "--preset", "healthy"],
        vec!["grid", "x.npy"],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
    }
    let (code, out, _) = run(&["--help"]);
    assert_eq!(code, 0);
    assert!(out.contains("synth") && out.contains("fit") && out.contains("grid"));
}

/// Bad input (a missing or malformed record, an unknown preset) is a refusal: exit 2 with
/// one `error:` line (INTERFACE.md; internal failures exit 1, see tests/input_refusals.rs).
#[test]
fn bad_input_exits_2_with_one_line() {
    let d = tmp();
    let bad = p(d.path(), "bad.npy");
    std::fs::write(&bad, b"not an npy file at all").unwrap();
    for args in [
        vec!["fit", "/nonexistent/run1.npy"],
        vec!["fit", bad.as_str()],
        vec!["synth", "--preset", "nosuch", "--out", "/tmp/x.npy"],
        vec!["spectrum", "/nonexistent/run1.npy"],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error")).collect();
        assert_eq!(lines.len(), 1, "{args:?}: want one error line, got {err}");
        assert!(
            !err.contains("panicked") && !err.contains("backtrace"),
            "{err}"
        );
    }
}

#[test]
fn synth_fit_reference_json_contract() {
    let d = tmp();
    let (h, w) = (p(d.path(), "h.npy"), p(d.path(), "w.npy"));
    for (preset, f, seed) in [("healthy", &h, "1"), ("wear", &w, "2")] {
        let (code, _, err) = run(&[
            "synth",
            "--preset",
            preset,
            "--out",
            f,
            "--duration",
            "4",
            "--seed",
            seed,
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let sidecar = std::fs::read_to_string(p(d.path(), "w.toml")).unwrap();
    assert!(sidecar.contains("g_d = 1.35"), "{sidecar}");
    let hj = p(d.path(), "h.json");
    let (code, out, err) = run(&["fit", &h, "--json", &hj]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("f_r") && out.contains("rel error"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&hj).unwrap()).unwrap();
    for key in [
        "record",
        "model",
        "backend",
        "n_samples",
        "fs",
        "j",
        "rel_error",
        "params",
        "stderr",
    ] {
        assert!(v.get(key).is_some(), "fit JSON lacks {key}");
    }
    assert_eq!(v["n_samples"], 81920);
    assert!((v["params"]["f_r"].as_f64().unwrap() - 17.5).abs() < 2e-4);
    // schema 2: the backend as a short kind, its description apart
    assert_eq!(v["schema_version"], 2);
    let kind = v["backend"].as_str().unwrap();
    assert!(kind == "cpu" || kind == "gpu", "{kind}");
    assert!(
        v["backend_detail"].as_str().unwrap().starts_with(kind),
        "{v}"
    );
    // the printed table: value and std. error in the same scaled unit, the std. error equal
    // to the JSON's (SI) one: `a_h1  20.0017 kPa  1.805e-3 kPa`
    let row: Vec<&str> = out
        .lines()
        .find(|l| l.starts_with("a_h1 "))
        .unwrap_or_else(|| panic!("no a_h1 row: {out}"))
        .split_whitespace()
        .collect();
    assert_eq!((row[2], row[4]), ("kPa", "kPa"), "{row:?}");
    let se_pa: f64 = row[3].parse::<f64>().unwrap() * 1e3;
    let se_json = v["stderr"]["a_h1"].as_f64().unwrap();
    assert!(
        (se_pa - se_json).abs() <= 1e-3 * se_json,
        "{se_pa} vs {se_json}"
    );
    let a_kpa: f64 = row[1].parse().unwrap();
    assert!(
        (a_kpa * 1e3 - v["params"]["a_h1"].as_f64().unwrap()).abs() <= 0.1,
        "{row:?}"
    );
    // g_d against the healthy reference (4-s records: 2 % here, 1 % on 30 s in fit_recovery)
    let wj = p(d.path(), "w.json");
    let (code, _, err) = run(&[
        "fit",
        &w,
        "--model",
        "rotation,mesh,mesh_am,mesh_fm",
        "--add",
        "clearance_gain",
        "--reference",
        &hj,
        "--json",
        &wj,
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&wj).unwrap()).unwrap();
    let g = v["params"]["g_d"].as_f64().unwrap();
    assert!((g - 1.35).abs() < 0.02 * 1.35, "g_d {g}");
    // clearance_gain without a reference is refused with a reason
    let (code, _, err) = run(&["fit", &w, "--model", "rotation,mesh,clearance_gain"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--reference"), "{err}");
}

/// Many records: a directory expands, the fits run in parallel with the batch screen on
/// the chosen backend, one row per record, and a bad record is reported and listed (the
/// others are still fitted; the run exits 2). The
/// GPU backend (lavapipe in CI) gives the same fits as the CPU one.
#[test]
fn many_records_keep_going_past_a_bad_one() {
    let d = tmp();
    for (name, rpm, seed) in [("a.npy", "1050", "1"), ("c.npy", "1062", "2")] {
        let path = p(d.path(), name);
        let (code, _, err) = run(&[
            "synth",
            "--preset",
            "healthy",
            "--out",
            &path,
            "--duration",
            "2",
            "--rpm",
            rpm,
            "--seed",
            seed,
        ]);
        assert_eq!(code, 0, "{err}");
    }
    let bad = p(d.path(), "b.npy");
    std::fs::write(&bad, b"garbage").unwrap();
    // outputs outside the data directory (it is an input: every record file in it is fitted)
    let o = tmp();
    let fit_all = |backend: &str| -> Option<(serde_json::Value, String)> {
        let sum = p(o.path(), &format!("summary-{backend}.csv"));
        let js = p(o.path(), &format!("all-{backend}.json"));
        let (code, out, err) = run(&[
            "fit",
            d.path().to_str().unwrap(),
            "--summary",
            &sum,
            "--json",
            &js,
            "--backend",
            backend,
        ]);
        if backend == "gpu" && code == 1 && err.contains("no GPU adapter") {
            assert!(
                std::env::var("PULSEFIT_REQUIRE_GPU").map_or(true, |v| v != "1"),
                "PULSEFIT_REQUIRE_GPU=1 but: {err}"
            );
            return None;
        }
        assert_eq!(code, 2, "a bad record fails the run: {err}");
        assert!(err.contains("b.npy"), "the bad record is reported: {err}");
        assert!(err.contains("1 of 3 records failed"), "{err}");
        assert!(err.contains("fit: batch screen on backend"), "{err}");
        assert!(out.contains("a.npy") && out.contains("c.npy"), "{out}");
        let csv = std::fs::read_to_string(&sum).unwrap();
        assert_eq!(
            csv.lines().count(),
            4,
            "header + two rows + the failed one: {csv}"
        );
        assert!(csv.lines().next().unwrap().contains("screened"), "{csv}");
        assert!(csv.lines().next().unwrap().ends_with(",error"), "{csv}");
        let bad_row = csv.lines().last().unwrap();
        assert!(
            bad_row.contains("b.npy") && bad_row.contains("bad magic"),
            "{csv}"
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        // input order, the failed record in its place with its error
        let all = v.as_array().unwrap();
        assert_eq!(all.len(), 3);
        assert_eq!(all[1]["record"], "b.npy");
        assert!(
            all[1]["error"].as_str().unwrap().contains("bad magic"),
            "{}",
            all[1]
        );
        let fitted: Vec<serde_json::Value> = all
            .iter()
            .filter(|f| f.get("error").is_none())
            .cloned()
            .collect();
        Some((serde_json::Value::Array(fitted), csv))
    };
    let (cpu, _) = fit_all("cpu").unwrap();
    let fits = cpu.as_array().unwrap();
    assert_eq!(fits.len(), 2);
    for (f, rpm) in fits.iter().zip([1050.0, 1062.0]) {
        assert!(f["backend"].as_str().unwrap().starts_with("cpu"), "{f}");
        assert!(f["screened"].as_u64().unwrap() > 50, "{}", f["screened"]);
        let fr = f["params"]["f_r"].as_f64().unwrap();
        assert!((fr - rpm / 60.0).abs() < 1e-3, "{}: f_r {fr}", f["record"]);
    }
    if let Some((gpu, _)) = fit_all("gpu") {
        for (g, c) in gpu.as_array().unwrap().iter().zip(fits) {
            assert!(g["backend"].as_str().unwrap().starts_with("gpu"), "{g}");
            assert_eq!(g["record"], c["record"]);
            assert_eq!(g["screened"], c["screened"]);
            let (fg, fc) = (
                g["params"]["f_r"].as_f64().unwrap(),
                c["params"]["f_r"].as_f64().unwrap(),
            );
            assert!((fg - fc).abs() < 1e-7, "f_r gpu {fg} cpu {fc}");
            let (rg, rc) = (
                g["rel_error"].as_f64().unwrap(),
                c["rel_error"].as_f64().unwrap(),
            );
            assert!((rg - rc).abs() < 1e-6 * rc, "rel error gpu {rg} cpu {rc}");
        }
    }
}

#[test]
fn spectrum_reports_speed_and_table() {
    let d = tmp();
    let a = p(d.path(), "a.npy");
    assert_eq!(
        run(&[
            "synth",
            "--preset",
            "breakage",
            "--out",
            &a,
            "--duration",
            "10",
            "--rpm",
            "1234",
            "--teeth",
            "9",
            "--fs",
            "12000"
        ])
        .0,
        0
    );
    let j = p(d.path(), "s.json");
    let plot = p(d.path(), "s.png");
    let (code, out, err) = run(&["spectrum", &a, "--json", &j, "--plot", &plot]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("mesh"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let f_r = v["f_r"].as_f64().unwrap();
    assert!((f_r - 1234.0 / 60.0).abs() < 2e-4, "f_r {f_r}");
    // breakage shifts the mesh line by √K_m = 0.2 Hz
    let fm = v["f_mesh"].as_f64().unwrap();
    assert!((fm - 9.0 * f_r - 0.2).abs() < 2e-3, "f_mesh {fm}");
    assert!(std::fs::metadata(&plot).unwrap().len() > 1000);
}

/// Hidden `clearance_gain`: with the healthy reference holding A_mH, diagnose of a worn
/// record names clearance_gain first and adding it brings the error to the noise floor.
#[test]
fn diagnose_names_clearance_gain_against_reference() {
    let d = tmp();
    let (h, w) = (p(d.path(), "h.npy"), p(d.path(), "w.npy"));
    assert_eq!(
        run(&[
            "synth",
            "--preset",
            "healthy",
            "--out",
            &h,
            "--duration",
            "4",
            "--seed",
            "7"
        ])
        .0,
        0
    );
    assert_eq!(
        run(&[
            "synth",
            "--preset",
            "wear",
            "--out",
            &w,
            "--duration",
            "4",
            "--seed",
            "8"
        ])
        .0,
        0
    );
    let hj = p(d.path(), "h.json");
    assert_eq!(run(&["fit", &h, "--json", &hj]).0, 0);
    let dj = p(d.path(), "d.json");
    let (code, out, err) = run(&[
        "diagnose",
        &w,
        "--model",
        "rotation,mesh,mesh_am,mesh_fm",
        "--reference",
        &hj,
        "--json",
        &dj,
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&dj).unwrap()).unwrap();
    let first = &v["suggestions"][0];
    assert_eq!(first["effect"], "clearance_gain", "{out}");
    let after = first["rel_error_after"].as_f64().unwrap();
    let floor = v["noise_floor_rel"].as_f64().unwrap();
    assert!(
        after <= 1.5 * floor,
        "error after {after} vs noise floor {floor}"
    );
}

/// Completion scripts and the man page come from the parser's own definitions: every
/// subcommand is in them.
#[test]
fn completions_and_man_generate() {
    for shell in ["bash", "zsh", "fish"] {
        let (code, out, err) = run(&["completions", shell]);
        assert_eq!(code, 0, "{shell}: {err}");
        for sub in ["synth", "fit", "diagnose", "grid", "sensitivity", "walk"] {
            assert!(out.contains(sub), "{shell} completions lack {sub}");
        }
    }
    let (code, out, err) = run(&["man"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with(".ie") || out.contains(".TH pulsefit"),
        "{out}"
    );
    // the one page covers every subcommand: its section, with its own flags
    for (sub, flag) in [
        ("synth", "preset"),
        ("spectrum", "fmax"),
        ("fit", "summary"),
        ("simulate", "pump"),
        ("compare", "time\\-range"),
        ("diagnose", "report"),
        ("walk", "out"),
        ("sensitivity", "from"),
        ("grid", "vary"),
        ("completions", "SHELL"),
    ] {
        let head = format!(".SH \"PULSEFIT-{}\"", sub.to_uppercase());
        let at = out
            .find(&head)
            .unwrap_or_else(|| panic!("man lacks {head}"));
        let section = &out[at + head.len()..];
        let section = &section[..section.find("\n.SH ").unwrap_or(section.len())];
        assert!(section.contains(flag), "man's {sub} section lacks {flag}");
    }
    // and --dir writes one page per command
    let d = tmp();
    let (code, _, err) = run(&["man", "--dir", &p(d.path(), "man")]);
    assert_eq!(code, 0, "{err}");
    for page in [
        "pulsefit.1",
        "pulsefit-fit.1",
        "pulsefit-grid.1",
        "pulsefit-walk.1",
    ] {
        assert!(d.path().join("man").join(page).is_file(), "no {page}");
    }
    let (code, _, _) = run(&["completions", "nosuchshell"]);
    assert_eq!(code, 2);
}

/// `--help` lists the allowed values of the named flags, and describes every flag.
#[test]
fn help_lists_values_and_describes_flags() {
    let (_, out, _) = run(&["fit", "--help"]);
    assert!(out.contains("[possible values: auto, gpu, cpu]"), "{out}");
    // the catalog's names, every one, from the catalog itself
    let listed = format!("[effects: {}]", pulsefit::model::CATALOG.join(", "));
    assert!(out.contains(&listed), "{out}");
    assert!(
        out.contains(&format!("[default: {}", pulsefit::model::NOMINAL)),
        "{out}"
    );
    let (_, out, _) = run(&["synth", "--help"]);
    assert!(
        out.contains("[possible values: healthy, wear, breakage]"),
        "{out}"
    );
    for cmd in [
        "synth",
        "spectrum",
        "fit",
        "simulate",
        "compare",
        "diagnose",
        "walk",
        "sensitivity",
        "grid",
    ] {
        let (_, out, _) = run(&[cmd, "--help"]);
        for l in out.lines().filter(|l| l.trim_start().starts_with("--")) {
            // "  --flag <VALUE>   description": a flag line with nothing after its name
            let words: Vec<&str> = l.split_whitespace().collect();
            let described = words.len() > 2 || (words.len() == 2 && !words[1].starts_with('<'));
            assert!(described, "{cmd}: flag without a description: {l:?}");
        }
    }
}

/// Progress bars are drawn only on a terminal: with stderr captured (not a terminal) a
/// fit's stderr holds its notes but no bar (no carriage return, no bar glyphs); `--quiet`
/// drops the notes too.
#[test]
fn progress_off_when_not_a_terminal() {
    let d = tmp();
    let r = p(d.path(), "h.npy");
    let (code, _, err) = run(&[
        "synth",
        "--preset",
        "healthy",
        "--out",
        &r,
        "--duration",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = run(&["fit", &r, "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rel error"), "{out}");
    assert!(err.contains("fit: batch screen on"), "{err}");
    assert!(
        !err.contains('\r') && !err.contains('█') && !err.contains("eta"),
        "{err:?}"
    );
    let (code, _, err) = run(&["--quiet", "fit", &r, "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        !err.contains("fit: batch screen on") && !err.contains('\r'),
        "{err:?}"
    );
}

/// An earlier result is never replaced silently: an existing --json, the default plot, or a
/// report folder of another record is refused (exit 2, one line naming it and --force);
/// with --force it is replaced. The default plot goes under out/, not the working folder.
#[test]
fn outputs_refuse_to_replace_earlier_results() {
    let d = tmp();
    let (a, b) = (p(d.path(), "a.npy"), p(d.path(), "b.npy"));
    for (f, seed) in [(&a, "1"), (&b, "2")] {
        let args = [
            "synth",
            "--preset",
            "healthy",
            "--out",
            f,
            "--duration",
            "2",
            "--seed",
            seed,
        ];
        assert_eq!(run(&args).0, 0);
    }
    let in_dir = |args: &[&str]| {
        let o = bin().args(args).current_dir(d.path()).output().unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, err) = in_dir(&["spectrum", "a.npy"]);
    assert_eq!(code, 0, "{err}");
    assert!(d.path().join("out/a.spectrum.svg").is_file());
    assert!(!d.path().join("a.spectrum.svg").exists());
    let (code, err) = in_dir(&["spectrum", "a.npy"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("out/a.spectrum.svg: exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(in_dir(&["spectrum", "a.npy", "--force"]).0, 0);

    let j = p(d.path(), "a.json");
    std::fs::write(&j, "earlier").unwrap();
    let (code, _, err) = run(&["fit", &a, "--json", &j, "--backend", "cpu"]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("a.json: exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&j).unwrap(), "earlier");
    let (code, _, err) = run(&["-q", "fit", &a, "--json", &j, "--backend", "cpu", "--force"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    assert!(v["rel_error"].as_f64().unwrap() < 0.01);

    // a report folder collects one record's fits; another record's is refused
    let rep = p(d.path(), "rep");
    let (code, out, err) = run(&["-q", "fit", &a, "--report", &rep, "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("(ledger: 1 steps)"), "{out}");
    let (code, out, err) = run(&["-q", "compare", &a, "--report", &rep, "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rel error"), "{out}");
    let (code, _, err) = run(&["-q", "compare", &b, "--report", &rep, "--backend", "cpu"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("another record (a.npy)"), "{err}");
    let (code, out, err) = run(&[
        "-q",
        "fit",
        &b,
        "--report",
        &rep,
        "--backend",
        "cpu",
        "--force",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("(ledger: 1 steps)"), "{out}");
}

/// A multi-record fit prints rel error as a percent, as the single fit does.
#[test]
fn multi_record_rows_print_rel_error_in_percent() {
    let d = tmp();
    for (n, seed) in [("a.npy", "1"), ("b.npy", "2")] {
        let f = p(d.path(), n);
        let args = [
            "synth",
            "--preset",
            "healthy",
            "--out",
            &f,
            "--duration",
            "2",
            "--seed",
            seed,
        ];
        assert_eq!(run(&args).0, 0);
    }
    let (code, out, err) = run(&["-q", "fit", &d.path().to_string_lossy(), "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.lines().next().unwrap().contains("rel error"), "{out}");
    let row = out
        .lines()
        .find(|l| l.starts_with("a.npy"))
        .expect("row of a.npy");
    let pct: f64 = row
        .split_whitespace()
        .find(|w| w.ends_with('%'))
        .and_then(|w| w.trim_end_matches('%').parse().ok())
        .unwrap_or_else(|| panic!("no percent in {row:?}"));
    // 1 kPa noise on ~16 kPa rms: the healthy record's floor is about 0.38 %
    assert!((0.3..0.5).contains(&pct), "{row}");
}

/// `walk RECORD`: the loop on a user's record from `--model`, printed step by step, with the
/// step JSONs, the ledger (stop reason, noise floor) and the report under --out; a second
/// walk into the same folder is refused without --force; --max-steps caps the walk and
/// says so (the earlier walk's later steps are gone); a data directory refuses a record's
/// flags.
#[test]
fn walk_runs_the_loop_on_a_record() {
    let d = tmp();
    let rec = p(d.path(), "rec.npy");
    let args = [
        "synth",
        "--preset",
        "healthy",
        "--out",
        &rec,
        "--duration",
        "2",
        "--seed",
        "3",
    ];
    assert_eq!(run(&args).0, 0);
    let out = p(d.path(), "walk");
    let walk = |extra: &[&str]| {
        let mut a = vec![
            "-q",
            "walk",
            &rec,
            "--model",
            "rotation,mesh",
            "--out",
            &out,
        ];
        a.extend(["--backend", "cpu"]);
        a.extend(extra);
        run(&a)
    };
    let (code, stdout, err) = walk(&[]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.starts_with("1. fit "), "{stdout}");
    for want in [
        "noise floor",
        "2. add mesh_",
        "3. add mesh_",
        "ΔBIC",
        "stop: nothing more pays",
    ] {
        assert!(stdout.contains(want), "no {want:?} in\n{stdout}");
    }
    let led: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("walk/ledger.json")).unwrap())
            .unwrap();
    let steps = led.as_array().unwrap();
    assert_eq!(steps.len(), 3, "{led}");
    assert_eq!(steps[0]["model"], "rotation,mesh");
    let last = &steps[2];
    assert!(last["stop"]
        .as_str()
        .unwrap()
        .starts_with("nothing more pays"));
    // 1 kPa noise on ~16 kPa rms: the floor is about 0.38 %; the walk ends there
    let floor = last["noise_floor_rel"].as_f64().unwrap();
    assert!((0.003..0.005).contains(&floor), "{floor}");
    assert!(
        last["rel_error"].as_f64().unwrap() <= 1.10 * floor,
        "{last}"
    );
    for f in [
        "step-1.fit.json",
        "step-3.fit.json",
        "index.html",
        "ledger.csv",
    ] {
        assert!(d.path().join("walk").join(f).is_file(), "no {f}");
    }

    let (code, _, err) = walk(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("earlier walk") && err.contains("--force"),
        "{err}"
    );
    let (code, stdout, err) = walk(&["--force", "--max-steps", "1"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("stop: step cap reached: 1 effect(s) added"),
        "{stdout}"
    );
    assert!(d.path().join("walk/step-2.fit.json").is_file());
    assert!(!d.path().join("walk/step-3.fit.json").exists());

    let (code, _, err) = run(&[
        "walk",
        &d.path().to_string_lossy(),
        "--model",
        "rotation,mesh",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--model apply to a record file"), "{err}");
}

/// A fit with a model file's effect, taken by `--from` alone from another directory: the
/// fit JSON's `model_spec` (the file's path absolute) rebuilds the model, so grid and
/// sensitivity need no `--model` (with the effect's name alone, "unknown effect").
#[test]
fn from_rebuilds_a_model_file_fit_elsewhere() {
    let d = tmp();
    let belt = "[[effect]]\nname = \"belt\"\nterms = [ { target = \"phase\", orders = [1, 6], \
                formula = \"{m} * beta_x * sin(order(r_x) + chi_x)\" } ]\nparams = [\n  \
                { name = \"beta_x\", unit = \"rad\", lower = -2.0, upper = 2.0, default = 0.0 },\n  \
                { name = \"r_x\", unit = \"1\", lower = 0.1, upper = 0.9, default = 0.4 },\n  \
                { name = \"chi_x\", unit = \"rad\", default = 0.0 },\n]\n";
    std::fs::write(d.path().join("belt.toml"), belt).unwrap();
    let sub = d.path().join("later");
    std::fs::create_dir(&sub).unwrap();
    let in_dir = |dir: &Path, args: &[&str]| {
        let o = bin().current_dir(dir).args(args).output().unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, _, err) = in_dir(
        d.path(),
        &[
            "synth",
            "-q",
            "--preset",
            "healthy",
            "--duration",
            "2",
            "--seed",
            "5",
            "--add",
            "belt.toml",
            "--set",
            "beta_x=0.1",
            "--set",
            "r_x=0.37",
            "--set",
            "chi_x=0.5",
            "--out",
            "rec.npy",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let model = "rotation,mesh,mesh_am,mesh_fm,belt.toml";
    let (code, _, err) = in_dir(
        d.path(),
        &[
            "-q", "fit", "rec.npy", "--model", model, "--json", "fit.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("fit.json")).unwrap()).unwrap();
    let spec = fit["model_spec"].as_str().unwrap();
    let file = std::fs::canonicalize(d.path().join("belt.toml")).unwrap();
    assert_eq!(
        spec,
        format!("rotation,mesh,mesh_am,mesh_fm,{}", file.display())
    );
    let (r_x, se) = (
        fit["params"]["r_x"].as_f64().unwrap(),
        fit["stderr"]["r_x"].as_f64().unwrap(),
    );
    assert!((r_x - 0.37).abs() < 4.0 * se, "r_x {r_x} ± {se}");
    // from another directory, no --model: a grid over the belt's ratio and index
    let lo = format!("r_x={}:{}:7", r_x - 6.0 * se, r_x + 6.0 * se);
    let (code, _, err) = in_dir(
        &sub,
        &[
            "-q",
            "grid",
            "../rec.npy",
            "--from",
            "../fit.json",
            "--vary",
            &lo,
            "--vary",
            "beta_x=0.08:0.12:5",
            "--refine",
            "1",
            "--json",
            "grid.json",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sub.join("grid.json")).unwrap()).unwrap();
    assert_eq!(g["model_spec"].as_str().unwrap(), spec, "{g}");
    let (rr, rse) = (
        g["refined"]["params"]["r_x"].as_f64().unwrap(),
        g["refined"]["stderr"]["r_x"].as_f64().unwrap(),
    );
    assert!((rr - 0.37).abs() < 4.0 * rse, "refined r_x {rr} ± {rse}");
    let (code, _, err) = in_dir(
        &sub,
        &[
            "-q",
            "sensitivity",
            "../rec.npy",
            "--from",
            "../fit.json",
            "--params",
            "r_x",
            "--out",
            "sens",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(sub.join("sens/sensitivity.json").is_file());
}
