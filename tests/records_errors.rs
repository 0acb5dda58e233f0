//! Every bad input gives a `RecordError` whose one-line message names the file and the
//! problem; none panics.

use std::io::Write;
use std::path::{Path, PathBuf};

use pulsefit::records::*;

fn fail(p: &Path, o: &LoadOptions) -> String {
    let e = match load(p, o) {
        Ok(r) => panic!(
            "{} loaded ({} samples) but should fail",
            p.display(),
            r.samples.len()
        ),
        Err(e) => e.to_string(),
    };
    assert!(!e.contains('\n'), "message is not one line: {e:?}");
    let name = p.file_name().unwrap().to_string_lossy().into_owned();
    assert!(e.contains(&name), "message does not name {name}: {e}");
    e
}

fn has(e: &str, words: &[&str]) {
    for w in words {
        assert!(e.contains(w), "{e:?} lacks {w:?}");
    }
}

fn fs(f: f64) -> LoadOptions {
    LoadOptions {
        fs: Some(f),
        ..Default::default()
    }
}

fn write(dir: &Path, name: &str, data: impl AsRef<[u8]>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, data).unwrap();
    p
}

fn npy_bytes(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
    h.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h.extend_from_slice(data);
    h
}

#[test]
fn missing_file() {
    let d = tempfile::tempdir().unwrap();
    let e = fail(&d.path().join("nothere.npy"), &fs(1.0));
    has(&e, &["not found"]);
}

#[test]
fn unknown_extension() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "run1.xyz", "1\n2\n");
    has(&fail(&p, &fs(1.0)), &["unknown extension", ".xyz"]);
    let p = write(d.path(), "noext", "1\n2\n");
    has(&fail(&p, &fs(1.0)), &["unknown extension"]);
    // (.mat is read since issue 29; another extension stands for the compressed unknown)
    let p = write(d.path(), "a.xls.gz", "x");
    has(&fail(&p, &fs(1.0)), &["unknown extension", ".xls.gz"]);
}

#[test]
fn column_beyond_width() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "c.txt", "1 2 3\n4 5 6\n");
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(3),
            ..Default::default()
        },
    );
    has(&e, &["column 3", "3 column"]);
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            tach_column: Some(7),
            tach_ppr: Some(1),
            ..Default::default()
        },
    );
    has(&e, &["tach column 7"]);
}

#[test]
fn several_columns_without_column_choice() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "c.dat", "1 2 3\n4 5 6\n");
    has(&fail(&p, &fs(1.0)), &["--column"]);
    let p = write(d.path(), "named.csv", "a,b\n1,2\n");
    has(
        &fail(&p, &fs(1.0)),
        &["no pressure_pa or pressure column", "a, b"],
    );
}

#[test]
fn ragged_rows() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "r.csv", "1,2,3\n4,5,6\n7,8\n");
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            ..Default::default()
        },
    );
    has(&e, &["ragged", "line 3"]);
}

#[test]
fn non_numeric_cell_with_line_number() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "n.txt", "1.0 2.0\r\n3.0 4.0\r\n5.0 abc\r\n");
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(1),
            ..Default::default()
        },
    );
    has(&e, &["line 3", "non-numeric", "abc", "column 1"]);
    // an unused column is not parsed, but the row width still is
    let r = load(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples, vec![1.0, 3.0, 5.0]);
    let p = write(d.path(), "e.csv", "time_s,pressure_pa\n0,1\n1,\n");
    has(
        &fail(&p, &LoadOptions::default()),
        &["line 3", "non-numeric"],
    );
}

#[test]
fn non_monotonic_time() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "t.csv",
        "time_s,pressure_pa\n0.0,1\n0.1,2\n0.1,3\n0.3,4\n",
    );
    has(
        &fail(&p, &LoadOptions::default()),
        &["time", "not strictly increasing", "t[2]"],
    );
}

#[test]
fn non_uniform_time() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "u.csv",
        "time_s,pressure_pa\n0.0,1\n0.1,2\n0.2,3\n0.35,4\n",
    );
    has(&fail(&p, &LoadOptions::default()), &["time", "not uniform"]);
    // a step off by 2e-6 relative is refused, 5e-7 is accepted
    let mk = |eps: f64| {
        let mut s = String::from("time_s,pressure_pa\n");
        for i in 0..100 {
            let t = i as f64 * 1e-3 + if i >= 50 { eps * 1e-3 } else { 0.0 };
            s.push_str(&format!("{t},{i}\n"));
        }
        s
    };
    let p = write(d.path(), "u2.csv", mk(2e-6));
    has(&fail(&p, &LoadOptions::default()), &["not uniform"]);
    let p = write(d.path(), "u3.csv", mk(5e-7));
    assert!((load(&p, &LoadOptions::default()).unwrap().fs - 1000.0).abs() < 1e-3);
}

#[test]
fn nan_and_inf_samples_name_the_index() {
    let d = tempfile::tempdir().unwrap();
    let mut x: Vec<f64> = (0..20).map(|i| i as f64).collect();
    x[7] = f64::NAN;
    let p = d.path().join("nan.npy");
    // write_npy_f64 refuses NaN itself, so build the file by hand
    let bytes: Vec<u8> = x.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&p, npy_bytes("<f8", "(20,)", &bytes)).unwrap();
    has(&fail(&p, &fs(1.0)), &["non-finite", "NaN", "index 7"]);
    let p = write(d.path(), "inf.csv", "time_s,pressure_pa\n0,1\n1,2\n2,inf\n");
    has(
        &fail(&p, &LoadOptions::default()),
        &["non-finite", "inf", "index 2"],
    );
    let p = write(d.path(), "tach.txt", "1 0\n2 nan\n3 1\n");
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            tach_column: Some(1),
            tach_ppr: Some(1),
            ..Default::default()
        },
    );
    has(&e, &["index 1", "tach"]);
    let e = write_npy_f64(&d.path().join("w.npy"), &x)
        .unwrap_err()
        .to_string();
    has(&e, &["w.npy", "index 7"]);
}

#[test]
fn empty_and_one_sample_records() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("empty.npy");
    std::fs::write(&p, npy_bytes("<f4", "(0,)", &[])).unwrap();
    has(&fail(&p, &fs(1.0)), &["too short", "0 sample"]);
    let p = d.path().join("one.npy");
    std::fs::write(&p, npy_bytes("<f4", "(1,)", &1.0f32.to_le_bytes())).unwrap();
    has(&fail(&p, &fs(1.0)), &["too short", "1 sample"]);
    let p = write(d.path(), "empty.txt", "");
    has(&fail(&p, &fs(1.0)), &["too short"]);
    let p = write(d.path(), "hdr.csv", "time_s,pressure_pa\n");
    has(&fail(&p, &LoadOptions::default()), &["too short"]);
    let p = write(d.path(), "one.csv", "time_s,pressure_pa\n0,5\n");
    has(
        &fail(&p, &LoadOptions::default()),
        &["too short", "1 sample"],
    );
}

#[test]
fn truncated_npy() {
    let d = tempfile::tempdir().unwrap();
    // header says 1000 float64, file holds 10
    let bytes: Vec<u8> = (0..10).flat_map(|i| (i as f64).to_le_bytes()).collect();
    let p = d.path().join("trunc.npy");
    std::fs::write(&p, npy_bytes("<f8", "(1000,)", &bytes)).unwrap();
    has(
        &fail(&p, &fs(1.0)),
        &["truncated", "1000 elements", "80 data bytes"],
    );
    // an absurd count must not overflow or allocate
    let p = d.path().join("huge.npy");
    std::fs::write(&p, npy_bytes("<f8", "(18446744073709551615,)", &bytes)).unwrap();
    let e = fail(&p, &fs(1.0));
    assert!(e.contains("truncated") || e.contains("impossible"), "{e}");
    // header cut short, and not an npy at all
    let mut b = npy_bytes("<f8", "(10,)", &bytes);
    b.truncate(40);
    let p = d.path().join("hdr.npy");
    std::fs::write(&p, b).unwrap();
    has(&fail(&p, &fs(1.0)), &["truncated header"]);
    let p = write(d.path(), "text.npy", "1,2,3\n");
    has(&fail(&p, &fs(1.0)), &["not an .npy"]);
    // the same through gzip, and a gzip stream cut short
    let full = npy_bytes("<f8", "(1000,)", &bytes);
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(&full).unwrap();
    let gz = enc.finish().unwrap();
    let p = write(d.path(), "trunc.npy.gz", &gz);
    has(&fail(&p, &fs(1.0)), &["truncated"]);
    let p = write(d.path(), "cut.npy.gz", &gz[..gz.len() / 2]);
    has(&fail(&p, &fs(1.0)), &["gzip"]);
    let p = write(d.path(), "plain.csv.gz", "time_s,pressure_pa\n");
    has(&fail(&p, &fs(1.0)), &["gzip", "not a gzip"]);
}

#[test]
fn npy_not_1d_float() {
    let d = tempfile::tempdir().unwrap();
    let ints: Vec<u8> = (0..12i64).flat_map(|i| i.to_le_bytes()).collect();
    let p = d.path().join("int.npy");
    std::fs::write(&p, npy_bytes("<i8", "(12,)", &ints)).unwrap();
    has(&fail(&p, &fs(1.0)), &["dtype", "<i8", "float32 or float64"]);
    let f: Vec<u8> = (0..12).flat_map(|i| (i as f64).to_le_bytes()).collect();
    let p = d.path().join("twod.npy");
    std::fs::write(&p, npy_bytes("<f8", "(3, 4)", &f)).unwrap();
    has(&fail(&p, &fs(1.0)), &["shape", "not 1-D"]);
    let p = d.path().join("threed.npy");
    std::fs::write(&p, npy_bytes("<f8", "(3, 2, 2)", &f)).unwrap();
    has(&fail(&p, &fs(1.0)), &["not 1-D"]);
    let p = d.path().join("c16.npy");
    std::fs::write(&p, npy_bytes("<c16", "(6,)", &f)).unwrap();
    has(&fail(&p, &fs(1.0)), &["dtype"]);
    let p = d.path().join("ok.npy");
    std::fs::write(&p, npy_bytes("<f8", "(12, 1)", &f)).unwrap();
    assert_eq!(load(&p, &fs(1.0)).unwrap().samples.len(), 12);
}

#[test]
fn wrong_unit_names() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("u.npy");
    write_npy_f64(&p, &[1.0, 2.0]).unwrap();
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            unit: Some("psig".into()),
            ..Default::default()
        },
    );
    has(&e, &["unknown unit", "psig"]);
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            unit: Some("mpa".into()),
            ..Default::default()
        },
    );
    has(&e, &["unknown unit", "megapascal"]);
    // from the sidecar: the sidecar is named
    write_sidecar(
        &p,
        &Sidecar {
            unit: Some("atm".into()),
            ..Default::default()
        },
    )
    .unwrap();
    let e = load(&p, &fs(1.0)).unwrap_err().to_string();
    has(&e, &["u.toml", "unknown unit", "atm"]);
}

#[test]
fn missing_sampling_rate_and_other_values() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("run1.npy");
    write_record(&p, &[1.0, 2.0, 3.0], 10.0, Unit::Pa).unwrap();
    let e = fail(&p, &LoadOptions::default());
    assert!(
        e.ends_with("run1.npy: sampling rate unknown: pass --fs or add fs to run1.toml"),
        "{e}"
    );
    let p = write(d.path(), "t.txt", "1 0\n2 1\n");
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            tach_column: Some(1),
            ..Default::default()
        },
    );
    has(
        &e,
        &["tach pulses per revolution unknown", "--tach-ppr", "t.toml"],
    );
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(-5.0),
            column: Some(0),
            ..Default::default()
        },
    );
    has(&e, &["invalid sampling rate"]);
    let e = fail(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(0),
            tach_column: Some(1),
            tach_ppr: Some(5),
            ..Default::default()
        },
    );
    has(&e, &["invalid tach channel", "rising edge"]);
}

#[test]
fn wav_integer_without_scale() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("i16.wav");
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: 8000,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(&p, spec).unwrap();
    for i in 0..100i16 {
        w.write_sample(i * 100).unwrap();
    }
    w.finalize().unwrap();
    has(
        &fail(&p, &LoadOptions::default()),
        &["scale unknown", "--scale", "16-bit integer"],
    );
    has(
        &fail(
            &p,
            &LoadOptions {
                unit: Some("bar".into()),
                ..Default::default()
            },
        ),
        &["scale unknown"],
    );
    // non-pressure unit: full scale 1, with a warning for V (none for raw)
    let r = load(
        &p,
        &LoadOptions {
            unit: Some("V".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples[3], 300.0 / 32768.0);
    assert_eq!(r.warnings.len(), 1);
    assert!(r.warnings[0].contains("--scale"));
    assert!(load(
        &p,
        &LoadOptions {
            unit: Some("raw".into()),
            ..Default::default()
        }
    )
    .unwrap()
    .warnings
    .is_empty());
    has(
        &fail(
            &p,
            &LoadOptions {
                scale: Some(f64::NAN),
                ..Default::default()
            },
        ),
        &["invalid scale"],
    );
    let p = write(d.path(), "junk.wav", "RIFF....WAVEfmt nonsense");
    has(&fail(&p, &LoadOptions::default()), &["wav"]);
    let e = write_record(&d.path().join("frac.wav"), &[1.0, 2.0], 66666.67, Unit::Pa)
        .unwrap_err()
        .to_string();
    has(&e, &["frac.wav", "whole number of Hz"]);
}

#[test]
fn csv_pressure_column_without_unit() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "p.csv", "time_s,pressure\n0,1\n1,2\n");
    has(
        &fail(&p, &LoadOptions::default()),
        &["unit unknown", "--unit", "p.toml"],
    );
}

#[test]
fn bad_sidecar() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("s.npy");
    write_npy_f64(&p, &[1.0, 2.0]).unwrap();
    std::fs::write(d.path().join("s.toml"), "fs = 100\nrpm = = 3\nteeth = 9\n").unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e:?}");
    has(&e, &["s.toml", "invalid sidecar", "line 2"]);
    std::fs::write(d.path().join("s.toml"), "fs = \"fast\"\n").unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e:?}");
    has(&e, &["s.toml", "invalid sidecar", "line 1"]);
    let e = read_sidecar(&p).unwrap_err().to_string();
    has(&e, &["s.toml"]);
}

#[test]
fn not_utf8_text() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "bin.txt", [0xffu8, 0xfe, 0x00, 0x31]);
    has(&fail(&p, &fs(1.0)), &["not UTF-8"]);
}
