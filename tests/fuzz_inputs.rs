//! Property tests ("fuzzing" on stable Rust) of every input parser and of the CLI's value
//! parsing: random bytes, and mutations of valid files (byte flips, truncation, insertion,
//! length fields overwritten with 0, 0x7FFFFFFF, 0xFFFFFFFF, …). Each case must give either a
//! clean one-line error naming the file or a valid record (≥ 2 finite samples, sane f_s),
//! never a panic, and must stay within a memory bound (a counting allocator measures the
//! peak of each parse on its own thread).
//!
//! `cargo test --release --test fuzz_inputs` runs `CASES` = 10,000 cases per parser (a few
//! seconds in all); a debug build runs 300 per parser to stay quick.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use pulsefit::records::{self, LoadOptions, Record, RecordError};

// ---------------------------------------------------------------- memory accounting

struct Counting;

thread_local! {
    static CUR: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn note(delta: isize) {
    let _ = CUR.try_with(|c| {
        let v = c.get() + delta;
        c.set(v);
        let _ = PEAK.try_with(|p| {
            if v > p.get() {
                p.set(v)
            }
        });
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = System.alloc(l);
        if !p.is_null() {
            note(l.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l);
        note(-(l.size() as isize));
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = System.realloc(p, l, new);
        if !q.is_null() {
            note(new as isize - l.size() as isize);
        }
        q
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Peak bytes allocated on this thread while `f` runs (above what was live before).
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = CUR.with(|c| c.get());
    PEAK.with(|p| p.set(base));
    let out = f();
    let peak = PEAK.with(|p| p.get());
    (out, (peak - base).max(0) as usize)
}

// ---------------------------------------------------------------- configuration

const CASES: u32 = if cfg!(debug_assertions) { 300 } else { 10_000 };

fn runner() -> TestRunner {
    TestRunner::new(Config {
        cases: CASES,
        failure_persistence: None,
        // shrinking a failure is worth a little time; keep it bounded
        max_shrink_iters: 2000,
        ..Config::default()
    })
}

// ---------------------------------------------------------------- seeds and mutations

fn sine(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 1e5 + 2e4 * (i as f64 * 0.37).sin() + 3e3 * (i as f64 * 2.1).cos())
        .collect()
}

/// A valid file of the format `name` names, written by the crate's own writer.
fn seed(name: &str, n: usize) -> Vec<u8> {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join(name);
    records::write_record(&p, &sine(n), 1000.0, records::Unit::Pa).unwrap();
    std::fs::read(&p).unwrap()
}

/// A 16-bit PCM wav with `ch` channels (integer path, channel selection).
fn pcm16_wav(frames: usize, ch: u16) -> Vec<u8> {
    let spec = hound::WavSpec {
        channels: ch,
        sample_rate: 8000,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut cur = std::io::Cursor::new(Vec::new());
    {
        let mut w = hound::WavWriter::new(&mut cur, spec).unwrap();
        for i in 0..frames * ch as usize {
            w.write_sample(((i as f64 * 0.3).sin() * 20000.0) as i16)
                .unwrap();
        }
        w.finalize().unwrap();
    }
    cur.into_inner()
}

fn gz(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// Mutations of `seed`: each op flips a byte, truncates, inserts, or overwrites 4 bytes with
/// a length-like value.
fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec((any::<usize>(), any::<u8>(), 0u8..5), 1..6).prop_map(move |ops| {
        let mut b = seed.clone();
        for (pos, byte, kind) in ops {
            if b.is_empty() {
                b.push(byte);
                continue;
            }
            let i = pos % b.len();
            match kind {
                0 => b[i] = byte,
                1 => b.truncate(i),
                2 => b.insert(i, byte),
                3 => {
                    let v = [0u32, 0xFFFF_FFFF, 0x7FFF_FFFF, 0x8000_0000, 1 << 20][pos % 5];
                    for (k, x) in v.to_le_bytes().iter().enumerate() {
                        if i + k < b.len() {
                            b[i + k] = *x;
                        }
                    }
                }
                _ => {
                    // a text-like mutation: a digit, a separator, a quote or a newline
                    const TEXT: &[u8] = b"0123456789.,;\t \n\"-eE+naNinf";
                    b[i] = TEXT[byte as usize % TEXT.len()];
                }
            }
        }
        b
    })
}

/// Random bytes, with a format's magic in front half of the time.
fn random_with(magic: &'static [u8]) -> impl Strategy<Value = Vec<u8>> {
    (any::<bool>(), prop::collection::vec(any::<u8>(), 0..1500)).prop_map(move |(m, mut b)| {
        if m {
            let mut v = magic.to_vec();
            v.append(&mut b);
            v
        } else {
            b
        }
    })
}

fn options() -> impl Strategy<Value = LoadOptions> {
    (
        prop::option::of(0usize..4),
        prop::option::of(0usize..4),
        1u32..4,
        prop::sample::select(vec![
            None,
            Some(1000.0),
            Some(1e-300),
            Some(f64::NAN),
            Some(-5.0),
        ]),
        prop::sample::select(vec![None, Some(1.0), Some(0.0), Some(f64::INFINITY)]),
    )
        .prop_map(|(column, tach_column, ppr, fs, scale)| LoadOptions {
            fs: fs.or(Some(1000.0)),
            column,
            tach_column,
            tach_ppr: Some(ppr),
            scale,
            ..Default::default()
        })
}

// ---------------------------------------------------------------- the property

/// A loaded record is valid: ≥ 2 finite samples, f_s finite and positive, one-line warnings.
fn assert_valid(r: &Record) {
    assert!(r.samples.len() >= 2, "{} samples", r.samples.len());
    assert!(r.samples.iter().all(|v| v.is_finite()), "non-finite sample");
    assert!(
        r.fs.is_finite() && r.fs > 0.0 && r.fs <= records::MAX_FS_HZ,
        "fs {}",
        r.fs
    );
    for w in &r.warnings {
        assert!(!w.contains('\n'), "warning not one line: {w:?}");
    }
}

fn assert_clean(e: &RecordError, name: &str) {
    let m = e.to_string();
    assert!(!m.contains('\n'), "error not one line: {m:?}");
    assert!(m.contains(name), "error does not name {name}: {m}");
}

/// Load `bytes` as file `name` under `opts`; a valid record or a clean error, within
/// `bound` bytes of peak allocation.
fn check_load(
    name: &str,
    bytes: &[u8],
    opts: &LoadOptions,
    bound: usize,
) -> Result<(), TestCaseError> {
    let (r, peak) = peak_of(|| records::load_bytes(Path::new(name), bytes, opts, None));
    match &r {
        Ok(rec) => assert_valid(rec),
        Err(e) => assert_clean(e, name),
    }
    prop_assert!(
        peak <= bound,
        "{name}: {} input bytes took a peak of {peak} bytes (bound {bound})",
        bytes.len()
    );
    Ok(())
}

/// 64 bytes per input byte (an f64 per 2 text bytes, vector doubling, the tach and time
/// columns) and 2 MiB of fixed overhead.
fn bound_for(len: usize) -> usize {
    64 * len + (2 << 20)
}

fn fuzz_format(name: &'static str, seeds: Vec<Vec<u8>>, magic: &'static [u8]) {
    let mut strategies: Vec<BoxedStrategy<Vec<u8>>> = vec![random_with(magic).boxed()];
    for s in seeds {
        strategies.push(mutated(s).boxed());
    }
    let input = prop::strategy::Union::new(strategies);
    let ran = std::sync::atomic::AtomicU32::new(0);
    runner()
        .run(&(input, options()), |(bytes, opts)| {
            ran.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            check_load(name, &bytes, &opts, bound_for(bytes.len()))
        })
        .unwrap();
    // the promised number of cases really ran
    assert!(ran.into_inner() >= CASES, "{name}");
}

// ---------------------------------------------------------------- parsers

#[test]
fn npy_never_panics_and_stays_bounded() {
    let mut f64seed = Vec::new();
    {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.npy");
        records::write_npy_f64(&p, &sine(40)).unwrap();
        f64seed = std::fs::read(&p).unwrap_or(f64seed);
    }
    fuzz_format(
        "r.npy",
        vec![seed("s.npy", 50), f64seed],
        b"\x93NUMPY\x01\x00",
    );
}

/// A fixture of tests/data (written by npTDMS / scipy.io.savemat).
fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name),
    )
    .unwrap()
}

#[test]
fn tdms_never_panics_and_stays_bounded() {
    fuzz_format(
        "r.tdms",
        vec![fixture("rig.tdms"), fixture("rig_int16_nofs.tdms")],
        b"TDSm",
    );
}

#[test]
fn mat_never_panics_and_stays_bounded() {
    fuzz_format(
        "r.mat",
        vec![fixture("rig.mat"), fixture("rig_compressed.mat")],
        b"MATLAB 5.0 MAT-file, Platform: posix",
    );
}

#[test]
fn wav_never_panics_and_stays_bounded() {
    fuzz_format(
        "r.wav",
        vec![seed("s.wav", 60), pcm16_wav(40, 2), pcm16_wav(30, 1)],
        b"RIFF\xff\xff\xff\xffWAVEfmt ",
    );
}

#[test]
fn text_and_csv_never_panic_and_stay_bounded() {
    let three = b"# comment\n0.0 1.5 0\n0.001 2.5 1\n0.002 -1.5 0\n0.003 4 1\n0.004 3 0\n".to_vec();
    let quoted = b"\"time_s\",\"pressure_pa\"\n\"0.000000\",\"1.5\"\n\"0.000049\",\"2.5\"\n\"0.000098\",\"0.5\"\n".to_vec();
    fuzz_format(
        "r.csv",
        vec![seed("s.csv", 40), quoted.clone()],
        b"time_s,pressure_pa\n",
    );
    fuzz_format("r.txt", vec![seed("s.txt", 40), three], b"0\n");
}

#[test]
fn gzip_never_panics_and_respects_the_cap() {
    let cap: u64 = 256 << 10;
    let seeds = vec![gz(&seed("s.npy", 60)), gz(&seed("s.csv", 40))];
    let mut strategies: Vec<BoxedStrategy<Vec<u8>>> =
        vec![random_with(b"\x1f\x8b\x08\x00").boxed()];
    for s in seeds {
        strategies.push(mutated(s).boxed());
    }
    let input = prop::strategy::Union::new(strategies);
    let names = prop::sample::select(vec!["r.npy.gz", "r.csv.gz", "r.txt.gz", "r.wav.gz"]);
    runner()
        .run(&(input, names, options()), |(bytes, name, mut opts)| {
            opts.max_bytes = Some(cap);
            // what a stream may expand to is the cap, whatever the input size
            check_load(
                name,
                &bytes,
                &opts,
                bound_for(cap as usize) + bound_for(bytes.len()),
            )
        })
        .unwrap();
}

#[test]
fn sidecar_never_panics_and_a_parsed_one_loads_cleanly() {
    let valid = "fs = 1000.0\nrpm = 1050.0\nteeth = 9\nunit = \"kPa\"\nrange_max = 5.0\n\n[truth]\nmodel = [\"rotation\", \"mesh\"]\nseed = 3\n[truth.params]\nf_r = 17.5\n".to_string();
    let record = seed("s.npy", 300);
    let text = prop_oneof![
        mutated(valid.into_bytes()).prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
        "[a-z_ =\\[\\]\".0-9\n+-]{0,200}",
        (
            prop::sample::select(vec![
                "fs",
                "rpm",
                "teeth",
                "tach_ppr",
                "scale",
                "range_min",
                "column"
            ]),
            prop::sample::select(vec![
                "1e-300",
                "inf",
                "-inf",
                "nan",
                "0",
                "-1",
                "4294967295",
                "1e12",
                "9223372036854775807",
                "\"x\"",
                "8"
            ]),
        )
            .prop_map(|(k, v)| format!("{k} = {v}\n")),
    ];
    let sp = Path::new("s.toml");
    runner()
        .run(&text, |t| {
            match records::parse_sidecar(sp, &t) {
                Ok((sc, w)) => {
                    assert!(w.iter().all(|w| !w.contains('\n')));
                    // the parsed metadata drives a load: valid or a clean refusal
                    let opts = LoadOptions::default();
                    match records::load_bytes(Path::new("s.npy"), &record, &opts, Some(sc)) {
                        Ok(r) => {
                            assert_valid(&r);
                            if let Some(rpm) = r.rpm {
                                assert!(rpm.is_finite() && rpm > 0.0 && rpm <= records::MAX_RPM);
                            }
                            if let Some(z) = r.teeth {
                                assert!((records::MIN_TEETH..=records::MAX_TEETH).contains(&z));
                            }
                        }
                        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
                    }
                }
                Err(e) => assert_clean(&e, "s.toml"),
            }
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- CLI values

#[test]
fn vary_axes_parse_cleanly_and_sizes_are_checked() {
    use pulsefit::grid::Axis;
    let num = prop::sample::select(vec![
        "0",
        "1",
        "-1",
        "0.5",
        "1e308",
        "inf",
        "NaN",
        "-0",
        "",
        "x",
        "6148914691236517206",
        "18446744073709551615",
        "18446744073709551616",
        "3",
    ]);
    let spec = prop_oneof![
        "[a-z_=:0-9.,eE+-]{0,40}",
        (
            prop::sample::select(vec!["k_m", "theta_b", "g_d", "", "k_m "]),
            num.clone(),
            num.clone(),
            num,
        )
            .prop_map(|(n, a, b, c)| format!("{n}={a}:{b}:{c}")),
    ];
    runner()
        .run(&prop::collection::vec(spec, 1..4), |specs| {
            let axes: Vec<Axis> = specs.iter().filter_map(|s| Axis::parse(s).ok()).collect();
            for a in &axes {
                prop_assert!(a.count >= 1 && a.lo.is_finite() && a.hi.is_finite());
            }
            if !axes.is_empty() {
                match pulsefit::app::check_axes(&axes, None) {
                    Ok(total) => {
                        // the checked product is the true one and within the limit
                        let p: u128 = axes.iter().map(|a| a.count as u128).product();
                        prop_assert_eq!(p, total as u128);
                        prop_assert!(total <= pulsefit::app::MAX_GRID_CELLS);
                    }
                    Err(e) => prop_assert!(!e.to_string().contains('\n')),
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn model_specs_and_files_never_panic() {
    use pulsefit::model::spec::{build_model, parse_formula, parse_model_file, parse_spec};
    use pulsefit::model::ModelConfig;
    let cfg = ModelConfig::default();
    let names = prop::sample::select(vec![
        "rotation",
        "mesh",
        "mesh_am",
        "mesh_fm",
        "mesh_high",
        "clearance_gain",
        "breakage_shift",
        "breakage_pulse",
        "line_family",
        "",
        " ",
        "nosuch",
        "ROTATION",
    ]);
    // comma lists of effect names (no '.' or '/': those would name files)
    let list = prop::collection::vec(
        prop_oneof![names.prop_map(String::from), "[a-z_]{0,10}"],
        0..7,
    )
    .prop_map(|v| v.join(","));
    let bound = prop::sample::select(vec![
        i64::MIN,
        i64::MAX,
        -1,
        0,
        1,
        2,
        10_000,
        -10_000,
        3_000_000_000,
    ]);
    let file = (
        bound.clone(),
        bound.clone(),
        bound.clone(),
        bound,
        prop::sample::select(vec!["m*9*f_r + k*f_r", "k*f_z", "m*f_r/0", "(((", "k*k*f_r", "1e308*k*f_r", ""]),
    )
        .prop_map(|(a, b, c, d, f)| {
            format!("effects = [\"rotation\"]\n[[family]]\nname = \"fam\"\nfreq = \"{f}\"\nk = [{a}, {b}]\nm = [{c}, {d}]\n")
        });
    let any_text = mutated(
        b"effects = [\"rotation\", \"mesh\"]\n[[family]]\nname = \"side\"\nfreq = \"m*9*f_r + k*f_r\"\nm = [1, 3]\nk = [-2, 2]\n".to_vec(),
    )
    .prop_map(|b| String::from_utf8_lossy(&b).into_owned());
    runner()
        .run(
            &(
                list,
                prop_oneof![file, any_text],
                "[mkf_rz*+/() 0-9.e-]{0,30}",
            ),
            |(spec, text, formula)| {
                if let Err(e) = parse_spec(&spec, &cfg) {
                    prop_assert!(!e.to_string().is_empty());
                }
                if let Ok(parts) = parse_model_file(&text) {
                    if let Ok(m) = build_model(&parts, &cfg) {
                        prop_assert!(m.n_params() > 0);
                    }
                }
                let _ = parse_formula(&formula, &["k".to_string(), "m".to_string()]);
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn time_range_and_other_flag_values_parse_cleanly() {
    let s = prop_oneof![
        "[0-9.:eE+-]{0,20}",
        "[ -~]{0,20}",
        (
            prop::sample::select(vec!["0", "1", "inf", "NaN", "-1", "1e400", ""]),
            prop::sample::select(vec!["0", "2", "inf", "NaN", "-1", "1e400", ""])
        )
            .prop_map(|(a, b)| format!("{a}:{b}")),
    ];
    runner()
        .run(&s, |s| {
            if let Ok((a, b)) = pulsefit::app::parse_time_range(&s) {
                prop_assert!(a.is_finite() && b.is_finite() && 0.0 <= a && a < b);
            }
            let _ = pulsefit::records::Unit::parse(&s);
            let _ = pulsefit::batch::BackendKind::parse(&s);
            let _ = pulsefit::synth::Preset::parse(&s);
            if let Ok(p) = s.parse::<f64>() {
                let _ = pulsefit::app::check_profile(p, 21);
            }
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- hostile sizes

/// A wav writer's header with `bits`-bit mono integer samples, `frames` of them.
fn int_wav(frames: usize, bits: u16) -> Vec<u8> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: 8000,
        bits_per_sample: bits,
        sample_format: hound::SampleFormat::Int,
    };
    let mut cur = std::io::Cursor::new(Vec::new());
    {
        let mut w = hound::WavWriter::new(&mut cur, spec).unwrap();
        let full = (1i32 << (bits - 1)) - 1;
        for i in 0..frames {
            w.write_sample(((i as f64 * 0.3).sin() * full as f64 * 0.9) as i32)
                .unwrap();
        }
        w.finalize().unwrap();
    }
    cur.into_inner()
}

/// A 1-KB wav whose data chunk declares 0xFFFFFFFF bytes (what streaming recorders write
/// when the length is unknown; 8-bit: 4.3 G frames, 24-bit: 1.4 G): what is there is read,
/// with a warning, and nothing near the declared size is allocated.
#[test]
fn wav_with_data_size_ffffffff_reads_what_is_there() {
    for bits in [8u16, 24] {
        let mut w = int_wav(300, bits);
        let at = w.windows(4).position(|c| c == b"data").unwrap();
        w[at + 4..at + 8].copy_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
        let opts = LoadOptions {
            scale: Some(1.0),
            unit: Some("raw".into()),
            ..Default::default()
        };
        let (r, peak) = peak_of(|| records::load_bytes(Path::new("big.wav"), &w, &opts, None));
        let r = r.unwrap();
        assert_eq!(r.samples.len(), 300, "{bits}-bit");
        assert!(
            r.warnings
                .iter()
                .any(|w| w.contains("declares") && w.contains("holds 300")),
            "{:?}",
            r.warnings
        );
        assert!(
            peak < 1 << 20,
            "{bits}-bit: peak {peak} bytes for a {}-byte file",
            w.len()
        );
    }
}

/// A gzip bomb (64 MiB of zeros in ~64 KB) under a 1 MiB cap: refused with the limit named,
/// having allocated about the cap, not the expansion.
#[test]
fn gzip_bomb_is_refused_at_the_cap() {
    let zeros = vec![b'0'; 64 << 20];
    let mut text = zeros;
    for i in (1..text.len()).step_by(2) {
        text[i] = b'\n';
    }
    let bomb = gz(&text);
    drop(text);
    assert!(bomb.len() < 1 << 20, "{}", bomb.len());
    let opts = LoadOptions {
        fs: Some(1000.0),
        max_bytes: Some(1 << 20),
        ..Default::default()
    };
    let (r, peak) = peak_of(|| records::load_bytes(Path::new("zeros.txt.gz"), &bomb, &opts, None));
    let e = r.unwrap_err().to_string();
    assert!(
        e.contains("zeros.txt.gz") && e.contains("1 MiB") && e.contains("--max-input-mib"),
        "{e}"
    );
    assert!(peak < 4 << 20, "peak {peak} bytes under a 1 MiB cap");
}

/// A text record of short rows ("0\n"): memory is a small multiple of the decoded record
/// (the row guess from the first line is capped, not trusted).
#[test]
fn short_rows_do_not_reserve_from_a_length_guess() {
    let n = 1 << 20;
    let text = "0\n1\n".repeat(n / 2);
    let opts = LoadOptions {
        fs: Some(1000.0),
        ..Default::default()
    };
    let (r, peak) =
        peak_of(|| records::load_bytes(Path::new("rows.txt"), text.as_bytes(), &opts, None));
    let r = r.unwrap();
    assert_eq!(r.samples.len(), n);
    let decoded = n * 8;
    assert!(
        peak <= 3 * decoded,
        "peak {peak} bytes for a {decoded}-byte record"
    );
}
