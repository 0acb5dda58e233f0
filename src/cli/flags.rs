//! Flag groups shared by the subcommands (flattened once): a record's metadata, the model
//! orders, and the model flags that build the one [`FitRequest`] every fitting command uses.
//! Named values (`--backend`, `--preset`) are parsed here and listed in `--help`.

use std::ffi::OsStr;
use std::path::PathBuf;

use anyhow::Result;
use clap::builder::{PossibleValue, TypedValueParser};
use clap::Args;

use pulsefit::app::{FitRequest, Orders};
use pulsefit::batch::BackendKind;
use pulsefit::observe::Obs;
use pulsefit::records::LoadOptions;
use pulsefit::spectrum::NameplateSearch;

/// The nominal model of the fitting commands (the library's one list).
pub use pulsefit::model::NOMINAL;

/// `--model`'s help: the default and the catalog's names, read from the catalog.
fn model_help() -> String {
    format!(
        "Comma list of effects, or a model file (TOML) [default: {NOMINAL} (grid adds \
         breakage_shift,breakage_pulse); with --from, diagnose, compare, grid and sensitivity take \
         that fit's own model] [effects: {}]",
        pulsefit::model::CATALOG.join(", ")
    )
}

/// `--add`'s help, with the catalog's names.
fn add_help() -> String {
    format!(
        "Append an effect (a catalog name or a model file) to the model (repeatable; one \
         already there is not added twice) [effects: {}]",
        pulsefit::model::CATALOG.join(", ")
    )
}

/// Metadata flags of a record (win over its sidecar TOML).
#[derive(Args, Clone, Debug, Default)]
pub struct RecordFlags {
    /// Sampling rate, Hz
    #[arg(long)]
    pub fs: Option<f64>,
    /// Nominal shaft speed, rev/min (a hint: refined from the data)
    #[arg(long)]
    pub rpm: Option<f64>,
    /// Tooth count z (f_z = z f_r)
    #[arg(long)]
    pub teeth: Option<u32>,
    /// Unit of the samples: Pa, kPa, MPa, bar, psi, raw, V, g, m/s2
    #[arg(long)]
    pub unit: Option<String>,
    /// Signal column (0-based) of text records
    #[arg(long)]
    pub column: Option<usize>,
    /// Tachometer column (0-based)
    #[arg(long)]
    pub tach_column: Option<usize>,
    /// TDMS/.mat: the signal channel (TDMS group/channel or channel name; a .mat variable),
    /// by name or 0-based index
    #[arg(long)]
    pub channel: Option<String>,
    /// TDMS/.mat: the tachometer channel, by name or 0-based index (needs --tach-ppr)
    #[arg(long)]
    pub tach_channel: Option<String>,
    /// Tachometer pulses per revolution
    #[arg(long)]
    pub tach_ppr: Option<u32>,
    /// wav: record unit per wav unit (full scale = 1 for integer formats)
    #[arg(long)]
    pub scale: Option<f64>,
    /// Cap on a record's file size and on what a .gz expands to, MiB (default 1024, or
    /// PULSEFIT_MAX_INPUT_MIB)
    #[arg(long)]
    pub max_input_mib: Option<u64>,
    /// Without --rpm (or sidecar rpm, tachometer): the shaft-speed range searched in the
    /// record, Hz [default: 5:60]
    #[arg(long, value_name = "LO:HI")]
    pub speed_range: Option<String>,
    /// Without --teeth (or sidecar teeth): the tooth-count range searched in the record
    /// [default: 5:60]
    #[arg(long, value_name = "LO:HI")]
    pub teeth_range: Option<String>,
}

impl RecordFlags {
    /// The nameplate search of `--speed-range` / `--teeth-range` (None: neither given, the
    /// defaults). Checked here: a bad range is refused before any work.
    pub fn nameplate_search(&self) -> Result<Option<NameplateSearch>> {
        if self.speed_range.is_none() && self.teeth_range.is_none() {
            return Ok(None);
        }
        let mut s = NameplateSearch::default();
        if let Some(r) = &self.speed_range {
            s.f_r_range = parse_range::<f64>("--speed-range", r)?;
        }
        if let Some(r) = &self.teeth_range {
            s.z_range = parse_range::<u32>("--teeth-range", r)?;
        }
        pulsefit::app::check_nameplate_search(&s)?;
        Ok(Some(s))
    }

    pub fn opts(&self) -> LoadOptions {
        LoadOptions {
            fs: self.fs,
            rpm: self.rpm,
            teeth: self.teeth,
            unit: self.unit.clone(),
            column: self.column,
            tach_column: self.tach_column,
            channel: self.channel.clone(),
            tach_channel: self.tach_channel.clone(),
            tach_ppr: self.tach_ppr,
            scale: self.scale,
            max_bytes: self.max_input_mib.map(|m| m.saturating_mul(1 << 20)),
        }
    }
}

/// `LO:HI` of a range flag.
fn parse_range<T: std::str::FromStr>(flag: &str, s: &str) -> Result<(T, T)> {
    let bad = || pulsefit::app::bad_input(format!("{flag} '{s}': expected LO:HI"));
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

/// Model orders.
#[derive(Args, Clone, Copy, Debug)]
pub struct OrderFlags {
    /// Rotational harmonics NL
    #[arg(long, default_value_t = 6)]
    pub nl: usize,
    /// Mesh harmonics M
    #[arg(long, default_value_t = 6)]
    pub m: usize,
    /// Highest mesh order of the `mesh_high` effect
    #[arg(long, default_value_t = 10)]
    pub m_high: usize,
}

impl OrderFlags {
    pub fn orders(&self) -> Orders {
        Orders {
            nl: self.nl,
            m: self.m,
            m_high: self.m_high,
        }
    }
}

/// The model flags of every fitting command (fit, compare, diagnose, grid, sensitivity).
#[derive(Args, Clone, Debug)]
pub struct ModelFlags {
    #[arg(long, help = model_help())]
    pub model: Option<String>,
    #[arg(long, help = add_help())]
    pub add: Vec<String>,
    /// Start from a previous fit (its JSON) instead of the spectrum
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Healthy fit of the same pump (JSON): its mesh amplitudes are held, g_d is identified
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Batch backend: the screen before each LM window, and grid/sensitivity evaluation
    /// (Levenberg–Marquardt itself is CPU f64)
    #[arg(long, default_value = "auto", value_parser = Named::<BackendKind>::new())]
    pub backend: BackendKind,
    #[command(flatten)]
    pub orders: OrderFlags,
}

impl ModelFlags {
    /// The fit request of this command, built once: `default_model` unless `--model`,
    /// each `--add` appended, the fit JSONs read, the batch screen opened on `--backend`.
    /// Prints which device runs the screen (a note: quiet with `--quiet`).
    pub fn request(&self, cmd: &str, default_model: &str, obs: &Obs) -> Result<FitRequest> {
        let model = self.model.as_deref().unwrap_or(default_model);
        let (mut req, why) = FitRequest::new(model, &self.add, self.orders.orders())
            .reference(self.reference.as_deref())?
            .start_from(self.from.as_deref())?
            .backend(Some(self.backend))
            .map_err(|e| anyhow::anyhow!("{cmd}: {e}"))?;
        // an empty default: the --from fit's own model, with each --add
        if model.is_empty() {
            if let Some(prev) = &req.from {
                req.spec = FitRequest::new(&prev.spec(), &self.add, self.orders.orders()).spec;
            }
        }
        if let Some(why) = why {
            obs.message(&format!(
                "{cmd}: batch screen on {why}; Levenberg–Marquardt on the CPU in f64"
            ));
        }
        Ok(req.observed(obs.clone()))
    }
}

/// A value with a fixed list of names (`--backend`, `--preset`): the names are listed in
/// `--help`, and a wrong one is refused with the list.
pub trait NamedValue: Clone + Send + Sync + 'static {
    const WHAT: &'static str;
    const NAMES: &'static [&'static str];
    fn parse(s: &str) -> Option<Self>;
}

impl NamedValue for BackendKind {
    const WHAT: &'static str = "backend";
    const NAMES: &'static [&'static str] = &["auto", "gpu", "cpu"];
    fn parse(s: &str) -> Option<Self> {
        BackendKind::parse(s)
    }
}

impl NamedValue for pulsefit::grid::Surface {
    const WHAT: &'static str = "surface";
    const NAMES: &'static [&'static str] = &["profile", "slice", "model"];
    fn parse(s: &str) -> Option<Self> {
        pulsefit::grid::Surface::parse(s)
    }
}

impl NamedValue for pulsefit::synth::Preset {
    const WHAT: &'static str = "preset";
    const NAMES: &'static [&'static str] = &["healthy", "wear", "breakage"];
    fn parse(s: &str) -> Option<Self> {
        pulsefit::synth::Preset::parse(s)
    }
}

#[derive(Clone)]
pub struct Named<T>(std::marker::PhantomData<T>);

impl<T> Named<T> {
    pub fn new() -> Self {
        Named(std::marker::PhantomData)
    }
}

impl<T: NamedValue> TypedValueParser for Named<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<T, clap::Error> {
        let s = value.to_string_lossy();
        T::parse(&s).ok_or_else(|| {
            clap::Error::raw(
                clap::error::ErrorKind::InvalidValue,
                format!("unknown {} '{s}' ({})\n", T::WHAT, T::NAMES.join(", ")),
            )
            .with_cmd(cmd)
        })
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(T::NAMES.iter().map(PossibleValue::new)))
    }
}
