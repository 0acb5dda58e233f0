//! [`detect_nameplate`]: the carrier and speed candidates from the record's peaks, every
//! (f_r, f_c) pair scored, the distinct answers rescored at their exact-DTFT speed, and the
//! answer with its margin, doubts and candidates.

use super::peaks::{bh_power, find_peaks, Peak, Peaks, Scale};
use super::score::{refine_fr, score, why_lost, Scored};
use super::types::{Nameplate, NameplateCandidate, NameplateSearch, SURE_MARGIN};
use crate::spectrum::{centred, estimate_speed};

/// Strongest peaks tried as the carrier (mesh fundamental).
const CARRIER_CANDIDATES: usize = 10;
/// Largest breakage shift |f_c − z f_r| accepted, as a fraction of f_r.
const MAX_SHIFT_REL: f64 = 0.2;

/// Leading distinct answers rescored at their exact-DTFT speed.
const RESCORED: usize = 4;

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
    let r = Ranges {
        f_lo,
        f_hi,
        z_lo,
        z_hi,
    };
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
    let (carriers, speeds) = candidates(&pk, &r, res);
    let all = score_pairs(&carriers, &speeds, &pk, &sc, &r);
    if all.is_empty() {
        return None;
    }
    let distinct = distinct_answers(all, x, fs, &pk, &sc, &r);
    Some(answer(x, fs, search, &distinct, &sc, &r))
}

/// The searched speed and tooth-count ranges.
struct Ranges {
    f_lo: f64,
    f_hi: f64,
    z_lo: u32,
    z_hi: u32,
}

impl Ranges {
    /// A speed in the searched range (within 0.1 %).
    fn in_range(&self, f: f64) -> bool {
        f >= self.f_lo * 0.999 && f <= self.f_hi * 1.001
    }
}

/// Carrier candidates (the strongest peaks that can be a mesh fundamental, and their
/// halves) and speed candidates (low peaks over small orders, spacings of strong peaks,
/// carriers over z, and each one's half and double).
fn candidates(pk: &Peaks, r: &Ranges, res: f64) -> (Vec<f64>, Vec<f64>) {
    // carrier candidates: the strongest peaks that can be a mesh fundamental
    let fc_lo = r.z_lo as f64 * r.f_lo * (1.0 - MAX_SHIFT_REL);
    let fc_hi = r.z_hi as f64 * r.f_hi * (1.0 + MAX_SHIFT_REL);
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
    for p in by_snr.iter().take(60) {
        for q in 1..=6 {
            let f = p.f / q as f64;
            if r.in_range(f) {
                speeds.push(f);
            }
        }
    }
    let strong: Vec<&Peak> = by_snr.iter().take(40).copied().collect();
    for a in &strong {
        for b in &strong {
            let d = b.f - a.f;
            if d > 0.0 && r.in_range(d) {
                speeds.push(d);
            }
        }
    }
    for &fc in &carriers {
        for z in r.z_lo..=r.z_hi {
            let f = fc / z as f64;
            if r.in_range(f) {
                speeds.push(f);
            }
        }
    }
    // ambiguity variants explicitly: f_r / 2, 2 f_r
    let more: Vec<f64> = speeds
        .iter()
        .flat_map(|&f| [0.5 * f, 2.0 * f])
        .filter(|&f| r.in_range(f))
        .collect();
    speeds.extend(more);
    speeds.sort_by(|a, b| a.total_cmp(b));
    speeds.dedup_by(|a, b| (*a - *b).abs() < 0.05 * res);
    (carriers, speeds)
}

/// Every (f_r, f_c) pair whose z is in range and whose shift is small, its f_r refined
/// and scored.
fn score_pairs(
    carriers: &[f64],
    speeds: &[f64],
    pk: &Peaks,
    sc: &Scale,
    r: &Ranges,
) -> Vec<Scored> {
    // score every (f_r, f_c) pair whose z is in range and whose shift is small
    let mut all: Vec<Scored> = Vec::new();
    for &fc in carriers {
        for &f0 in speeds {
            let z0 = (fc / f0).round();
            if z0 < r.z_lo as f64 || z0 > r.z_hi as f64 {
                continue;
            }
            if (fc - z0 * f0).abs() > MAX_SHIFT_REL * f0 + sc.tol0 {
                continue;
            }
            let f_r = refine_fr(f0, fc, pk, sc);
            if !r.in_range(f_r) {
                continue;
            }
            let z = (fc / f_r).round();
            if z < r.z_lo as f64
                || z > r.z_hi as f64
                || (fc - z * f_r).abs() > MAX_SHIFT_REL * f_r + sc.tol0
            {
                continue;
            }
            all.push(score(f_r, fc, z as u32, pk, sc));
        }
    }
    all
}

/// The distinct answers (another z, or an f_r more than 1 % away), best first, the
/// leading ones rescored at their exact-DTFT speed.
fn distinct_answers(
    mut all: Vec<Scored>,
    x: &[f64],
    fs: f64,
    pk: &Peaks,
    sc: &Scale,
    r: &Ranges,
) -> Vec<Scored> {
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
        if est.f_r.is_finite() && (est.f_r - s.f_r).abs() < 0.005 * s.f_r && r.in_range(est.f_r) {
            let r = score(est.f_r, s.f_c, s.z, pk, sc);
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
    merged
}

/// The answer: the best of the distinct answers, its margin over the runner-up, the
/// doubts, its f_r refined by exact-DTFT least squares, and the candidates.
fn answer(
    x: &[f64],
    fs: f64,
    search: &NameplateSearch,
    distinct: &[Scored],
    sc: &Scale,
    r: &Ranges,
) -> Nameplate {
    let best = distinct[0].clone();
    let runner = distinct.get(1).cloned();
    let margin = runner
        .as_ref()
        .map(|r| best.score - r.score)
        .unwrap_or(f64::INFINITY);
    let given = r.z_lo == r.z_hi || r.f_hi <= 1.1 * r.f_lo;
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
        (
            best.f_r,
            0.1 * sc.res / (best.n_rot.max(1) as f64),
            best.f_c,
        )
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
    Nameplate {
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
    }
}
