//! `pulsefit grid`: every grid cell evaluated in one batch (GPU or CPU), the K best refined
//! with LM, the error surface written.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{ModelFlags, RecordFlags, NOMINAL};
use super::open;
use super::out::{named, outln, write_json};
use pulsefit::app::{self, bad_input};
use pulsefit::observe::Obs;

/// Evaluate every grid candidate (GPU or CPU batch), refine the K best, write the error surface
#[derive(clap::Args)]
pub struct Args {
    /// Record
    file: PathBuf,
    /// Grid axis NAME=LO:HI:COUNT in the parameter's SI unit, or NAME=LO:HI:COUNT:UNIT in the
    /// unit `fit` prints (k_km1=0:100:11:kPa/Hz^2, d_gap=40:60:5:µm), repeatable
    #[arg(long, required = true)]
    vary: Vec<String>,
    /// Refine the K best candidates with Levenberg–Marquardt
    #[arg(long, default_value_t = 4)]
    refine: usize,
    /// What a cell's J is: `profile` solves the profiled basis's coefficients per cell (the
    /// global search's evaluation, on --backend cpu or gpu); `model` re-solves the model's own
    /// linear parameters with the phases held (f64, CPU, slower); `slice` holds them at the
    /// start's values (batch backend, GPU or CPU)
    #[arg(long, default_value = "profile", value_parser = super::flags::Named::<pulsefit::grid::Surface>::new())]
    surface: pulsefit::grid::Surface,
    /// Samples per profiled cell: `auto` (a budget of ~4e6 candidate-samples over the grid,
    /// at least the global search's count), `all`, or a count (a stride below the basis's
    /// alias limit over a centred window)
    #[arg(long, default_value = "auto", value_parser = parse_samples)]
    samples: pulsefit::grid::engine::Samples,
    /// Grid JSON (best cell, refined fit) to write
    #[arg(long)]
    json: Option<PathBuf>,
    /// Directory of the default CSV and picture (created; default: next to --json, else the
    /// current directory)
    #[arg(long)]
    out: Option<PathBuf>,
    /// Error surface CSV (default FILE.grid.csv; numbered FILE.grid-2.csv, … where an
    /// earlier grid's is; a path given that exists is refused)
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Error surface picture, .svg or .png (default FILE.grid.svg, numbered as the CSV)
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

fn parse_samples(s: &str) -> Result<pulsefit::grid::engine::Samples, String> {
    pulsefit::grid::engine::Samples::parse(s)
        .ok_or_else(|| format!("'{s}': expected auto, all or a sample count"))
}

/// The grid's CSV and plot paths. Outputs never overwrite an earlier grid's: a default name
/// that exists is numbered (NAME.grid-2.csv with NAME.grid-2.svg, …), a path given that
/// exists is refused, and an output that is an input is refused as such.
fn outputs(a: &Args) -> Result<(PathBuf, PathBuf)> {
    let file = &a.file;
    let dir = match &a.out {
        Some(d) => {
            std::fs::create_dir_all(d)
                .map_err(|e| bad_input(format!("--out {}: {e}", d.display())))?;
            Some(d.clone())
        }
        None => None,
    };
    let default_at = |suffix: &str| -> PathBuf {
        let p = app::default_output(file, a.json.as_deref(), suffix);
        match &dir {
            Some(d) => d.join(p.file_name().unwrap_or_default()),
            None => p,
        }
    };
    let numbered = |k: usize, ext: &str| -> PathBuf {
        if k == 1 {
            default_at(&format!("grid.{ext}"))
        } else {
            default_at(&format!("grid-{k}.{ext}"))
        }
    };
    let plot_ext = a
        .plot
        .as_ref()
        .and_then(|p| p.extension())
        .map(|e| e.to_string_lossy().to_string())
        .unwrap_or_else(|| "svg".into());
    let free = (1..10_000)
        .find(|&k| {
            (a.csv.is_some() || !numbered(k, "csv").exists())
                && (a.plot.is_some() || !numbered(k, &plot_ext).exists())
        })
        .unwrap_or(10_000);
    let csv = a.csv.clone().unwrap_or_else(|| numbered(free, "csv"));
    let plot = a.plot.clone().unwrap_or_else(|| numbered(free, "svg"));
    let mut ins = app::record_inputs(file);
    ins.extend(named("--from", &a.model.from));
    ins.extend(named("--reference", &a.model.reference));
    let mut outs = named("--json", &a.json);
    outs.push(("--csv".into(), csv.clone()));
    outs.push(("--plot".into(), plot.clone()));
    app::check_outputs(&ins, &outs)?;
    // (after the input check: an output that is an input is refused as such)
    for (flag, p) in [("--csv", &a.csv), ("--plot", &a.plot), ("--json", &a.json)] {
        if let Some(p) = p {
            if p.exists() {
                return Err(bad_input(format!(
                    "{flag} {}: exists (an earlier result); give another path or remove it",
                    p.display()
                ))
                .into());
            }
        }
    }
    Ok((csv, plot))
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let file = &a.file;
    let axes = a
        .vary
        .iter()
        .map(|v| pulsefit::grid::Axis::parse(v).map_err(|e| bad_input(e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    app::check_axes(&axes, None)?;
    let (csv, plot) = outputs(&a)?;
    app::check_plot_path("--plot", &plot)?;
    let (r, ord) = open(file, &a.rec, &a.model)?;
    // the model: --model, else the --from fit's own, else the nominal one and the breakage
    let fit = a.model.request(
        "grid",
        &if a.model.from.is_some() {
            String::new()
        } else {
            format!("{NOMINAL},breakage_shift,breakage_pulse")
        },
        obs,
    )?;
    let spec = fit.spec.clone();
    // the axes against the model before the start fit (unknown or held names)
    let m = app::build_model(&spec, app::config_for(&r, ord)?)?;
    app::check_axes(&axes, Some(&m))?;
    pulsefit::grid::check_units(&axes, &m).map_err(|e| bad_input(e.to_string()))?;
    let req = app::GridRequest {
        fit,
        axes,
        refine: a.refine,
        surface: a.surface,
        backend: a.model.backend,
        samples: a.samples,
        csv,
        plot,
    };
    let out = app::grid_record(&r, &req)?;
    for l in &out.summary {
        outln!("{l}");
    }
    if let Some(j) = a.json {
        write_json(&j, &out.json)?;
    }
    Ok(())
}
