//! What a fit returns: [`FitResult`] (also the `fit` JSON object of docs/INTERFACE.md, with
//! its schema version), the global search's summary in it, the outcome with the internal
//! parameter vector, and the BIC.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::model::Model;

/// The `schema_version` the fit JSON is written with.
pub const FIT_SCHEMA_VERSION: u32 = 2;

/// One shaft of a gear train in a fit's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShaftFit {
    pub name: String,
    /// Speed over the reference shaft's (exact, from the tooth counts).
    pub ratio: f64,
    /// Speed, Hz: ratio × the fitted f_r.
    pub f_hz: f64,
    /// Once-per-turn modulation index of the record's high mesh band at this shaft's speed
    /// (as report.json's `once_per_turn` for the input shaft): a damaged tooth on this
    /// shaft's gears raises it.
    pub once_per_turn_index: f64,
    /// Each of its gears' kurtosis of the mesh-band difference signal of this shaft's
    /// synchronous average (`report::tsa`): a tooth that hits once per turn of this
    /// shaft raises its gear's above the 3 of noise.
    #[serde(default)]
    pub gears: Vec<GearIndicator>,
    /// Whole turns of this shaft the average is taken over.
    #[serde(default)]
    pub revolutions_averaged: usize,
}

/// One gear's indicator in its shaft's synchronous average (computed by
/// `report::tsa::gear_indicators`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GearIndicator {
    /// Teeth of the gear (on this shaft).
    pub teeth: u32,
    /// Kurtosis of the mesh-band difference signal (3 for Gaussian noise; a tooth that hits
    /// once per turn raises it).
    pub kurtosis: f64,
}

/// A part of a record's energy: its share of the record's Σ (y − ȳ)² and its own mean
/// square (unit², the record's unit: Pa² for pressure).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyPart {
    /// Of Σ (y − ȳ)²: for the model's parts ⟨part, model − c0⟩ / Σ (y − ȳ)² (the parts add
    /// up exactly to the explained energy); for the residual's, its bins' periodogram energy.
    pub share: f64,
    /// Mean square of the part itself over the record, unit² (√ms: its rms).
    pub ms: f64,
}

/// One shaft's part of the error budget of a gear train's fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShaftBudget {
    pub name: String,
    pub f_hz: f64,
    /// The model's rotational harmonics n f_s of this shaft.
    pub harmonics: EnergyPart,
    /// Its once-per-turn modulation of the carriers of every mesh it carries a gear in.
    pub modulation: EnergyPart,
    /// harmonics + modulation, share of the record's energy.
    pub explained_share: f64,
    /// Residual at its orders n f_s below the train's lowest mesh line.
    pub residual_orders: EnergyPart,
    /// Residual at its sidebands k f_mesh ± l f_s (l ≤ 3) of the meshes it carries a gear in.
    pub residual_sidebands: EnergyPart,
}

/// One mesh's part of the error budget of a gear train's fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeshBudget {
    /// "mesh 1", … in the model file's order.
    pub name: String,
    /// Its two gears: (shaft, teeth).
    pub gears: Vec<(String, u32)>,
    /// Its fundamental, Hz.
    pub f_hz: f64,
    /// The model's carriers k f_mesh.
    pub carriers: EnergyPart,
    /// The model's sidebands: its shafts' once-per-turn modulation of its carriers.
    pub sidebands: EnergyPart,
    /// carriers + sidebands, share of the record's energy.
    pub explained_share: f64,
    /// Residual at its carriers k f_mesh (every k below Nyquist).
    pub residual_carriers: EnergyPart,
    /// Residual at its sidebands k f_mesh ± l f_s (its two shafts, l ≤ 3).
    pub residual_sidebands: EnergyPart,
}

/// The error budget of a gear train's fit by shaft and by mesh (`report::train_budget`).
/// Two views of one split: Σ shafts (harmonics + modulation) + Σ meshes' carriers + other
/// = Σ meshes (carriers + sidebands) + Σ shafts' harmonics + other = explained; and on the
/// residual Σ shafts (orders + sidebands) + Σ meshes' residual carriers + elsewhere = the
/// residual (Parseval, each bin counted once).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainBudget {
    /// The record's mean square Σ (y − ȳ)² / n, unit²: what every share is of.
    pub record_ms: f64,
    /// ‖model − c0‖² over the record's energy (≈ 1 − rel_error at a converged fit).
    pub explained_share: f64,
    /// The model's parts no shaft or mesh owns (effects added beside the train).
    pub other: EnergyPart,
    /// Σ r² over the record's energy (the fit's rel_error).
    pub residual_share: f64,
    /// Residual bins near none of the train's lines.
    pub residual_elsewhere: EnergyPart,
    /// Half width of the residual's line bands, Hz.
    pub line_half_width_hz: f64,
    pub shafts: Vec<ShaftBudget>,
    pub meshes: Vec<MeshBudget>,
}

/// A fit's result, also the `fit` JSON object of INTERFACE.md.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FitResult {
    /// Version of this JSON layout (2: `backend` the short kind, `backend_detail` the adapter).
    #[serde(default)]
    pub schema_version: u32,
    pub record: String,
    pub model: Vec<String>,
    /// The model as the fit was asked for it (`--model` with each `--add`), each model
    /// file's path absolute: what a later `--from` rebuilds the model from (`model` names a
    /// model file's effects, not the file). Absent in JSON of older fits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_spec: Option<String>,
    /// What ran the batch screen: `cpu` or `gpu` (a GPU that failed and finished on the CPU
    /// counts as `cpu`); LM itself always runs on the CPU in f64.
    pub backend: String,
    /// The backend's own description: threads and SIMD, or the adapter and why it was chosen.
    #[serde(default)]
    pub backend_detail: String,
    pub n_samples: usize,
    pub fs: f64,
    /// Eq. 14, unit².
    pub j: f64,
    pub rel_error: f64,
    pub params: BTreeMap<String, f64>,
    /// NaN (written as null) where the Jacobian is singular.
    #[serde(deserialize_with = "nan_map")]
    pub stderr: BTreeMap<String, f64>,
    #[serde(default)]
    pub unit: String,
    /// Each parameter's unit as its effect declares it (SI; "Pa" stands for the record's
    /// unit, see `unit`): user effects' units come from their model file.
    #[serde(default)]
    pub units: BTreeMap<String, String>,
    #[serde(default)]
    pub teeth: u32,
    #[serde(default)]
    pub nl: usize,
    #[serde(default)]
    pub m: usize,
    #[serde(default)]
    pub n_free_params: usize,
    #[serde(default)]
    pub bic: f64,
    #[serde(default)]
    pub iterations: usize,
    #[serde(default)]
    pub converged: bool,
    #[serde(default)]
    pub seconds: f64,
    #[serde(default)]
    pub start: String,
    #[serde(default)]
    pub fixed: Vec<String>,
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Candidates the batch screen evaluated (0: no screen) and the windows where LM from
    /// the screen's candidate beat LM from the current point.
    #[serde(default)]
    pub screened: usize,
    #[serde(default)]
    pub screen_moves: usize,
    /// Seconds the screen's batch evaluations took.
    #[serde(default)]
    pub screen_seconds: f64,
    /// Free parameters that ended at a bound (their stderr is 0 and means "at bound").
    #[serde(default)]
    pub at_bound: Vec<String>,
    /// A gear train's shafts (model files with `[[mesh]]` tables): each shaft's speed and
    /// its once-per-turn modulation index; empty without a train.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shafts: Vec<ShaftFit>,
    /// A gear train's error budget by shaft and by mesh; absent without a train.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_budget: Option<TrainBudget>,
    /// Free parameters whose standard error is only approximate: the model's unabsorbed
    /// second-order change over ±2 SE along its profile direction, relative to the
    /// first-order one (above 0.1, [`super::curvature`]).
    #[serde(default)]
    pub nonlinear_se: BTreeMap<String, f64>,
    /// What the global search did (absent when the fit started from a previous fit that
    /// gives every free parameter).
    #[serde(default)]
    pub global_search: Option<GlobalInfo>,
    /// Decimation factor D of the long LM windows (≥ 1 s; `fit::decimate`): they ran on the
    /// record low-passed and sampled at f_s/D. 1: every window at the full rate. J, the
    /// rel error and the standard errors are full-rate either way.
    #[serde(default = "one")]
    pub decimation: usize,
    /// The nameplate read from the record when the speed and/or the tooth count were not
    /// given (`app::fill_nameplate`): the detection, how sure, the runner-up, and which
    /// values were given. Absent when everything was given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nameplate: Option<crate::spectrum::NameplateReport>,
}

fn one() -> usize {
    1
}

/// The global search's part of a fit result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GlobalInfo {
    /// Profiled candidates evaluated.
    pub candidates: usize,
    pub stages: usize,
    /// Longest window the search ran on, s.
    pub window_s: f64,
    pub seconds: f64,
    /// Basins handed to LM.
    pub basins: usize,
    /// LM from a basin of the search beat LM from the spectral start (or the previous fit).
    pub better_basin: bool,
    /// Speed range searched, Hz.
    pub f_r_range: (f64, f64),
    /// Free parameters the previous fit did not give (the search was for their basins);
    /// empty for a fit from the spectrum.
    #[serde(default)]
    pub new_params: Vec<String>,
}

/// Read a map whose values may be null (serde_json writes NaN as null) as NaN.
fn nan_map<'de, D: serde::Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    let m: BTreeMap<String, Option<f64>> = Deserialize::deserialize(d)?;
    Ok(m.into_iter()
        .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
        .collect())
}

impl FitResult {
    /// The spec that rebuilds this fit's model: `model_spec` where the fit recorded it,
    /// else the effects' names (which a model file's effects are not found by).
    pub fn spec(&self) -> String {
        self.model_spec
            .clone()
            .unwrap_or_else(|| self.model.join(","))
    }

    /// The parts of a fit's result that follow from the model, the (canonical) internal
    /// parameters `x`, their standard errors `se` (internal) and the samples: parameters and
    /// errors in public units, J, rel error, BIC, held parameters. Run details (iterations,
    /// time, start, record name, warnings) are left at their defaults for the caller.
    pub fn from_model(
        model: &Model,
        x: &[f64],
        se: &[f64],
        y: &[f64],
        fs: f64,
        j: f64,
    ) -> FitResult {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        let var: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
        let n_free = model.params.n_free();
        FitResult {
            record: String::new(),
            model: model.effect_names(),
            model_spec: None,
            schema_version: FIT_SCHEMA_VERSION,
            backend: "cpu".into(),
            backend_detail: String::new(),
            n_samples: y.len(),
            fs,
            j,
            rel_error: j / var,
            params: model.params.to_public_map(x),
            stderr: model
                .params
                .specs
                .iter()
                .zip(x)
                .zip(se)
                .map(|((s, &v), &e)| (s.name.clone(), s.stderr_public(v, e)))
                .collect(),
            unit: "Pa".into(),
            units: model
                .params
                .specs
                .iter()
                .map(|s| (s.name.clone(), s.unit.to_string()))
                .collect(),
            teeth: model.config.teeth,
            nl: model.config.nl,
            m: model.config.m,
            n_free_params: n_free,
            bic: bic(j, y.len(), n_free),
            iterations: 0,
            converged: true,
            seconds: 0.0,
            start: String::new(),
            fixed: model
                .params
                .specs
                .iter()
                .filter(|s| s.fixed)
                .map(|s| s.name.clone())
                .collect(),
            warnings: Vec::new(),
            screened: 0,
            screen_moves: 0,
            screen_seconds: 0.0,
            at_bound: Vec::new(),
            shafts: Vec::new(),
            train_budget: None,
            nonlinear_se: BTreeMap::new(),
            global_search: None,
            decimation: 1,
            nameplate: None,
        }
    }
}

/// Outcome with the internal parameter vector (for chaining fits).
pub struct FitOutcome {
    pub result: FitResult,
    pub x: Vec<f64>,
}

/// BIC of a Gaussian least-squares fit: n ln(J/n) + k ln n.
pub fn bic(j: f64, n: usize, k: usize) -> f64 {
    let n = n as f64;
    n * (j / n).ln() + k as f64 * n.ln()
}
