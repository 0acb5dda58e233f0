//! The sizes and ranges a command is given: `--time-range`, grid axes (count, cells, names
//! against the model) and sensitivity profiles.

use crate::error::{bad_input, Result};
use crate::model::Model;

/// Most grid cells (`--vary` counts multiplied).
pub const MAX_GRID_CELLS: usize = 10_000_000;
/// Most points of a sensitivity profile.
pub const MAX_PROFILE_POINTS: usize = 1001;
/// Most grid axes.
pub const MAX_GRID_AXES: usize = 8;

pub fn parse_time_range(s: &str) -> Result<(f64, f64)> {
    let bad = || {
        bad_input(format!(
            "--time-range '{s}': expected START:END in seconds (0 ≤ START < END)"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && b > a && a >= 0.0) {
        return Err(bad());
    }
    Ok((a, b))
}

/// Check `--vary` axes against a model before any work: known, free, each once, at most
/// `MAX_GRID_AXES`, and the cell count (checked product) at most `MAX_GRID_CELLS`.
pub fn check_axes(axes: &[crate::grid::Axis], model: Option<&Model>) -> Result<usize> {
    if axes.is_empty() {
        return Err(bad_input("grid: give at least one --vary NAME=LO:HI:COUNT"));
    }
    if axes.len() > MAX_GRID_AXES {
        return Err(bad_input(format!(
            "grid: {} axes, at most {MAX_GRID_AXES}",
            axes.len()
        )));
    }
    let mut total: usize = 1;
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.name == a.name) {
            return Err(bad_input(format!(
                "--vary {}: the same parameter is given twice",
                a.name
            )));
        }
        if let Some(m) = model {
            match m.params.index(&a.name) {
                None => {
                    return Err(bad_input(format!(
                        "--vary {}: not a parameter of this model ({})",
                        a.name,
                        m.params
                            .specs
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )))
                }
                Some(k) if m.params.specs[k].fixed => {
                    return Err(bad_input(format!(
                        "--vary {}: this parameter is held in this model",
                        a.name
                    )))
                }
                _ => {}
            }
        }
        total =
            total
                .checked_mul(a.count)
                .filter(|&t| t <= MAX_GRID_CELLS)
                .ok_or_else(|| {
                    bad_input(format!(
                "grid: {} cells, above the limit of {MAX_GRID_CELLS}: lower the --vary counts",
                axes.iter().map(|a| a.count.to_string()).collect::<Vec<_>>().join(" x ")
            ))
                })?;
    }
    Ok(total)
}

/// Check `sensitivity --span` (relative half-width, in (0, 1]) and `--points` (3 to
/// `MAX_PROFILE_POINTS`).
pub fn check_profile(span: f64, points: usize) -> Result<()> {
    if !(span.is_finite() && span > 0.0 && span <= 1.0) {
        return Err(bad_input(format!(
            "--span {span}: the relative half-width must be in (0, 1]"
        )));
    }
    if !(3..=MAX_PROFILE_POINTS).contains(&points) {
        return Err(bad_input(format!(
            "--points {points}: must be 3 to {MAX_PROFILE_POINTS}"
        )));
    }
    Ok(())
}
