//! The nameplate from the record (`detect_nameplate`): the shaft speed f_r and the tooth
//! count z read from the line structure alone, for records that come without `--rpm`,
//! `--teeth` or a sidecar.
//!
//! Method. The record's lines are the peaks of a 2×-padded 4-term Blackman–Harris power
//! spectrum (sidelobes −92 dB: a strong mesh line makes no spurious neighbours) that stand
//! above a threshold set by the number of independent bins (a noise peak passes with odds
//! ≈ e^−5 per record). Each hypothesis H = (f_r, carrier f_c, z = round(f_c / f_r)) predicts
//! a line set in the order of Eq. 12: the carriers m f_c (m = 1..M; with breakage f_c =
//! f_z + √K_m, so the carriers are taken as measured, not as z f_r), their sidebands
//! m f_c ± k f_r (k = 1..K: the f_r spacing survives a breakage shift) and the rotational
//! comb n f_r (n = 1..N). M, K and N are each chosen by H itself (the prefix that scores
//! best). The score counts every predicted line once: a line with power gains its SNR
//! (capped), a predicted line without power costs a penalty c (2c for a family's
//! fundamental, the first carrier or the shaft line: the strongest line of its family), a
//! line another family already took is free, and a carrier off z f_r (a breakage shift)
//! costs c once (one more parameter). f_r of each hypothesis is refined by weighted least
//! squares over its matched rotational orders (outside the carriers' sideband zones, where
//! a shifted carrier's sidebands sit next to the orders) and sidebands. This is a line-count BIC, and it settles the classic ambiguities by evidence:
//! - f_r/2 (z doubled) predicts the odd orders of f_r/2 and sidebands at ± f_r/2: each
//!   without power costs c ("its odd orders carry no power");
//! - 2 f_r (z halved) leaves the odd orders and the ± f_r sidebands unexplained;
//! - 2z (carrier 2 f_z) leaves the odd mesh orders unexplained; z/2 predicts empty carriers;
//! - a mesh line without rotational lines or sidebands gives no f_r at all: then every z
//!   scores the same and the answer is "not sure" (unless z or f_r is given).
//!
//! The confidence is the margin between the best and the runner-up (the best hypothesis
//! with another z or an f_r more than 1 % away), in units of c: the number of clean lines
//! that tell them apart. Sure: margin ≥ [`SURE_MARGIN`] and the best has evidence for f_r
//! (a rotational line or a sideband) unless z or f_r was given. The f_r of the winner is
//! refined by [`estimate_speed`] (joint exact-DTFT least squares), which also gives its
//! standard error.

use rustfft::{num_complex::Complex64, FftPlanner};

use super::fft::fast_len;
use super::{centred, estimate_speed};
use serde::{Deserialize, Serialize};

/// Default speed range searched, Hz (300–3600 rpm).
pub const DEFAULT_F_R_RANGE: (f64, f64) = (5.0, 60.0);
/// Default tooth-count range searched.
pub const DEFAULT_Z_RANGE: (u32, u32) = (5, 60);
/// Margin (in lines of evidence, units of the penalty c) above which a detection is sure.
pub const SURE_MARGIN: f64 = 2.0;
/// Most carrier harmonics, sideband indices and rotational orders a hypothesis predicts.
const MAX_CARRIERS: usize = 10;
const MAX_SIDEBANDS: usize = 4;
const MAX_ROT: usize = 40;
/// Strongest peaks tried as the carrier (mesh fundamental).
const CARRIER_CANDIDATES: usize = 10;
/// Largest breakage shift |f_c − z f_r| accepted, as a fraction of f_r.
const MAX_SHIFT_REL: f64 = 0.2;
/// Most peaks kept (strongest first).
const MAX_PEAKS: usize = 400;
/// Leading distinct answers rescored at their exact-DTFT speed.
const RESCORED: usize = 4;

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

/// A spectral peak.
#[derive(Debug, Clone, Copy)]
struct Peak {
    f: f64,
    /// Power over the mean noise power of a bin.
    snr: f64,
}

/// The scale of the score: threshold, penalty, cap, tolerances.
struct Scale {
    /// Penalty c of a predicted line without power.
    c: f64,
    /// Cap of a line's gain.
    cap: f64,
    /// Frequency tolerance of a match at order 0, Hz.
    tol0: f64,
    /// Resolution 1/T, Hz.
    res: f64,
    nyq: f64,
}

/// Peaks sorted by frequency, with lookups.
struct Peaks {
    p: Vec<Peak>,
}

impl Peaks {
    /// Nearest peak to f within tol.
    fn near(&self, f: f64, tol: f64) -> Option<usize> {
        let i = self.p.partition_point(|q| q.f < f);
        let mut best: Option<(usize, f64)> = None;
        for j in [i.wrapping_sub(1), i] {
            if let Some(q) = self.p.get(j) {
                let d = (q.f - f).abs();
                if d <= tol && best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((j, d));
                }
            }
        }
        best.map(|b| b.0)
    }
}

/// A hypothesis' scoring.
#[derive(Debug, Clone)]
struct Scored {
    f_r: f64,
    f_c: f64,
    z: u32,
    score: f64,
    explained: usize,
    empty: usize,
    f_r_lines: usize,
    n_rot: usize,
    n_car: usize,
    n_side: usize,
    shifted: bool,
}

/// Power spectrum (2×-padded, 4-term Blackman–Harris) of the centred record: (power, df).
fn bh_power(xc: &[f64], fs: f64) -> (Vec<f64>, f64) {
    const A: [f64; 4] = [0.35875, 0.48829, 0.14128, 0.01168];
    let n = xc.len();
    let nfft = fast_len(2 * n);
    let mut buf: Vec<Complex64> = Vec::with_capacity(nfft);
    buf.extend(xc.iter().enumerate().map(|(k, v)| {
        let x = std::f64::consts::TAU * k as f64 / n as f64;
        let w = A[0] - A[1] * x.cos() + A[2] * (2.0 * x).cos() - A[3] * (3.0 * x).cos();
        Complex64::new(v * w, 0.0)
    }));
    buf.resize(nfft, Complex64::new(0.0, 0.0));
    FftPlanner::<f64>::new()
        .plan_fft_forward(nfft)
        .process(&mut buf);
    buf.truncate(nfft / 2 + 1);
    (buf.iter().map(|c| c.norm_sqr()).collect(), fs / nfft as f64)
}

/// The record's lines: local maxima above `thr` × the mean noise power (median / ln 2),
/// frequency by a parabola through the log powers, none within 4 bins of a line 30 dB
/// stronger (the skirt of a strong main lobe), strongest `MAX_PEAKS` kept.
fn find_peaks(pw: &[f64], df: f64, res: f64, f_min: f64, f_max: f64, thr: f64) -> (Vec<Peak>, f64) {
    let i0 = ((f_min / df).ceil() as usize).max(1);
    let i1 = ((f_max / df) as usize).min(pw.len().saturating_sub(2));
    if i1 <= i0 + 2 {
        return (Vec::new(), f64::NAN);
    }
    let mut v: Vec<f64> = pw[i0..i1].to_vec();
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let mean = med / std::f64::consts::LN_2;
    if !(mean > 0.0) {
        return (Vec::new(), mean);
    }
    let mut raw: Vec<Peak> = Vec::new();
    for i in i0..=i1 {
        let (a, b, c) = (pw[i - 1], pw[i], pw[i + 1]);
        if b >= a && b > c && b > thr * mean {
            let (la, lb, lc) = (a.max(1e-300).ln(), b.ln(), c.max(1e-300).ln());
            let den = la - 2.0 * lb + lc;
            let d = if den < 0.0 {
                0.5 * (la - lc) / den
            } else {
                0.0
            };
            raw.push(Peak {
                f: (i as f64 + d.clamp(-0.5, 0.5)) * df,
                snr: b / mean,
            });
        }
    }
    raw.sort_by(|a, b| b.snr.total_cmp(&a.snr));
    let mut kept: Vec<Peak> = Vec::new();
    for p in raw {
        if kept.len() >= MAX_PEAKS {
            break;
        }
        let skirt = kept
            .iter()
            .any(|k| (k.f - p.f).abs() < 4.0 * res && p.snr * 1e3 < k.snr);
        if !skirt {
            kept.push(p);
        }
    }
    kept.sort_by(|a, b| a.f.total_cmp(&b.f));
    (kept, mean)
}

/// Refine f_r for a hypothesis: match its f_r lines (rotational orders n f_r and sidebands
/// m f_c ± k f_r, m ≤ 3) order by order with a tolerance that shrinks as the estimate
/// improves, and solve the weighted least squares f_r = Σ w q y / Σ w q².
fn refine_fr(f_r0: f64, f_c: f64, pk: &Peaks, sc: &Scale) -> f64 {
    let mut f_r = f_r0;
    let (mut swqy, mut swqq) = (0.0, 0.0);
    // uncertainty of f_r: the candidate's (a peak, or a carrier over z)
    let mut sigma = 0.3 * sc.res;
    let per_line = 0.15 * sc.res;
    let (mut cnt_q2, mut any) = (0.0, false);
    for q in 1..=MAX_ROT {
        let qf = q as f64;
        let tol = sc.tol0 + qf * sigma;
        if tol > 0.25 * f_r {
            break;
        }
        let mut obs: Vec<(f64, f64, f64)> = Vec::new(); // (q signed, y, w)
                                                        // a rotational order inside a carrier's sideband zone may be a sideband of a
                                                        // shifted carrier (breakage: m f_c ± k f_r sits √K_m·m off an order): not used
        let zone = (MAX_SIDEBANDS as f64 + 0.5) * f_r;
        let in_zone = (1..=MAX_CARRIERS).any(|m| (qf * f_r - m as f64 * f_c).abs() <= zone);
        if qf * f_r < sc.nyq && !in_zone {
            if let Some(i) = pk.near(qf * f_r, tol) {
                obs.push((qf, pk.p[i].f, pk.p[i].snr.min(sc.cap)));
            }
        }
        if q <= MAX_SIDEBANDS {
            for m in 1..=3 {
                let c = m as f64 * f_c;
                for s in [-1.0, 1.0] {
                    let f = c + s * qf * f_r;
                    if f <= 0.0 || f >= sc.nyq {
                        continue;
                    }
                    if let Some(i) = pk.near(f, tol + m as f64 * per_line) {
                        obs.push((s * qf, pk.p[i].f - c, pk.p[i].snr.min(sc.cap)));
                    }
                }
            }
        }
        for (q, y, w) in obs {
            swqy += w * q * y;
            swqq += w * q * q;
            cnt_q2 += q * q;
            any = true;
        }
        if any && swqq > 0.0 {
            f_r = swqy / swqq;
            sigma = per_line / cnt_q2.sqrt();
        }
    }
    f_r
}

/// Score the hypothesis (f_r, f_c): carriers, then sidebands, then the rotational comb,
/// each family's length the prefix that scores best; a peak counts once.
fn score(f_r: f64, f_c: f64, z: u32, pk: &Peaks, sc: &Scale) -> Scored {
    let mut claimed = vec![false; pk.p.len()];
    let mut predicted: Vec<f64> = Vec::new();
    let sigma = 0.1 * sc.res / 6.0; // f_r after refinement: a tenth of a bin at order 6
    let tol_at = |q: f64| sc.tol0 + q * sigma;
    // value of one predicted line; claims go into `cl`, predictions into `pr`
    let value =
        |f: f64, tol: f64, cost: f64, cl: &mut Vec<bool>, pr: &mut Vec<f64>| -> (f64, bool, bool) {
            if f <= 0.5 * sc.res || f >= sc.nyq {
                return (0.0, false, false);
            }
            let dup = pr.iter().any(|&g| (g - f).abs() < tol);
            pr.push(f);
            match pk.near(f, tol) {
                Some(i) if !cl[i] => {
                    cl[i] = true;
                    (pk.p[i].snr.min(sc.cap) - sc.c, true, false)
                }
                Some(_) => (0.0, false, false),
                None if dup => (0.0, false, false),
                None => (-cost * sc.c, false, true),
            }
        };
    // the fundamentals (the first carrier, the shaft line) are a family's strongest lines:
    // a hypothesis whose fundamental carries no power pays twice
    let first = |i: usize| if i == 1 { 2.0 } else { 1.0 };
    let mut total = 0.0;
    let (mut explained, mut empty, mut f_r_lines) = (0usize, 0usize, 0usize);
    // 1. carriers m f_c
    {
        let (mut cl, mut pr) = (claimed.clone(), predicted.clone());
        let (mut run, mut best, mut best_m) = (0.0, f64::NEG_INFINITY, 0);
        let mut counts = Vec::new();
        let (mut e, mut x) = (0, 0);
        for m in 1..=MAX_CARRIERS {
            let f = m as f64 * f_c;
            if f >= sc.nyq {
                break;
            }
            let (v, hit, miss) = value(
                f,
                sc.tol0 + m as f64 * 0.05 * sc.res,
                first(m),
                &mut cl,
                &mut pr,
            );
            run += v;
            e += hit as usize;
            x += miss as usize;
            counts.push((e, x, cl.clone(), pr.clone()));
            if run > best {
                best = run;
                best_m = m;
            }
        }
        if best_m > 0 {
            let (e, x, c, p) = counts.swap_remove(best_m - 1);
            total += best;
            explained += e;
            empty += x;
            claimed = c;
            predicted = p;
        }
        let n_car = best_m;
        // 2. sidebands m f_c ± k f_r, m ≤ n_car
        let (mut cl, mut pr) = (claimed.clone(), predicted.clone());
        let (mut run, mut best, mut best_k) = (0.0, 0.0, 0);
        let mut snaps = Vec::new();
        let (mut e, mut x) = (0, 0);
        for k in 1..=MAX_SIDEBANDS {
            for m in 1..=n_car {
                for s in [-1.0, 1.0] {
                    let f = m as f64 * f_c + s * k as f64 * f_r;
                    let (v, hit, miss) =
                        value(f, tol_at(k as f64) + sc.tol0 * 0.5, 1.0, &mut cl, &mut pr);
                    run += v;
                    e += hit as usize;
                    x += miss as usize;
                }
            }
            snaps.push((e, x, cl.clone(), pr.clone()));
            if run > best {
                best = run;
                best_k = k;
            }
        }
        if best_k > 0 {
            let (e, x, c, p) = snaps.swap_remove(best_k - 1);
            total += best;
            explained += e;
            f_r_lines += e;
            empty += x;
            claimed = c;
            predicted = p;
        }
        let n_side = best_k;
        // 3. rotational comb n f_r
        let (mut cl, mut pr) = (claimed.clone(), predicted.clone());
        let (mut run, mut best, mut best_n) = (0.0, 0.0, 0);
        let mut snaps = Vec::new();
        let (mut e, mut x) = (0, 0);
        for n in 1..=MAX_ROT {
            let f = n as f64 * f_r;
            if f >= sc.nyq {
                break;
            }
            let (v, hit, miss) = value(f, tol_at(n as f64), first(n), &mut cl, &mut pr);
            run += v;
            e += hit as usize;
            x += miss as usize;
            snaps.push((e, x));
            if run > best {
                best = run;
                best_n = n;
            }
        }
        if best_n > 0 {
            let (e, x) = snaps[best_n - 1];
            total += best;
            explained += e;
            f_r_lines += e;
            empty += x;
        }
        let shifted = (f_c - z as f64 * f_r).abs() > tol_at(z as f64);
        if shifted {
            total -= sc.c;
        }
        Scored {
            f_r,
            f_c,
            z,
            score: total / sc.c,
            explained,
            empty,
            f_r_lines,
            n_rot: best_n,
            n_car,
            n_side,
            shifted,
        }
    }
}

/// Why `r` lost to `b`, in words.
fn why_lost(b: &Scored, r: &Scored) -> String {
    let ratio = r.f_r / b.f_r;
    let near = |x: f64, k: f64| (x - k).abs() < 0.01 * k;
    let margin = b.score - r.score;
    let tail = format!(
        "{:.1} lines of evidence behind ({} lines explained, {} predicted without power; the winner: {}, {})",
        margin, r.explained, r.empty, b.explained, b.empty
    );
    if near(ratio, 0.5) {
        format!("its odd orders (and sidebands at ± f_r/2) carry no power; {tail}")
    } else if near(ratio, 1.0 / 3.0) {
        format!("its orders that are not multiples of 3 carry no power; {tail}")
    } else if near(ratio, 2.0) || near(ratio, 3.0) {
        format!(
            "it leaves the lines at the other orders of {:.4} Hz (and the ± {:.4} Hz sidebands) unexplained; {tail}",
            b.f_r, b.f_r
        )
    } else if near(ratio, 1.0) && r.z == 2 * b.z {
        format!("it leaves the odd mesh orders unexplained; {tail}")
    } else if near(ratio, 1.0) && 2 * r.z == b.z {
        format!("its odd carriers (at f_z/2, 3 f_z/2) carry no power; {tail}")
    } else if near(ratio, 1.0) {
        format!(
            "its carrier at {:.3} Hz is not the mesh line; {tail}",
            r.f_c
        )
    } else {
        tail
    }
}

/// Find f_r and z from the record `x` (f_s `fs`) within `search`. Returns None when the
/// record shows no line structure at all (nothing above the noise, or no hypothesis in the
/// ranges); otherwise the best answer, sure or not (see [`Nameplate::sure`]).
pub fn detect_nameplate(x: &[f64], fs: f64, search: &NameplateSearch) -> Option<Nameplate> {
    let n = x.len();
    if n < 64 || !(fs > 0.0) {
        return None;
    }
    let (f_lo, f_hi) = search.f_r_range;
    let (z_lo, z_hi) = search.z_range;
    if !(f_lo > 0.0 && f_hi >= f_lo) || z_lo == 0 || z_hi < z_lo {
        return None;
    }
    let t = n as f64 / fs;
    let res = 1.0 / t;
    let nyq = 0.98 * fs / 2.0;
    let xc = centred(x);
    let (pw, df) = bh_power(&xc, fs);
    // a noise bin passes with odds e^-thr; n/2 independent bins: e^-5 per record
    let thr = ((n as f64 / 2.0).ln() + 5.0).max(8.0);
    let (mut peaks, _) = find_peaks(&pw, df, res, (0.5 * f_lo).max(1.5 * res), nyq, thr);
    if peaks.is_empty() {
        return None;
    }
    let sc = Scale {
        c: 0.5 * thr,
        cap: 4.0 * thr,
        tol0: (0.6 * res).max(1.5 * df),
        res,
        nyq,
    };
    peaks.sort_by(|a, b| a.f.total_cmp(&b.f));
    let pk = Peaks { p: peaks };
    // carrier candidates: the strongest peaks that can be a mesh fundamental
    let fc_lo = z_lo as f64 * f_lo * (1.0 - MAX_SHIFT_REL);
    let fc_hi = z_hi as f64 * f_hi * (1.0 + MAX_SHIFT_REL);
    let mut by_snr: Vec<&Peak> = pk.p.iter().collect();
    by_snr.sort_by(|a, b| b.snr.total_cmp(&a.snr));
    let mut carriers: Vec<f64> = by_snr
        .iter()
        .filter(|p| p.f >= fc_lo && p.f <= fc_hi)
        .take(CARRIER_CANDIDATES)
        .map(|p| p.f)
        .collect();
    // z/2 explicitly: half of each carrier candidate
    let halves: Vec<f64> = carriers
        .iter()
        .map(|f| 0.5 * f)
        .filter(|f| *f >= fc_lo)
        .collect();
    carriers.extend(halves);
    // speed candidates: low peaks over small orders, spacings of strong peaks, carriers / z
    let mut speeds: Vec<f64> = Vec::new();
    let in_range = |f: f64| f >= f_lo * 0.999 && f <= f_hi * 1.001;
    for p in by_snr.iter().take(60) {
        for q in 1..=6 {
            let f = p.f / q as f64;
            if in_range(f) {
                speeds.push(f);
            }
        }
    }
    let strong: Vec<&Peak> = by_snr.iter().take(40).copied().collect();
    for a in &strong {
        for b in &strong {
            let d = b.f - a.f;
            if d > 0.0 && in_range(d) {
                speeds.push(d);
            }
        }
    }
    for &fc in &carriers {
        for z in z_lo..=z_hi {
            let f = fc / z as f64;
            if in_range(f) {
                speeds.push(f);
            }
        }
    }
    // ambiguity variants explicitly: f_r / 2, 2 f_r
    let more: Vec<f64> = speeds
        .iter()
        .flat_map(|&f| [0.5 * f, 2.0 * f])
        .filter(|&f| in_range(f))
        .collect();
    speeds.extend(more);
    speeds.sort_by(|a, b| a.total_cmp(b));
    speeds.dedup_by(|a, b| (*a - *b).abs() < 0.05 * res);
    // score every (f_r, f_c) pair whose z is in range and whose shift is small
    let mut all: Vec<Scored> = Vec::new();
    for &fc in &carriers {
        for &f0 in &speeds {
            let z0 = (fc / f0).round();
            if z0 < z_lo as f64 || z0 > z_hi as f64 {
                continue;
            }
            if (fc - z0 * f0).abs() > MAX_SHIFT_REL * f0 + sc.tol0 {
                continue;
            }
            let f_r = refine_fr(f0, fc, &pk, &sc);
            if !in_range(f_r) {
                continue;
            }
            let z = (fc / f_r).round();
            if z < z_lo as f64
                || z > z_hi as f64
                || (fc - z * f_r).abs() > MAX_SHIFT_REL * f_r + sc.tol0
            {
                continue;
            }
            all.push(score(f_r, fc, z as u32, &pk, &sc));
        }
    }
    if all.is_empty() {
        return None;
    }
    all.sort_by(|a, b| b.score.total_cmp(&a.score));
    // distinct answers: another z, or an f_r more than 1 % away
    let mut distinct: Vec<Scored> = Vec::new();
    for s in all {
        if !distinct
            .iter()
            .any(|d| d.z == s.z && (d.f_r - s.f_r).abs() < 0.01 * d.f_r)
        {
            distinct.push(s);
        }
        if distinct.len() >= 8 {
            break;
        }
    }
    // the leading answers again at their exact-DTFT speed (joint least squares over all
    // their lines, `estimate_speed`): a peak-based f_r can sit a few 1/T off at high orders,
    // which would cost a hypothesis its high-order lines; each keeps its better score
    for s in distinct.iter_mut().take(RESCORED) {
        let est = estimate_speed(x, fs, s.f_r, Some(s.z), s.n_rot.clamp(1, 12));
        if est.f_r.is_finite() && (est.f_r - s.f_r).abs() < 0.005 * s.f_r && in_range(est.f_r) {
            let r = score(est.f_r, s.f_c, s.z, &pk, &sc);
            if r.score > s.score {
                *s = r;
            }
        }
    }
    distinct.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut merged: Vec<Scored> = Vec::new();
    for s in distinct {
        if !merged
            .iter()
            .any(|d| d.z == s.z && (d.f_r - s.f_r).abs() < 0.01 * d.f_r)
        {
            merged.push(s);
        }
    }
    let distinct = merged;
    let best = distinct[0].clone();
    let runner = distinct.get(1).cloned();
    let margin = runner
        .as_ref()
        .map(|r| best.score - r.score)
        .unwrap_or(f64::INFINITY);
    let given = z_lo == z_hi || f_hi <= 1.1 * f_lo;
    let mut doubt = Vec::new();
    if best.f_r_lines == 0 && !given {
        doubt.push(format!(
            "the mesh line at {:.3} Hz shows no rotational lines and no sidebands: nothing gives f_r, so the tooth count cannot be told (f_r = f_mesh / z for any z)",
            best.f_c
        ));
    }
    if margin < SURE_MARGIN - 1e-9 {
        doubt.push(format!(
            "the runner-up is only {margin:.1} lines of evidence behind (sure at {SURE_MARGIN})"
        ));
    }
    if best.score <= 0.0 {
        doubt.push("no hypothesis explains more than it predicts".to_string());
    }
    // refine the winner: joint exact-DTFT least squares at (f_r, z)
    let est = estimate_speed(x, fs, best.f_r, Some(best.z), best.n_rot.clamp(1, 12));
    let (f_r, f_r_stderr, f_mesh) = if est.f_r.is_finite()
        && (est.f_r - best.f_r).abs() < 2.0 * sc.tol0 / best.z as f64 + 0.002 * best.f_r
    {
        (est.f_r, est.f_r_stderr, est.f_mesh.unwrap_or(best.f_c))
    } else {
        (best.f_r, 0.1 * res / (best.n_rot.max(1) as f64), best.f_c)
    };
    let cand = |s: &Scored, why: String| NameplateCandidate {
        f_r: s.f_r,
        teeth: s.z,
        f_mesh: s.f_c,
        score: s.score,
        lines_explained: s.explained,
        lines_empty: s.empty,
        f_r_lines: s.f_r_lines,
        why,
    };
    let candidates: Vec<NameplateCandidate> = distinct
        .iter()
        .enumerate()
        .map(|(i, s)| {
            cand(
                s,
                if i == 0 {
                    String::new()
                } else {
                    why_lost(&best, s)
                },
            )
        })
        .collect();
    let evidence = format!(
        "{} carrier harmonics, {} sideband pair index(es), {} rotational orders: {} lines explained, {} predicted without power{}",
        best.n_car,
        best.n_side,
        best.n_rot,
        best.explained,
        best.empty,
        if best.shifted {
            format!(
                "; the mesh line sits {:+.4} Hz off z f_r (a breakage shift)",
                best.f_c - best.z as f64 * best.f_r
            )
        } else {
            String::new()
        }
    );
    Some(Nameplate {
        f_r,
        f_r_stderr,
        teeth: best.z,
        f_mesh,
        margin,
        sure: doubt.is_empty(),
        evidence,
        runner_up: candidates.get(1).cloned(),
        candidates,
        searched: search.describe(),
        doubt: doubt.join("; "),
    })
}
