//! Modulations at a common non-order sideband spacing around the carriers (a belt, a
//! coupling, another shaft: AM or PM from the pairs' phases, the index per order), the
//! sideband and combination-tone predicates the other searches share.

use std::collections::BTreeMap;

use super::{
    cv, effect_file, param, param_m, pm_hz, small_fraction, Ctx, Proposal, MAX_SIDEBAND_K,
};

/// A line's place among the sidebands: (line, carrier order m, sideband k).
type Hit = (usize, i64, i64);

/// What the carriers' pairs say of a modulation at spacing s.
struct Pairs {
    /// AM, PM, or both (unequal sidebands).
    am: bool,
    pm: bool,
    /// Per carrier m: the pair's amplitude over the carrier's (the index).
    index: Vec<(i64, f64)>,
    /// The lowest carrier's upper sideband phase against the carrier's (χ of a PM).
    chi_low: Option<(i64, f64)>,
    /// The carriers' orders.
    carriers: std::collections::BTreeSet<i64>,
}

impl Ctx<'_> {
    /// The strongest modulation at a common non-order spacing around the carriers, and the
    /// lines it claims.
    pub(super) fn modulation(&self, pool: &[usize], idx: usize) -> Option<(Proposal, Vec<usize>)> {
        let b = self.b;
        let f_mesh = b.f_mesh;
        let m_max = b.cfg.m_total().max(1) as i64;
        // each line near a carrier: (line, m, δ = f − m f_mesh)
        let near: Vec<(usize, i64, f64)> = pool
            .iter()
            .filter_map(|&i| {
                let f = self.lines[i].freq_hz;
                let m = (f / f_mesh).round() as i64;
                let d = f - m as f64 * f_mesh;
                (m >= 1 && m <= m_max && d.abs() > self.tol && d.abs() < 0.5 * f_mesh)
                    .then_some((i, m, d))
            })
            .collect();
        if near.len() < 2 {
            return None;
        }
        let (s0, hits) = self.best_spacing(&near)?;
        // least-squares spacing over the matched lines (weights: power ratios)
        let (mut num, mut den) = (0.0, 0.0);
        for &(i, m, k) in &hits {
            let w = self.lines[i].snr;
            let d = self.lines[i].freq_hz - m as f64 * f_mesh;
            num += w * k as f64 * d;
            den += w * (k * k) as f64;
        }
        let s = if den > 0.0 { num / den } else { s0 };
        let rho = s / b.f_r;
        let Pairs {
            am,
            pm,
            index,
            chi_low,
            carriers,
        } = self.pairs(&hits, s);
        let m_lo = *carriers.iter().next()?;
        let m_hi = *carriers.iter().next_back()?;
        // index ∝ m when the per-order indices over m agree (coefficient of variation < 0.5)
        let per_m: Vec<f64> = index.iter().map(|(m, v)| v / *m as f64).collect();
        let prop_m = per_m.len() >= 2 && cv(&per_m) < 0.5;
        // the same sidebands around the rotational lines: the shaft angle itself wobbles
        // (SIGNATURES.md §4), a speed fluctuation rather than a modulation of the mesh
        let rot_hits = self.rotational_sidebands(pool, s);
        if pm && rot_hits.len() >= 2 {
            let mut claimed: Vec<usize> = hits.iter().map(|h| h.0).collect();
            claimed.extend(&rot_hits);
            // the lowest carrier's index: the small-index reading holds best there
            let (m1, beta1) = index.first().copied().unwrap_or((1, 0.0));
            let chi = chi_low.map_or(0.0, |c| c.1);
            return Some((
                self.fluctuation(idx, s, beta1 / m1 as f64, chi, &claimed),
                claimed,
            ));
        }
        let name = format!("mod_{idx}");
        let rp = format!("rho_{idx}");
        let ratio_sd = self.sigma_f(hits.iter().map(|h| self.lines[h.0].snr).sum()) / b.f_r;
        let mut params = vec![param(
            &rp,
            "1",
            rho - (6.0 * ratio_sd).max(2e-3 * rho),
            rho + (6.0 * ratio_sd).max(2e-3 * rho),
            rho,
        )];
        let terms = self.modulation_terms(idx, (am, pm, prop_m), (m_lo, m_hi), &mut params);
        let belief = self.modulation_belief(
            (am, pm, prop_m),
            (m_lo, m_hi),
            s,
            ratio_sd,
            &per_m,
            rot_hits.len(),
        );
        let text = effect_file(&name, &belief, None, &terms, &params);
        let lines_hz = hits.iter().map(|h| self.lines[h.0].freq_hz).collect();
        Some((
            Proposal {
                name,
                kind: "modulation".into(),
                belief,
                text,
                file: String::new(),
                lines_hz,
                spacing_hz: s,
                start: BTreeMap::new(),
            },
            hits.iter().map(|h| h.0).collect(),
        ))
    }

    /// The proposal's belief: AM, PM or both of carriers m_lo..m_hi at ρ f_r, the index
    /// (∝ m or per order), what sits at that ratio (a member at p/q of the shaft, a belt;
    /// or a speed fluctuation whose rotational sidebands are below the noise).
    fn modulation_belief(
        &self,
        (am, pm, prop_m): (bool, bool, bool),
        (m_lo, m_hi): (i64, i64),
        s: f64,
        ratio_sd: f64,
        per_m: &[f64],
        n_rot_hits: usize,
    ) -> String {
        let b = self.b;
        let rho = s / b.f_r;
        let kind_words = match (am, pm) {
            (false, true) => "phase modulation",
            (true, false) => "amplitude modulation",
            _ => "amplitude and phase modulation (unequal sidebands)",
        };
        let index_words = if pm && prop_m {
            let beta = per_m.iter().sum::<f64>() / per_m.len() as f64;
            format!(" (index ∝ m: ≈ {beta:.3} rad × m)")
        } else if pm {
            format!(" (index per order, m = {m_lo}..{m_hi})")
        } else {
            String::new()
        };
        let member = match small_fraction(rho, ratio_sd) {
            Some((p, q)) => format!(
                "a member at {p}/{q} of the shaft (another shaft of a gear train, an idler)"
            ),
            None => "a belt or coupling at that ratio".to_string(),
        };
        // a phase modulation ∝ m is also what a speed fluctuation does to the mesh: its
        // rotational lines' sidebands, z times weaker per order, may sit below the noise
        let beta_bar = per_m.iter().sum::<f64>() / per_m.len().max(1) as f64;
        let member = if pm && prop_m && n_rot_hits < 2 && !self.rot_sidebands_visible(s, beta_bar) {
            format!(
                "{member}; or the shaft speed fluctuating at {s:.3} Hz, if the rotational lines' sidebands (z = {} times weaker per order) are below the noise",
                b.z
            )
        } else {
            member
        };
        format!(
            "{kind_words} of the mesh carriers {m_lo}..{m_hi} at {rho:.4} f_r ({}){index_words}: {member}",
            pm_hz(s, ratio_sd * b.f_r)
        )
    }

    /// The candidate spacing |δ|/k (k ≤ 3) of the lines `near` the carriers whose sideband
    /// series scores highest by the matched lines' power, and its lines; None where no
    /// spacing catches a pair.
    fn best_spacing(&self, near: &[(usize, i64, f64)]) -> Option<(f64, Vec<Hit>)> {
        let mut best: Option<(f64, f64, Vec<Hit>)> = None;
        for &(_, _, d) in near {
            for k in 1..=3 {
                let s = d.abs() / k as f64;
                if s <= 2.0 * self.tol || self.is_whole_order(s) {
                    continue;
                }
                let series = self.sideband_series(near, s);
                let hits: Vec<Hit> = series.iter().map(|h| (h.0, h.1, h.2)).collect();
                // each line's power less the chance that a comb of spacing s catches a line
                // anyway (2 w / s): a third of the spacing took a belt's ±0.58 f_r pairs as
                // its ±3rd sidebands and the weak ±0.42 f_r combination tones as its ±2nd
                let score: f64 = series
                    .iter()
                    .map(|&(i, _, _, w)| self.lines[i].snr * (1.0 - (2.0 * w / s).min(1.0)))
                    .sum();
                // a modulation shows as pairs: ±k around one carrier (SIGNATURES.md §3)
                let paired = hits
                    .iter()
                    .any(|h| h.2 > 0 && hits.iter().any(|o| o.1 == h.1 && o.2 == -h.2));
                if hits.len() < 2 || !paired {
                    continue;
                }
                if best
                    .as_ref()
                    .map_or(true, |(_, sc, _)| score > *sc * 1.0001)
                {
                    best = Some((s, score, hits));
                }
            }
        }
        best.map(|(s, _, hits)| (s, hits))
    }

    /// AM or PM from the first pairs' mean phase against their carrier's, the index per
    /// carrier, the lowest carrier's χ.
    fn pairs(&self, hits: &[Hit], s: f64) -> Pairs {
        let f_mesh = self.b.f_mesh;
        let (mut c2, mut wsum) = (0.0, 0.0);
        let mut index: Vec<(i64, f64)> = Vec::new();
        // the lowest carrier's upper sideband phase against the carrier's: χ of a phase
        // modulation β sin(2π s t + χ) (no mod-π ambiguity: one side, the carrier known)
        let mut chi_low: Option<(i64, f64)> = None;
        let carriers: std::collections::BTreeSet<i64> = hits.iter().map(|h| h.1).collect();
        for &m in &carriers {
            let fc = m as f64 * f_mesh;
            let c = self.line(&self.pred_w, fc);
            let u = self.line(&self.res_w, fc + s);
            let lo = self.line(&self.res_w, fc - s);
            if c.norm() <= 0.0 {
                continue;
            }
            let d = 0.5 * (u.arg() + lo.arg()) - c.arg();
            let w = u.norm().min(lo.norm());
            c2 += w * (2.0 * d).cos();
            wsum += w;
            index.push((m, (u.norm() + lo.norm()) / c.norm()));
            if chi_low.is_none() {
                chi_low = Some((m, u.arg() - c.arg()));
            }
        }
        let am_like = if wsum > 0.0 { c2 / wsum } else { 0.0 };
        let (am, pm) = if am_like > 0.5 {
            (true, false)
        } else if am_like < -0.5 {
            (false, true)
        } else {
            (true, true)
        };
        Pairs {
            am,
            pm,
            index,
            chi_low,
            carriers,
        }
    }

    /// The model file's terms of modulation `idx` (phase: ∝ m or per order; envelope per
    /// order), their parameters appended to `params`.
    fn modulation_terms(
        &self,
        idx: usize,
        (am, pm, prop_m): (bool, bool, bool),
        (m_lo, m_hi): (i64, i64),
        params: &mut Vec<String>,
    ) -> Vec<String> {
        let rp = format!("rho_{idx}");
        let mut terms = Vec::new();
        let all = format!("[1, {}]", self.b.cfg.m);
        if pm {
            if prop_m {
                terms.push(format!(
                    "  {{ target = \"phase\", orders = {all}, formula = \"{{m}} * (pc_{idx} * sin(order({rp})) + ps_{idx} * cos(order({rp})))\" }},"
                ));
                params.push(param(&format!("pc_{idx}"), "rad", -1.0, 1.0, 0.0));
                params.push(param(&format!("ps_{idx}"), "rad", -1.0, 1.0, 0.0));
            } else {
                terms.push(format!(
                    "  {{ target = \"phase\", orders = [{m_lo}, {m_hi}], formula = \"pc_{idx}_{{m}} * sin(order({rp})) + ps_{idx}_{{m}} * cos(order({rp}))\" }},"
                ));
                params.push(param_m(
                    &format!("pc_{idx}_{{m}}"),
                    m_lo,
                    m_hi,
                    "rad",
                    -1.0,
                    1.0,
                ));
                params.push(param_m(
                    &format!("ps_{idx}_{{m}}"),
                    m_lo,
                    m_hi,
                    "rad",
                    -1.0,
                    1.0,
                ));
            }
        }
        if am {
            terms.push(format!(
                "  {{ target = \"envelope\", orders = [{m_lo}, {m_hi}], formula = \"ac_{idx}_{{m}} * cos(order({rp})) + as_{idx}_{{m}} * sin(order({rp}))\" }},"
            ));
            let u = &self.b.opts.unit;
            params.push(param_m(
                &format!("ac_{idx}_{{m}}"),
                m_lo,
                m_hi,
                u,
                -1e9,
                1e9,
            ));
            params.push(param_m(
                &format!("as_{idx}_{{m}}"),
                m_lo,
                m_hi,
                u,
                -1e9,
                1e9,
            ));
        }
        terms
    }

    /// Would a speed fluctuation at s with a mesh index `beta_bar` × m show sidebands
    /// around the rotational lines (index β̄ n / z on order n) above the significance level?
    pub(super) fn rot_sidebands_visible(&self, s: f64, beta_bar: f64) -> bool {
        let b = self.b;
        let noise = crate::diagnose::lines::hann_noise_amp2(self.noise_var, b.n);
        (1..=b.cfg.nl).any(|n| {
            let a = self.line(&self.pred_w, n as f64 * b.f_r).norm();
            let side = 0.5 * a * beta_bar * n as f64 / b.z.max(1) as f64;
            s < n as f64 * b.f_r && side * side > 2.0 * self.thr_ratio * noise
        })
    }

    /// Lines at n f_r ± k s around the rotational lines (n ≤ NL, 1 ≤ |k| ≤ MAX_SIDEBAND_K).
    pub(super) fn rotational_sidebands(&self, pool: &[usize], s: f64) -> Vec<usize> {
        pool.iter()
            .copied()
            .filter(|&i| self.rot_sideband(self.lines[i].freq_hz, s))
            .collect()
    }

    /// The sidebands of spacing near s0: the lines within the match tolerance, the spacing
    /// re-estimated from them (least squares, weights k² p), then only the lines that agree
    /// with it within their own uncertainty and k times the spacing's (4 σ, at least a fifth
    /// of a bin), each with its acceptance window (Hz): (line, m, k, window).
    pub(super) fn sideband_series(
        &self,
        near: &[(usize, i64, f64)],
        s0: f64,
    ) -> Vec<(usize, i64, i64, f64)> {
        let f_mesh = self.b.f_mesh;
        self.refine_comb(s0, |s| {
            self.sideband_hits(near, s)
                .into_iter()
                .map(|(i, m, k)| (i, k, self.lines[i].freq_hz - m as f64 * f_mesh, m))
                .collect()
        })
        .into_iter()
        .map(|((i, k, _, m), w)| (i, m, k, w))
        .collect()
    }

    /// Lines at m f_mesh + k s (1 ≤ |k| ≤ MAX_SIDEBAND_K): (line, m, k).
    pub(super) fn sideband_hits(
        &self,
        near: &[(usize, i64, f64)],
        s: f64,
    ) -> Vec<(usize, i64, i64)> {
        near.iter()
            .filter_map(|&(i, m, d)| {
                let k = (d / s).round() as i64;
                (k != 0 && k.abs() <= MAX_SIDEBAND_K && (d - k as f64 * s).abs() <= self.tol)
                    .then_some((i, m, k))
            })
            .collect()
    }

    /// Is f a combination tone of a proposal's spacing (or fundamental) s: m f_mesh + n f_r
    /// + k s for a modulation, that or n f_r + k s for a speed fluctuation (every line has
    /// its sidebands), h s for a clock (it adds to the record: its own harmonics only)?
    pub(super) fn combination(&self, f: f64, s: f64, kind: &str) -> bool {
        match kind {
            "modulation" => self.mesh_sideband(f, s),
            "speed" => self.mesh_sideband(f, s) || self.rot_sideband(f, s),
            _ => {
                let h = (f / s).round();
                h >= 1.0 && (f - h * s).abs() <= self.tol
            }
        }
    }

    /// f = m f_mesh + n f_r + k s (|n| ≤ z/2, 1 ≤ |k| ≤ MAX_SIDEBAND_K)?
    pub(super) fn mesh_sideband(&self, f: f64, s: f64) -> bool {
        let b = self.b;
        let m = (f / b.f_mesh).round();
        if m < 1.0 {
            return false;
        }
        let n_max = (b.z as i64 / 2).max(2) as f64;
        (-MAX_SIDEBAND_K..=MAX_SIDEBAND_K)
            .filter(|&k| k != 0)
            .any(|k| {
                let d = f - m * b.f_mesh - k as f64 * s;
                let n = (d / b.f_r).round();
                n.abs() <= n_max && (d - n * b.f_r).abs() <= self.tol
            })
    }

    /// f = n f_r + k s around a rotational line (n ≤ NL, 1 ≤ |k| ≤ MAX_SIDEBAND_K)?
    pub(super) fn rot_sideband(&self, f: f64, s: f64) -> bool {
        let b = self.b;
        (1..=b.cfg.nl as i64).any(|n| {
            let d = f - n as f64 * b.f_r;
            let k = (d / s).round() as i64;
            k != 0 && k.abs() <= MAX_SIDEBAND_K && (d - k as f64 * s).abs() <= self.tol
        })
    }

    /// Is f a whole order of f_r (a catalog effect's spacing or harmonic), to within what
    /// the record resolves ([`super::RESOLVED_BINS`] bins)? The fit's
    /// f_r is known to a small fraction of a bin; mains at 60.02 Hz, 2.5 bins from 2 f_r,
    /// was refused as one within the former two tolerances (4 bins).
    pub(super) fn is_whole_order(&self, f: f64) -> bool {
        let n = (f / self.b.f_r).round();
        n >= 1.0 && (f - n * self.b.f_r).abs() < super::RESOLVED_BINS / self.b.t_rec
    }
}
