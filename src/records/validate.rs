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
    if worst > TIME_TOL {
        return Err(RecordError::Time {
            path: path.to_path_buf(),
            msg: format!(
                "not uniform: step t[{at}] - t[{}] = {} s against the mean step {} s (relative deviation {:.3e} > {:.0e})",
                at - 1,
                t[at] - t[at - 1],
                mean,
                worst,
                TIME_TOL
            ),
        });
    }
    Ok(1.0 / mean)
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
