//! The ridge of a strong order in a short-time spectrum: the shaft speed f_r(t) of a record
//! whose speed varies (order tracking). Frames of a few revolutions (Hann, zero-padded ×4,
//! half overlap); a guide order (the mesh line z, else the first rotational line) is found
//! in each frame inside the speed range given, outliers against the frames' running median
//! dropped; then the highest order whose line stands well above the frames' floor is followed
//! in a narrow band around its guide (its q times finer resolution sets the speed's), each
//! peak refined by a parabola through the log-magnitudes of the three bins around it.

use rustfft::{num_complex::Complex64, FftPlanner};

/// The tracked speed: frame centre times (s), speeds (Hz), and what it was made from.
#[derive(Debug, Clone)]
pub struct Ridge {
    pub t: Vec<f64>,
    pub f_r: Vec<f64>,
    /// The order whose ridge gave the speeds (in f_r units).
    pub order: f64,
    /// Frame length, s.
    pub frame_s: f64,
    /// Scatter of the speeds about their neighbours' mean, Hz (the track's noise).
    pub scatter: f64,
}

/// Smallest ratio of an order's peak to the frames' median magnitude for it to count as a
/// strong line (20 dB in amplitude).
const STRONG: f64 = 10.0;

fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
        .collect()
}

/// Peak of `mag` (bins of width df) inside [f_lo, f_hi], refined by a parabola on the log
/// magnitudes: (frequency, magnitude).
fn peak_in(mag: &[f64], df: f64, f_lo: f64, f_hi: f64) -> Option<(f64, f64)> {
    let lo = ((f_lo / df).floor() as usize).max(1);
    let hi = ((f_hi / df).ceil() as usize).min(mag.len().saturating_sub(2));
    if lo >= hi {
        return None;
    }
    let i = (lo..=hi).max_by(|&a, &b| mag[a].total_cmp(&mag[b]))?;
    let (a, b, c) = (
        mag[i - 1].max(1e-300).ln(),
        mag[i].max(1e-300).ln(),
        mag[i + 1].max(1e-300).ln(),
    );
    let den = a - 2.0 * b + c;
    let d = if den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some(((i as f64 + d) * df, mag[i]))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        return f64::NAN;
    }
    s[s.len() / 2]
}

/// The magnitude spectra of Hann frames of `n` samples at half overlap, zero-padded to
/// `nfft`, each with its centre time.
fn frame_spectra(y: &[f64], fs: f64, n: usize, nfft: usize) -> Vec<(f64, Vec<f64>)> {
    let hop = n / 2;
    let win = hann(n);
    let fft = FftPlanner::<f64>::new().plan_fft_forward(nfft);
    let mut frames: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut buf = vec![Complex64::new(0.0, 0.0); nfft];
    let mut k0 = 0;
    while k0 + n <= y.len() {
        let seg = &y[k0..k0 + n];
        let mean = seg.iter().sum::<f64>() / n as f64;
        for (i, b) in buf.iter_mut().enumerate() {
            *b = if i < n {
                Complex64::new((seg[i] - mean) * win[i], 0.0)
            } else {
                Complex64::new(0.0, 0.0)
            };
        }
        fft.process(&mut buf);
        let mag: Vec<f64> = buf[..nfft / 2].iter().map(|c| c.norm()).collect();
        frames.push(((k0 as f64 + 0.5 * n as f64) / fs, mag));
        k0 += hop;
    }
    frames
}

/// The guide's speed per frame (the guide's peak in [f_lo, f_hi]·guide, over guide), an
/// outlier against a running median of five replaced by the median; None where no frame
/// finds it. `tol` is the guide's frame resolution in f_r.
fn guide_track(
    frames: &[(f64, Vec<f64>)],
    df: f64,
    (f_lo, f_hi): (f64, f64),
    guide: f64,
    tol: f64,
) -> Option<Vec<f64>> {
    let g: Vec<Option<f64>> = frames
        .iter()
        .map(|(_, m)| peak_in(m, df, guide * f_lo, guide * f_hi).map(|p| p.0 / guide))
        .collect();
    let vals: Vec<f64> = g.iter().map(|v| v.unwrap_or(f64::NAN)).collect();
    let smooth: Vec<f64> = (0..vals.len())
        .map(|i| {
            let a = i.saturating_sub(2);
            let b = (i + 3).min(vals.len());
            let w: Vec<f64> = vals[a..b]
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            median(&w)
        })
        .collect();
    if smooth.iter().all(|v| !v.is_finite()) {
        return None;
    }
    Some(
        (0..vals.len())
            .map(|i| {
                if vals[i].is_finite() && (vals[i] - smooth[i]).abs() <= 2.0 * tol {
                    vals[i]
                } else {
                    smooth[i]
                }
            })
            .collect(),
    )
}

/// Track the shaft speed of `y` (f_s `fs`) inside [f_lo, f_hi] Hz. `guide` is the order
/// found first in each frame (it must be the strongest line in its band: the mesh line z,
/// or 1 for the rotation); `orders` the orders the record may carry (rotational n, mesh
/// m·z), of which the highest strong one is followed. None when the record holds fewer
/// than four frames or no frame finds the guide.
pub fn track_speed(
    y: &[f64],
    fs: f64,
    f_lo: f64,
    f_hi: f64,
    guide: f64,
    orders: &[f64],
) -> Option<Ridge> {
    let t_rec = y.len() as f64 / fs;
    // a few revolutions (sidebands ±f_r resolved) and at least 16 frames where possible
    let frame_s = (4.0 / f_lo)
        .max(t_rec / 16.0)
        .min(8.0 / f_lo)
        .min(t_rec / 4.0);
    let n = (frame_s * fs) as usize;
    if n < 16 {
        return None;
    }
    let nfft = (4 * n).next_power_of_two();
    let df = fs / nfft as f64;
    let frames = frame_spectra(y, fs, n, nfft);
    if frames.len() < 4 {
        return None;
    }
    // the guide's frame resolution in f_r: a quarter bin of the unpadded frame
    let tol = (1.0 / frame_s) / guide;
    // the guide in each frame, then outliers against a running median of five dropped
    let guide_f = guide_track(&frames, df, (f_lo, f_hi), guide, tol)?;
    // each order's strength: the median over frames of its peak against the frame's median
    let nyq = 0.45 * fs;
    let strength = |q: f64| -> f64 {
        let r: Vec<f64> = frames
            .iter()
            .zip(&guide_f)
            .filter(|(_, f)| f.is_finite() && q * **f * 1.05 < nyq)
            .filter_map(|((_, m), f)| {
                let w = 0.25 * f;
                let p = peak_in(m, df, q * f - w, q * f + w)?;
                let floor = median(&m[1..m.len() - 1]).max(1e-300);
                Some(p.1 / floor)
            })
            .collect();
        if r.len() < frames.len() / 2 {
            0.0
        } else {
            median(&r)
        }
    };
    let mut best = guide;
    for &q in orders {
        if q > best && strength(q) >= STRONG {
            best = q;
        }
    }
    // the chosen order in a band of ± a quarter f_r around its guide (sidebands at ±f_r
    // and the neighbouring orders stay outside)
    let mut t = Vec::new();
    let mut f = Vec::new();
    for ((tc, m), gf) in frames.iter().zip(&guide_f) {
        if !gf.is_finite() {
            continue;
        }
        let w = (0.25 * gf).min(best * 2.0 * tol);
        if let Some(p) = peak_in(m, df, best * gf - w, best * gf + w) {
            t.push(*tc);
            f.push(p.0 / best);
        }
    }
    if f.len() < 4 {
        return None;
    }
    // each speed against the mean of its neighbours (a smooth track's curvature cancels)
    let dev: Vec<f64> = (1..f.len() - 1)
        .map(|i| (f[i] - 0.5 * (f[i - 1] + f[i + 1])).abs())
        .collect();
    let scatter = 1.4826 * median(&dev) / 1.5f64.sqrt();
    Some(Ridge {
        t,
        f_r: f,
        order: best,
        frame_s,
        scatter,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chirp's mesh line and its third harmonic: the track follows the true speed to a
    /// small fraction of the frame's resolution, on the stronger higher order.
    #[test]
    fn tracks_a_run_up() {
        let fs = 8192.0;
        let n = (4.0 * fs) as usize;
        let (f0, rate) = (20.0, 1.0); // +20 % over 4 s
        let z = 10.0;
        let y: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 / fs;
                let rev = f0 * t + 0.5 * rate * t * t;
                (std::f64::consts::TAU * z * rev).cos()
                    + 0.8 * (std::f64::consts::TAU * 3.0 * z * rev).cos()
                    + 0.3 * (std::f64::consts::TAU * rev).cos()
            })
            .collect();
        let r = track_speed(&y, fs, 16.0, 28.0, z, &[1.0, z, 2.0 * z, 3.0 * z]).unwrap();
        assert_eq!(r.order, 3.0 * z);
        let worst =
            r.t.iter()
                .zip(&r.f_r)
                .map(|(t, f)| (f - (f0 + rate * t)).abs())
                .fold(0.0, f64::max);
        assert!(worst < 0.02, "worst speed error {worst} Hz");
    }
}
