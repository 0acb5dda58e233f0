//! Clocks: a harmonic series h f_c whose fundamental is no whole order of f_r (mains, a
//! second machine with its tooth count, a member locked at p/q of the shaft).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::{effect_file, gcd_all, param, pm_hz, small_fraction, Ctx, Proposal, MAX_HARMONICS};

/// Highest harmonic number a line is read as (a series member beyond it is more likely a
/// chance line inside the comb's widening windows than a member).
const MAX_HARMONIC: i64 = 64;

/// A harmonic series: its fundamental, its score, its members (line, h).
type Series = (f64, f64, Vec<(usize, i64)>);

impl Ctx<'_> {
    /// The strongest harmonic series h f_c whose fundamental is no whole order of f_r.
    pub(super) fn clock(&self, pool: &[usize], idx: usize) -> Option<(Proposal, Vec<usize>)> {
        let b = self.b;
        let (f0, score, mut hits) = self.best_series(pool)?;
        // a lone line must stand well clear of the false-alarm level
        if hits.len() == 1 && self.lines[hits[0].0].snr < 2.0 * self.thr_ratio {
            return None;
        }
        // least-squares fundamental over the series: f_h / h weighted by h² p_h
        let (mut num, mut den) = (0.0, 0.0);
        for &(i, h) in &hits {
            let w = self.lines[i].snr * (h * h) as f64;
            num += w * self.lines[i].freq_hz / h as f64;
            den += w;
        }
        let f_c = if den > 0.0 { num / den } else { f0 };
        let sd = self.sigma_f(den.max(score));
        hits.sort_by_key(|h| h.1);
        hits.dedup_by_key(|h| h.1);
        let (keep, harmonics) = self.clock_harmonics(&hits, f_c);
        let ratio = f_c / b.f_r;
        let member = small_fraction(ratio, sd / b.f_r);
        let name = format!("clock_{idx}");
        let (term, params) = self.clock_terms(idx, f_c, sd, member.is_some(), &harmonics);
        let list = harmonics
            .iter()
            .map(|h| h.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        // a strong high harmonic with neighbours: another machine's mesh line
        let top = keep
            .iter()
            .copied()
            .max_by(|a, c| self.lines[a.0].snr.total_cmp(&self.lines[c.0].snr))?;
        let machine_z = (top.1 >= 5
            && keep
                .iter()
                .any(|h| (h.1 - top.1).abs() == 1 || h.1 == 2 * top.1))
        .then_some(top.1);
        let fq = pm_hz(f_c, sd);
        let (kind, belief) = if let Some((p, q)) = member {
            (
                "member",
                format!(
                    "lines at {list} × {ratio:.4} f_r ({fq}, ≈ {p}/{q} f_r): a member locked to the shaft at that ratio (another shaft, an idler, a belt)"
                ),
            )
        } else if [50.0, 60.0].iter().any(|m| (f_c - m).abs() < 0.005 * m) {
            (
                "clock",
                format!(
                    "a clock at {fq} with harmonics {list}: electrical (mains hum), no order of f_r ({ratio:.4} f_r)"
                ),
            )
        } else if let Some(z2) = machine_z {
            (
                "machine",
                format!(
                    "a second machine at {fq} with {z2} teeth (its mesh line {:.2} Hz is its strongest line; harmonics {list}), no order of f_r ({ratio:.4} f_r)",
                    z2 as f64 * f_c
                ),
            )
        } else {
            (
                "clock",
                format!(
                    "a clock at {fq} with harmonics {list}, no order of f_r ({ratio:.4} f_r): another machine, a fan or an electrical source"
                ),
            )
        };
        let text = effect_file(&name, &belief, Some(&term), &[], &params);
        let claimed: Vec<usize> = hits.iter().map(|h| h.0).collect();
        Some((
            Proposal {
                name,
                kind: kind.into(),
                belief,
                text,
                file: String::new(),
                lines_hz: claimed.iter().map(|&i| self.lines[i].freq_hz).collect(),
                spacing_hz: f_c,
                start: BTreeMap::new(),
            },
            claimed,
        ))
    }

    /// The fundamental (a line of the 20 strongest over h ≤ 24) whose harmonic series scores
    /// highest, its score and its members (line, h); None where no series has coprime
    /// members.
    fn best_series(&self, pool: &[usize]) -> Option<Series> {
        let mut strongest: Vec<usize> = pool.to_vec();
        strongest.sort_by(|&a, &c| self.lines[c].snr.total_cmp(&self.lines[a].snr));
        strongest.truncate(20);
        let mut best: Option<Series> = None;
        for &i in &strongest {
            // up to the 24th: a member at p/q of the shaft shows only its high orders
            // (half orders 11/2 … 19/2 f_r are harmonics 11 … 19 of f_r/2)
            for h in 1..=24 {
                let f_c = self.lines[i].freq_hz / h as f64;
                if f_c < 2.0 * self.tol || self.is_whole_order(f_c) {
                    continue;
                }
                let series = self.series_hits(pool, f_c);
                let hits: Vec<(usize, i64)> = series.iter().map(|h| (h.0, h.1)).collect();
                if hits.is_empty() || gcd_all(hits.iter().map(|h| h.1)) != 1 {
                    continue;
                }
                // each member's power, less the chance that a line anywhere falls within its
                // window of some harmonic (2 w / f_c): a low fundamental's wide comb catches
                // other structures' lines (a 2.5-Hz "clock" took the 24th and 48th harmonics
                // for mains at 59.93 Hz and a chance line as its 457th)
                let score: f64 = series
                    .iter()
                    .map(|&(i, _, w)| self.lines[i].snr * (1.0 - (2.0 * w / f_c).min(1.0)))
                    .sum();
                // the same lines with a higher fundamental win (f_c, not a subharmonic)
                if best
                    .as_ref()
                    .map_or(true, |(_, sc, _)| score > *sc * 1.0001)
                {
                    best = Some((f_c, score, hits));
                }
            }
        }
        best
    }

    /// The series' strongest members (at most MAX_HARMONICS, by h) and the harmonics the
    /// model file carries: those, then members no peak was found for, sorted.
    fn clock_harmonics(&self, hits: &[(usize, i64)], f_c: f64) -> (Vec<(usize, i64)>, Vec<i64>) {
        let b = self.b;
        // members of the series no peak was found for (hidden beside a model line): every
        // harmonic up to two beyond the highest whose residual power is significant there
        let h_top = hits.iter().map(|h| h.1).max().unwrap_or(1);
        let h_end = (h_top + 2)
            .min((b.fmax / f_c).floor() as i64)
            .min(MAX_HARMONIC);
        let noise = crate::diagnose::lines::hann_noise_amp2(self.noise_var, b.n);
        let mut extra: Vec<i64> = Vec::new();
        for h in 1..=h_end {
            if hits.iter().any(|x| x.1 == h) {
                continue;
            }
            let a = self.line(&self.res_w, h as f64 * f_c).norm();
            if a * a > self.thr_ratio * noise {
                extra.push(h);
            }
        }
        // the strongest harmonics, in order
        let mut keep = hits.to_vec();
        keep.sort_by(|a, c| self.lines[c.0].snr.total_cmp(&self.lines[a.0].snr));
        keep.truncate(MAX_HARMONICS);
        keep.sort_by_key(|h| h.1);
        let mut harmonics: Vec<i64> = keep.iter().map(|h| h.1).collect();
        harmonics.extend(
            extra
                .iter()
                .take(MAX_HARMONICS.saturating_sub(harmonics.len())),
        );
        harmonics.sort_unstable();
        (keep, harmonics)
    }

    /// The clock's term (Σ_h a cos(h angle) + b sin(h angle), the angle a ratio of the
    /// shaft's for a `member`, else of its own clock) and its parameters, the amplitudes
    /// started at the residual's.
    fn clock_terms(
        &self,
        idx: usize,
        f_c: f64,
        sd: f64,
        member: bool,
        harmonics: &[i64],
    ) -> (String, Vec<String>) {
        let b = self.b;
        let ratio = f_c / b.f_r;
        let (fp, angle) = if member {
            (format!("rho_c{idx}"), format!("order(rho_c{idx})"))
        } else {
            (format!("f_c{idx}"), format!("clock(f_c{idx})"))
        };
        let width = (6.0 * sd).max(1e-3 * f_c).max(0.5 / b.t_rec);
        let mut params = vec![if member {
            param(
                &fp,
                "1",
                (f_c - width) / b.f_r,
                (f_c + width) / b.f_r,
                ratio,
            )
        } else {
            param(&fp, "Hz", f_c - width, f_c + width, f_c)
        }];
        let mut term = String::new();
        let u = &b.opts.unit;
        for &h in harmonics {
            // start amplitudes: the residual's complex amplitude at h f_c (a cos + b sin)
            let x = self.line(&self.res_w, h as f64 * f_c);
            let (a, bb) = (x.re, -x.im);
            let (an, bn) = (format!("a_c{idx}h{h}"), format!("b_c{idx}h{h}"));
            let arg = if h == 1 {
                angle.clone()
            } else {
                format!("{h} * {angle}")
            };
            if !term.is_empty() {
                term += " + ";
            }
            let _ = write!(term, "{an} * cos({arg}) + {bn} * sin({arg})");
            params.push(param(&an, u, -1e9, 1e9, a));
            params.push(param(&bn, u, -1e9, 1e9, bb));
        }
        (term, params)
    }

    /// The members of the series near h f_c0: the lines within the match tolerance, the
    /// fundamental re-estimated from them (least squares, weights h² p), then only the lines
    /// that agree with it within their own uncertainty and h times the fundamental's
    /// (4 σ, at least a fifth of a bin): a chance line near a high harmonic of a low f_c is
    /// no member.
    /// Each member with its acceptance window (Hz).
    pub(super) fn series_hits(&self, pool: &[usize], f_c0: f64) -> Vec<(usize, i64, f64)> {
        self.refine_comb(f_c0, |f_c| {
            self.harmonic_hits(pool, f_c)
                .into_iter()
                .map(|(i, h)| (i, h, self.lines[i].freq_hz, ()))
                .collect()
        })
        .into_iter()
        .map(|((i, h, _, ()), w)| (i, h, w))
        .collect()
    }

    /// Lines at h f_c (1 ≤ h ≤ [`MAX_HARMONIC`], within the match tolerance): (line, h).
    pub(super) fn harmonic_hits(&self, pool: &[usize], f_c: f64) -> Vec<(usize, i64)> {
        pool.iter()
            .filter_map(|&i| {
                let f = self.lines[i].freq_hz;
                let h = (f / f_c).round() as i64;
                ((1..=MAX_HARMONIC).contains(&h) && (f - h as f64 * f_c).abs() <= self.tol)
                    .then_some((i, h))
            })
            .collect()
    }
}
