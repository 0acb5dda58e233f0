//! What the nameplate detector searches ([`NameplateSearch`]) and what it finds
//! ([`Nameplate`], its scored [`NameplateCandidate`]s, and the [`NameplateReport`] a JSON
//! carries), with where each value came from.

use serde::{Deserialize, Serialize};

/// Default speed range searched, Hz (300–3600 rpm).
pub const DEFAULT_F_R_RANGE: (f64, f64) = (5.0, 60.0);
/// Default tooth-count range searched.
pub const DEFAULT_Z_RANGE: (u32, u32) = (5, 60);
/// Margin (in lines of evidence, units of the penalty c) above which a detection is sure.
pub const SURE_MARGIN: f64 = 2.0;

/// Where the detector searches; what is known narrows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NameplateSearch {
    /// Shaft-speed range, Hz.
    pub f_r_range: (f64, f64),
    /// Tooth-count range (equal ends: the count is known).
    pub z_range: (u32, u32),
}

impl Default for NameplateSearch {
    fn default() -> Self {
        NameplateSearch {
            f_r_range: DEFAULT_F_R_RANGE,
            z_range: DEFAULT_Z_RANGE,
        }
    }
}

impl NameplateSearch {
    /// The search with what is known: a speed (hint ± `rel`) and/or a tooth count.
    pub fn knowing(f_r: Option<(f64, f64)>, teeth: Option<u32>) -> NameplateSearch {
        let mut s = NameplateSearch::default();
        if let Some((f, rel)) = f_r {
            s.f_r_range = (f * (1.0 - rel), f * (1.0 + rel));
        }
        if let Some(z) = teeth {
            s.z_range = (z, z);
        }
        s
    }

    /// The ranges in words, for messages.
    pub fn describe(&self) -> String {
        let (a, b) = self.f_r_range;
        let z = if self.z_range.0 == self.z_range.1 {
            format!("z = {} (given)", self.z_range.0)
        } else {
            format!("z {}–{}", self.z_range.0, self.z_range.1)
        };
        format!("f_r {a:.4}–{b:.4} Hz, {z}")
    }
}

/// One hypothesis of the detector, scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NameplateCandidate {
    /// Shaft speed, Hz.
    pub f_r: f64,
    /// Tooth count.
    pub teeth: u32,
    /// The carrier (first mesh line) as measured, Hz (f_z + √K_m under breakage).
    pub f_mesh: f64,
    /// Score (line-count BIC, in units of the penalty c: lines of evidence).
    pub score: f64,
    /// Lines with power this hypothesis explains.
    pub lines_explained: usize,
    /// Predicted lines without power.
    pub lines_empty: usize,
    /// Lines that give f_r (rotational orders and sidebands) it explains.
    pub f_r_lines: usize,
    /// Why it lost to the winner (empty for the winner).
    pub why: String,
}

/// What the detector found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Nameplate {
    /// Shaft speed, Hz (refined by [`estimate_speed`]).
    pub f_r: f64,
    /// Its standard error, Hz.
    pub f_r_stderr: f64,
    /// Tooth count.
    pub teeth: u32,
    /// First mesh line, Hz.
    pub f_mesh: f64,
    /// Margin over the runner-up in lines of evidence (infinite without a runner-up).
    pub margin: f64,
    /// Whether the detection is sure (see the module doc: margin ≥ `SURE_MARGIN` and
    /// evidence for f_r).
    pub sure: bool,
    /// The winner's evidence in words.
    pub evidence: String,
    /// The runner-up and why it lost.
    pub runner_up: Option<NameplateCandidate>,
    /// The best hypotheses, best first (distinct answers), for messages.
    pub candidates: Vec<NameplateCandidate>,
    /// The ranges searched, in words.
    pub searched: String,
    /// Why the detection is not sure (empty when sure).
    pub doubt: String,
}

/// Where a value of the nameplate came from (`NameplateReport::f_r_from`, `teeth_from`).
pub const FROM_RECORD: &str = "record";
/// Given: `--rpm` / `--teeth`, the sidecar, or the Python call's `rpm=` / `teeth=`.
pub const FROM_GIVEN: &str = "given";
/// A tachometer channel (the speed).
pub const FROM_TACHOMETER: &str = "tachometer";
/// A gear-train model file's first mesh (the tooth count).
pub const FROM_TRAIN: &str = "train";

/// What a fit (or diagnosis, or spectrum) JSON carries as `nameplate` when the speed and/or
/// the tooth count were read from the record: the detection (its f_r, the start the fit
/// refines, with its standard error; z; how sure; the runner-up and why it lost) and which
/// values were given. Absent when everything was given (no detection ran).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NameplateReport {
    /// Always "record": something came from the record.
    pub source: String,
    /// Where the speed came from: "record", "given" (searched ± 3 % around it) or
    /// "tachometer".
    pub f_r_from: String,
    /// Where the tooth count came from: "record", "given" or "train".
    pub teeth_from: String,
    /// The detection's shaft speed, Hz (the fit's start; the fit's own is `params.f_r`).
    pub f_r: f64,
    /// Its standard error, Hz (null when unknown).
    #[serde(deserialize_with = "nan_or")]
    pub f_r_stderr: f64,
    /// Tooth count z (detected, or the given / train value the search held).
    pub teeth: u32,
    /// First mesh line as measured, Hz.
    pub f_mesh: f64,
    /// The winner's score (lines of evidence).
    #[serde(deserialize_with = "nan_or")]
    pub score: f64,
    /// Margin over the runner-up, lines of evidence (null: no runner-up).
    pub margin: Option<f64>,
    /// Margin needed to be sure ([`SURE_MARGIN`]).
    pub sure_margin: f64,
    /// Whether the detection was sure (a value is taken from the record only when it is).
    pub sure: bool,
    /// The winner's evidence in words.
    pub evidence: String,
    /// The runner-up and why it lost (`why`).
    pub runner_up: Option<NameplateCandidate>,
    /// The ranges searched, in words.
    pub searched: String,
}

/// A number that JSON may carry as null (NaN).
fn nan_or<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl Nameplate {
    /// The one line a command prints.
    pub fn line(&self) -> String {
        let ru = match &self.runner_up {
            Some(r) => format!(
                "; runner-up f_r = {:.4} Hz, z = {} lost: {}",
                r.f_r, r.teeth, r.why
            ),
            None => String::new(),
        };
        format!(
            "no nameplate: from the record f_r = {:.5} Hz ± {:.1e} Hz ({:.2} rpm), z = {} (mesh line {:.3} Hz); {} by {:.1} lines of evidence (sure at {SURE_MARGIN}){ru} [searched {}]",
            self.f_r,
            self.f_r_stderr,
            self.f_r * 60.0,
            self.teeth,
            self.f_mesh,
            if self.sure { "sure" } else { "NOT sure" },
            self.margin,
            self.searched
        )
    }

    /// The JSON report of this detection, saying where the speed (`f_r_from`) and the
    /// tooth count (`teeth_from`) came from (see [`NameplateReport`]).
    pub fn report(&self, f_r_from: &str, teeth_from: &str) -> NameplateReport {
        NameplateReport {
            source: FROM_RECORD.to_string(),
            f_r_from: f_r_from.to_string(),
            teeth_from: teeth_from.to_string(),
            f_r: self.f_r,
            f_r_stderr: self.f_r_stderr,
            teeth: self.teeth,
            f_mesh: self.f_mesh,
            score: self.candidates.first().map(|c| c.score).unwrap_or(f64::NAN),
            margin: Some(self.margin).filter(|m| m.is_finite()),
            sure_margin: SURE_MARGIN,
            sure: self.sure,
            evidence: self.evidence.clone(),
            runner_up: self.runner_up.clone(),
            searched: self.searched.clone(),
        }
    }

    /// The candidates in words (for a refusal).
    pub fn candidates_text(&self) -> String {
        self.candidates
            .iter()
            .take(4)
            .map(|c| {
                format!(
                    "f_r = {:.4} Hz ({:.1} rpm), z = {} (score {:.1})",
                    c.f_r,
                    c.f_r * 60.0,
                    c.teeth,
                    c.score
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}
