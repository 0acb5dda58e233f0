//! TDMS and MATLAB `.mat` records against files written by independent writers (npTDMS
//! and scipy.io.savemat, `scripts/write-tdms-mat-fixtures.py`; the files are committed under
//! tests/data/, so no Python is needed here): the samples to the bit (f64) or to f32
//! rounding, f_s from the file (`wf_increment`, a variable `fs`), channels by name and by
//! index, and the refusals (truncated files, a wrong channel, NaN data, a matrix).

use std::path::{Path, PathBuf};

use pulsefit::records::{load, load_bytes, LoadOptions, Record, RecordError, Unit};

const FS: f64 = 2048.0;
const N: usize = 512;

/// The fixtures' signal (the script's `signal()`), Pa.
fn truth(k: usize) -> f64 {
    let t = k as f64 / FS;
    let w = 2.0 * std::f64::consts::PI * 17.5;
    1.0e5 + 800.0 * (w * t + 0.3).cos() + 400.0 * (12.0 * w * t - 1.1).cos()
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn opts(channel: Option<&str>) -> LoadOptions {
    LoadOptions {
        channel: channel.map(String::from),
        ..Default::default()
    }
}

fn ok(name: &str, o: &LoadOptions) -> Record {
    load(&data(name), o).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn refused(name: &str, o: &LoadOptions, words: &[&str]) -> RecordError {
    let e = load(&data(name), o).expect_err(name);
    let m = e.to_string();
    assert!(!m.contains('\n'), "{m}");
    assert!(m.starts_with(&data(name).display().to_string()), "{m}");
    for w in words {
        assert!(m.contains(w), "{name}: {m:?} lacks {w:?}");
    }
    e
}

/// Largest |x_k − truth(k)| relative to the signal's scale.
fn max_err(r: &Record) -> f64 {
    assert_eq!(r.samples.len(), N);
    r.samples
        .iter()
        .enumerate()
        .map(|(k, x)| (x - truth(k)).abs())
        .fold(0.0, f64::max)
}

#[test]
fn tdms_channel_by_name_path_and_index_with_fs_from_wf_increment() {
    for ch in ["pressure", "rig/pressure", "/'rig'/'pressure'", "0"] {
        let r = ok("rig.tdms", &opts(Some(ch)));
        assert_eq!(r.fs, FS, "{ch}: f_s from wf_increment = 1/2048 s");
        assert_eq!(max_err(&r), 0.0, "{ch}: f64 samples to the bit");
        assert_eq!(r.unit, Unit::Pa, "unit_string Pa");
    }
    // the other channel (f32) by index: a 0/5 V pulse train
    let r = ok("rig.tdms", &opts(Some("1")));
    assert!(
        r.samples.iter().all(|&v| v == 0.0 || v == 5.0),
        "{:?}",
        &r.samples[..8]
    );
    // high where the shaft is in the first 5 % of a revolution (the script's tach)
    let high = (0..N)
        .filter(|&k| (k as f64 * 17.5 / FS) % 1.0 < 0.05)
        .count();
    assert_eq!(r.samples.iter().filter(|&&v| v == 5.0).count(), high);
}

#[test]
fn tdms_tach_channel_gives_the_shaft_speed() {
    let o = LoadOptions {
        channel: Some("pressure".into()),
        tach_channel: Some("tach".into()),
        tach_ppr: Some(1),
        ..Default::default()
    };
    let r = ok("rig.tdms", &o);
    let t = r.tach.expect("tach speed");
    assert!((t.f_r - 17.5).abs() < 0.05, "f_r {}", t.f_r);
}

#[test]
fn tdms_int16_over_two_segments_needs_fs_and_reads_both() {
    refused(
        "rig_int16_nofs.tdms",
        &opts(None),
        &["sampling rate", "--fs"],
    );
    let r = ok(
        "rig_int16_nofs.tdms",
        &LoadOptions {
            fs: Some(FS),
            ..Default::default()
        },
    );
    assert_eq!(r.samples.len(), N);
    for (k, x) in r.samples.iter().enumerate() {
        let want = ((truth(k) - 1.0e5) / 4.0).round();
        assert_eq!(*x, want, "sample {k}");
    }
}

#[test]
fn tdms_refusals_name_the_file_and_the_cause() {
    // two channels and none chosen: both listed
    refused(
        "rig.tdms",
        &opts(None),
        &["2 channels", "rig/pressure", "rig/tach", "--channel"],
    );
    refused(
        "rig.tdms",
        &opts(Some("nosuch")),
        &["no signal channel 'nosuch'", "0: rig/pressure"],
    );
    refused("rig.tdms", &opts(Some("7")), &["no signal channel 7"]);
    refused(
        "rig_truncated.tdms",
        &opts(Some("pressure")),
        &["truncated", "segment 1"],
    );
    refused(
        "rig_nan.tdms",
        &opts(None),
        &["non-finite", "NaN", "index 100"],
    );
    // the tach needs its pulses per revolution
    let o = LoadOptions {
        channel: Some("pressure".into()),
        tach_channel: Some("tach".into()),
        ..Default::default()
    };
    refused("rig.tdms", &o, &["tach pulses per revolution"]);
    // not TDMS at all
    let e = load_bytes(
        Path::new("x.tdms"),
        b"RIFF1234WAVE",
        &LoadOptions::default(),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not a TDMS file"), "{e}");
}

#[test]
fn tdms_gz_reads_as_the_plain_file() {
    use std::io::Write;
    let raw = std::fs::read(data("rig.tdms")).unwrap();
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(&raw).unwrap();
    let gz = enc.finish().unwrap();
    let r = load_bytes(Path::new("rig.tdms.gz"), &gz, &opts(Some("pressure")), None).unwrap();
    assert_eq!(max_err(&r), 0.0);
    assert_eq!(r.fs, FS);
}

#[test]
fn mat_variables_by_name_and_index_with_fs_from_a_variable() {
    for ch in ["p", "0"] {
        let r = ok("rig.mat", &opts(Some(ch)));
        assert_eq!(r.fs, FS, "{ch}: f_s from the variable fs");
        assert_eq!(max_err(&r), 0.0, "{ch}: f64 to the bit");
    }
    // a row vector (1x512) by name, as the tachometer
    let o = LoadOptions {
        channel: Some("p".into()),
        tach_channel: Some("tach".into()),
        tach_ppr: Some(1),
        ..Default::default()
    };
    let r = ok("rig.mat", &o);
    assert!((r.tach.unwrap().f_r - 17.5).abs() < 0.05);
    // compressed (-v7), single precision, the only vector: no --channel needed
    let r = ok("rig_compressed.mat", &opts(None));
    assert_eq!(r.fs, FS);
    let e = max_err(&r);
    assert!(
        e > 0.0 && e <= 1.0e5 * f32::EPSILON as f64,
        "f32 rounding, got {e}"
    );
}

#[test]
fn mat_refusals_name_the_file_and_the_cause() {
    refused(
        "rig.mat",
        &opts(None),
        &[
            "2 numeric variables",
            "p (512x1)",
            "tach (1x512)",
            "--channel",
        ],
    );
    refused(
        "rig.mat",
        &opts(Some("q")),
        &["no signal variable 'q'", "0: p"],
    );
    refused(
        "rig_truncated.mat",
        &opts(Some("p")),
        &["truncated", "declares"],
    );
    refused(
        "rig_nan.mat",
        &opts(None),
        &["non-finite", "NaN", "index 100"],
    );
    refused("rig_2d.mat", &opts(None), &["'p'", "4x3 matrix"]);
    // a v7.3 (HDF5) header
    let mut h = vec![b' '; 128];
    h[..19].copy_from_slice(b"MATLAB 7.3 MAT-file");
    h[124..126].copy_from_slice(&0x0200u16.to_le_bytes());
    h[126..128].copy_from_slice(b"IM");
    let e = load_bytes(Path::new("h.mat"), &h, &LoadOptions::default(), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("v7.3") && e.contains("-v7"), "{e}");
    // --channel on a format without channels
    let e = load_bytes(
        Path::new("x.txt"),
        b"1\n2\n3\n",
        &LoadOptions {
            fs: Some(1.0),
            channel: Some("a".into()),
            ..Default::default()
        },
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--channel") && e.contains("--column"), "{e}");
}

#[test]
fn a_compressed_mat_bomb_stops_at_the_cap() {
    // a level-5 header and one miCOMPRESSED element that inflates to 8 MiB of zeros
    use std::io::Write;
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    z.write_all(&vec![0u8; 8 << 20]).unwrap();
    let body = z.finish().unwrap();
    let mut f = vec![b' '; 128];
    f[..10].copy_from_slice(b"MATLAB 5.0");
    f[124..126].copy_from_slice(&0x0100u16.to_le_bytes());
    f[126..128].copy_from_slice(b"IM");
    f.extend_from_slice(&15u32.to_le_bytes());
    f.extend_from_slice(&(body.len() as u32).to_le_bytes());
    f.extend_from_slice(&body);
    let o = LoadOptions {
        max_bytes: Some(1 << 20),
        ..Default::default()
    };
    let e = load_bytes(Path::new("bomb.mat"), &f, &o, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("input limit"), "{e}");
}

#[test]
fn cli_fits_a_tdms_record() {
    let d = tempfile::tempdir().unwrap();
    let json = d.path().join("fit.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pulsefit"))
        .args([
            "fit",
            &data("rig.tdms").display().to_string(),
            "--channel",
            "rig/pressure",
        ])
        .args([
            "--rpm",
            "1050",
            "--teeth",
            "12",
            "--model",
            "rotation,mesh",
            "--nl",
            "2",
            "--m",
            "2",
        ])
        .args(["--backend", "cpu", "--json", &json.display().to_string()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f_r = v["params"]["f_r"].as_f64().unwrap();
    assert!((f_r - 17.5).abs() < 1e-6, "f_r {f_r}");
    assert!(
        (v["params"]["c0"].as_f64().unwrap() - 1.0e5).abs() < 1e-3,
        "{v}"
    );
    assert_eq!(v["fs"].as_f64(), Some(FS));
}
