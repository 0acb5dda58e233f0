//! Accuracy tests of the spectrum module on synthetic Eq. 12-like records: rotational
//! harmonics n·f_r, mesh harmonics m·(z f_r + shift), AM sidebands ± f_r, Gaussian noise.

use std::f64::consts::{PI, TAU};
use std::time::Instant;

use pulsefit::spectrum::*;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (u, v) = (self.next(), self.next());
        (-2.0 * u.ln()).sqrt() * (TAU * v).cos()
    }
}

#[derive(Clone, Copy)]
struct Case {
    fs: f64,
    n: usize,
    f_r: f64,
    z: u32,
    shift: f64,
    noise: f64,
    seed: u64,
}

#[derive(Clone, Debug)]
struct True {
    kind: &'static str,
    freq: f64,
    amp: f64,
    phase: f64,
}

const ROT: [f64; 6] = [4000.0, 2500.0, 1500.0, 1000.0, 700.0, 500.0];
const MESH: [f64; 6] = [20000.0, 12000.0, 7000.0, 4000.0, 2400.0, 1400.0];

fn synth(c: Case) -> (Vec<f64>, Vec<True>) {
    let mut rng = Lcg(c.seed);
    let mut lines = Vec::new();
    let nyq = c.fs / 2.0;
    let f_mesh = c.z as f64 * c.f_r + c.shift;
    for (i, &a) in ROT.iter().enumerate() {
        lines.push(True {
            kind: "rotation",
            freq: (i + 1) as f64 * c.f_r,
            amp: a,
            phase: PI * (2.0 * rng.next() - 1.0),
        });
    }
    for (i, &a) in MESH.iter().enumerate() {
        let m = (i + 1) as f64;
        lines.push(True {
            kind: "mesh",
            freq: m * f_mesh,
            amp: a,
            phase: PI * (2.0 * rng.next() - 1.0),
        });
        for k in [-1.0, 1.0] {
            lines.push(True {
                kind: "sideband",
                freq: m * f_mesh + k * c.f_r,
                amp: 0.15 * a,
                phase: PI * (2.0 * rng.next() - 1.0),
            });
        }
    }
    lines.retain(|l| l.freq < nyq);
    let mut x = vec![5.0e5; c.n];
    for l in &lines {
        let nu = l.freq / c.fs;
        for (k, v) in x.iter_mut().enumerate() {
            let cyc = nu * k as f64;
            *v += l.amp * (TAU * (cyc - cyc.floor()) + l.phase).cos();
        }
    }
    for v in x.iter_mut() {
        *v += c.noise * rng.gauss();
    }
    (x, lines)
}

/// 17.5 Hz, 12 teeth, 20.48 kHz, 30 s: every line on an FFT bin (T·f integer).
fn case_a(shift: f64, noise: f64) -> Case {
    Case {
        fs: 20480.0,
        n: 614_400,
        f_r: 17.5,
        z: 12,
        shift,
        noise,
        seed: 1,
    }
}
/// 23.1 Hz, 9 teeth, 10 kHz, 12.345 s: lines off-bin, FFT zero-padded.
fn case_b(noise: f64) -> Case {
    Case {
        fs: 10_000.0,
        n: 123_450,
        f_r: 23.1,
        z: 9,
        shift: 0.0,
        noise,
        seed: 2,
    }
}
/// 29.9 Hz, 32 teeth, 66,666.67 Hz, 4 s.
fn case_c(shift: f64) -> Case {
    let fs = 200_000.0 / 3.0;
    Case {
        fs,
        n: (4.0 * fs) as usize,
        f_r: 29.9,
        z: 32,
        shift,
        noise: 1000.0,
        seed: 3,
    }
}

fn dphase(a: f64, b: f64) -> f64 {
    let d = a - b;
    (d - TAU * (d / TAU).round()).abs()
}

#[test]
fn hann_and_flattop_peak_amplitudes_on_bin() {
    let c = case_a(0.0, 1000.0);
    let (x, lines) = synth(c);
    let hann = amplitude_spectrum(&x, c.fs, Window::Hann);
    assert_eq!(hann.n, c.n);
    assert!((hann.df - 1.0 / 30.0).abs() < 1e-12);
    let ft = amplitude_spectrum(&x, c.fs, Window::FlatTop);
    for l in &lines {
        let eh = (hann.amp_at(l.freq) - l.amp).abs() / l.amp;
        assert!(
            eh < 0.02,
            "Hann {} {:.3} Hz: rel err {eh:.2e}",
            l.kind,
            l.freq
        );
        if l.amp >= 4000.0 {
            let ef = (ft.amp_at(l.freq) - l.amp).abs() / l.amp;
            assert!(
                ef < 0.005,
                "flat-top {} {:.3} Hz: rel err {ef:.2e}",
                l.kind,
                l.freq
            );
        }
    }
}

#[test]
fn flattop_peak_amplitudes_off_bin() {
    // noiseless: the window's own scalloping + leakage, every line
    let c = case_b(0.0);
    let (x, lines) = synth(c);
    let ft = amplitude_spectrum(&x, c.fs, Window::FlatTop);
    assert!(ft.nfft() > c.n, "expected zero padding to a fast length");
    let mut worst: f64 = 0.0;
    for l in &lines {
        let e = (ft.amp_at(l.freq) - l.amp).abs() / l.amp;
        worst = worst.max(e);
        assert!(
            e < 0.005,
            "flat-top {} {:.3} Hz: rel err {e:.2e}",
            l.kind,
            l.freq
        );
    }
    eprintln!("flat-top off-bin worst rel err {worst:.2e}");
    // single line swept across a bin
    let n = 20_000;
    let fs = 1000.0;
    for frac in [0.0, 0.17, 0.33, 0.5] {
        let f = (1234.0 + frac) * fs / n as f64;
        let x: Vec<f64> = (0..n)
            .map(|k| 3.0 * (TAU * f * k as f64 / fs + 0.4).cos())
            .collect();
        let s = amplitude_spectrum(&x, fs, Window::FlatTop);
        let e = (s.amp_at(f) - 3.0).abs() / 3.0;
        assert!(e < 0.005, "bin offset {frac}: {e:.2e}");
        let h = amplitude_spectrum(&x, fs, Window::Hann);
        if frac == 0.0 {
            assert!((h.amp_at(f) - 3.0).abs() / 3.0 < 0.02);
        }
    }
    // noisy: strong lines still within 0.5 %
    let c = case_b(1000.0);
    let (x, lines) = synth(c);
    let ft = amplitude_spectrum(&x, c.fs, Window::FlatTop);
    for l in lines.iter().filter(|l| l.amp >= 7000.0) {
        let e = (ft.amp_at(l.freq) - l.amp).abs() / l.amp;
        assert!(
            e < 0.005,
            "noisy flat-top {} {:.3} Hz: rel err {e:.2e}",
            l.kind,
            l.freq
        );
    }
}

#[test]
fn line_at_amplitude_and_phase() {
    let c = case_a(0.0, 1000.0);
    let (x, lines) = synth(c);
    let sig_a = c.noise * (2.0 / c.n as f64).sqrt();
    let (mut wa, mut wp): (f64, f64) = (0.0, 0.0);
    for l in &lines {
        let got = line_at(&x, c.fs, l.freq);
        let ea = (got.amplitude - l.amp).abs();
        let ep = dphase(got.phase, l.phase);
        assert!(got.phase > -PI && got.phase <= PI);
        // statistical bound for every line, the brief's bound where noise allows it
        assert!(
            ea < 5.0 * sig_a,
            "{} {:.2} Hz amp err {ea:.3}",
            l.kind,
            l.freq
        );
        assert!(
            ep < 5.0 * sig_a / l.amp,
            "{} {:.2} Hz phase err {ep:.2e}",
            l.kind,
            l.freq
        );
        if l.amp >= 4000.0 {
            assert!(
                ea / l.amp < 1e-3,
                "{} amp rel err {:.2e}",
                l.kind,
                ea / l.amp
            );
            assert!(ep < 1e-3, "{} phase err {ep:.2e}", l.kind);
            wa = wa.max(ea / l.amp);
            wp = wp.max(ep);
        }
    }
    eprintln!(
        "line_at (>=4 kPa lines, 1 kPa noise): worst amp rel err {wa:.2e}, phase err {wp:.2e} rad"
    );

    // noiseless, off-bin, single line with a large offset: exact
    let fs = 20480.0;
    let f = 123.456_789;
    let x: Vec<f64> = (0..614_400)
        .map(|k| 5e5 + 1234.5 * (TAU * f * k as f64 / fs - 2.9).cos())
        .collect();
    let l = line_at(&x, fs, f);
    assert!((l.amplitude - 1234.5).abs() < 1e-6, "{l:?}");
    assert!(dphase(l.phase, -2.9) < 1e-9, "{l:?}");
}

#[test]
fn lines_at_joint_exact_off_bin_and_close_lines() {
    let c = case_b(0.0);
    let (x, lines) = synth(c);
    let freqs: Vec<f64> = lines.iter().map(|l| l.freq).collect();
    let got = lines_at(&x, c.fs, &freqs);
    assert_eq!(got.len(), lines.len());
    for (g, l) in got.iter().zip(&lines) {
        assert!(
            (g.amplitude - l.amp).abs() / l.amp < 1e-8,
            "{} {:.3}: {} vs {}",
            l.kind,
            l.freq,
            g.amplitude,
            l.amp
        );
        assert!(dphase(g.phase, l.phase) < 1e-8);
        assert_eq!(g.freq, l.freq);
    }
    // two lines 0.6 bin apart (30 s record, 0.02 Hz apart)
    let fs = 2048.0;
    let n = 61_440;
    let (f1, f2) = (100.0, 100.02);
    let x: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            7.0 + 2.0 * (TAU * f1 * t + 0.3).cos() + 1.0 * (TAU * f2 * t - 1.1).cos()
        })
        .collect();
    let got = lines_at(&x, fs, &[f1, f2]);
    assert!(
        (got[0].amplitude - 2.0).abs() < 1e-8 && (got[1].amplitude - 1.0).abs() < 1e-8,
        "{got:?}"
    );
    assert!(
        dphase(got[0].phase, 0.3) < 1e-8 && dphase(got[1].phase, -1.1) < 1e-8,
        "{got:?}"
    );
    // while a single-line projection is visibly contaminated
    let single = line_at(&x, fs, f1);
    assert!((single.amplitude - 2.0).abs() > 0.05, "{single:?}");
}

#[test]
fn refine_line_sub_bin() {
    let c = case_b(1000.0);
    let (x, lines) = synth(c);
    let t = c.n as f64 / c.fs;
    for l in lines.iter().filter(|l| l.kind == "mesh") {
        let r = refine_line(&x, c.fs, l.freq + 0.7 / t, 1.0);
        assert!(
            (r.freq - l.freq).abs() < 1e-3,
            "{} {:.4}: got {:.6}",
            l.kind,
            l.freq,
            r.freq
        );
        assert!((r.amplitude - l.amp).abs() / l.amp < 5e-3);
    }
    // narrow search (exact-grid coarse step)
    let l = &lines[0];
    let r = refine_line(&x, c.fs, l.freq + 0.1, 0.3);
    assert!(
        (r.freq - l.freq).abs() < 1e-3,
        "{:.6} vs {:.6}",
        r.freq,
        l.freq
    );
}

fn check_speed(c: Case, hint_rel: f64, teeth: Option<u32>, tol: f64) -> SpeedEstimate {
    let (x, _) = synth(c);
    let t0 = Instant::now();
    let est = estimate_speed(&x, c.fs, c.f_r * (1.0 + hint_rel), teeth, 6);
    let dt = t0.elapsed().as_secs_f64();
    let err = est.f_r - c.f_r;
    eprintln!(
        "f_r={} z={:?} shift={} n={}: err {err:.3e} Hz, stderr {:.3e}, f_mesh {:?} (true {}), {:.3} s, {}",
        c.f_r, teeth, c.shift, c.n, est.f_r_stderr, est.f_mesh, c.z as f64 * c.f_r + c.shift, dt, est.method
    );
    assert!(err.abs() < tol, "f_r error {err:.3e} Hz");
    assert!(
        est.f_r_stderr > 0.0 && est.f_r_stderr < 1e-4,
        "stderr {}",
        est.f_r_stderr
    );
    assert!(
        err.abs() < 6.0 * est.f_r_stderr,
        "error {err:.2e} vs stderr {:.2e}",
        est.f_r_stderr
    );
    if teeth.is_some() {
        let fm = est.f_mesh.expect("f_mesh");
        let e = fm - (c.z as f64 * c.f_r + c.shift);
        assert!(e.abs() < 1e-3, "f_mesh error {e:.3e}");
    } else {
        assert!(est.f_mesh.is_none());
    }
    est
}

#[test]
fn estimate_speed_30s_records() {
    check_speed(case_a(0.0, 1000.0), 0.02, Some(12), 1e-4);
    check_speed(case_a(0.3, 1000.0), -0.02, Some(12), 1e-4);
    check_speed(case_a(0.0, 1000.0), 0.02, None, 1e-4);
    let b = Case {
        n: 300_000,
        ..case_b(1000.0)
    };
    check_speed(b, -0.02, Some(9), 1e-4);
    let a2 = Case {
        f_r: 17.5123,
        shift: -0.7,
        seed: 9,
        ..case_a(0.0, 1000.0)
    };
    check_speed(a2, 0.025, Some(12), 1e-4);
}

#[test]
fn estimate_speed_4s_66khz() {
    // 4 s: the CRLB for these amplitudes is ≈ 3.4e-5 Hz and the Hann-weighted estimator's
    // standard error ≈ 5e-5 Hz, so 1e-4 Hz is only ~2σ here: bound 2e-4 Hz (and < 6σ).
    check_speed(case_c(0.0), 0.02, Some(32), 2e-4);
    check_speed(case_c(0.3), -0.02, Some(32), 2e-4);
}

#[test]
fn noise_floor_variance() {
    let c = case_a(0.3, 1000.0);
    let (x, lines) = synth(c);
    let freqs: Vec<f64> = lines.iter().map(|l| l.freq).collect();
    for w in [Window::Hann, Window::FlatTop, Window::Rect] {
        let s = amplitude_spectrum(&x, c.fs, w);
        let nf = noise_floor(&s, &freqs, 1.0);
        let e = nf.variance / (c.noise * c.noise) - 1.0;
        eprintln!(
            "noise floor {w:?} (on-bin lines): variance rel err {e:+.3e}, psd {:.4e}",
            nf.psd
        );
        assert!(e.abs() < 0.1, "{w:?}: {e}");
        assert!((nf.psd * c.fs / 2.0 - nf.variance).abs() < 1e-9 * nf.variance);
    }
    let c = case_b(1000.0);
    let (x, lines) = synth(c);
    let freqs: Vec<f64> = lines.iter().map(|l| l.freq).collect();
    for w in [Window::Hann, Window::FlatTop] {
        let s = amplitude_spectrum(&x, c.fs, w);
        let nf = noise_floor(&s, &freqs, 1.0);
        let e = nf.variance / (c.noise * c.noise) - 1.0;
        eprintln!("noise floor {w:?} (off-bin lines, padded): variance rel err {e:+.3e}");
        assert!(e.abs() < 0.1, "{w:?}: {e}");
        let var: f64 = {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64
        };
        let r = nf.relative_variance(var);
        assert!(r > 0.0 && r < 0.01, "{r}");
    }
}

#[test]
fn line_table_rows_and_amplitudes() {
    let c = case_a(0.3, 1000.0);
    let (x, lines) = synth(c);
    let fm = c.z as f64 * c.f_r + c.shift;
    let rows = line_table(&x, c.fs, c.f_r, fm, 6, 6);
    assert_eq!(rows.len(), 6 + 6 + 12);
    assert_eq!(rows.iter().filter(|r| r.kind == "rotation").count(), 6);
    assert_eq!(rows.iter().filter(|r| r.kind == "mesh").count(), 6);
    assert_eq!(rows.iter().filter(|r| r.kind == "sideband").count(), 12);
    for r in &rows {
        let l = lines
            .iter()
            .find(|l| (l.freq - r.freq).abs() < 1e-9)
            .expect("row at a true line");
        assert_eq!(r.kind, l.kind);
        assert!((r.amplitude - l.amp).abs() < 20.0, "{r:?} vs {l:?}");
        match r.kind.as_str() {
            "rotation" => assert!((r.order_fr - r.n as f64).abs() < 1e-12 && r.m == 0 && r.k == 0),
            "mesh" => assert!((r.order_fz - r.m as f64).abs() < 1e-12 && r.n == 0 && r.k == 0),
            _ => assert!(r.k.abs() == 1 && r.m >= 1),
        }
    }
    // healthy with z ≤ nl + 1: a sideband coincides with a rotational order, table still sane
    let c = Case {
        z: 5,
        ..case_a(0.0, 1000.0)
    };
    let (x, _) = synth(c);
    let rows = line_table(&x, c.fs, c.f_r, 5.0 * c.f_r, 6, 2);
    let r4 = rows
        .iter()
        .find(|r| r.kind == "rotation" && r.n == 4)
        .unwrap();
    let s = rows
        .iter()
        .find(|r| r.kind == "sideband" && r.m == 1 && r.k == -1)
        .unwrap();
    assert_eq!(r4.amplitude, s.amplitude);
    assert!(r4.amplitude.is_finite() && r4.amplitude > 0.0);
}

#[test]
fn plot_spectrum_svg_and_png() {
    let c = case_b(1000.0);
    let (x, _) = synth(c);
    let s = amplitude_spectrum(&x, c.fs, Window::Hann);
    let rows = line_table(&x, c.fs, c.f_r, 9.0 * c.f_r, 6, 4);
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("s.svg");
    let png = dir.path().join("s.png");
    plot_spectrum(&s, &rows, 1200.0, "synthetic 23.1 Hz, z = 9", "Pa", &svg).unwrap();
    plot_spectrum(&s, &rows, 1200.0, "synthetic 23.1 Hz, z = 9", "Pa", &png).unwrap();
    let sv = std::fs::read_to_string(&svg).unwrap();
    assert!(sv.len() > 1000 && sv.contains("<svg") && sv.contains("Amplitude [Pa]"));
    let pb = std::fs::read(&png).unwrap();
    assert!(pb.len() > 1000 && pb.starts_with(b"\x89PNG"));
    assert!(plot_spectrum(&s, &rows, 1200.0, "t", "Pa", &dir.path().join("s.txt")).is_err());
    if let Ok(d) = std::env::var("SPECTRUM_PLOT_DIR") {
        std::fs::copy(&svg, format!("{d}/spectrum.svg")).unwrap();
        std::fs::copy(&png, format!("{d}/spectrum.png")).unwrap();
    }
}

#[test]
fn timing_line_at_and_estimate_speed() {
    let c = case_a(0.3, 1000.0);
    let (x, _) = synth(c);
    let t0 = Instant::now();
    let reps = 20;
    for i in 0..reps {
        std::hint::black_box(line_at(&x, c.fs, 210.3 + i as f64));
    }
    let per = t0.elapsed().as_secs_f64() / reps as f64;
    let t1 = Instant::now();
    let _ = estimate_speed(&x, c.fs, 17.85, Some(12), 6);
    let es = t1.elapsed().as_secs_f64();
    eprintln!(
        "line_at on {} samples: {:.3} ms; estimate_speed: {:.3} s",
        c.n,
        per * 1e3,
        es
    );
    // generous bounds: the machine's cores are shared
    assert!(per < 0.05, "line_at {per} s");
    assert!(es < 3.0, "estimate_speed {es} s");
}

#[test]
fn estimate_speed_stderr_is_calibrated() {
    // 24 noise realisations of a 5-s, 10-kHz record: RMS of err/stderr should be ≈ 1.
    let mut z2 = Vec::new();
    for seed in 0..24u64 {
        let c = Case {
            fs: 10_000.0,
            n: 50_000,
            f_r: 23.1,
            z: 9,
            shift: 0.2,
            noise: 1000.0,
            seed: 100 + seed,
        };
        let (x, _) = synth(c);
        let est = estimate_speed(&x, c.fs, c.f_r * 1.015, Some(9), 6);
        z2.push(((est.f_r - c.f_r) / est.f_r_stderr).powi(2));
    }
    let rms = (z2.iter().sum::<f64>() / z2.len() as f64).sqrt();
    eprintln!("RMS(err/stderr) over 24 records = {rms:.3}");
    assert!(rms > 0.6 && rms < 1.5, "{rms}");
}
