//! Checks on loaded samples: length, finiteness, a `time_s` column's monotonicity and
//! uniformity (and the f_s it implies), and the clipping heuristic (warnings, not errors).

use std::path::Path;

use super::{RecordError, Unit};

/// Relative tolerance on the steps of a `time_s` column.
pub const TIME_TOL: f64 = 1e-6;
/// Fraction of samples at one extreme above which a record is flagged as clipped.
pub const CLIP_FRACTION: f64 = 0.001;
/// Run of consecutive samples at one extreme from which a record is flagged as clipped.
pub const CLIP_RUN: usize = 10;
/// The fraction rule needs more than this many samples at the limit (so that a short record's
/// one maximum sample is not "clipping").
pub const CLIP_MIN_COUNT: usize = 4;

/// Most samples one record may hold (2^28: 2 GiB as f64, 3.6 h at 20.48 kHz); also the
/// limit of `synth` and `simulate`.
pub const MAX_SAMPLES: usize = 1 << 28;
/// Highest sampling rate accepted, Hz.
pub const MAX_FS_HZ: f64 = 1e7;
/// Highest nominal shaft speed accepted, rev/min.
pub const MAX_RPM: f64 = 200_000.0;
/// Tooth counts accepted (a gear pump's z).
pub const MIN_TEETH: u32 = 3;
pub const MAX_TEETH: u32 = 200;
/// Most tachometer pulses per revolution.
pub const MAX_TACH_PPR: u32 = 100_000;

fn invalid(path: &Path, what: &'static str, msg: String) -> RecordError {
    RecordError::Invalid {
        path: path.to_path_buf(),
        what,
        msg,
    }
}

/// Sampling rate finite, positive and at most `MAX_FS_HZ`.
pub fn check_fs(path: &Path, fs: f64) -> Result<(), RecordError> {
    if !(fs.is_finite() && fs > 0.0) {
        return Err(invalid(
            path,
            "sampling rate",
            format!("{fs} Hz (must be positive and finite)"),
        ));
    }
    if fs > MAX_FS_HZ {
        return Err(invalid(
            path,
            "sampling rate",
            format!("{fs} Hz is above the limit of {MAX_FS_HZ:e} Hz"),
        ));
    }
    Ok(())
}

/// The metadata a record carries (flag or sidecar): nominal speed finite, positive and at
/// most `MAX_RPM`; tooth count in `MIN_TEETH..=MAX_TEETH`; pulses per revolution in
/// `1..=MAX_TACH_PPR`.
pub fn check_metadata(
    path: &Path,
    rpm: Option<f64>,
    teeth: Option<u32>,
    tach_ppr: Option<u32>,
) -> Result<(), RecordError> {
    if let Some(r) = rpm {
        if !(r.is_finite() && r > 0.0) {
            return Err(invalid(
                path,
                "shaft speed",
                format!("{r} rpm (must be positive and finite)"),
            ));
        }
        if r > MAX_RPM {
            return Err(invalid(
                path,
                "shaft speed",
                format!("{r} rpm is above the limit of {MAX_RPM} rpm"),
            ));
        }
    }
    if let Some(z) = teeth {
        if !(MIN_TEETH..=MAX_TEETH).contains(&z) {
            return Err(invalid(
                path,
                "tooth count",
                format!("{z} (a gear pump has {MIN_TEETH} to {MAX_TEETH} teeth)"),
            ));
        }
    }
    if let Some(p) = tach_ppr {
        if !(1..=MAX_TACH_PPR).contains(&p) {
            return Err(invalid(
                path,
                "tach pulses per revolution",
                format!("{p} (must be 1 to {MAX_TACH_PPR})"),
            ));
        }
    }
    Ok(())
}

/// At least two samples.
pub fn check_len(path: &Path, n: usize) -> Result<(), RecordError> {
    if n < 2 {
        Err(RecordError::TooShort {
            path: path.to_path_buf(),
            n,
        })
    } else {
        Ok(())
    }
}

/// Every sample finite (the first offender is named by index).
pub fn check_finite(
    path: &Path,
    x: &[f64],
    channel: Option<&'static str>,
) -> Result<(), RecordError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(RecordError::NonFinite {
            path: path.to_path_buf(),
            index,
            value: x[index],
            channel,
        }),
        None => Ok(()),
    }
}

/// f_s from a `time_s` column: strictly increasing, steps equal within `TIME_TOL` relative.
pub fn fs_from_time(path: &Path, t: &[f64]) -> Result<f64, RecordError> {
    fs_from_time_rounded(path, t, 0.0)
}

/// As [`fs_from_time`] for times written with a finite resolution `quantum` (s, the unit in
/// the last place of the cells, e.g. 1e-6 for 6 decimals): 1/20480 s written as `0.000049`,
/// `0.000098`, `0.000146` is uniform. Each time must then lie within `quantum` of the line
/// through the first and last (each rounded by at most half of it), and the resolution must
/// be finer than half a step.
pub fn fs_from_time_rounded(path: &Path, t: &[f64], quantum: f64) -> Result<f64, RecordError> {
    check_len(path, t.len())?;
    check_finite(path, t, Some("time column"))?;
    for i in 1..t.len() {
        if t[i] <= t[i - 1] {
            return Err(RecordError::Time {
                path: path.to_path_buf(),
                msg: format!(
                    "not strictly increasing: t[{i}] = {} s after t[{}] = {} s",
                    t[i],
                    i - 1,
                    t[i - 1]
                ),
            });
        }
    }
    let n = t.len();
    let mean = (t[n - 1] - t[0]) / (n - 1) as f64;
    let (mut worst, mut at) = (0.0f64, 0usize);
    for i in 1..n {
        let d = ((t[i] - t[i - 1]) - mean).abs() / mean;
        if d > worst {
            worst = d;
            at = i;
        }
    }
    let rounded = worst > TIME_TOL;
    if rounded && !(quantum > 0.0 && quantum < 0.5 * mean && on_rounded_line(t, mean, quantum)) {
        return Err(RecordError::Time {
            path: path.to_path_buf(),
            msg: format!(
                "not uniform: step t[{at}] - t[{}] = {} s against the mean step {} s (relative deviation {:.3e} > {:.0e}, cells rounded to {:e} s)",
                at - 1,
                t[at] - t[at - 1],
                mean,
                worst,
                TIME_TOL,
                quantum
            ),
        });
    }
    if rounded {
        // rounded cells: the least-squares step over all of them, not the two end cells
        // (error ~ quantum / n^1.5 instead of quantum / n)
        let ib = (n - 1) as f64 / 2.0;
        let tb = t.iter().sum::<f64>() / n as f64;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (i, &ti) in t.iter().enumerate() {
            let di = i as f64 - ib;
            sxy += di * (ti - tb);
            sxx += di * di;
        }
        return Ok(sxx / sxy);
    }
    Ok(1.0 / mean)
}

/// Every time within `quantum` (plus float noise) of `t[0] + i·mean`.
fn on_rounded_line(t: &[f64], mean: f64, quantum: f64) -> bool {
    t.iter().enumerate().all(|(i, &ti)| {
        let line = t[0] + i as f64 * mean;
        (ti - line).abs() <= quantum * (1.0 + 1e-9) + 8.0 * f64::EPSILON * ti.abs().max(line.abs())
    })
}

/// Clipping warnings: a limit (the record's own max and min, and the sidecar's `range_max`
/// and `range_min`) is flagged when more than `CLIP_FRACTION` of the samples (and more than
/// `CLIP_MIN_COUNT`), or a run of `CLIP_RUN` consecutive ones, sit at it (at or beyond it for
/// the sidecar's range).
/// `x` and the limits are in the record's own unit `unit`.
pub fn clipping_warnings(
    path: &Path,
    x: &[f64],
    unit: Unit,
    range_min: Option<f64>,
    range_max: Option<f64>,
) -> Vec<String> {
    let mut out = Vec::new();
    if x.is_empty() {
        return out;
    }
    let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = x.iter().copied().fold(f64::INFINITY, f64::min);
    // (limit, is_upper, from_sidecar)
    let mut limits: Vec<(f64, bool, bool)> = Vec::new();
    if let Some(r) = range_max {
        limits.push((r, true, true));
    }
    if let Some(r) = range_min {
        limits.push((r, false, true));
    }
    if !limits.iter().any(|l| l.0 == max) {
        limits.push((max, true, false));
    }
    if min != max && !limits.iter().any(|l| l.0 == min) {
        limits.push((min, false, false));
    }
    for (lim, upper, sidecar) in limits {
        let hit = |v: f64| {
            if sidecar {
                if upper {
                    v >= lim
                } else {
                    v <= lim
                }
            } else {
                v == lim
            }
        };
        let (mut count, mut run, mut longest) = (0usize, 0usize, 0usize);
        for &v in x {
            if hit(v) {
                count += 1;
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
        }
        if (count > CLIP_MIN_COUNT && count as f64 > CLIP_FRACTION * x.len() as f64)
            || longest >= CLIP_RUN
        {
            let pct = 100.0 * count as f64 / x.len() as f64;
            let which = if sidecar {
                "the sensor range limit"
            } else {
                "the range limit"
            };
            out.push(format!(
                "{}: {pct:.2} % of samples at {which} {lim} {} (longest run {longest}): clipped?",
                path.display(),
                unit.label()
            ));
        }
    }
    out
}
