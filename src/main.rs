//! The `pulsefit` command line: argument parsing and printing over the library (`app`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, Result};
use clap::{Args, Parser, Subcommand};
use rayon::prelude::*;

use pulsefit::app::{self, bad_input, FitRequest, Orders, SynthRequest};
use pulsefit::records::LoadOptions;
use pulsefit::synth::{self, Preset};

/// `println!` that ends the program quietly when stdout is closed (`pulsefit spectrum F |
/// head`): a reader that has seen enough is not an error, and `println!` would panic.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($t)*) {
            quiet_exit(e);
        }
    }};
}

fn quiet_exit(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("error: cannot write to stdout: {e}");
    std::process::exit(1);
}

#[derive(Parser)]
#[command(
    name = "pulsefit",
    version,
    about = "Identify gear-pump parameters (Eq. 12 of Li et al.) from outlet-pressure records"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Metadata flags of a record (win over its sidecar TOML).
#[derive(Args, Clone, Debug, Default)]
struct RecordFlags {
    /// Sampling rate, Hz
    #[arg(long)]
    fs: Option<f64>,
    /// Nominal shaft speed, rev/min (a hint: refined from the data)
    #[arg(long)]
    rpm: Option<f64>,
    /// Tooth count z (f_z = z f_r)
    #[arg(long)]
    teeth: Option<u32>,
    /// Unit of the samples: Pa, kPa, MPa, bar, psi, raw, V, g, m/s2
    #[arg(long)]
    unit: Option<String>,
    /// Signal column (0-based) of text records
    #[arg(long)]
    column: Option<usize>,
    /// Tachometer column (0-based)
    #[arg(long)]
    tach_column: Option<usize>,
    /// Tachometer pulses per revolution
    #[arg(long)]
    tach_ppr: Option<u32>,
    /// wav: record unit per wav unit (full scale = 1 for integer formats)
    #[arg(long)]
    scale: Option<f64>,
    /// Cap on a record's file size and on what a .gz expands to, MiB (default 1024, or
    /// PULSEFIT_MAX_INPUT_MIB)
    #[arg(long)]
    max_input_mib: Option<u64>,
}

impl RecordFlags {
    fn opts(&self) -> LoadOptions {
        LoadOptions {
            fs: self.fs,
            rpm: self.rpm,
            teeth: self.teeth,
            unit: self.unit.clone(),
            column: self.column,
            tach_column: self.tach_column,
            tach_ppr: self.tach_ppr,
            scale: self.scale,
            max_bytes: self.max_input_mib.map(|m| m.saturating_mul(1 << 20)),
        }
    }
}

#[derive(Args, Clone, Copy, Debug)]
struct OrderFlags {
    /// Rotational harmonics NL
    #[arg(long, default_value_t = 6)]
    nl: usize,
    /// Mesh harmonics M
    #[arg(long, default_value_t = 6)]
    m: usize,
    /// Highest mesh order of the `mesh_high` effect
    #[arg(long, default_value_t = 10)]
    m_high: usize,
}

impl OrderFlags {
    fn orders(&self) -> Orders {
        Orders {
            nl: self.nl,
            m: self.m,
            m_high: self.m_high,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Write a record drawn from Eq. 12 with noise, and its sidecar holding the true parameters
    Synth {
        #[arg(long)]
        preset: String,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Seconds
        #[arg(long, default_value_t = synth::RIG_DURATION)]
        duration: f64,
        #[arg(long, default_value_t = synth::RIG_FS)]
        fs: f64,
        #[arg(long, default_value_t = synth::RIG_RPM)]
        rpm: f64,
        #[arg(long, default_value_t = synth::RIG_TEETH)]
        teeth: u32,
        /// Noise standard deviation, Pa
        #[arg(long, default_value_t = synth::RIG_NOISE_PA)]
        noise: f64,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// Speed estimate, harmonic and sideband table, spectrum plot
    Spectrum {
        file: PathBuf,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Plot file (.svg or .png); default FILE's name with .spectrum.svg
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Upper plot frequency, Hz (default: above the highest mesh order)
        #[arg(long)]
        fmax: Option<f64>,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// Fit the model; several files fit in parallel, one row per file
    Fit {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Comma list of effects, or a model file (TOML)
        #[arg(long, default_value = "rotation,mesh,mesh_am,mesh_fm")]
        model: String,
        /// Append effects to the model
        #[arg(long)]
        add: Vec<String>,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Healthy fit of the same pump: its mesh amplitudes are held, g_d is identified
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Start from a previous fit
        #[arg(long)]
        from: Option<PathBuf>,
        /// Summary table of a multi-record fit (CSV)
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Report directory: figures, index.html and the error ledger (single record)
        #[arg(long)]
        report: Option<PathBuf>,
        /// Pump map (JSON, from the simulator): report d_gap in µm from g_d
        #[arg(long)]
        map: Option<PathBuf>,
        /// Backend of the batch screen before each LM window (LM itself is CPU f64)
        #[arg(long, default_value = "auto")]
        backend: String,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// Simulate the lumped-parameter pump (not Eq. 12): a record and its physical truth
    Simulate {
        /// Pump description (TOML), e.g. data/pumps/cbw10.toml
        #[arg(long)]
        pump: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Side clearance, m (default: the pump file's healthy value)
        #[arg(long)]
        d_gap: Option<f64>,
        /// Broken-tooth severity: fraction of the tooth's tip height lost, 0..1
        #[arg(long, default_value_t = 0.0)]
        breakage: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value_t = 30.0)]
        duration: f64,
        /// Sensor noise std, Pa
        #[arg(long, default_value_t = 1000.0)]
        noise: f64,
        #[arg(long, default_value_t = 20480.0)]
        fs: f64,
    },
    /// Where the model fails: overlays, spectra, residual folded on angle, error budget, ledger
    Compare {
        file: PathBuf,
        #[arg(long, default_value = "rotation,mesh,mesh_am,mesh_fm")]
        model: String,
        #[arg(long)]
        add: Vec<String>,
        /// Take this fit instead of fitting now
        #[arg(long)]
        from: Option<PathBuf>,
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Report directory (index.html, figures, ledger)
        #[arg(long)]
        report: PathBuf,
        /// Overlay time range START:END in seconds (default: the first 4 revolutions)
        #[arg(long)]
        time_range: Option<String>,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// Which effect is missing, ranked by how far adding it lowers the error (ΔBIC)
    Diagnose {
        file: PathBuf,
        #[arg(long, default_value = "rotation,mesh,mesh_am,mesh_fm")]
        model: String,
        #[arg(long)]
        add: Vec<String>,
        #[arg(long)]
        from: Option<PathBuf>,
        #[arg(long)]
        reference: Option<PathBuf>,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Also write the report (with the diagnosis) here
        #[arg(long)]
        report: Option<PathBuf>,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// The main job on a data directory: fit, diagnose, add the missing effect, refit, ledger
    Walk {
        #[arg(default_value = "data")]
        data: PathBuf,
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// How J and each mesh harmonic respond to each fault parameter around the fit; correlations
    Sensitivity {
        file: PathBuf,
        /// Fit to study (default: fit now with --model)
        #[arg(long)]
        from: Option<PathBuf>,
        #[arg(long, default_value = "")]
        model: String,
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Comma list of parameters to profile (default: the fault parameters of the model)
        #[arg(long)]
        params: Option<String>,
        /// Half-width of each profile, relative to the value
        #[arg(long, default_value_t = 0.25)]
        span: f64,
        #[arg(long, default_value_t = 21)]
        points: usize,
        /// Output directory
        #[arg(long, default_value = "sensitivity")]
        out: PathBuf,
        #[arg(long, default_value = "auto")]
        backend: String,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
    /// Evaluate every grid candidate (GPU or CPU batch), refine the K best, write the error surface
    Grid {
        file: PathBuf,
        #[arg(
            long,
            default_value = "rotation,mesh,mesh_am,mesh_fm,breakage_shift,breakage_pulse"
        )]
        model: String,
        #[arg(long)]
        add: Vec<String>,
        /// Grid axis NAME=LO:HI:COUNT (public units), repeatable
        #[arg(long, required = true)]
        vary: Vec<String>,
        /// Refine the K best candidates with Levenberg–Marquardt
        #[arg(long, default_value_t = 4)]
        refine: usize,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Error surface CSV (default FILE.grid.csv)
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Error surface picture, .svg or .png (default FILE.grid.svg)
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Start from this fit instead of fitting first
        #[arg(long)]
        from: Option<PathBuf>,
        #[arg(long)]
        reference: Option<PathBuf>,
        #[arg(long, default_value = "auto")]
        backend: String,
        #[command(flatten)]
        rec: RecordFlags,
        #[command(flatten)]
        orders: OrderFlags,
    },
}

fn main() -> ExitCode {
    // Mesa's Vulkan WSI probes Wayland and prints an error when XDG_RUNTIME_DIR is unset
    // (headless machines); give it a private directory so stderr stays clean.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let d = std::env::temp_dir().join("pulsefit-xdg");
        if std::fs::create_dir_all(&d).is_ok() {
            std::env::set_var("XDG_RUNTIME_DIR", &d);
        }
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // A panic is a bug: one line on stderr and exit 1, never a backtrace dump. The hook only
    // keeps the message: a panic caught on purpose (the wav decoder's guard) prints nothing.
    static PANIC: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut p) = PANIC.lock() {
            *p = Some(format!("{}{at}", msg.replace('\n', " ")));
        }
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli))) {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::from(if app::is_input_error(&e) { 2 } else { 1 })
        }
        Err(_) => {
            let what = PANIC
                .lock()
                .ok()
                .and_then(|p| p.clone())
                .unwrap_or_default();
            eprintln!("error: internal error: {what}");
            ExitCode::from(1)
        }
    }
}

fn one_line(e: &anyhow::Error) -> String {
    let mut s = e.to_string();
    if let Some(c) = e.chain().nth(1) {
        if !s.contains(&c.to_string()) {
            s = format!("{s}: {c}");
        }
    }
    s.replace('\n', " ")
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Synth {
            preset,
            out,
            seed,
            duration,
            fs,
            rpm,
            teeth,
            noise,
            orders,
        } => {
            let preset = Preset::parse(&preset).ok_or_else(|| {
                bad_input(format!(
                    "unknown preset '{preset}' (healthy, wear, breakage)"
                ))
            })?;
            app::check_outputs(
                &[],
                &[
                    ("--out".into(), out.clone()),
                    (
                        "the sidecar of --out".into(),
                        pulsefit::records::sidecar_path(&out),
                    ),
                ],
            )?;
            let n = app::synth_record(&SynthRequest {
                preset,
                out: out.clone(),
                seed,
                duration,
                fs,
                rpm,
                teeth,
                noise,
                orders: orders.orders(),
            })?;
            outln!(
                "wrote {} ({n} samples, {:.1} s at {fs} Hz, preset {}) and its sidecar",
                out.display(),
                n as f64 / fs,
                preset.name()
            );
            Ok(())
        }
        Cmd::Spectrum {
            file,
            json,
            plot,
            fmax,
            rec,
            orders,
        } => cmd_spectrum(file, json, plot, fmax, rec, orders),
        Cmd::Sensitivity {
            file,
            from,
            model,
            reference,
            params,
            span,
            points,
            out,
            backend,
            rec,
            orders,
        } => {
            let backend = parse_backend(&backend)?;
            app::check_profile(span, points)?;
            let mut ins = app::record_inputs(&file);
            ins.extend(named("--from", &from));
            ins.extend(named("--reference", &reference));
            let outs: Vec<(String, PathBuf)> = [
                "sensitivity.json",
                "profiles.csv",
                "profiles.svg",
                "correlation.svg",
            ]
            .iter()
            .map(|n| (format!("--out {}", out.display()), out.join(n)))
            .collect();
            app::check_outputs(&ins, &outs)?;
            let (r, ord) = open(&file, &rec, &orders)?;
            let from = from.as_deref().map(app::read_fit_json).transpose()?;
            if from.is_none() && model.is_empty() {
                return Err(bad_input(
                    "sensitivity: give --from FIT.json or --model SPEC",
                ));
            }
            let req = FitRequest {
                spec: model,
                orders: ord,
                reference: reference.as_deref().map(app::read_fit_json).transpose()?,
                from,
                hold: Default::default(),
                progress: true,
                screen: None,
            };
            let params = params.map(|p| {
                p.split(',')
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .collect()
            });
            for l in app::sensitivity_record(&r, &req, params, span, points, backend, &out)? {
                outln!("{l}");
            }
            Ok(())
        }
        Cmd::Simulate {
            pump,
            out,
            d_gap,
            breakage,
            seed,
            duration,
            noise,
            fs,
        } => {
            app::check_synth_size("simulate", duration, fs)?;
            if !(noise.is_finite() && noise >= 0.0) {
                return Err(bad_input(format!(
                    "simulate: --noise {noise} Pa must be finite and ≥ 0"
                )));
            }
            if !(0.0..=1.0).contains(&breakage) {
                return Err(bad_input(format!(
                    "simulate: --breakage {breakage} must be in [0, 1]"
                )));
            }
            if let Some(d) = d_gap {
                if !(d.is_finite() && d > 0.0 && d < 1e-3) {
                    return Err(bad_input(format!(
                        "simulate: --d-gap {d} m must be positive and below 1 mm"
                    )));
                }
            }
            app::check_outputs(
                &[("--pump".into(), pump.clone())],
                &[
                    ("--out".into(), out.clone()),
                    (
                        "the sidecar of --out".into(),
                        pulsefit::records::sidecar_path(&out),
                    ),
                ],
            )?;
            let opts = pulsefit::physics::SimOptions {
                d_gap,
                breakage,
                seed,
                duration,
                noise_pa: noise,
                fs,
                ..Default::default()
            };
            let r = pulsefit::physics::maps::simulate_record(&pump, &opts, &out)?;
            outln!(
                "wrote {} ({} samples at {} Hz): d_gap {:.1} µm, breakage {:.2}, mean pressure {:.4} MPa, f_r {:.4} Hz, z {}",
                out.display(),
                r.pressure.len(),
                r.fs,
                r.d_gap * 1e6,
                r.breakage,
                r.mean_pressure / 1e6,
                r.f_r,
                r.teeth
            );
            Ok(())
        }
        Cmd::Walk { data, out } => app::walk(&data, &out, &|l| outln!("{l}")),
        Cmd::Compare {
            file,
            model,
            add,
            from,
            reference,
            report,
            time_range,
            rec,
            orders,
        } => {
            let tr = time_range
                .as_deref()
                .map(app::parse_time_range)
                .transpose()?;
            let (r, ord) = open(&file, &rec, &orders)?;
            let spec = add
                .iter()
                .fold(model, |s, a| pulsefit::model::spec::add_effect(&s, a));
            let req = FitRequest {
                spec: spec.clone(),
                orders: ord,
                reference: reference.as_deref().map(app::read_fit_json).transpose()?,
                from: from.as_deref().map(app::read_fit_json).transpose()?,
                hold: Default::default(),
                progress: true,
                screen: None,
            };
            let (m, fit, fresh) = app::fit_or_from(&r, &req)?;
            let spec = if req.from.is_some() {
                fit.result.model.join(",")
            } else {
                spec
            };
            let s = app::report_fit(&r, &spec, &m, &fit, &report, fresh, None, tr)?;
            outln!(
                "{}: model {spec}: rel error {:.4} % (residual {:.2}× the noise floor)",
                file.display(),
                100.0 * fit.result.rel_error,
                s.budget.over_noise
            );
            let mut bands = s.budget.bands.clone();
            bands.sort_by(|a, b| b.share.total_cmp(&a.share));
            outln!(
                "  {:<24} {:>8} {:>10}",
                "band (largest shares)",
                "share",
                "× noise"
            );
            for b in bands.iter().take(8) {
                outln!(
                    "  {:<24} {:>7.2}% {:>10.2}",
                    b.band,
                    100.0 * b.share,
                    b.over_noise
                );
            }
            outln!("report: {}", s.index.display());
            Ok(())
        }
        Cmd::Diagnose {
            file,
            model,
            add,
            from,
            reference,
            json,
            report,
            rec,
            orders,
        } => {
            let mut ins = app::record_inputs(&file);
            ins.extend(named("--from", &from));
            ins.extend(named("--reference", &reference));
            app::check_outputs(&ins, &named("--json", &json))?;
            let (r, ord) = open(&file, &rec, &orders)?;
            let spec = add
                .iter()
                .fold(model, |s, a| pulsefit::model::spec::add_effect(&s, a));
            let reference = reference.as_deref().map(app::read_fit_json).transpose()?;
            let req = FitRequest {
                spec: spec.clone(),
                orders: ord,
                reference: reference.clone(),
                from: from.as_deref().map(app::read_fit_json).transpose()?,
                hold: Default::default(),
                progress: true,
                screen: None,
            };
            let (m, fit, fresh) = app::fit_or_from(&r, &req)?;
            let spec = if req.from.is_some() {
                fit.result.model.join(",")
            } else {
                spec
            };
            eprintln!("diagnose: residual lines, signatures, candidate refits …");
            let d = app::diagnose_fit(&r, &spec, &m, &fit, reference.as_ref())?;
            outln!("{}", d.summary);
            outln!(
                "model {spec}: rel error {:.4} %, noise floor {:.4} %",
                100.0 * d.rel_error,
                100.0 * d.noise_floor_rel
            );
            if !d.suggestions.is_empty() {
                outln!(
                    "{:<16} {:>14} {:>14}  evidence",
                    "effect",
                    "error after",
                    "ΔBIC"
                );
                for sg in &d.suggestions {
                    outln!(
                        "{:<16} {:>13.4}% {:>14.1}  {}",
                        sg.effect,
                        100.0 * sg.rel_error_after,
                        sg.delta_bic,
                        sg.evidence
                    );
                }
                outln!(
                    "next: pulsefit fit {} --model {} --add {}",
                    file.display(),
                    spec,
                    d.suggestions[0].effect
                );
            }
            if !d.unexplained.is_empty() {
                outln!("unexplained lines ({}):", d.unexplained.len());
                outln!(
                    "{:>11} {:>10} {:>10} {:>14}  name",
                    "freq Hz",
                    "order f_r",
                    "order f_z",
                    "amplitude"
                );
                for u in d.unexplained.iter().take(20) {
                    outln!(
                        "{:>11.4} {:>10.4} {:>10.4} {:>14.4e}  {}",
                        u.freq_hz,
                        u.order_fr,
                        u.order_fz,
                        u.amplitude_pa,
                        u.name
                    );
                }
            }
            if let Some(j) = json {
                write_json(&j, &d)?;
            }
            if let Some(dir) = report {
                let s = app::report_fit(&r, &spec, &m, &fit, &dir, fresh, Some(&d), None)?;
                outln!("report: {}", s.index.display());
            }
            Ok(())
        }
        Cmd::Grid {
            file,
            model,
            add,
            vary,
            refine,
            json,
            csv,
            plot,
            from,
            reference,
            backend,
            rec,
            orders,
        } => {
            let backend = parse_backend(&backend)?;
            let axes = vary
                .iter()
                .map(|v| pulsefit::grid::Axis::parse(v).map_err(|e| bad_input(e.to_string())))
                .collect::<Result<Vec<_>>>()?;
            app::check_axes(&axes, None)?;
            let csv =
                csv.unwrap_or_else(|| app::default_output(&file, json.as_deref(), "grid.csv"));
            let plot =
                plot.unwrap_or_else(|| app::default_output(&file, json.as_deref(), "grid.svg"));
            let mut ins = app::record_inputs(&file);
            ins.extend(named("--from", &from));
            ins.extend(named("--reference", &reference));
            let mut outs = named("--json", &json);
            outs.push(("--csv".into(), csv.clone()));
            outs.push(("--plot".into(), plot.clone()));
            app::check_outputs(&ins, &outs)?;
            app::check_plot_path("--plot", &plot)?;
            let (r, ord) = open(&file, &rec, &orders)?;
            let spec = add.iter().fold(model, |s, a| format!("{s},{a}"));
            // the axes against the model before the start fit (unknown or held names)
            let m = app::build_model(&spec, app::config_for(&r, ord)?)?;
            app::check_axes(&axes, Some(&m))?;
            let req = app::GridRequest {
                fit: FitRequest {
                    spec,
                    orders: ord,
                    reference: reference.as_deref().map(app::read_fit_json).transpose()?,
                    from: from.as_deref().map(app::read_fit_json).transpose()?,
                    hold: Default::default(),
                    progress: true,
                    screen: None,
                },
                axes,
                refine,
                backend,
                csv,
                plot,
            };
            let out = app::grid_record(&r, &req)?;
            for l in &out.summary {
                outln!("{l}");
            }
            if let Some(j) = json {
                write_json(&j, &out.json)?;
            }
            Ok(())
        }
        Cmd::Fit {
            files,
            model,
            add,
            json,
            reference,
            from,
            summary,
            report,
            map,
            backend,
            rec,
            orders,
        } => {
            let files = app::expand_inputs(&files)?;
            let mut ins: Vec<(String, PathBuf)> =
                files.iter().flat_map(|f| app::record_inputs(f)).collect();
            ins.extend(named("--from", &from));
            ins.extend(named("--reference", &reference));
            ins.extend(named("--map", &map));
            let mut outs = named("--json", &json);
            outs.extend(named("--summary", &summary));
            app::check_outputs(&ins, &outs)?;
            if report.is_some() && files.len() != 1 {
                return Err(bad_input(format!(
                    "--report takes one record (got {})",
                    files.len()
                )));
            }
            let map = map
                .as_deref()
                .map(pulsefit::physics::maps::load_map)
                .transpose()?;
            let (screen, why) = pulsefit::batch::SharedBatch::select(parse_backend(&backend)?)
                .map_err(|e| anyhow!("fit: {e}"))?;
            eprintln!("fit: batch screen on {why}; Levenberg–Marquardt on the CPU in f64");
            let mut spec = model;
            for a in add {
                spec = format!("{spec},{a}");
            }
            let req = FitRequest {
                spec,
                orders: orders.orders(),
                reference: reference.as_deref().map(app::read_fit_json).transpose()?,
                from: from.as_deref().map(app::read_fit_json).transpose()?,
                hold: Default::default(),
                progress: files.len() == 1,
                screen: Some(screen),
            };
            if let Some(dir) = report {
                let (r, _) = open(&files[0], &rec, &orders)?;
                let (m, mut o) = app::fit_record(&r, &req)?;
                add_d_gap(&mut o.result, map.as_ref());
                for w in o.result.warnings.iter().filter(|w| !r.warnings.contains(w)) {
                    eprintln!("warning: {w}");
                }
                print_fit(&o.result);
                let s = app::report_fit(&r, &req.spec, &m, &o, &dir, true, None, None)?;
                if let Some(j) = json {
                    write_json(&j, &o.result)?;
                }
                outln!(
                    "report: {} (ledger: {} steps)",
                    s.index.display(),
                    s.ledger_steps
                );
                return Ok(());
            }
            cmd_fit(files, req, json, summary, rec, map.as_ref())
        }
    }
}

fn cmd_spectrum(
    file: PathBuf,
    json: Option<PathBuf>,
    plot: Option<PathBuf>,
    fmax: Option<f64>,
    rec: RecordFlags,
    orders: OrderFlags,
) -> Result<()> {
    use pulsefit::spectrum::{
        amplitude_spectrum, estimate_speed, line_table, plot_spectrum, Window,
    };
    if let Some(f) = fmax {
        if !(f.is_finite() && f > 0.0) {
            return Err(bad_input(format!(
                "--fmax {f} Hz must be positive and finite"
            )));
        }
    }
    let plot = plot.unwrap_or_else(|| app::default_output(&file, json.as_deref(), "spectrum.svg"));
    let mut outs = named("--json", &json);
    outs.push(("--plot".into(), plot.clone()));
    app::check_outputs(&app::record_inputs(&file), &outs)?;
    app::check_plot_path("--plot", &plot)?;
    let (r, ord) = open(&file, &rec, &orders)?;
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
    outln!("shaft speed f_r = {:.6} Hz ± {:.1e} ({:.3} rpm; {}), mesh line {:.5} Hz (z f_r = {:.5} Hz)", f_r, est.f_r_stderr, f_r * 60.0, est.method, f_mesh, z as f64 * f_r);
    outln!(
        "{:<9} {:>4} {:>4} {:>4} {:>11} {:>10} {:>14} {:>9}",
        "kind",
        "n",
        "m",
        "k",
        "freq Hz",
        "order f_r",
        "amplitude",
        "phase"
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
    let fmax = fmax.unwrap_or(((ord.m as f64 + 0.5) * f_mesh).min(r.fs / 2.0));
    plot_spectrum(
        &spec,
        &rows,
        fmax,
        &format!("{} — amplitude spectrum", file.display()),
        unit,
        &plot,
    )?;
    eprintln!("plot: {}", plot.display());
    if let Some(j) = json {
        let v = serde_json::json!({ "record": file.display().to_string(), "fs": r.fs, "n_samples": r.samples.len(), "unit": unit,
            "f_r": f_r, "f_r_stderr": est.f_r_stderr, "f_mesh": f_mesh, "method": est.method, "lines": rows });
        write_json(&j, &v)?;
    }
    Ok(())
}

/// Load a record and run the checks every command makes before work (see
/// `app::check_record`); prints the record's warnings. Returns the orders to use.
fn open(
    file: &std::path::Path,
    rec: &RecordFlags,
    orders: &OrderFlags,
) -> Result<(pulsefit::records::Record, Orders)> {
    let mut r = app::load_record(file, &rec.opts())?;
    let o = app::check_record(&mut r, orders.orders())?;
    warn(&r);
    Ok((r, o))
}

/// (what, path) for `app::check_outputs`.
fn named(what: &str, p: &Option<PathBuf>) -> Vec<(String, PathBuf)> {
    p.iter().map(|p| (what.to_string(), p.clone())).collect()
}

fn write_json(path: &std::path::Path, v: &impl serde::Serialize) -> Result<()> {
    app::write_file(path, serde_json::to_string_pretty(v)?.as_bytes())
}

fn warn(r: &pulsefit::records::Record) {
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
}

fn parse_backend(s: &str) -> Result<pulsefit::batch::BackendKind> {
    pulsefit::batch::BackendKind::parse(s)
        .ok_or_else(|| bad_input(format!("unknown backend '{s}' (auto, gpu, cpu)")))
}

fn fmt_amp(v: f64, unit: &str) -> String {
    if unit == "Pa" {
        format!("{:.4} kPa", v / 1e3)
    } else {
        format!("{v:.4e} {unit}")
    }
}

/// With a pump map, add the side clearance d_gap (m) inverted from g_d to the fit's
/// parameters (and its standard error).
fn add_d_gap(
    res: &mut pulsefit::fit::driver::FitResult,
    map: Option<&pulsefit::physics::maps::PumpMap>,
) {
    if let Some(m) = map {
        match pulsefit::physics::maps::d_gap_from_fit(&m.clearance, res) {
            Some((d, se)) => {
                res.params.insert("d_gap".into(), d);
                res.stderr.insert("d_gap".into(), se);
            }
            None if res.params.contains_key("g_d") => res.warnings.push(format!(
                "g_d = {:.5} is outside the pump map of {}: no d_gap",
                res.params["g_d"], m.pump_name
            )),
            None => {}
        }
    }
}

fn cmd_fit(
    files: Vec<PathBuf>,
    req: FitRequest,
    json: Option<PathBuf>,
    summary: Option<PathBuf>,
    rec: RecordFlags,
    map: Option<&pulsefit::physics::maps::PumpMap>,
) -> Result<()> {
    let opts = rec.opts();
    let many = files.len() > 1;
    let bar = if many {
        Some(indicatif::ProgressBar::new(files.len() as u64))
    } else {
        None
    };
    // Records fit in parallel; a bad record is reported and listed, and the run fails.
    let results: Vec<(PathBuf, Result<pulsefit::fit::driver::FitResult>)> = files
        .par_iter()
        .map(|f| {
            let r = app::load_record(f, &opts).and_then(|mut rec| {
                app::check_record(&mut rec, req.orders)?;
                app::fit_record(&rec, &req).map(|(_, o)| {
                    let mut r = o.result;
                    add_d_gap(&mut r, map);
                    // the record's warnings and the fit's own, once
                    for w in &r.warnings {
                        eprintln!("warning: {}: {w}", r.record);
                    }
                    r
                })
            });
            if let Some(b) = &bar {
                b.inc(1);
            }
            (f.clone(), r)
        })
        .collect();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if !many {
        if let Some((_, Err(_))) = results.first() {
            // keep the error's kind (input or internal) for the exit code
            let (_, r) = results.into_iter().next().unwrap();
            return Err(r.unwrap_err());
        }
    }
    let mut ok = Vec::new();
    let mut failed: Vec<(String, String)> = Vec::new();
    let mut all_input = true;
    for (f, r) in &results {
        match r {
            Ok(res) => ok.push(res.clone()),
            Err(e) => {
                all_input &= app::is_input_error(e);
                let msg = one_line(e);
                let name = f.display().to_string();
                if msg.contains(&name) {
                    eprintln!("error: {msg}")
                } else {
                    eprintln!("error: {name}: {msg}")
                }
                failed.push((name, msg));
            }
        }
    }
    if !many {
        if let Some(res) = ok.first() {
            print_fit(res);
        }
    } else {
        outln!(
            "{:<32} {:>12} {:>11} {:>12} {:>10} {:>10}",
            "record",
            "f_r Hz",
            "rel_error",
            "a_h1",
            "g_d",
            "k_m Hz²"
        );
        for res in &ok {
            let g = |k: &str| {
                res.params
                    .get(k)
                    .map(|v| format!("{v:.5}"))
                    .unwrap_or_else(|| "-".into())
            };
            outln!(
                "{:<32} {:>12.6} {:>11.4e} {:>12} {:>10} {:>10}",
                res.record,
                res.params["f_r"],
                res.rel_error,
                fmt_amp(*res.params.get("a_h1").unwrap_or(&0.0), &res.unit),
                g("g_d"),
                g("k_m")
            );
        }
        for (name, _) in &failed {
            outln!("{name:<32} failed (see stderr)");
        }
    }
    // nothing is written when no record could be fitted (earlier results stay)
    if ok.is_empty() {
        let msg = format!("no record could be fitted ({} failed)", failed.len());
        return Err(if all_input {
            bad_input(msg)
        } else {
            anyhow!(msg)
        });
    }
    if let Some(j) = json {
        if many {
            // input order; a failed record is {"record", "error"} in its place
            let mut arr = Vec::new();
            let mut k = 0;
            for (f, r) in &results {
                match r {
                    Ok(_) => {
                        arr.push(serde_json::to_value(&ok[k])?);
                        k += 1;
                    }
                    Err(e) => arr.push(serde_json::json!({
                        "record": f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                        "path": f.display().to_string(),
                        "error": one_line(e),
                    })),
                }
            }
            write_json(&j, &arr)?;
        } else {
            write_json(&j, &ok[0])?;
        }
    }
    if let Some(s) = summary {
        app::write_summary_csv(&s, &ok, &failed)?;
    }
    if !failed.is_empty() {
        let names: Vec<&str> = failed.iter().map(|f| f.0.as_str()).collect();
        let msg = format!(
            "{} of {} records failed: {}",
            failed.len(),
            results.len(),
            names.join(", ")
        );
        return Err(if all_input {
            bad_input(msg)
        } else {
            anyhow!(msg)
        });
    }
    Ok(())
}

fn print_fit(res: &pulsefit::fit::driver::FitResult) {
    outln!(
        "{}: model {} ({} free parameters), {} samples at {} Hz",
        res.record,
        res.model.join(","),
        res.n_free_params,
        res.n_samples,
        res.fs
    );
    outln!(
        "J = {:.6e} {}², rel error = {:.4} %, BIC = {:.1}, {} LM iterations in {:.1} s",
        res.j,
        res.unit,
        res.rel_error * 100.0,
        res.bic,
        res.iterations,
        res.seconds
    );
    if res.screened > 0 {
        outln!(
            "batch screen: {} candidates in {:.2} s on {}; it changed the fit in {} window(s)",
            res.screened,
            res.screen_seconds,
            res.backend,
            res.screen_moves
        );
    }
    if let Some(g) = &res.global_search {
        outln!(
            "global search: {} profiled candidates over f_r {:.4}–{:.4} Hz in {:.2} s ({} stages, last window {:.2} s, {} basin(s) to LM){}",
            g.candidates,
            g.f_r_range.0,
            g.f_r_range.1,
            g.seconds,
            g.stages,
            g.window_s,
            g.basins,
            if g.better_basin {
                "; it found a better basin than the spectral start"
            } else {
                ""
            }
        );
    }
    outln!("{:<10} {:>22} {:>16}", "parameter", "value", "std. error");
    let unit_of = |k: &str| -> &str {
        if k == "f_r" {
            "Hz"
        } else if k == "k_m" {
            "Hz^2"
        } else if k.starts_with("psi")
            || k.starts_with("zeta")
            || k.starts_with("theta")
            || k == "phi"
            || k.starts_with("beta")
        {
            "rad"
        } else if k.starts_with("k_km") {
            "Pa/Hz^2"
        } else if k == "g_d" || k.starts_with("kappa") {
            "1"
        } else {
            "Pa"
        }
    };
    for (k, v) in &res.params {
        if k == "d_gap" {
            outln!(
                "{:<10} {:>22} {:>16}  (from g_d through the pump map)",
                k,
                format!("{:.3} µm", v * 1e6),
                format!(
                    "{:.3e} µm",
                    res.stderr.get(k).copied().unwrap_or(f64::NAN) * 1e6
                )
            );
            continue;
        }
        let u = unit_of(k);
        let u = if u == "Pa" && res.unit != "Pa" {
            res.unit.as_str()
        } else {
            u
        };
        let fixed = if res.fixed.contains(k) { " (held)" } else { "" };
        let se = if res.at_bound.contains(k) {
            "at bound".to_string()
        } else {
            format!("{:.3e}", res.stderr.get(k).copied().unwrap_or(f64::NAN))
        };
        outln!("{:<10} {:>22} {:>16}{fixed}", k, app::fmt_value(u, *v), se);
    }
}
