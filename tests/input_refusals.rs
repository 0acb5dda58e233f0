//! One test per defect of issue 10 (bad input → a clear refusal, never a panic, hang,
//! blow-up, silent wrong answer or overwritten file), mostly through the binary: exit code
//! 2 and one `error:` line naming the value and the limit for bad input, 1 for an internal
//! failure, inputs left untouched. See docs/INPUT_LIMITS.md for the inventory.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pulsefit"))
}

fn run_in(dir: Option<&Path>, env: &[(&str, &str)], args: &[&str]) -> (i32, String, String) {
    let mut c = bin();
    c.args(args);
    if let Some(d) = dir {
        c.current_dir(d);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().expect("run pulsefit");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn run(args: &[&str]) -> (i32, String, String) {
    run_in(None, &[], args)
}

/// Exit 2, exactly one `error:` line, containing every word of `words`; no panic.
fn refused(args: &[&str], words: &[&str]) -> String {
    let (code, _, err) = run(args);
    assert_eq!(code, 2, "{args:?}: exit {code}: {err}");
    one_error_line(&err, words, args)
}

fn one_error_line(err: &str, words: &[&str], args: &[&str]) -> String {
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{args:?}: {err}"
    );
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

/// A 2-s healthy synthetic record (and its sidecar) in `d`.
fn synth(d: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let p = d.join(name);
    let mut args = vec!["synth", "--preset", "healthy", "--out"];
    let ps = s(&p);
    args.push(&ps);
    args.extend(["--duration", "2"]);
    args.extend(extra);
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    p
}

/// A one-column text record with its sidecar.
fn text_record(d: &Path, name: &str, values: &[f64], sidecar: &str) -> PathBuf {
    let p = d.join(name);
    let body: String = values.iter().map(|v| format!("{v}\n")).collect();
    std::fs::write(&p, body).unwrap();
    std::fs::write(pulsefit::records::sidecar_path(&p), sidecar).unwrap();
    p
}

fn noise(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((i * 7919) % 1000) as f64 - 500.0).collect()
}

// ------------------------------------------------------------------ exit codes

#[test]
fn bad_values_exit_2_with_one_error_line() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    let bad = d.path().join("bad.npy");
    std::fs::write(&bad, b"not an npy").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["fit", &h, "--backend", "gpx"], "unknown backend 'gpx'"),
        (vec!["grid", &h, "--vary", "k_m=0:1"], "--vary 'k_m=0:1'"),
        (
            vec!["synth", "--preset", "heathy", "--out", "/tmp/never.npy"],
            "unknown preset 'heathy'",
        ),
        (vec!["fit", "/nonexistent/run1.npy"], "file not found"),
        (vec!["fit", bad.to_str().unwrap()], "bad magic"),
        (vec!["fit", &h, "--model", "rotation,nosuch"], "nosuch"),
        (
            vec![
                "compare",
                &h,
                "--report",
                "/tmp/never",
                "--time-range",
                "3:1",
            ],
            "--time-range '3:1'",
        ),
    ];
    for (args, word) in cases {
        refused(&args, &[word]);
    }
}

#[test]
fn internal_failure_exits_1() {
    // writing into a directory that does not exist is not a refusal of the input
    let (code, _, err) = run(&[
        "synth",
        "--preset",
        "healthy",
        "--out",
        "/nonexistent-dir/x.npy",
        "--duration",
        "1",
    ]);
    assert_eq!(code, 1, "{err}");
    one_error_line(&err, &["x.npy", "cannot write"], &["synth"]);
}

#[test]
fn closed_stdout_ends_quietly() {
    let d = tempfile::tempdir().unwrap();
    let h = synth(d.path(), "h.npy", &[]);
    let plot = d.path().join("p.svg");
    let mut child = bin()
        .args(["spectrum", &s(&h), "--plot", &s(&plot)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader is gone before anything is printed
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
}

// ------------------------------------------------------------------ panics

#[test]
fn sampling_rate_of_8_hz_or_1e_300_is_refused_not_a_panic() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(
        &["fit", &h, "--fs", "8"],
        &["h.npy", "Nyquist", "f_s/2 = 4 Hz"],
    );
    refused(&["diagnose", &h, "--fs", "8"], &["Nyquist"]);
    let r = text_record(
        d.path(),
        "tiny.txt",
        &noise(4000),
        "fs = 1e-300\nrpm = 1050\nteeth = 12\n",
    );
    refused(&["fit", &s(&r)], &["tiny.txt", "Nyquist", "5e-301"]);
    refused(&["diagnose", &s(&r)], &["Nyquist"]);
}

#[test]
fn sensitivity_span_nan_and_too_many_points_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(
        &[
            "sensitivity",
            &h,
            "--model",
            "rotation,mesh",
            "--span",
            "NaN",
        ],
        &["--span NaN", "(0, 1]"],
    );
    refused(
        &[
            "sensitivity",
            &h,
            "--model",
            "rotation,mesh",
            "--points",
            "100000000",
        ],
        &["--points 100000000", "1001"],
    );
}

#[test]
fn synth_duration_inf_and_1e12_are_refused() {
    refused(
        &[
            "synth",
            "--preset",
            "healthy",
            "--out",
            "/tmp/never.npy",
            "--duration",
            "inf",
        ],
        &["--duration inf", "finite"],
    );
    refused(
        &[
            "synth",
            "--preset",
            "healthy",
            "--out",
            "/tmp/never.npy",
            "--duration",
            "1e12",
        ],
        &["--duration 1000000000000", "268435456 samples"],
    );
    assert!(!Path::new("/tmp/never.npy").exists());
}

// ------------------------------------------------------------------ hangs

#[test]
fn infinite_speed_is_refused_by_flag_and_sidecar() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(&["fit", &h, "--rpm", "inf"], &["shaft speed", "inf rpm"]);
    refused(
        &["spectrum", &h, "--rpm", "inf"],
        &["shaft speed", "inf rpm"],
    );
    let r = text_record(
        d.path(),
        "r.txt",
        &noise(40960),
        "fs = 20480\nrpm = inf\nteeth = 12\n",
    );
    refused(&["spectrum", &s(&r)], &["r.txt", "inf rpm"]);
    refused(
        &["fit", &h, "--rpm", "1e12"],
        &["1000000000000 rpm", "200000 rpm"],
    );
}

#[test]
fn orders_beyond_the_limit_are_refused_and_above_nyquist_dropped() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(&["fit", &h, "--nl", "1000"], &["--nl 1000", "1 to 64"]);
    refused(&["fit", &h, "--m", "1000"], &["--m 1000", "1 to 64"]);
    refused(&["spectrum", &h, "--m", "0"], &["--m 0"]);
    // at 4 kHz, mesh orders above 9 × 210 Hz (+ f_r) pass Nyquist (2 kHz): dropped, said
    let low = s(&synth(d.path(), "low.npy", &["--fs", "4000"]));
    let plot = s(&d.path().join("low.svg"));
    let (code, out, err) = run(&["spectrum", &low, "--m", "12", "--plot", &plot]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("mesh orders above Nyquist (2000 Hz) dropped: M 12 -> 9"),
        "{err}"
    );
    assert!(
        !out.contains("  mesh      10 "),
        "order 10 is beyond Nyquist: {out}"
    );
}

// ------------------------------------------------------------------ silent wrong results

#[test]
fn mesh_above_nyquist_and_absurd_teeth_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(
        &["fit", &h, "--fs", "400"],
        &["210.00 Hz", "Nyquist (f_s/2 = 200 Hz)"],
    );
    refused(
        &["fit", &h, "--teeth", "500"],
        &["tooth count", "500", "3 to 200"],
    );
    refused(
        &["fit", &h, "--teeth", "4294967295"],
        &["4294967295", "3 to 200"],
    );
}

#[test]
fn records_too_short_for_the_model_are_refused() {
    let d = tempfile::tempdir().unwrap();
    for n in [2usize, 7, 20] {
        let r = text_record(
            d.path(),
            &format!("s{n}.txt"),
            &noise(n),
            "fs = 20480\nrpm = 1050\nteeth = 12\n",
        );
        refused(
            &["fit", &s(&r)],
            &[&format!("{n} samples"), "revolutions", "need at least 2"],
        );
    }
    // 60 samples cover 2.1 revolutions at 35 Hz but cannot carry the model's parameters
    let r = text_record(
        d.path(),
        "s60.txt",
        &noise(60),
        "fs = 1000\nrpm = 2100\nteeth = 9\n",
    );
    refused(
        &["fit", &s(&r)],
        &["60 samples", "free parameters", "need at least"],
    );
}

#[test]
fn constant_and_zero_records_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let sc = "fs = 20480\nrpm = 1050\nteeth = 12\n";
    let c = text_record(d.path(), "c.txt", &vec![3.0; 40960], sc);
    refused(
        &["fit", &s(&c)],
        &["c.txt", "all 40960 samples equal 3 Pa", "constant"],
    );
    let z = text_record(d.path(), "z.txt", &vec![0.0; 40960], sc);
    refused(&["spectrum", &s(&z)], &["all 40960 samples equal 0 Pa"]);
}

#[test]
fn grid_size_overflow_and_a_repeated_axis_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    refused(
        &[
            "grid",
            &h,
            "--vary",
            "theta_b=0:1:6148914691236517206",
            "--vary",
            "k_m=0:1:3",
        ],
        &["6148914691236517206 x 3 cells", "10000000"],
    );
    refused(
        &["grid", &h, "--vary", "k_m=0:1:3", "--vary", "k_m=0:2:3"],
        &["--vary k_m", "twice"],
    );
}

#[test]
fn line_family_ranges_that_overflow_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    let m = d.path().join("fam.toml");
    std::fs::write(
        &m,
        "effects = [\"rotation\", \"mesh\"]\n[[family]]\nname = \"wide\"\nfreq = \"k*f_r\"\nk = [-9223372036854775808, 9223372036854775807]\n",
    )
    .unwrap();
    refused(
        &["fit", &h, "--model", &s(&m)],
        &["index 'k' range too large"],
    );
    // each range allowed, their product (10^8 members) not, and no overflow on the way
    std::fs::write(
        &m,
        "effects = [\"rotation\"]\n[[family]]\nname = \"many\"\nfreq = \"k*f_r + m*f_z\"\nk = [0, 9999]\nm = [0, 9999]\n",
    )
    .unwrap();
    refused(
        &["fit", &h, "--model", &s(&m)],
        &["family 'many'", "at most 2000"],
    );
}

// ------------------------------------------------------------------ overwritten inputs

#[test]
fn outputs_that_are_inputs_are_refused_and_left_untouched() {
    let d = tempfile::tempdir().unwrap();
    let h = synth(d.path(), "r.npy", &[]);
    let toml = d.path().join("r.toml");
    let fit_json = d.path().join("b.json");
    std::fs::write(&fit_json, "{\"not\": \"read\"}").unwrap();
    let pump = d.path().join("pump.toml");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/data/pumps/cbw10.toml"),
        &pump,
    )
    .unwrap();
    let before: Vec<Vec<u8>> = [&h, &toml, &fit_json, &pump]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let (r, t, b, pu) = (s(&h), s(&toml), s(&fit_json), s(&pump));
    // the same file spelled another way is the same file
    let dotted = format!("{}/./r.npy", d.path().display());
    let cases: Vec<Vec<&str>> = vec![
        vec!["simulate", "--pump", &pu, "--out", "pump.npy"],
        vec!["fit", &r, "--json", &r],
        vec!["fit", &r, "--json", &t],
        vec!["fit", &r, "--summary", &dotted],
        vec!["grid", &r, "--vary", "k_m=0:1:3", "--csv", &r],
        vec!["spectrum", &r, "--json", &r],
        vec!["spectrum", &r, "--plot", &t],
        vec!["diagnose", &r, "--json", &dotted],
        vec!["fit", &r, "--from", &b, "--json", &b],
        vec!["fit", &r, "--reference", &b, "--summary", &b],
        vec!["fit", &r, "--json", "x.json", "--summary", "x.json"],
    ];
    for args in cases {
        let (code, _, err) = run_in(Some(d.path()), &[], &args);
        assert_eq!(code, 2, "{args:?}: {err}");
        one_error_line(&err, &["refusing to"], &args);
    }
    let after: Vec<Vec<u8>> = [&h, &toml, &fit_json, &pump]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert!(before == after, "an input changed");
    assert!(!d.path().join("pump.npy").exists() && !d.path().join("x.json").exists());
}

#[test]
fn a_multi_record_fit_where_all_fail_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    for n in ["a.npy", "b.npy"] {
        std::fs::write(d.path().join(n), b"garbage").unwrap();
    }
    let js = d.path().join("earlier.json");
    let csv = d.path().join("earlier.csv");
    std::fs::write(&js, "earlier results").unwrap();
    std::fs::write(&csv, "earlier table").unwrap();
    let (code, _, err) = run(&[
        "fit",
        &s(&d.path().join("a.npy")),
        &s(&d.path().join("b.npy")),
        "--json",
        &s(&js),
        "--summary",
        &s(&csv),
        "--force", // the earlier files may be replaced, yet a run that fits nothing keeps them
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no record could be fitted (2 failed)"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&js).unwrap(), "earlier results");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "earlier table");
    // and no temporary file is left behind
    let left: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 4, "{left:?}");
}

#[test]
fn atomic_write_replaces_whole_and_leaves_no_temporary() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("out.json");
    std::fs::write(&p, "old").unwrap();
    pulsefit::records::write_atomic(&p, b"new contents").unwrap();
    assert_eq!(std::fs::read_to_string(&p).unwrap(), "new contents");
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    // a failed write (no such directory) creates nothing
    let q = d.path().join("missing").join("x.json");
    assert!(pulsefit::records::write_atomic(&q, b"x").is_err());
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
}

#[test]
fn default_spectrum_and_grid_outputs_go_to_the_working_directory_not_the_data_directory() {
    let data = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let h = synth(data.path(), "run1.npy", &[]);
    let (code, _, err) = run_in(Some(work.path()), &[], &["spectrum", &s(&h)]);
    assert_eq!(code, 0, "{err}");
    // spectrum's default plot: in the default output folder out/ of the working directory
    assert!(work.path().join("out/run1.spectrum.svg").is_file(), "{err}");
    assert!(!data.path().join("run1.spectrum.svg").exists());
    // in --out when one is given
    let plots = work.path().join("plots");
    let (code, _, err) = run(&["spectrum", &s(&h), "--out", &s(&plots)]);
    assert_eq!(code, 0, "{err}");
    assert!(plots.join("run1.spectrum.svg").is_file(), "{err}");
    let outdir = work.path().join("out");
    std::fs::create_dir_all(&outdir).unwrap();
    // grid: the surface CSV and picture likewise
    let grid = [
        "grid",
        "--model",
        "rotation,mesh,mesh_am,mesh_fm",
        "--vary",
        "a_h1=19000:21000:5",
        "--refine",
        "1",
        "--backend",
        "cpu",
    ];
    let hs = s(&h);
    let mut args = vec![grid[0], &hs];
    args.extend(&grid[1..]);
    let (code, _, err) = run_in(Some(work.path()), &[], &args);
    assert_eq!(code, 0, "{err}");
    for f in ["run1.grid.csv", "run1.grid.svg"] {
        assert!(work.path().join(f).is_file(), "{f}: {err}");
        assert!(!data.path().join(f).exists(), "{f} in the data directory");
    }
    let gj = s(&outdir.join("g.json"));
    args.extend(["--json", &gj]);
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(outdir.join("run1.grid.csv").is_file() && outdir.join("run1.grid.svg").is_file());
    let csv = std::fs::read_to_string(outdir.join("run1.grid.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6, "header + 5 cells: {csv}");
}

// ------------------------------------------------------------------ smaller

#[test]
fn csv_times_rounded_to_6_or_9_decimals_and_quoted_cells_load() {
    use pulsefit::records::{load, LoadOptions};
    let d = tempfile::tempdir().unwrap();
    let fs = 20480.0;
    for (name, decimals, quote) in [
        ("t6.csv", 6usize, ""),
        ("t9.csv", 9, ""),
        ("q.csv", 9, "\""),
    ] {
        let mut text = format!("{quote}time_s{quote},{quote}pressure_pa{quote}\n");
        for i in 0..20480 {
            let t = i as f64 / fs;
            let p = 1e5 + 1e3 * (2.0 * std::f64::consts::PI * 17.5 * t).sin();
            text.push_str(&format!("{quote}{t:.decimals$}{quote},{quote}{p}{quote}\n"));
        }
        let path = d.path().join(name);
        std::fs::write(&path, text).unwrap();
        let r = load(&path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(r.samples.len(), 20480);
        assert!((r.fs - fs).abs() < 1e-3, "{name}: fs {}", r.fs);
        assert!(
            (r.samples[1] - (1e5 + 1e3 * (2.0 * std::f64::consts::PI * 17.5 / fs).sin())).abs()
                < 1e-6
        );
    }
    // rounding does not excuse a real gap: a missing row is still refused
    let mut text = String::from("time_s,pressure_pa\n");
    for i in (0..2000).filter(|&i| i != 700) {
        text.push_str(&format!("{:.6},{}\n", i as f64 / fs, i % 7));
    }
    let path = d.path().join("gap.csv");
    std::fs::write(&path, text).unwrap();
    let e = load(&path, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not uniform") && e.contains("rounded to 1e-6 s"),
        "{e}"
    );
}

#[test]
fn walk_names_unused_files_and_goes_on_past_a_bad_record() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    synth(data.path(), "healthy.npy", &[]);
    std::fs::write(data.path().join("wear.npy"), b"not an npy").unwrap();
    std::fs::write(data.path().join("breakage.npy"), b"not an npy either").unwrap();
    std::fs::write(data.path().join("extra.csv"), b"time_s,pressure_pa\n0,1\n").unwrap();
    let (code, stdout, err) = run(&["walk", &s(data.path()), "--out", &s(out.path())]);
    assert_eq!(code, 2, "{stdout}{err}");
    assert!(stdout.contains("not used: extra.csv"), "{stdout}");
    assert!(stdout.contains("wear.npy: npy bad magic"), "{stdout}");
    // the breakage record is tried although the worn one failed
    assert!(stdout.contains("breakage.npy: npy bad magic"), "{stdout}");
    assert!(out.path().join("healthy.fit.json").is_file());
    one_error_line(
        &err,
        &["walk: 2 of 3 steps failed (wear.npy, breakage.npy)"],
        &["walk"],
    );
}

/// `PULSEFIT_GPU_FAIL_AFTER` counts sub-batches over the evaluator's life: a failure can be
/// injected in the middle of a run of several batch calls (a grid), not only in its first.
#[test]
fn injected_gpu_failure_counts_across_calls() {
    use common::test_gpu;
    use pulsefit::batch::testkit::*;
    use pulsefit::batch::{BatchEvaluator, CpuBatch};
    use pulsefit::model::ModelConfig;
    let Some(mut g) = test_gpu() else { return };
    let (model, x) = model_with_truth(FULL, ModelConfig::default());
    let y = record(&model, &x, 20_001, 5);
    let cands = candidates(&model, &x, 8, 6);
    g.set_sub_batch(4);
    g.inject_failure_after(Some(3));
    let c = CpuBatch::new()
        .evaluate(&model, &y, 20480.0, &cands)
        .unwrap();
    // two sub-batches per call: the first call runs on the device, the second fails in
    // its second sub-batch (the third overall) and finishes on the CPU
    let j1 = g.evaluate(&model, &y, 20480.0, &cands).unwrap();
    assert!(g.fallen_back().is_none());
    let j2 = g.evaluate(&model, &y, 20480.0, &cands).unwrap();
    assert!(
        g.fallen_back().is_some(),
        "the failure landed in the second call"
    );
    assert!(
        g.warnings()[0].contains("finishing candidates 4..8 on the CPU"),
        "{:?}",
        g.warnings()
    );
    for j in [&j1, &j2] {
        assert_eq!(j.len(), 8);
        assert!(max_rel(j, &c) < TOL);
    }
}

/// A GPU loss during a fit finishes on the CPU and says so in the JSON `warnings`.
#[test]
fn gpu_fallback_warning_is_in_the_json() {
    let d = tempfile::tempdir().unwrap();
    let h = s(&synth(d.path(), "h.npy", &[]));
    let j = d.path().join("h.json");
    let (code, _, err) = run_in(
        None,
        &[("PULSEFIT_GPU_FAIL_AFTER", "0")],
        &["fit", &h, "--backend", "gpu", "--json", &s(&j)],
    );
    if code == 1 && err.contains("no GPU adapter") {
        assert!(
            std::env::var("PULSEFIT_REQUIRE_GPU").map_or(true, |v| v != "1"),
            "PULSEFIT_REQUIRE_GPU=1 but: {err}"
        );
        eprintln!("skipping: no GPU adapter");
        return;
    }
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let w: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str())
        .collect();
    assert!(
        w.iter()
            .any(|w| w.contains("GPU path failed") && w.contains("finished on the CPU")),
        "{w:?}"
    );
    // the short kind says what finished the work; the detail says why
    assert_eq!(v["backend"], "cpu", "{v}");
    assert!(
        v["backend_detail"]
            .as_str()
            .unwrap()
            .contains("fell back to cpu"),
        "{}",
        v["backend_detail"]
    );
}
