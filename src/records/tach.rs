//! Shaft speed from a tachometer channel: rising edges at a threshold midway between the
//! channel's robust low and high levels (with hysteresis), sub-sample edge times by linear
//! interpolation, every `ppr`-th edge a revolution start, mean speed and linear drift.

use std::path::PathBuf;

use super::{RecordError, TachSpeed};

fn invalid(msg: impl Into<String>) -> RecordError {
    RecordError::Invalid {
        path: PathBuf::new(),
        what: "tach channel",
        msg: msg.into(),
    }
}

fn median(v: &mut [f64]) -> f64 {
    let m = v.len() / 2;
    let (_, x, _) = v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    *x
}

/// Robust (low, high) levels of a two-level signal: start from the midpoint of the 1st and
/// 99th percentiles, then iterate the medians of the samples below and above the midpoint.
pub fn tach_levels(signal: &[f64]) -> Option<(f64, f64)> {
    let n = signal.len();
    if n < 2 {
        return None;
    }
    let mut s = signal.to_vec();
    let k1 = n / 100;
    let k99 = (n - 1) - n / 100;
    let p1 = *s.select_nth_unstable_by(k1, |a, b| a.total_cmp(b)).1;
    let p99 = *s.select_nth_unstable_by(k99, |a, b| a.total_cmp(b)).1;
    let mut thr = 0.5 * (p1 + p99);
    let (mut lo, mut hi) = (p1, p99);
    for _ in 0..3 {
        let mut below: Vec<f64> = signal.iter().copied().filter(|&x| x < thr).collect();
        let mut above: Vec<f64> = signal.iter().copied().filter(|&x| x >= thr).collect();
        if below.is_empty() || above.is_empty() {
            return None;
        }
        lo = median(&mut below);
        hi = median(&mut above);
        thr = 0.5 * (lo + hi);
    }
    (hi > lo).then_some((lo, hi))
}

/// Sub-sample times (s) of the rising edges through `thr`; re-armed only after the signal
/// falls below `thr - hyst`, and never counting an edge the record starts on.
pub fn rising_edges(signal: &[f64], fs: f64, thr: f64, hyst: f64) -> Vec<f64> {
    let mut edges = Vec::new();
    let mut armed = signal.first().is_some_and(|&x| x < thr);
    for i in 1..signal.len() {
        let (a, b) = (signal[i - 1], signal[i]);
        if armed {
            if b >= thr && a < thr {
                let frac = (thr - a) / (b - a);
                edges.push(((i - 1) as f64 + frac) / fs);
                armed = false;
            }
        } else if b < thr - hyst {
            armed = true;
        }
    }
    edges
}

/// Shaft speed from a tachometer signal with `ppr` pulses per revolution.
///
/// f_r = (full revolutions) / (time from the first to the last revolution-start edge);
/// `rev_speeds[k]` = 1 / (duration of revolution k); drift = least-squares slope of those
/// speeds against the revolutions' mid-times (0 with fewer than two revolutions).
pub fn tach_speed(signal: &[f64], fs: f64, ppr: u32) -> Result<TachSpeed, RecordError> {
    if !(fs.is_finite() && fs > 0.0) {
        return Err(invalid(format!("sampling rate {fs} Hz is not positive")));
    }
    if ppr == 0 {
        return Err(invalid("pulses per revolution is 0"));
    }
    if let Some(i) = signal.iter().position(|x| !x.is_finite()) {
        return Err(invalid(format!(
            "non-finite sample {} at index {i}",
            signal[i]
        )));
    }
    let (lo, hi) = tach_levels(signal)
        .ok_or_else(|| invalid(format!("flat: no two levels in {} samples", signal.len())))?;
    let thr = 0.5 * (lo + hi);
    let edges = rising_edges(signal, fs, thr, 0.1 * (hi - lo));
    let ppr = ppr as usize;
    if edges.len() < ppr + 1 {
        return Err(invalid(format!(
            "only {} rising edge(s) through {thr:.4} (levels {lo:.4} / {hi:.4}); one revolution needs {} with {ppr} pulses/rev",
            edges.len(),
            ppr + 1
        )));
    }
    let revs = (edges.len() - 1) / ppr;
    let rev_times: Vec<f64> = (0..=revs).map(|k| edges[k * ppr]).collect();
    let span = rev_times[revs] - rev_times[0];
    let f_r = revs as f64 / span;
    let rev_speeds: Vec<f64> = rev_times.windows(2).map(|w| 1.0 / (w[1] - w[0])).collect();
    let mids: Vec<f64> = rev_times.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
    let drift_hz_per_s = if revs >= 2 {
        let n = revs as f64;
        let mt = mids.iter().sum::<f64>() / n;
        let ms = rev_speeds.iter().sum::<f64>() / n;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (t, s) in mids.iter().zip(&rev_speeds) {
            sxy += (t - mt) * (s - ms);
            sxx += (t - mt) * (t - mt);
        }
        sxy / sxx
    } else {
        0.0
    };
    Ok(TachSpeed {
        f_r,
        drift_hz_per_s,
        rev_times,
        rev_speeds,
    })
}
