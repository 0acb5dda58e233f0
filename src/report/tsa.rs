//! The time-synchronous average of each shaft of a gear train and, per gear, the kurtosis of
//! its mesh-band difference signal: the condition indicator of gear diagnostics (FM4, Stewart;
//! defined as in Lebold et al. 2000) that localises a damaged tooth to its gear.
//!
//! A shaft's average keeps what repeats every turn of that shaft: the record is resampled at
//! uniform shaft revolutions (the tachometer's angle where there is one, else the fit's) and
//! the whole revolutions are averaged. A tooth that hits once per turn is one impulse in it,
//! so the averaged signal's kurtosis rises above the 3 of a smooth or Gaussian one. For each
//! gear (z teeth) the difference signal keeps the orders within ±z/2 of every mesh harmonic
//! h z except the harmonics themselves (the regular meshing), below 0.45 f_s, and drops the
//! orders that are lines of a faster shaft: those pass this shaft's average whole (each is a
//! multiple of this one's turn), where a slower shaft's lines pass a faster shaft's average only
//! at their common orders.

pub use crate::fit::result::GearIndicator;
use crate::model::train::Train;
use crate::spectrum::signal::{at_uniform_revolutions, fft_real};
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;

/// The reference shaft's revolutions at each of `n` samples (rate `fs`) from the
/// tachometer's revolution start times `rev_times` (s): linear between them, the end
/// segments' speed beyond. None with fewer than two.
pub fn tach_revolutions(rev_times: &[f64], fs: f64, n: usize) -> Option<Vec<f64>> {
    if rev_times.len() < 2
        || rev_times
            .windows(2)
            .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
    {
        return None;
    }
    let last = rev_times.len() - 1;
    let mut j = 0usize;
    Some(
        (0..n)
            .map(|k| {
                let t = k as f64 / fs;
                while j + 1 < last && rev_times[j + 1] <= t {
                    j += 1;
                }
                let (t0, t1) = (rev_times[j], rev_times[j + 1]);
                j as f64 + (t - t0) / (t1 - t0)
            })
            .collect(),
    )
}

/// Each shaft's gear indicators (in the train's shaft order; each shaft's gears in mesh
/// order) and the whole revolutions averaged, from the record `y` (rate `fs`) and the
/// reference shaft's revolutions `rev` at its samples (rising). A shaft with fewer than two
/// whole revolutions gets none.
pub fn gear_indicators(
    y: &[f64],
    fs: f64,
    rev: &[f64],
    train: &Train,
) -> Vec<(Vec<GearIndicator>, usize)> {
    let n = y.len().min(rev.len());
    if n < 16 || rev[n - 1].partial_cmp(&rev[0]) != Some(std::cmp::Ordering::Greater) {
        return vec![(Vec::new(), 0); train.shafts.len()];
    }
    let turns = rev[n - 1] - rev[0];
    let rho: Vec<f64> = train.shafts.iter().map(|s| s.ratio()).collect();
    (0..train.shafts.len())
        .map(|s| {
            let revs = (turns * rho[s]).floor() as usize;
            if revs < 2 {
                return (Vec::new(), 0);
            }
            // samples per turn of this shaft, to the next power of two: the record's band kept
            let p = ((n as f64 / (turns * rho[s])).ceil() as usize)
                .next_power_of_two()
                .max(64);
            let rs: Vec<f64> = rev[..n].iter().map(|r| (r - rev[0]) * rho[s]).collect();
            let yr = at_uniform_revolutions(&y[..n], &rs, 1.0 / p as f64);
            let revs = revs.min(yr.len() / p);
            if revs < 2 {
                return (Vec::new(), 0);
            }
            let mut avg = vec![0.0; p];
            for r in 0..revs {
                for (a, v) in avg.iter_mut().zip(&yr[r * p..(r + 1) * p]) {
                    *a += v / revs as f64;
                }
            }
            // the highest order inside 0.45 f_s: an order o of shaft s is o ρ_s f_r Hz
            let f_turn = fs * turns * rho[s] / n as f64;
            let o_max = ((0.45 * fs / f_turn).floor() as usize).min(p / 2 - 1);
            let faster: Vec<f64> = (0..rho.len())
                .filter(|&t| rho[t] > rho[s] * (1.0 + 1e-9))
                .map(|t| rho[s] / rho[t])
                .collect();
            let on_faster = |o: usize| {
                faster.iter().any(|q| {
                    let v = o as f64 * q;
                    (v - v.round()).abs() < 1e-6
                })
            };
            // one spectrum of the average, masked per gear
            let spec = fft_real(&avg);
            let gears = train
                .meshes
                .iter()
                .flat_map(|m| m.gears.iter().filter(|g| g.0 == s).map(|g| g.1))
                .map(|z| GearIndicator {
                    teeth: z,
                    kurtosis: band_kurtosis(&spec, z as usize, o_max, &on_faster),
                })
                .collect();
            (gears, revs)
        })
        .collect()
}

/// Kurtosis of one turn's average, from its FFT `spec`, kept at the orders within ±z/2 of a
/// harmonic of z (the harmonics left out), up to `o_max`, where `drop` says no.
fn band_kurtosis(spec: &[Complex64], z: usize, o_max: usize, drop: &dyn Fn(usize) -> bool) -> f64 {
    let p = spec.len();
    let mut buf = spec.to_vec();
    let keep = |o: usize| {
        if o == 0 || o > o_max || z == 0 || drop(o) {
            return false;
        }
        let h = (o as f64 / z as f64).round() as usize;
        h >= 1 && o != h * z && 2 * o.abs_diff(h * z) < z
    };
    let mut kept = 0usize;
    for o in 0..=p / 2 {
        if keep(o) {
            kept += 1;
        } else {
            buf[o] = Complex64::new(0.0, 0.0);
            if o > 0 && o < p - o {
                buf[p - o] = Complex64::new(0.0, 0.0);
            }
        }
    }
    if kept == 0 {
        return f64::NAN;
    }
    FftPlanner::<f64>::new()
        .plan_fft_inverse(p)
        .process(&mut buf);
    let d: Vec<f64> = buf.iter().map(|c| c.re).collect();
    let mean = d.iter().sum::<f64>() / p as f64;
    let (m2, m4) = d.iter().fold((0.0, 0.0), |(a, b), v| {
        let e = (v - mean) * (v - mean);
        (a + e, b + e * e)
    });
    let (m2, m4) = (m2 / p as f64, m4 / p as f64);
    if m2 > 0.0 {
        m4 / (m2 * m2)
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spur() -> Train {
        let toml = "[[mesh]]\ngears = [[\"input\", 32], [\"idler\", 96]]\n[[mesh]]\ngears = [[\"idler\", 48], [\"output\", 80]]\n";
        let v: toml::Table = toml.parse().expect("toml");
        Train::parse(&v["mesh"]).expect("train")
    }

    /// A train record: every mesh's carriers, noise, and one tooth impulse once per turn of
    /// `hit` (a shaft index). That shaft's gears get the highest kurtosis.
    fn record(hit: usize, seed: u64) -> (Vec<f64>, f64, Vec<f64>) {
        let fs = 20480.0;
        let f_r = 29.9;
        let n = (4.0 * fs) as usize;
        let t = spur();
        let rho: Vec<f64> = t.shafts.iter().map(|s| s.ratio()).collect();
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = rand_distr::Normal::new(0.0, 0.1).unwrap();
        let rev: Vec<f64> = (0..n).map(|k| f_r * k as f64 / fs).collect();
        let y = (0..n)
            .map(|k| {
                let r = rev[k];
                let mut v = 0.0;
                for j in 0..t.meshes.len() {
                    let (a, b) = t.mesh_order(j);
                    let q = a as f64 / b as f64;
                    v += (std::f64::consts::TAU * q * r).cos()
                        + 0.4 * (2.0 * std::f64::consts::TAU * q * r).cos();
                }
                // an impulse at one angle of the hit shaft: a short burst of the shaft's mesh
                let phase = (r * rho[hit]).fract();
                let d = (phase - 0.3).abs().min(1.0 - (phase - 0.3).abs());
                let burst = 0.3 * (-(d * 400.0).powi(2)).exp();
                v + burst * (std::f64::consts::TAU * 40.0 * q_of(&t, hit) * r).cos()
                    + noise.sample(&mut rng)
            })
            .collect();
        (y, fs, rev)
    }

    fn q_of(t: &Train, s: usize) -> f64 {
        let j = t
            .meshes
            .iter()
            .position(|m| m.gears.iter().any(|g| g.0 == s))
            .unwrap();
        let (a, b) = t.mesh_order(j);
        a as f64 / b as f64 / 40.0
    }

    #[test]
    fn a_tooth_hitting_once_a_turn_stands_out_on_its_shaft() {
        for hit in 0..3 {
            let (y, fs, rev) = record(hit, 7 + hit as u64);
            let g = gear_indicators(&y, fs, &rev, &spur());
            let top: Vec<f64> = g
                .iter()
                .map(|(v, _)| v.iter().map(|x| x.kurtosis).fold(f64::MIN, f64::max))
                .collect();
            let best = (0..3).max_by(|&a, &b| top[a].total_cmp(&top[b])).unwrap();
            assert_eq!(
                best, hit,
                "impulse on shaft {hit}: kurtosis by shaft {top:?}"
            );
            // excess kurtosis: a slower shaft's impulse passes a faster shaft's average at
            // their common orders, spread over its shorter turn (about 1/ratio of the excess)
            let others = (0..3)
                .filter(|&s| s != hit)
                .map(|s| top[s])
                .fold(f64::MIN, f64::max);
            assert!(
                top[hit] - 3.0 > 1.25 * (others - 3.0),
                "shaft {hit}: {top:?}"
            );
            for s in (0..3).filter(|&s| g[s].1 < g[hit].1) {
                assert!(top[s] < 3.5, "shaft {s} is slower than {hit}: {top:?}");
            }
        }
    }

    #[test]
    fn the_tachometer_angle_is_linear_between_revolution_starts() {
        let r = tach_revolutions(&[0.01, 0.11, 0.21], 100.0, 30).unwrap();
        assert!((r[0] + 0.1).abs() < 1e-12, "{}", r[0]);
        assert!((r[6] - 0.5).abs() < 1e-12, "{}", r[6]);
        assert!((r[29] - 2.8).abs() < 1e-12, "{}", r[29]);
        assert!(tach_revolutions(&[0.1], 100.0, 3).is_none());
    }
}
