//! Diagnosis of a fitted record ("close the loop", INTERFACE.md `diagnose`): where the
//! residual still has structure, which catalog effect the model lacks, and by how much
//! adding it lowers the error.
//!
//! 1. Residual r = data − model; its Hann spectrum; a robust noise floor (median of the bins
//!    away from the model's lines); local peaks above `threshold` × the mean noise bin power
//!    (raised where needed so that noise alone gives ~0.1 false peak over the band).
//! 2. Every peak is named by its orders (n f_r, m f_z ± k f_r, shifted mesh lines m f_z + δ,
//!    fractional orders of f_r) and matched against the signatures (MODEL.md §3) of the
//!    catalog effects the model lacks: line families m f_z + k f_r, or lines beside the
//!    model's own lines (smear: `speed_drift`; displaced mesh lines: `breakage_shift`).
//! 2b. Effects the catalog lacks, proposed from the residual's structure ([`proposals`]): a
//!    modulation at a common non-order sideband spacing, a clock's harmonic series, a speed
//!    fluctuation; each written as a model file with start values.
//! 3. Each plausible effect (and each proposal) (at most `max_candidates`, by matched residual power) is fitted:
//!    model + effect, started from the current fit (new parameters from the spectrum, the
//!    pulse angles from the residual folded on shaft angle). Ranked by ΔBIC; suggested only
//!    when ΔBIC < 0 (the effect pays for its parameters). A line counts as explained by an
//!    effect when its refit residual there is below the significance level (or ≤ 10 % of the
//!    power it had).
//! 4. Lines no suggested effect removes are `unexplained`; groups of them at one fractional
//!    order ± whole orders give a custom-family hint for a model file.

pub mod angle;
mod attribution;
mod candidates;
pub mod lines;
mod peaks;
pub mod proposals;
mod ranking;

pub use candidates::{shift_evidence, ShiftEvidence, SECOND_LOOK_OVER_FLOOR};
pub use proposals::Proposal;

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::fit::driver::{FitOptions, FitOutcome, FitResult};
use crate::fit::problem::RecordProblem;
use crate::model::effects::SignatureKind;
use crate::model::spec::parse_spec;
use crate::model::{Model, ModelConfig, ModelError, SignatureFamily};
use crate::spectrum::refine_line;

pub use lines::{find_peaks, name_line, LineName, Peak};

/// Version of the diagnosis JSON layout: 2 has `amplitude` + `unit` (1 had `amplitude_pa`).
pub const SCHEMA_VERSION: u32 = 2;

/// Options of [`diagnose`].
#[derive(Debug, Clone)]
pub struct DiagnoseOptions {
    /// Significance: peak power over the mean noise bin power (raised for false alarms).
    pub threshold: f64,
    /// Most candidate effects fitted.
    pub max_candidates: usize,
    /// Base options of the candidate refits (`from` is set to the current fit).
    pub fit: FitOptions,
    /// Highest frequency searched for lines, Hz (default: Nyquist · 0.98).
    pub fmax: Option<f64>,
    /// Most residual lines analysed.
    pub max_lines: usize,
    /// Most unexplained lines reported.
    pub max_unexplained: usize,
    /// Fit every compatible catalog effect, whatever the evidence.
    pub try_all: bool,
    /// Record name for the JSON.
    pub record: String,
    /// Unit of the record's samples (the amplitudes' unit in the JSON).
    pub unit: String,
    /// Candidates are ranked on the first this many seconds (the winner is refitted on all).
    pub rank_seconds: f64,
    /// Where the candidate refits report their progress (default: nowhere).
    pub obs: crate::observe::Obs,
    /// Where proposals' model files are written (`<record>.<effect>.toml`; default: a
    /// fresh folder under the system's temporary directory). None of them is written
    /// with `propose` off.
    pub proposal_dir: Option<std::path::PathBuf>,
    /// Propose effects the catalog lacks from the residual's structure (stage 2b).
    pub propose: bool,
}

impl Default for DiagnoseOptions {
    fn default() -> Self {
        DiagnoseOptions {
            threshold: 6.0,
            max_candidates: 4,
            // refits start at the current fit: short windows, fewer iterations
            fit: FitOptions {
                windows: vec![],
                max_iter: 60,
                ..FitOptions::default()
            },
            fmax: None,
            max_lines: 1500,
            max_unexplained: 50,
            try_all: false,
            record: String::new(),
            unit: "Pa".into(),
            rank_seconds: 6.4,
            obs: Default::default(),
            proposal_dir: None,
            propose: true,
        }
    }
}

/// One candidate effect, fitted.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Suggestion {
    /// The catalog effect's name, or the proposed effect's name in its model file.
    pub effect: String,
    /// What `--add` takes: the catalog name, or the proposal's model file.
    #[serde(default)]
    pub add: String,
    /// Set for an effect the catalog lacks, proposed from the residual's structure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proposal: Option<Proposal>,
    pub rel_error_after: f64,
    /// BIC(model + effect) − BIC(model); < 0: the effect pays for its parameters.
    pub delta_bic: f64,
    pub evidence: String,
    /// The spec with the effect added (for `--model`).
    #[serde(default)]
    pub spec: String,
    /// Residual lines matching the effect's signature / removed by its refit.
    #[serde(default)]
    pub lines_matched: usize,
    #[serde(default)]
    pub lines_explained: usize,
    #[serde(default)]
    pub params_added: usize,
    #[serde(default)]
    pub j_after: f64,
    #[serde(default)]
    pub seconds: f64,
    #[serde(default)]
    pub iterations: usize,
    /// ΔBIC on the ranking stretch (the first `rank_samples` samples; every candidate and
    /// the current model refitted there).
    #[serde(default)]
    pub delta_bic_rank: f64,
    #[serde(default)]
    pub rank_samples: usize,
    /// Refitted on the whole record (the winner; `delta_bic`, `rel_error_after` are then
    /// whole-record values; otherwise `delta_bic` is the ranking ΔBIC and the error is the
    /// short fit's residual over the whole record).
    #[serde(default)]
    pub full_refit: bool,
}

/// A residual line no suggested effect explains (INTERFACE.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Unexplained {
    pub freq_hz: f64,
    pub order_fr: f64,
    pub order_fz: f64,
    /// Amplitude in the record's unit (the diagnosis' `unit`; JSON `amplitude`, read also
    /// as the former `amplitude_pa`).
    #[serde(rename = "amplitude", alias = "amplitude_pa")]
    pub amplitude_pa: f64,
    #[serde(default)]
    pub name: String,
    /// Where the line was read ([`LineDomain`]).
    #[serde(default)]
    pub domain: LineDomain,
}

/// Where a residual line was read: the record's spectrum in Hz, or (a model whose speed
/// varies) the residual at uniform shaft revolutions, where a line locked to the shaft is one
/// line and its `freq_hz` is its order times the reference f_r. Each line is listed in the
/// domain where it is sharper (a clock's in Hz, a shaft order's at uniform revolutions).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineDomain {
    #[default]
    Time,
    Angle,
}

/// A significant residual line with its name and attribution.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResidualLine {
    pub freq_hz: f64,
    pub order_fr: f64,
    pub order_fz: f64,
    /// Amplitude in the record's unit (the diagnosis' `unit`; JSON `amplitude`, read also
    /// as the former `amplitude_pa`).
    #[serde(rename = "amplitude", alias = "amplitude_pa")]
    pub amplitude_pa: f64,
    /// Peak power over the mean noise bin power.
    pub snr: f64,
    pub name: String,
    pub kind: String,
    /// At one of the model's own lines (the model's line is not stationary or not fitted).
    pub at_model_line: bool,
    /// Catalog effects whose signature it matches.
    pub matches: Vec<String>,
    /// Suggested effect whose refit removes it.
    pub explained_by: Option<String>,
    /// Where it was read.
    #[serde(default)]
    pub domain: LineDomain,
}

/// The diagnosis (INTERFACE.md `diagnose` JSON, extended).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Diagnosis {
    /// Version of this JSON layout (INTERFACE.md).
    #[serde(default)]
    pub schema_version: u32,
    pub record: String,
    /// Unit of the record, and of every amplitude in this diagnosis.
    #[serde(default)]
    pub unit: String,
    pub model: Vec<String>,
    pub rel_error: f64,
    /// Noise variance (spectral floor) over the record's variance: the best reachable error.
    pub noise_floor_rel: f64,
    /// Effects with ΔBIC < 0, best (most negative ΔBIC) first.
    pub suggestions: Vec<Suggestion>,
    pub unexplained: Vec<Unexplained>,
    /// One line for people.
    #[serde(default)]
    pub summary: String,
    /// Every candidate fitted (including ΔBIC ≥ 0), best first.
    #[serde(default)]
    pub tried: Vec<Suggestion>,
    /// Significant residual lines, strongest first.
    #[serde(default)]
    pub lines: Vec<ResidualLine>,
    /// Model-file `[[family]]` tables for groups of unexplained lines.
    #[serde(default)]
    pub family_hints: Vec<String>,
    #[serde(default)]
    pub bic: f64,
    /// The refits of the tried candidates (same order as `tried`).
    #[serde(skip)]
    pub refits: Vec<FitResult>,
    /// The record's nameplate as read from it (the fit JSON's `nameplate`); absent when
    /// the speed and the tooth count were given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nameplate: Option<crate::spectrum::NameplateReport>,
}

impl Diagnosis {
    /// The whole-record refit of model + `effect` that the ranking made, if any: the start
    /// that adding the effect refits from (its f_r is the one that separates the speed from
    /// the effect).
    pub fn full_refit(&self, effect: &str) -> Option<&FitResult> {
        self.tried
            .iter()
            .position(|t| t.effect == effect && t.full_refit)
            .and_then(|i| self.refits.get(i))
    }
}

/// Residual data − model of a fitted model (internal parameter vector x).
pub fn residual(model: &Model, x: &[f64], y: &[f64], fs: f64) -> Vec<f64> {
    let mut r = RecordProblem::new(model, y, fs).residuals(x);
    r.iter_mut().for_each(|v| *v = -*v);
    r
}

/// The model's parameter vector from a fit's public parameters.
pub fn x_from_fit(model: &Model, fit: &FitOutcome) -> Vec<f64> {
    if fit.x.len() == model.n_params() && fit.result.model == model.effect_names() {
        return fit.x.clone();
    }
    let mut x = model.defaults();
    model.params.set_from_public(&mut x, &fit.result.params);
    x
}

/// Mesh-line frequency of a fitted model: z f_r (+ s of an effect that moves the mesh
/// lines, `Effect::mesh_shift_param`: √K_m with `breakage_shift`).
pub fn mesh_freq(model: &Model, x: &[f64]) -> f64 {
    let mut f = model.f_z(x);
    if let Some(i) = crate::model::effects::mesh_shift_param(&model.effects) {
        f += x[i].abs();
    }
    f
}

/// Frequencies of every line of a model's line signatures (below `fmax`).
pub fn signature_freqs(sigs: &[SignatureFamily], f_r: f64, f_mesh: f64, fmax: f64) -> Vec<f64> {
    let mut v = Vec::new();
    for s in sigs {
        if s.kind != SignatureKind::Lines {
            continue;
        }
        for m in s.m_lo.max(0)..=s.m_hi {
            for k in s.k_lo..=s.k_hi {
                let f = m as f64 * f_mesh + k as f64 * f_r;
                if f > 0.0 && f < fmax {
                    v.push(f);
                }
            }
        }
    }
    v
}

/// Does frequency f fall on a line of the signature (within tol Hz)?
fn matches_lines(s: &SignatureFamily, f: f64, f_r: f64, f_mesh: f64, tol: f64) -> bool {
    for m in s.m_lo.max(0)..=s.m_hi {
        let k = ((f - m as f64 * f_mesh) / f_r).round();
        if k >= s.k_lo as f64
            && k <= s.k_hi as f64
            && (f - m as f64 * f_mesh - k * f_r).abs() <= tol
        {
            return true;
        }
    }
    false
}

fn sig_phrase(s: &[SignatureFamily]) -> String {
    let Some(s) = s.first() else {
        return "lines".into();
    };
    match s.kind {
        SignatureKind::Lines if s.m_hi == 0 => "n f_r".into(),
        SignatureKind::Lines if s.k_lo == 0 && s.k_hi == 0 => "m f_z".into(),
        SignatureKind::Lines => "m f_z ± k f_r".into(),
        SignatureKind::Smear => "the skirts of the model's lines".into(),
        SignatureKind::ShiftedMesh => "displaced mesh lines".into(),
        SignatureKind::Gain => "the mesh amplitudes".into(),
    }
}

/// Percent with 2 significant digits.
pub fn pct(v: f64) -> String {
    let p = v * 100.0;
    if p >= 10.0 {
        format!("{p:.0} %")
    } else if p >= 1.0 {
        format!("{p:.1} %")
    } else if p >= 0.1 {
        format!("{p:.2} %")
    } else {
        format!("{p:.3} %")
    }
}

/// What every stage reads: the record, the fit's model and parameters, its residual, and the
/// record's scales (computed once in [`diagnose`]).
pub(crate) struct Base<'a> {
    pub y: &'a [f64],
    pub fs: f64,
    pub spec: &'a str,
    pub cfg: &'a ModelConfig,
    pub fit: &'a FitOutcome,
    pub opts: &'a DiagnoseOptions,
    pub model: Model,
    pub x: Vec<f64>,
    pub n: usize,
    pub t_rec: f64,
    pub f_r: f64,
    pub has_mesh: bool,
    pub f_mesh: f64,
    pub z: u32,
    pub fmax: f64,
    pub res: Vec<f64>,
    pub var_y: f64,
    pub rel0: f64,
    pub k0: usize,
    pub bic0: f64,
}

/// Diagnose the fit `fit` of model `spec` (config `cfg`) to the record `y` (f_s `fs`):
/// stages 1–2 in [`peaks`], 2b in [`proposals`], 3 in [`candidates`], 3b in [`ranking`], 4 in
/// [`attribution`].
pub fn diagnose(
    y: &[f64],
    fs: f64,
    spec: &str,
    cfg: &ModelConfig,
    fit: &FitOutcome,
    opts: &DiagnoseOptions,
) -> Result<Diagnosis, ModelError> {
    let model = parse_spec(spec, cfg)?;
    let x = x_from_fit(&model, fit);
    let n = y.len();
    let t_rec = n as f64 / fs;
    let f_r = x[model.i_fr];
    let has_mesh = model.has("mesh");
    let f_mesh = mesh_freq(&model, &x);
    let z = cfg.teeth;
    let fmax = opts.fmax.unwrap_or(0.49 * fs).min(0.49 * fs);
    let res = residual(&model, &x, y, fs);
    let mean = y.iter().sum::<f64>() / n.max(1) as f64;
    let var_y: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let j0: f64 = res.iter().map(|v| v * v).sum();
    let rel0 = j0 / var_y;
    // the fit's own count: a fresh model frees what the fit held (a speed profile's knots
    // past its K, `--fix`), and BIC's penalty of the current model would be too high
    let k0 = match fit.result.n_free_params {
        0 => model.params.n_free(),
        k => k,
    };
    let bic0 = crate::fit::driver::bic(j0, n, k0);

    let b = Base {
        y,
        fs,
        spec,
        cfg,
        fit,
        opts,
        model,
        x,
        n,
        t_rec,
        f_r,
        has_mesh,
        f_mesh,
        z,
        fmax,
        res,
        var_y,
        rel0,
        k0,
        bic0,
    };
    let lines = peaks::residual_lines(&b);
    let (scored, shift) = candidates::candidates(&b, &lines);
    let mut props = if opts.propose {
        // the proposals are written in Hz, from the record's own spectrum
        proposals::proposals(&b, &lines.in_time())
    } else {
        vec![]
    };
    write_proposals(&mut props, opts)?;
    let props = buildable(props, spec, cfg);
    let mut tried = ranking::rank(&b, &lines, scored, shift, &props)?;
    let names: Vec<String> = tried.iter().map(|t| t.0.add.clone()).collect();
    let pays = tried.iter().any(|t| t.0.delta_bic < 0.0);
    let second = candidates::second_look(&b, &lines, &names, pays);
    if !second.is_empty() {
        tried.extend(ranking::rank(&b, &lines, second, None, &[])?);
        ranking::order(&mut tried);
    }
    Ok(attribution::attribute(&b, lines, tried))
}

/// Write each proposal's model file into `opts.proposal_dir` (or a fresh temporary folder)
/// as `<record>.<effect>.toml`, and note where.
fn write_proposals(props: &mut [Proposal], opts: &DiagnoseOptions) -> Result<(), ModelError> {
    if props.is_empty() {
        return Ok(());
    }
    let dir = match &opts.proposal_dir {
        Some(d) => d.clone(),
        None => {
            static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            std::env::temp_dir().join(format!("pulsefit-proposals-{}-{n}", std::process::id()))
        }
    };
    let bad = |e: std::io::Error| ModelError::Bad(format!("{}: {e}", dir.display()));
    std::fs::create_dir_all(&dir).map_err(bad)?;
    let stem: String = std::path::Path::new(&opts.record)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "record".into())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    for p in props.iter_mut() {
        let f = dir.join(format!("{stem}.{}.toml", p.name));
        std::fs::write(&f, &p.text).map_err(bad)?;
        p.file = f.to_string_lossy().into_owned();
    }
    Ok(())
}

/// Keep the proposals whose model (`spec` + the proposal) builds; a proposal this build
/// cannot evaluate is dropped (and its file removed), never the diagnosis.
fn buildable(props: Vec<Proposal>, spec: &str, cfg: &ModelConfig) -> Vec<Proposal> {
    props
        .into_iter()
        .filter(|p| {
            let ok = parse_spec(&crate::model::spec::add_effect(spec, &p.file), cfg).is_ok();
            if !ok {
                let _ = std::fs::remove_file(&p.file);
            }
            ok
        })
        .collect()
}
