//! Round trips through every record format (plain and gzipped), the sidecar, unit conversion,
//! header handling of text formats, clipping warnings, and cross-checks against npyz.

use std::io::Write;
use std::path::{Path, PathBuf};

use pulsefit::records::*;

fn sine(n: usize, fs: f64) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            1.0e5
                + 2.0e4 * (2.0 * std::f64::consts::PI * 17.5 * t).sin()
                + 3.1e3 * (2.0 * std::f64::consts::PI * 402.5 * t).cos()
        })
        .collect()
}

fn gzip_file(src: &Path) -> PathBuf {
    let dst = PathBuf::from(format!("{}.gz", src.display()));
    let data = std::fs::read(src).unwrap();
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    enc.write_all(&data).unwrap();
    std::fs::write(&dst, enc.finish().unwrap()).unwrap();
    dst
}

fn opts_fs(fs: f64) -> LoadOptions {
    LoadOptions {
        fs: Some(fs),
        ..Default::default()
    }
}

#[test]
fn npy_f32_round_trip_plain_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    let x = sine(5000, 20480.0);
    for name in ["run1.npy", "run2.npy.gz"] {
        let p = dir.path().join(name);
        write_record(&p, &x, 20480.0, Unit::Pa).unwrap();
        let r = load(&p, &opts_fs(20480.0)).unwrap();
        assert_eq!(r.samples.len(), 5000);
        assert_eq!(r.fs, 20480.0);
        assert_eq!(r.unit, Unit::Pa);
        for (a, b) in r.samples.iter().zip(&x) {
            assert_eq!(*a, *b as f32 as f64);
        }
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }
    // f32 is really what is stored: 4 bytes a sample plus a 64-byte-aligned header.
    let len = std::fs::metadata(dir.path().join("run1.npy"))
        .unwrap()
        .len();
    assert_eq!(len, 128 + 4 * 5000);
}

#[test]
fn npy_f64_round_trip_plain_and_gz_exact() {
    let dir = tempfile::tempdir().unwrap();
    let x = sine(3001, 10000.0);
    for name in ["a.npy", "b.npy.gz"] {
        let p = dir.path().join(name);
        write_npy_f64(&p, &x).unwrap();
        let r = load(&p, &opts_fs(10000.0)).unwrap();
        assert_eq!(r.samples, x);
    }
}

#[test]
fn npy_written_here_reads_in_npyz_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let x = sine(777, 1000.0);
    let p32 = dir.path().join("f32.npy");
    let p64 = dir.path().join("f64.npy");
    write_record(&p32, &x, 1000.0, Unit::Pa).unwrap();
    write_npy_f64(&p64, &x).unwrap();
    let b = std::fs::read(&p32).unwrap();
    let f = npyz::NpyFile::new(&b[..]).unwrap();
    assert_eq!(f.shape(), &[777]);
    let v: Vec<f32> = f.into_vec().unwrap();
    assert_eq!(v[100], x[100] as f32);
    let b = std::fs::read(&p64).unwrap();
    let v: Vec<f64> = npyz::NpyFile::new(&b[..]).unwrap().into_vec().unwrap();
    assert_eq!(v, x);
}

fn npyz_write<T: npyz::AutoSerialize + Copy>(p: &Path, data: &[T], shape: &[u64]) {
    use npyz::WriterBuilder;
    let mut buf = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut buf)
            .begin_nd()
            .unwrap();
        w.extend(data.iter().copied()).unwrap();
        w.finish().unwrap();
    }
    std::fs::write(p, buf).unwrap();
}

#[test]
fn npy_from_npyz_1d_and_one_column_2d() {
    let dir = tempfile::tempdir().unwrap();
    let x: Vec<f64> = (0..100).map(|i| i as f64 * 0.25 - 3.0).collect();
    let p = dir.path().join("n1.npy");
    npyz_write(&p, &x, &[100]);
    assert_eq!(load(&p, &opts_fs(50.0)).unwrap().samples, x);
    let p = dir.path().join("n2.npy");
    npyz_write(&p, &x, &[100, 1]);
    assert_eq!(load(&p, &opts_fs(50.0)).unwrap().samples, x);
    let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let p = dir.path().join("n3.npy");
    npyz_write(&p, &x32, &[1, 100]);
    assert_eq!(load(&p, &opts_fs(50.0)).unwrap().samples, x);
}

#[test]
fn big_endian_f8_npy_reads() {
    let dir = tempfile::tempdir().unwrap();
    let dict = "{'descr': '>f8', 'fortran_order': False, 'shape': (3,), }";
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    let pad = 64 - (10 + dict.len() + 1) % 64;
    h.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    for v in [1.5f64, -2.0, 1e6] {
        h.extend_from_slice(&v.to_be_bytes());
    }
    let p = dir.path().join("be.npy");
    std::fs::write(&p, h).unwrap();
    assert_eq!(
        load(&p, &opts_fs(1.0)).unwrap().samples,
        vec![1.5, -2.0, 1e6]
    );
}

#[test]
fn csv_with_time_round_trip_plain_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    for fs in [20480.0, 66666.67] {
        let x = sine(4000, fs);
        let p = dir.path().join("run1.csv");
        write_record(&p, &x, fs, Unit::Pa).unwrap();
        let head = std::fs::read_to_string(&p).unwrap();
        assert!(head.starts_with("time_s,pressure_pa\n"));
        let pg = gzip_file(&p);
        for path in [&p, &pg] {
            let r = load(path, &LoadOptions::default()).unwrap();
            assert_eq!(r.samples, x, "csv values must read back exactly");
            assert!((r.fs - fs).abs() <= 1e-9 * fs, "fs {} vs {}", r.fs, fs);
            assert_eq!(r.unit, Unit::Pa);
        }
    }
}

#[test]
fn csv_in_kpa_needs_unit_and_converts_by_1000_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let x: Vec<f64> = (0..50).map(|i| 101.325 + 0.37 * i as f64).collect();
    let p = dir.path().join("k.csv");
    write_record(&p, &x, 1000.0, Unit::KPa).unwrap();
    assert!(std::fs::read_to_string(&p)
        .unwrap()
        .starts_with("time_s,pressure\n"));
    let e = load(&p, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("k.csv") && e.contains("unit unknown"), "{e}");
    let r = load(
        &p,
        &LoadOptions {
            unit: Some("kPa".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.unit, Unit::Pa);
    for (a, b) in r.samples.iter().zip(&x) {
        assert_eq!(*a, *b * 1000.0);
    }
    assert!((r.fs - 1000.0).abs() < 1e-9);
    // the unit may also come from the sidecar
    write_sidecar(
        &p,
        &Sidecar {
            unit: Some("bar".into()),
            ..Default::default()
        },
    )
    .unwrap();
    let r = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(r.samples[1], x[1] * 1e5);
    // and the flag wins over it
    let r = load(
        &p,
        &LoadOptions {
            unit: Some("kpa".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples[1], x[1] * 1e3);
}

#[test]
fn non_pressure_units_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let x = vec![0.5, -0.25, 0.125, 0.0];
    let p = dir.path().join("v.npy");
    write_npy_f64(&p, &x).unwrap();
    for (u, unit) in [
        ("V", Unit::V),
        ("g", Unit::G),
        ("m/s2", Unit::MPerS2),
        ("raw", Unit::Raw),
    ] {
        let r = load(
            &p,
            &LoadOptions {
                fs: Some(10.0),
                unit: Some(u.into()),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.unit, unit);
        assert_eq!(r.samples, x);
    }
    let r = load(
        &p,
        &LoadOptions {
            fs: Some(10.0),
            unit: Some("MPa".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples, vec![0.5e6, -0.25e6, 0.125e6, 0.0]);
}

#[test]
fn unit_parse_and_factors() {
    assert_eq!(Unit::parse("kPa").unwrap().to_si_factor(), 1000.0);
    assert_eq!(Unit::parse("KPA").unwrap(), Unit::KPa);
    assert_eq!(Unit::parse("pa").unwrap(), Unit::Pa);
    assert_eq!(Unit::parse("MPa").unwrap().to_si_factor(), 1e6);
    assert_eq!(Unit::parse("MPA").unwrap(), Unit::MPa);
    assert_eq!(Unit::parse("BAR").unwrap().to_si_factor(), 1e5);
    assert!((Unit::parse("psi").unwrap().to_si_factor() - 6894.757293168361).abs() < 1e-9);
    assert_eq!(Unit::parse("v").unwrap(), Unit::V);
    assert_eq!(Unit::parse("m/s^2").unwrap(), Unit::MPerS2);
    assert_eq!(Unit::parse(" raw ").unwrap(), Unit::Raw);
    for u in Unit::ALL {
        assert_eq!(Unit::parse(u.label()).unwrap(), u);
        assert_eq!(u.is_pressure(), u.to_si_factor() != 1.0 || u == Unit::Pa);
    }
    assert!(!Unit::G.is_pressure() && Unit::Psi.is_pressure());
    // ambiguous or unknown
    let e = Unit::parse("mpa").unwrap_err().to_string();
    assert!(e.contains("unknown unit") && e.contains("MPa"), "{e}");
    assert!(Unit::parse("mPa").is_err());
    assert!(Unit::parse("furlong")
        .unwrap_err()
        .to_string()
        .starts_with("unknown unit \"furlong\""));
}

fn write_wav_int(p: &Path, bits: u16, channels: u16, frames: &[Vec<i32>], rate: u32) {
    let spec = hound::WavSpec {
        channels,
        sample_rate: rate,
        bits_per_sample: bits,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(p, spec).unwrap();
    for f in frames {
        for &s in f {
            match bits {
                16 => w.write_sample(s as i16).unwrap(),
                _ => w.write_sample(s).unwrap(),
            }
        }
    }
    w.finalize().unwrap();
}

#[test]
fn wav_float_round_trip_plain_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    let x = sine(3000, 48000.0);
    for name in ["w.wav", "w2.wav.gz"] {
        let p = dir.path().join(name);
        write_record(&p, &x, 48000.0, Unit::Pa).unwrap();
        let r = load(&p, &LoadOptions::default()).unwrap();
        assert_eq!(r.fs, 48000.0);
        assert_eq!(r.samples.len(), 3000);
        for (a, b) in r.samples.iter().zip(&x) {
            assert_eq!(*a, *b as f32 as f64);
        }
    }
    // values are in the unit given: kPa float wav → Pa after load with --unit kPa
    let p = dir.path().join("k.wav");
    write_record(&p, &[1.5, -2.0, 0.25], 8000.0, Unit::KPa).unwrap();
    let r = load(
        &p,
        &LoadOptions {
            unit: Some("kPa".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples, vec![1500.0, -2000.0, 250.0]);
}

#[test]
fn wav_int16_and_int24_with_scale_plain_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    for bits in [16u16, 24] {
        let full = (1i64 << (bits - 1)) as f64;
        let ints: Vec<i32> = (0..2000)
            .map(|i| ((i as f64 * 0.01).sin() * (full - 1.0)).round() as i32)
            .collect();
        let frames: Vec<Vec<i32>> = ints.iter().map(|&s| vec![s]).collect();
        let p = dir.path().join(format!("i{bits}.wav"));
        write_wav_int(&p, bits, 1, &frames, 25600);
        let pg = gzip_file(&p);
        for path in [&p, &pg] {
            let r = load(
                path,
                &LoadOptions {
                    scale: Some(2.0e5),
                    ..Default::default()
                },
            )
            .unwrap();
            assert_eq!(r.fs, 25600.0);
            assert_eq!(r.samples.len(), 2000);
            for (a, &s) in r.samples.iter().zip(&ints) {
                assert_eq!(*a, s as f64 / full * 2.0e5);
            }
        }
        // scale from the sidecar, in bar: full scale 4 bar
        write_sidecar(
            &p,
            &Sidecar {
                scale: Some(4.0),
                unit: Some("bar".into()),
                ..Default::default()
            },
        )
        .unwrap();
        let r = load(&p, &LoadOptions::default()).unwrap();
        assert_eq!(r.samples[500], ints[500] as f64 / full * 4.0 * 1e5);
    }
}

#[test]
fn wav_stereo_channel_and_tach_channel() {
    let dir = tempfile::tempdir().unwrap();
    let fs = 48000u32;
    let ppr = 4;
    let f_r = 25.0;
    // channel 0: tach (square through 0 with ramps), channel 1: signal
    let frames: Vec<Vec<i32>> = (0..48000)
        .map(|i| {
            let u = (i as f64 / fs as f64 * f_r * ppr as f64 + 0.7).fract();
            let tach = if u < 0.5 { 20000 } else { -20000 };
            vec![tach, i % 100]
        })
        .collect();
    let p = dir.path().join("st.wav");
    write_wav_int(&p, 16, 2, &frames, fs);
    let r = load(
        &p,
        &LoadOptions {
            column: Some(1),
            tach_column: Some(0),
            tach_ppr: Some(ppr),
            unit: Some("raw".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples[37], 37.0 / 32768.0);
    let t = r.tach.unwrap();
    assert!((t.f_r - 25.0).abs() < 1e-3, "{}", t.f_r);
}

#[test]
fn txt_phm_style_round_trip_plain_and_gz() {
    let dir = tempfile::tempdir().unwrap();
    let fs = 66666.67;
    let n = 1234;
    let mut s = String::new();
    let mut want = Vec::new();
    for i in 0..n {
        let a = (i as f64 * 0.013).sin() * 0.02;
        let b = -(i as f64 * 0.007).cos() * 0.002;
        let c = if (i / 37) % 2 == 0 { -0.6 } else { 4.96 };
        // %.7e with three-digit exponents, CRLF
        let f = |v: f64| {
            let t = format!("{v:.7e}");
            let (m, e) = t.split_once('e').unwrap();
            let e: i32 = e.parse().unwrap();
            format!("{m}e{}{:03}", if e < 0 { '-' } else { '+' }, e.abs())
        };
        s.push_str(&format!("  {} {}  {}\r\n", f(a), f(b), f(c)));
        want.push(f(b).parse::<f64>().unwrap());
    }
    assert!(s.contains("e-002") || s.contains("e-003"));
    let p = dir.path().join("phm.txt");
    std::fs::write(&p, &s).unwrap();
    let pg = gzip_file(&p);
    let pd = dir.path().join("phm.dat");
    std::fs::write(&pd, &s).unwrap();
    let pdg = gzip_file(&pd);
    for path in [&p, &pg, &pd, &pdg] {
        let r = load(
            path,
            &LoadOptions {
                fs: Some(fs),
                column: Some(1),
                unit: Some("V".into()),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.samples, want);
        assert_eq!(r.fs, fs);
        assert_eq!(r.unit, Unit::V);
    }
}

#[test]
fn txt_written_by_write_record_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let x = sine(100, 500.0);
    for name in ["o.txt", "o.dat.gz"] {
        let p = dir.path().join(name);
        write_record(&p, &x, 500.0, Unit::Pa).unwrap();
        assert_eq!(load(&p, &opts_fs(500.0)).unwrap().samples, x);
    }
}

#[test]
fn headerless_csv_semicolon_tab_and_header_columns() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("h.csv");
    std::fs::write(&p, "0.0,1.5,9\n0.1,2.5,9\n0.2,-3.5,9\n").unwrap();
    let r = load(
        &p,
        &LoadOptions {
            fs: Some(10.0),
            column: Some(1),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples, vec![1.5, 2.5, -3.5]);
    let p = dir.path().join("s.csv");
    std::fs::write(
        &p,
        "# comment\r\n\"time_s\";\"pressure_pa\"\r\n0;10\r\n0.5;20\r\n1.0;30\r\n\r\n",
    )
    .unwrap();
    let r = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(r.samples, vec![10.0, 20.0, 30.0]);
    assert_eq!(r.fs, 2.0);
    let p = dir.path().join("t.txt");
    std::fs::write(&p, "1\t2\t3\n4\t5\t6\n").unwrap();
    let r = load(
        &p,
        &LoadOptions {
            fs: Some(1.0),
            column: Some(2),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.samples, vec![3.0, 6.0]);
    // header csv with extra columns; pressure_pa found by name, column order arbitrary
    let p = dir.path().join("m.csv");
    std::fs::write(
        &p,
        "flow,pressure_pa,time_s\n1,100,0.000\n2,200,0.001\n3,300,0.002\n",
    )
    .unwrap();
    let r = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(r.samples, vec![100.0, 200.0, 300.0]);
    assert!((r.fs - 1000.0).abs() < 1e-9);
    // a single-column file needs no --column
    let p = dir.path().join("one.txt");
    std::fs::write(&p, "1e-002\n2E+001\n").unwrap();
    assert_eq!(load(&p, &opts_fs(1.0)).unwrap().samples, vec![0.01, 20.0]);
}

#[test]
fn sidecar_round_trip_with_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("run1.npy");
    assert_eq!(sidecar_path(&rec), dir.path().join("run1.toml"));
    assert_eq!(
        sidecar_path(&dir.path().join("run1.txt.gz")),
        dir.path().join("run1.toml")
    );
    assert_eq!(
        sidecar_path(Path::new("a/b.c.wav")),
        Path::new("a/b.c.toml")
    );
    assert!(read_sidecar(&rec).unwrap().is_none());
    let mut truth = Truth {
        model: vec!["rotation".into(), "mesh".into()],
        nl: Some(3),
        m: Some(4),
        noise_pa: Some(250.0),
        seed: Some(42),
        ..Default::default()
    };
    truth.params.insert("f_r".into(), 17.5012);
    truth.params.insert("a_h1".into(), 20012.0);
    truth
        .extra
        .insert("note".into(), toml::Value::String("sim".into()));
    let s = Sidecar {
        fs: Some(20480.0),
        rpm: Some(1050.0),
        teeth: Some(9),
        unit: Some("Pa".into()),
        range_min: Some(-1.0e6),
        range_max: Some(1.6e6),
        truth: Some(truth.clone()),
        ..Default::default()
    };
    write_sidecar(&rec, &s).unwrap();
    let back = read_sidecar(&rec).unwrap().unwrap();
    assert_eq!(back, s);
    // load merges it: fs, rpm, teeth, truth from the sidecar; flags win
    write_record(&rec, &sine(100, 20480.0), 20480.0, Unit::Pa).unwrap();
    let r = load(&rec, &LoadOptions::default()).unwrap();
    assert_eq!(r.fs, 20480.0);
    assert_eq!(r.rpm, Some(1050.0));
    assert_eq!(r.teeth, Some(9));
    assert_eq!(r.truth.as_ref().unwrap().params["f_r"], 17.5012);
    assert_eq!(r.truth, Some(truth));
    let r = load(
        &rec,
        &LoadOptions {
            fs: Some(10000.0),
            teeth: Some(11),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(r.fs, 10000.0);
    assert_eq!(r.teeth, Some(11));
    assert_eq!(r.rpm, Some(1050.0));
}

#[test]
fn sidecar_integer_fs_and_unknown_keys_warn() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("r.npy");
    write_record(&rec, &[1.0, 2.0, 3.0], 100.0, Unit::Pa).unwrap();
    std::fs::write(
        dir.path().join("r.toml"),
        "fs = 4096\nlocation = \"bench 3\"\n[truth.params]\nf_r = 12\n",
    )
    .unwrap();
    let r = load(&rec, &LoadOptions::default()).unwrap();
    assert_eq!(r.fs, 4096.0);
    assert_eq!(r.truth.unwrap().params["f_r"], 12.0);
    assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
    assert!(r.warnings[0].contains("r.toml") && r.warnings[0].contains("location"));
}

#[test]
fn clipping_warnings_at_record_extremes_and_sidecar_range() {
    let dir = tempfile::tempdir().unwrap();
    // clean sine: no warning
    let x = sine(20000, 20480.0);
    let p = dir.path().join("clean.npy");
    write_npy_f64(&p, &x).unwrap();
    assert!(load(&p, &opts_fs(20480.0)).unwrap().warnings.is_empty());
    // clip the top at 1.15e5 Pa: many samples sit at the max
    let c: Vec<f64> = x.iter().map(|&v| v.min(1.15e5)).collect();
    let frac = c.iter().filter(|&&v| v == 1.15e5).count() as f64 / c.len() as f64;
    assert!(frac > 0.01);
    let p = dir.path().join("clip.npy");
    write_npy_f64(&p, &c).unwrap();
    let w = load(&p, &opts_fs(20480.0)).unwrap().warnings;
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].contains("clip.npy") && w[0].contains("clipped?") && w[0].contains("115000 Pa"),
        "{}",
        w[0]
    );
    assert!(w[0].contains(&format!("{:.2} %", 100.0 * frac)), "{}", w[0]);
    // 10 consecutive at the min (well under 0.1 % of 20000 = 20 samples) also warns
    let mut d = x.clone();
    let lo = x.iter().copied().fold(f64::INFINITY, f64::min) - 1.0;
    for v in &mut d[5000..5010] {
        *v = lo;
    }
    let p = dir.path().join("run.npy");
    write_npy_f64(&p, &d).unwrap();
    let w = load(&p, &opts_fs(20480.0)).unwrap().warnings;
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("longest run 10"), "{}", w[0]);
    // 9 consecutive: no warning
    d[5009] = x[5009];
    write_npy_f64(&p, &d).unwrap();
    assert!(load(&p, &opts_fs(20480.0)).unwrap().warnings.is_empty());
    // sidecar range in MPa: samples at or beyond 0.115 MPa flagged, message in MPa
    let cm: Vec<f64> = c.iter().map(|v| v / 1e6).collect();
    let p = dir.path().join("mpa.npy");
    write_npy_f64(&p, &cm).unwrap();
    write_sidecar(
        &p,
        &Sidecar {
            fs: Some(20480.0),
            unit: Some("MPa".into()),
            range_max: Some(0.115),
            ..Default::default()
        },
    )
    .unwrap();
    let r = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
    assert!(
        r.warnings[0].contains("sensor range limit 0.115 MPa"),
        "{}",
        r.warnings[0]
    );
    assert!((r.samples.iter().copied().fold(0.0, f64::max) - 1.15e5).abs() < 1e-6);
}

#[test]
fn fs_flag_overrides_file_with_warning_sidecar_fs_ignored_with_warning() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("w.wav");
    write_record(&p, &[1.0, 2.0, 3.0], 66667.0, Unit::Pa).unwrap();
    let r = load(&p, &opts_fs(66666.67)).unwrap();
    assert_eq!(r.fs, 66666.67);
    assert_eq!(r.warnings.len(), 1);
    assert!(
        r.warnings[0].contains("--fs 66666.67 overrides 66667"),
        "{}",
        r.warnings[0]
    );
    // equal within 1e-6: no warning
    assert!(load(&p, &opts_fs(66667.0)).unwrap().warnings.is_empty());
    write_sidecar(
        &p,
        &Sidecar {
            fs: Some(50000.0),
            ..Default::default()
        },
    )
    .unwrap();
    let r = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(r.fs, 66667.0);
    assert!(r.warnings[0].contains("w.toml ignored"), "{:?}", r.warnings);
}
