//! One nameplate hypothesis (f_r, carrier f_c, z) scored against the record's lines (a
//! line-count BIC: carriers, sidebands, rotational comb, each the prefix that scores best),
//! its f_r refined by weighted least squares over its matched lines, and why a runner-up
//! lost, in words.

use super::peaks::{Peaks, Scale};

/// Most carrier harmonics, sideband indices and rotational orders a hypothesis predicts.
pub(super) const MAX_CARRIERS: usize = 10;
pub(super) const MAX_SIDEBANDS: usize = 4;
pub(super) const MAX_ROT: usize = 40;

/// A hypothesis' scoring.
#[derive(Debug, Clone)]
pub(super) struct Scored {
    pub(super) f_r: f64,
    pub(super) f_c: f64,
    pub(super) z: u32,
    pub(super) score: f64,
    pub(super) explained: usize,
    pub(super) empty: usize,
    pub(super) f_r_lines: usize,
    pub(super) n_rot: usize,
    pub(super) n_car: usize,
    pub(super) n_side: usize,
    pub(super) shifted: bool,
}

/// Refine f_r for a hypothesis: match its f_r lines (rotational orders n f_r and sidebands
/// m f_c ± k f_r, m ≤ 3) order by order with a tolerance that shrinks as the estimate
/// improves, and solve the weighted least squares f_r = Σ w q y / Σ w q².
pub(super) fn refine_fr(f_r0: f64, f_c: f64, pk: &Peaks, sc: &Scale) -> f64 {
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
pub(super) fn score(f_r: f64, f_c: f64, z: u32, pk: &Peaks, sc: &Scale) -> Scored {
    let mut claims = Claims {
        peaks: vec![false; pk.p.len()],
        lines: Vec::new(),
    };
    let sigma = 0.1 * sc.res / 6.0; // f_r after refinement: a tenth of a bin at order 6
    let tol_at = |q: f64| sc.tol0 + q * sigma;
    // the fundamentals (the first carrier, the shaft line) are a family's strongest lines:
    // a hypothesis whose fundamental carries no power pays twice
    let first = |i: usize| if i == 1 { 2.0 } else { 1.0 };
    let mut total = 0.0;
    let (mut explained, mut empty, mut f_r_lines) = (0usize, 0usize, 0usize);
    // 1. carriers m f_c
    let carriers = (1..=MAX_CARRIERS)
        .take_while(|&m| (m as f64 * f_c) < sc.nyq)
        .map(|m| {
            let tol = sc.tol0 + m as f64 * 0.05 * sc.res;
            vec![(m as f64 * f_c, tol, first(m))]
        });
    let mut n_car = 0;
    if let Some(b) = best_prefix(pk, sc, &claims, f64::NEG_INFINITY, carriers) {
        total += b.score;
        explained += b.hits;
        empty += b.misses;
        claims = b.claims;
        n_car = b.len;
    }
    // 2. sidebands m f_c ± k f_r, m ≤ n_car
    let sidebands = (1..=MAX_SIDEBANDS).map(|k| {
        let tol = tol_at(k as f64) + sc.tol0 * 0.5;
        let mut lines = Vec::new();
        for m in 1..=n_car {
            for s in [-1.0, 1.0] {
                lines.push((m as f64 * f_c + s * k as f64 * f_r, tol, 1.0));
            }
        }
        lines
    });
    let mut n_side = 0;
    if let Some(b) = best_prefix(pk, sc, &claims, 0.0, sidebands) {
        total += b.score;
        explained += b.hits;
        f_r_lines += b.hits;
        empty += b.misses;
        claims = b.claims;
        n_side = b.len;
    }
    // 3. rotational comb n f_r
    let comb = (1..=MAX_ROT)
        .take_while(|&n| (n as f64 * f_r) < sc.nyq)
        .map(|n| vec![(n as f64 * f_r, tol_at(n as f64), first(n))]);
    let mut n_rot = 0;
    if let Some(b) = best_prefix(pk, sc, &claims, 0.0, comb) {
        total += b.score;
        explained += b.hits;
        f_r_lines += b.hits;
        empty += b.misses;
        n_rot = b.len;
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
        n_rot,
        n_car,
        n_side,
        shifted,
    }
}

/// What a hypothesis has claimed so far: the peaks its lines took, the lines it predicted.
#[derive(Clone)]
struct Claims {
    peaks: Vec<bool>,
    lines: Vec<f64>,
}

/// The value of one predicted line at f (tolerance tol; without power it costs cost·c):
/// (value, explained, predicted without power). A line predicted twice counts once, a peak
/// another line took is free.
fn value(
    pk: &Peaks,
    sc: &Scale,
    f: f64,
    tol: f64,
    cost: f64,
    cl: &mut Claims,
) -> (f64, bool, bool) {
    if f <= 0.5 * sc.res || f >= sc.nyq {
        return (0.0, false, false);
    }
    let dup = cl.lines.iter().any(|&g| (g - f).abs() < tol);
    cl.lines.push(f);
    match pk.near(f, tol) {
        Some(i) if !cl.peaks[i] => {
            cl.peaks[i] = true;
            (pk.p[i].snr.min(sc.cap) - sc.c, true, false)
        }
        Some(_) => (0.0, false, false),
        None if dup => (0.0, false, false),
        None => (-cost * sc.c, false, true),
    }
}

/// The prefix of a family that scores best.
struct Prefix {
    /// Steps taken (carrier harmonics, sideband indices, rotational orders).
    len: usize,
    score: f64,
    hits: usize,
    misses: usize,
    /// The claims after the prefix.
    claims: Claims,
}

/// The best prefix of a family, step by step (each step its lines: frequency, tolerance,
/// cost), above `floor`; None when no prefix scores above it.
fn best_prefix(
    pk: &Peaks,
    sc: &Scale,
    claims: &Claims,
    floor: f64,
    steps: impl Iterator<Item = Vec<(f64, f64, f64)>>,
) -> Option<Prefix> {
    let mut cl = claims.clone();
    let (mut run, mut hits, mut misses) = (0.0, 0, 0);
    let mut best: Option<Prefix> = None;
    let mut best_score = floor;
    for (i, lines) in steps.enumerate() {
        for (f, tol, cost) in lines {
            let (v, hit, miss) = value(pk, sc, f, tol, cost, &mut cl);
            run += v;
            hits += hit as usize;
            misses += miss as usize;
        }
        if run > best_score {
            best_score = run;
            best = Some(Prefix {
                len: i + 1,
                score: run,
                hits,
                misses,
                claims: cl.clone(),
            });
        }
    }
    best
}

/// Why `r` lost to `b`, in words.
pub(super) fn why_lost(b: &Scored, r: &Scored) -> String {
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
