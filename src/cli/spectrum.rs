//! `pulsefit spectrum`: speed estimate, harmonic and sideband table, spectrum plot. Without
//! a nameplate (no --rpm, --teeth or sidecar) f_r and z come from the record.

use std::path::PathBuf;

use anyhow::{anyhow, Result};

use super::flags::{OrderFlags, RecordFlags};
use super::out::{fmt_amp, named, no_overwrite, outln, write_json};
use pulsefit::app::{self, bad_input};
use pulsefit::observe::Obs;
use pulsefit::spectrum::{amplitude_spectrum, estimate_speed, line_table, plot_spectrum, Window};

/// Speed estimate, harmonic and sideband table, spectrum plot
#[derive(clap::Args)]
pub struct Args {
    /// Record
    file: PathBuf,
    /// Table as JSON (speed, lines) to write
    #[arg(long)]
    json: Option<PathBuf>,
    /// Plot file (.svg or .png) [default: OUT/NAME.spectrum.svg, NAME the record's]
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Folder of the default plot (created when missing)
    #[arg(long, default_value = super::out::DEFAULT_OUT)]
    out: PathBuf,
    /// Replace outputs of an earlier run (otherwise an existing output is refused)
    #[arg(long)]
    force: bool,
    /// Upper plot frequency, Hz (default: above the highest mesh order)
    #[arg(long)]
    fmax: Option<f64>,
    #[command(flatten)]
    rec: RecordFlags,
    #[command(flatten)]
    orders: OrderFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    let file = &a.file;
    if let Some(f) = a.fmax {
        if !(f.is_finite() && f > 0.0) {
            return Err(bad_input(format!("--fmax {f} Hz must be positive and finite")).into());
        }
    }
    let default_plot = a.plot.is_none();
    let plot = a.plot.unwrap_or_else(|| {
        a.out
            .join(format!("{}.spectrum.svg", app::record_stem(file)))
    });
    let mut outs = named("--json", &a.json);
    outs.push(("--plot".into(), plot.clone()));
    app::check_outputs(&app::record_inputs(file), &outs)?;
    app::check_plot_path("--plot", &plot)?;
    no_overwrite(&outs, a.force)?;
    // as `open`, keeping the nameplate read from the record (no --rpm/--teeth) for the JSON
    let mut r = app::load_record(file, &a.rec.opts())?;
    app::fill_nameplate_within(&mut r, a.rec.nameplate_search()?.as_ref())?;
    let ord = app::check_record(&mut r, a.orders.orders())?;
    super::out::warn(&r);
    if default_plot {
        std::fs::create_dir_all(&a.out)
            .map_err(|e| anyhow!("--out {}: cannot create: {e}", a.out.display()))?;
    }
    let z = app::teeth_of(&r)?;
    let (hint, tach) = app::speed_hint(&r)?;
    let est = estimate_speed(&r.samples, r.fs, hint, Some(z), ord.nl);
    let f_r = if tach && (est.f_r - hint).abs() > 0.01 * hint {
        hint
    } else {
        est.f_r
    };
    let f_mesh = est.f_mesh.unwrap_or(z as f64 * f_r);
    if !(f_r.is_finite() && f_r > 0.0 && f_mesh.is_finite()) {
        return Err(anyhow!(
            "{}: speed estimate failed (f_r = {f_r} Hz)",
            file.display()
        ));
    }
    let rows = line_table(&r.samples, r.fs, f_r, f_mesh, ord.nl, ord.m);
    let unit = r.unit.label();
    outln!(
        "{}: {} samples, {:.3} s at {} Hz",
        file.display(),
        r.samples.len(),
        r.samples.len() as f64 / r.fs,
        r.fs
    );
    outln!("shaft speed f_r = {:.6} Hz ± {:.1e} Hz ({:.3} rpm; {}), mesh line {:.5} Hz (z f_r = {:.5} Hz)", f_r, est.f_r_stderr, f_r * 60.0, est.method, f_mesh, z as f64 * f_r);
    outln!(
        "{:<9} {:>4} {:>4} {:>4} {:>11} {:>10} {:>14} {:>9}",
        "kind",
        "n",
        "m",
        "k",
        "freq Hz",
        "order f_r",
        "amplitude",
        "phase rad"
    );
    for row in &rows {
        outln!(
            "{:<9} {:>4} {:>4} {:>4} {:>11.4} {:>10.4} {:>14} {:>9.4}",
            row.kind,
            row.n,
            row.m,
            row.k,
            row.freq,
            row.order_fr,
            fmt_amp(row.amplitude, unit),
            row.phase
        );
    }
    let spec = amplitude_spectrum(&r.samples, r.fs, Window::Hann);
    let fmax = a
        .fmax
        .unwrap_or(((ord.m as f64 + 0.5) * f_mesh).min(r.fs / 2.0));
    plot_spectrum(
        &spec,
        &rows,
        fmax,
        &format!("{} — amplitude spectrum", file.display()),
        unit,
        &plot,
    )?;
    obs.message(&format!("plot: {}", plot.display()));
    if let Some(j) = a.json {
        let v = serde_json::json!({ "record": file.display().to_string(), "fs": r.fs, "n_samples": r.samples.len(), "unit": unit,
            "f_r": f_r, "f_r_stderr": est.f_r_stderr, "f_mesh": f_mesh, "method": est.method, "lines": rows,
            "teeth": z, "nameplate": nameplate_json(r.nameplate.as_ref()) });
        write_json(&j, &v)?;
    }
    Ok(())
}

/// The JSON's `nameplate`: where f_r and z came from ("given", or the fit JSON's
/// `nameplate`: source "record" with the detection, its margin, the runner-up and why it
/// lost, and which values were given).
fn nameplate_json(np: Option<&pulsefit::spectrum::NameplateReport>) -> serde_json::Value {
    match np {
        None => serde_json::json!({ "source": "given" }),
        Some(n) => serde_json::to_value(n).unwrap_or(serde_json::Value::Null),
    }
}
