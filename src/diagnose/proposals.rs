//! Stage 2b of the diagnosis: effects the catalog lacks, read from the residual's structure
//! (SIGNATURES.md) and written as model-file effects with start values, which stage 3b
//! trial-fits beside the catalog candidates and ranks by ΔBIC.
//!
//! - Sidebands at m f_mesh ± k s around several carriers with a common spacing s that is no
//!   whole order of f_r: a member at the ratio ρ = s/f_r (a belt, a coupling, another
//!   shaft) modulating the mesh. The pairs' mean phase against the carrier's tells amplitude
//!   (0 mod π) from phase modulation (±π/2) (SIGNATURES.md §3); the index per order from the
//!   pairs' amplitudes over the carrier's (∝ m: one index for every carrier).
//! - A harmonic series h f_c (h = 1, 2, 3, 5 …) whose fundamental is no whole order of f_r:
//!   a clock with its own frequency (mains at 50/60 Hz; another machine, whose mesh line is
//!   its strongest high harmonic, giving its tooth count), or, where f_c is a small fraction
//!   p/q of f_r within its uncertainty, a member locked to the shaft at that ratio.
//!
//! Each proposal uses the fewest parameters that explain its lines: one ratio or frequency
//! (nonlinear, refined by LM from the lines' estimate) and the amplitudes as cos/sin pairs
//! (linear, started from the residual's complex amplitudes).

use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;

use rustfft::num_complex::Complex64;

use crate::spectrum::{hann_amplitudes, hann_weighted};
use serde::{Deserialize, Serialize};

use super::peaks::Lines;
use super::{Base, ResidualLine};

/// Most proposals of one diagnosis (each costs a trial fit).
const MAX_PROPOSALS: usize = 3;
/// Most harmonics of one clock written into its effect.
const MAX_HARMONICS: usize = 12;
/// Most sideband orders k searched around a carrier.
const MAX_SIDEBAND_K: i64 = 4;
/// Largest denominator q of a ratio p/q read as a member locked to the shaft.
const MAX_RATIO_DEN: i64 = 8;

/// A proposed effect: what it believes, its model file, the residual lines it claims.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Proposal {
    /// Name of the effect in its model file (`clock_1`, `mod_1`).
    pub name: String,
    /// "clock", "machine", "member", "modulation".
    pub kind: String,
    /// What it believes, in words, with its numbers.
    pub belief: String,
    /// The model file's text (TOML, one `[[effect]]`).
    pub text: String,
    /// Where the model file was written (what `--add` takes).
    #[serde(default)]
    pub file: String,
    /// Frequencies of the residual lines it claims, Hz.
    pub lines_hz: Vec<f64>,
    /// The sideband spacing (a modulation) or the fundamental (a clock), Hz.
    #[serde(default)]
    pub spacing_hz: f64,
    /// Start values the trial refit takes for the current model's parameters (public
    /// units): a speed fluctuation's carriers under their Bessel share.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub start: BTreeMap<String, f64>,
}

/// A carrier that kept less than 1 / this of its amplitude under a fluctuation (near a zero
/// of J0) says nothing of its envelope: the start restarts that from 0.
const RESTART_GAIN: f64 = 5.0;

/// Stage 2b: proposals from the residual lines (at most [`MAX_PROPOSALS`]).
pub(crate) fn proposals(b: &Base, l: &Lines) -> Vec<Proposal> {
    // lines within two tolerances of one of the model's own lines are its misfit (a biased
    // f_r puts a model line's residual just beside it), not another structure's
    let model_sigs: Vec<_> = b.model.signatures().into_iter().map(|s| s.1).collect();
    let model_lines = super::signature_freqs(&model_sigs, b.f_r, b.f_mesh, b.fmax);
    let free: Vec<usize> = (0..l.rlines.len())
        .filter(|&i| {
            let r = &l.rlines[i];
            !r.at_model_line
                && (r.kind == "fractional" || r.kind == "shifted_mesh")
                && !model_lines
                    .iter()
                    .any(|&f| (f - r.freq_hz).abs() <= 2.0 * l.tol)
        })
        .collect();
    if free.is_empty() {
        return vec![];
    }
    let ctx = Ctx::new(b, l);
    let mut left = free;
    let mut out = Vec::new();
    // numbered after the proposals an earlier step added (a walk's second modulation is
    // mod_2, its parameters rho_2 …): names stay unique in the model
    let first = 1 + b
        .model
        .effect_names()
        .iter()
        .filter_map(|e| {
            ["mod_", "clock_", "speed_"]
                .iter()
                .find_map(|p| e.strip_prefix(p))
                .and_then(|n| n.parse::<usize>().ok())
        })
        .max()
        .unwrap_or(0);
    // greedy: the structure that claims the most line power first, its lines then gone
    while out.len() < MAX_PROPOSALS {
        let n = first + out.len();
        let m = if b.has_mesh {
            ctx.modulation(&left, n)
        } else {
            None
        };
        // a line both could claim goes to the modulation (its pairs are stronger evidence
        // than a harmonic number, which a chance line near a high harmonic also has)
        let unpaired: Vec<usize> = match &m {
            Some((p, claimed)) => left
                .iter()
                .copied()
                .filter(|&i| {
                    !claimed.contains(&i)
                        && !ctx.combination(ctx.lines[i].freq_hz, p.spacing_hz, &p.kind)
                })
                .collect(),
            None => left.clone(),
        };
        let c = ctx.clock(&unpaired, n);
        let power = |p: &Option<(Proposal, Vec<usize>)>| {
            p.as_ref()
                .map_or(0.0, |p| p.1.iter().map(|&i| ctx.lines[i].snr).sum::<f64>())
        };
        let best = if power(&m) >= power(&c) { m } else { c };
        let Some((p, claimed)) = best else {
            break;
        };
        // its combination tones with the shaft's orders go with it (a modulation at s
        // beside the catalog's ± n f_r sidebands puts lines at m f_mesh ± n f_r ± k s)
        let spacing = p.spacing_hz;
        left.retain(|&i| {
            !claimed.contains(&i) && !ctx.combination(ctx.lines[i].freq_hz, spacing, &p.kind)
        });
        out.push(p);
    }
    out
}

/// What the searches read: the lines, the record, the model's prediction.
struct Ctx<'a> {
    lines: &'a [ResidualLine],
    b: &'a Base<'a>,
    tol: f64,
    /// Significance level of a line, as a power ratio over the mean noise bin.
    thr_ratio: f64,
    /// The model's prediction y − r (the carriers' phases are read from it), Hann-weighted.
    pred_w: Vec<f64>,
    /// The residual, Hann-weighted.
    res_w: Vec<f64>,
    /// The residual's noise variance per sample (the spectral floor).
    noise_var: f64,
}

impl<'a> Ctx<'a> {
    fn new(b: &'a Base<'a>, l: &'a Lines) -> Ctx<'a> {
        let noise = super::lines::hann_noise_amp2(l.floor.variance, b.n).max(1e-300);
        Ctx {
            lines: &l.rlines,
            b,
            tol: l.tol,
            thr_ratio: l.thr / noise,
            pred_w: hann_weighted(
                &b.y.iter()
                    .zip(&b.res)
                    .map(|(y, r)| y - r)
                    .collect::<Vec<_>>(),
            ),
            res_w: hann_weighted(&b.res),
            noise_var: l.floor.variance,
        }
    }

    /// Complex amplitude A e^{iψ} of the line A cos(2π f t + ψ) in a Hann-weighted signal.
    fn line(&self, w: &[f64], f: f64) -> Complex64 {
        hann_amplitudes(w, self.b.fs, &[f])[0]
    }

    /// Uncertainty (1 σ) of a line's frequency from its power ratio p over the mean noise
    /// bin (Cramér–Rao for one sinusoid in white noise: 1 / (π T √(2p))).
    fn sigma_f(&self, p: f64) -> f64 {
        1.0 / (PI * self.b.t_rec * (2.0 * p.max(1.0)).sqrt())
    }

    /// The strongest modulation at a common non-order spacing around the carriers, and the
    /// lines it claims.
    fn modulation(&self, pool: &[usize], idx: usize) -> Option<(Proposal, Vec<usize>)> {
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
        // candidate spacings |δ|/k, scored by the matched lines' power
        let mut best: Option<(f64, f64, Vec<(usize, i64, i64)>)> = None;
        for &(_, _, d) in &near {
            for k in 1..=3 {
                let s = d.abs() / k as f64;
                if s <= 2.0 * self.tol || self.is_whole_order(s) {
                    continue;
                }
                let hits = self.sideband_hits(&near, s);
                let score: f64 = hits.iter().map(|h| self.lines[h.0].snr).sum();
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
        let (s0, _, hits) = best?;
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
        // AM or PM from the first pairs' mean phase against their carrier's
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
        let mut terms = Vec::new();
        let mut params = vec![param(
            &rp,
            "1",
            rho - (6.0 * ratio_sd).max(2e-3 * rho),
            rho + (6.0 * ratio_sd).max(2e-3 * rho),
            rho,
        )];
        let all = format!("[1, {}]", b.cfg.m);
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
            let u = &b.opts.unit;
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
        let member = if pm
            && prop_m
            && rot_hits.len() < 2
            && !self.rot_sidebands_visible(s, beta_bar)
        {
            format!(
                "{member}; or the shaft speed fluctuating at {s:.3} Hz, if the rotational lines' sidebands (z = {} times weaker per order) are below the noise",
                b.z
            )
        } else {
            member
        };
        let belief = format!(
            "{kind_words} of the mesh carriers {m_lo}..{m_hi} at {rho:.4} f_r ({}){index_words}: {member}",
            pm_hz(s, ratio_sd * b.f_r)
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

    /// Would a speed fluctuation at s with a mesh index `beta_bar` × m show sidebands
    /// around the rotational lines (index β̄ n / z on order n) above the significance level?
    fn rot_sidebands_visible(&self, s: f64, beta_bar: f64) -> bool {
        let b = self.b;
        let noise = super::lines::hann_noise_amp2(self.noise_var, b.n);
        (1..=b.cfg.nl).any(|n| {
            let a = self.line(&self.pred_w, n as f64 * b.f_r).norm();
            let side = 0.5 * a * beta_bar * n as f64 / b.z.max(1) as f64;
            s < n as f64 * b.f_r && side * side > 2.0 * self.thr_ratio * noise
        })
    }

    /// Lines at n f_r ± k s around the rotational lines (n ≤ NL, 1 ≤ |k| ≤ MAX_SIDEBAND_K).
    fn rotational_sidebands(&self, pool: &[usize], s: f64) -> Vec<usize> {
        pool.iter()
            .copied()
            .filter(|&i| self.rot_sideband(self.lines[i].freq_hz, s))
            .collect()
    }

    /// A speed fluctuation at f_v = s: the shaft's revolutions wobble by w(t) =
    /// wc cos 2π f_v t + ws sin 2π f_v t (a warp), every line's index ∝ its order; `beta`
    /// the mesh carriers' index per mesh order.
    fn fluctuation(&self, idx: usize, s: f64, beta: f64, chi: f64, claimed: &[usize]) -> Proposal {
        let b = self.b;
        let sd = self.sigma_f(claimed.iter().map(|&i| self.lines[i].snr).sum());
        // a mesh order m is shaft order m z: its index 2π m z A_w
        let a_w = beta / (TAU * b.z.max(1) as f64);
        let eps = TAU * s * a_w / b.f_r;
        let name = format!("speed_{idx}");
        let fv = format!("f_v{idx}");
        let width = (6.0 * sd).max(1e-3 * s).max(0.5 / b.t_rec);
        let terms = vec![format!(
            "  {{ target = \"warp\", formula = \"wc_{idx} * cos(clock({fv})) + ws_{idx} * sin(clock({fv}))\" }},"
        )];
        let params = vec![
            param(&fv, "Hz", s - width, s + width, s),
            // w = A_w sin(2π f_v t + χ) = wc cos + ws sin: wc = A_w sin χ, ws = A_w cos χ
            param(&format!("wc_{idx}"), "rev", -1.0, 1.0, a_w * chi.sin()),
            param(&format!("ws_{idx}"), "rev", -1.0, 1.0, a_w * chi.cos()),
        ];
        let belief = format!(
            "the shaft speed fluctuates at {} by about ±{:.2} % of f_r (every line, rotational ones too, carries sidebands at ± k f_v with an index ∝ its order): a cyclic load or a drive's torque ripple",
            pm_hz(s, sd),
            100.0 * eps
        );
        let text = effect_file(&name, &belief, None, &terms, &params);
        Proposal {
            name,
            kind: "speed".into(),
            belief,
            text,
            file: String::new(),
            lines_hz: claimed.iter().map(|&i| self.lines[i].freq_hz).collect(),
            spacing_hz: s,
            start: self.carriers_under_wobble(s, a_w * chi.sin(), a_w * chi.cos()),
        }
    }

    /// The current model's lines read again under the wobble w(t) = wc cos 2π f_v t + ws
    /// sin 2π f_v t (revolutions): a line of shaft order q keeps only J0(2π q A_w) of its
    /// amplitude at its carrier (the rest is in its sidebands, a phase π off past J0's first
    /// zero), so the nominal fit's amplitudes are not the start. Each line's Hann-weighted
    /// demodulation on the warped shaft angle, c_w = Σ w y e^{−i2πq(f_r t + w(t))}, against
    /// the plain one c_p at q f_r gives its true amplitude and phase as the factor c_w / c_p
    /// on the fitted ones (computed order tracking; no phase convention needed). LM cannot
    /// make this move itself: in (amplitude, phase) it cannot pass through amplitude 0 to
    /// turn a carrier round (a ±0.5 % fluctuation at 2.3 Hz on an 11-tooth pump, mesh
    /// index up to 2.8 rad, ended at twice the floor from the nominal amplitudes).
    fn carriers_under_wobble(&self, f_v: f64, wc: f64, ws: f64) -> BTreeMap<String, f64> {
        let b = self.b;
        let p = &b.fit.result.params;
        let f_r = p.get("f_r").copied().unwrap_or(b.f_r);
        let z = b.z.max(1) as f64;
        // (amplitude prefix, phase prefix, shaft orders per index)
        let mut lines: Vec<(String, String, f64)> = Vec::new();
        for (amp, phase, per) in [
            ("a_h", "zeta", z),
            ("am", "", z),
            ("beta", "", z),
            ("a_l", "psi", 1.0),
        ] {
            for k in p.keys() {
                if let Some(idx) = k
                    .strip_prefix(amp)
                    .filter(|r| !r.is_empty() && r.bytes().all(|c| c.is_ascii_digit()))
                {
                    let q = idx.parse::<f64>().unwrap_or(0.0) * per;
                    let ph = if phase.is_empty() {
                        String::new()
                    } else {
                        format!("{phase}{idx}")
                    };
                    lines.push((k.clone(), ph, q));
                }
            }
        }
        let mut orders: Vec<f64> = lines.iter().map(|l| l.2).collect();
        orders.sort_by(f64::total_cmp);
        orders.dedup();
        let n = b.y.len();
        let factors: Vec<(Complex64, Complex64)> = orders
            .iter()
            .map(|&q| {
                let (mut cw, mut cp) = (Complex64::new(0.0, 0.0), Complex64::new(0.0, 0.0));
                for (k, &v) in b.y.iter().enumerate() {
                    let t = k as f64 / b.fs;
                    let hann = 0.5 - 0.5 * (TAU * k as f64 / n as f64).cos();
                    let (sv, cv) = (TAU * f_v * t).sin_cos();
                    let rev = f_r * t;
                    let w = wc * cv + ws * sv;
                    // the fractional revolutions keep the phase exact over long records
                    let a = TAU * (q * rev).rem_euclid(1.0);
                    let aw = TAU * (q * (rev + w)).rem_euclid(1.0);
                    cp += hann * v * Complex64::from_polar(1.0, -a);
                    cw += hann * v * Complex64::from_polar(1.0, -aw);
                }
                (cw, cp)
            })
            .collect();
        let hann_sum = 0.5 * n as f64;
        let mut out = BTreeMap::new();
        for (amp, phase, q) in lines {
            let i = orders.iter().position(|&o| o == q).unwrap_or(0);
            let (cw, cp) = factors[i];
            let r = if cp.norm() > 0.0 {
                cw / cp
            } else {
                Complex64::new(1.0, 0.0)
            };
            match p.get(&phase) {
                // a line: its amplitude read on the warped angle, its phase turned as its
                // demodulation turned
                Some(&ph) => {
                    out.insert(amp, 2.0 * cw.norm() / hann_sum);
                    out.insert(phase, ph + r.arg());
                }
                // an envelope on a carrier (AM in Pa, FM's index): fitted on a carrier
                // that had lost most of its amplitude it holds what the carrier lacked
                // (a 2-rad FM index on the 5th mesh order of that pump): restarted at 0;
                // otherwise AM takes the carrier's gain
                None if r.norm() > RESTART_GAIN => {
                    out.insert(amp, 0.0);
                }
                None if amp.starts_with("am") => {
                    out.insert(amp.clone(), p[&amp] * r.norm());
                }
                None => {}
            }
        }
        out
    }

    /// Lines at m f_mesh + k s (1 ≤ |k| ≤ MAX_SIDEBAND_K): (line, m, k).
    fn sideband_hits(&self, near: &[(usize, i64, f64)], s: f64) -> Vec<(usize, i64, i64)> {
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
    fn combination(&self, f: f64, s: f64, kind: &str) -> bool {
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
    fn mesh_sideband(&self, f: f64, s: f64) -> bool {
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
    fn rot_sideband(&self, f: f64, s: f64) -> bool {
        let b = self.b;
        (1..=b.cfg.nl as i64).any(|n| {
            let d = f - n as f64 * b.f_r;
            let k = (d / s).round() as i64;
            k != 0 && k.abs() <= MAX_SIDEBAND_K && (d - k as f64 * s).abs() <= self.tol
        })
    }

    /// Is f within two tolerances of a whole order of f_r (a catalog effect's spacing, read
    /// on a possibly biased f_r)?
    fn is_whole_order(&self, f: f64) -> bool {
        let n = (f / self.b.f_r).round();
        n >= 1.0 && (f - n * self.b.f_r).abs() <= 2.0 * self.tol
    }

    /// The strongest harmonic series h f_c whose fundamental is no whole order of f_r.
    fn clock(&self, pool: &[usize], idx: usize) -> Option<(Proposal, Vec<usize>)> {
        let b = self.b;
        let mut strongest: Vec<usize> = pool.to_vec();
        strongest.sort_by(|&a, &c| self.lines[c].snr.total_cmp(&self.lines[a].snr));
        strongest.truncate(20);
        let mut best: Option<(f64, f64, Vec<(usize, i64)>)> = None;
        for &i in &strongest {
            // up to the 24th: a member at p/q of the shaft shows only its high orders
            // (half orders 11/2 … 19/2 f_r are harmonics 11 … 19 of f_r/2)
            for h in 1..=24 {
                let f_c = self.lines[i].freq_hz / h as f64;
                if f_c < 2.0 * self.tol || self.is_whole_order(f_c) {
                    continue;
                }
                let hits = self.series_hits(pool, f_c);
                if hits.is_empty() || gcd_all(hits.iter().map(|h| h.1)) != 1 {
                    continue;
                }
                let score: f64 = hits.iter().map(|h| self.lines[h.0].snr).sum();
                // the same lines with a higher fundamental win (f_c, not a subharmonic)
                if best
                    .as_ref()
                    .map_or(true, |(_, sc, _)| score > *sc * 1.0001)
                {
                    best = Some((f_c, score, hits));
                }
            }
        }
        let (f0, score, mut hits) = best?;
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
        // members of the series no peak was found for (hidden beside a model line): every
        // harmonic up to two beyond the highest whose residual power is significant there
        let h_top = hits.iter().map(|h| h.1).max().unwrap_or(1);
        let h_end = (h_top + 2).min((b.fmax / f_c).floor() as i64).min(64);
        let noise = super::lines::hann_noise_amp2(self.noise_var, b.n);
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
        let mut keep = hits.clone();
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
        let ratio = f_c / b.f_r;
        let member = small_fraction(ratio, sd / b.f_r);
        let name = format!("clock_{idx}");
        let (fp, angle) = match member {
            Some(_) => (format!("rho_c{idx}"), format!("order(rho_c{idx})")),
            None => (format!("f_c{idx}"), format!("clock(f_c{idx})")),
        };
        let width = (6.0 * sd).max(1e-3 * f_c).max(0.5 / b.t_rec);
        let mut params = vec![match member {
            Some(_) => param(
                &fp,
                "1",
                (f_c - width) / b.f_r,
                (f_c + width) / b.f_r,
                ratio,
            ),
            None => param(&fp, "Hz", f_c - width, f_c + width, f_c),
        }];
        let mut term = String::new();
        let u = &b.opts.unit;
        for &h in &harmonics {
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

    /// The members of the series near h f_c0: the lines within the match tolerance, the
    /// fundamental re-estimated from them (least squares, weights h² p), then only the lines
    /// that agree with it within their own uncertainty and h times the fundamental's
    /// (4 σ, at least a fifth of a bin): a chance line near a high harmonic of a low f_c is
    /// no member.
    fn series_hits(&self, pool: &[usize], f_c0: f64) -> Vec<(usize, i64)> {
        let mut f_c = f_c0;
        let mut hits = self.harmonic_hits(pool, f_c);
        for _ in 0..2 {
            let (mut num, mut den) = (0.0, 0.0);
            for &(i, h) in &hits {
                let w = self.lines[i].snr * (h * h) as f64;
                num += w * self.lines[i].freq_hz / h as f64;
                den += w;
            }
            if den <= 0.0 {
                return vec![];
            }
            f_c = num / den;
            let sd_c = self.sigma_f(den);
            let floor = 0.2 / self.b.t_rec;
            hits = self
                .harmonic_hits(pool, f_c)
                .into_iter()
                .filter(|&(i, h)| {
                    let sd_i = self.sigma_f(self.lines[i].snr);
                    let sd = (sd_i * sd_i + (h as f64 * sd_c).powi(2)).sqrt();
                    (self.lines[i].freq_hz - h as f64 * f_c).abs() <= (4.0 * sd).max(floor)
                })
                .collect();
        }
        hits
    }

    /// Lines at h f_c (h ≥ 1, within the match tolerance): (line, h).
    fn harmonic_hits(&self, pool: &[usize], f_c: f64) -> Vec<(usize, i64)> {
        pool.iter()
            .filter_map(|&i| {
                let f = self.lines[i].freq_hz;
                let h = (f / f_c).round() as i64;
                (h >= 1 && (f - h as f64 * f_c).abs() <= self.tol).then_some((i, h))
            })
            .collect()
    }
}

/// "f ± σ Hz" with the digits σ calls for (two significant digits of σ).
fn pm_hz(f: f64, sd: f64) -> String {
    let d = if sd > 0.0 && sd.is_finite() {
        (1.0 - sd.log10().floor()).clamp(0.0, 9.0) as usize
    } else {
        3
    };
    format!("{f:.d$} Hz ± {sd:.d$} Hz")
}

/// p/q (q ≤ MAX_RATIO_DEN) within 4 σ of a ratio (σ its uncertainty), if any.
fn small_fraction(r: f64, sd: f64) -> Option<(i64, i64)> {
    (1..=MAX_RATIO_DEN).find_map(|q| {
        let p = (r * q as f64).round() as i64;
        (p >= 1 && (r - p as f64 / q as f64).abs() <= 4.0 * sd && gcd(p, q) == 1).then_some((p, q))
    })
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a.abs()
    } else {
        gcd(b, a % b)
    }
}

fn gcd_all(v: impl Iterator<Item = i64>) -> i64 {
    v.fold(0, gcd)
}

/// Coefficient of variation of positive values.
fn cv(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    if mean > 0.0 {
        var.sqrt() / mean
    } else {
        f64::INFINITY
    }
}

fn param(name: &str, unit: &str, lo: f64, hi: f64, default: f64) -> String {
    let (lo, hi, default) = (num(lo), num(hi), num(default));
    format!(
        "  {{ name = \"{name}\", unit = \"{unit}\", lower = {lo}, upper = {hi}, default = {default} }},"
    )
}

/// A TOML float with 9 significant digits, in plain decimals where they read well.
fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0.0".into();
    }
    let a = v.abs();
    if (1e-3..1e6).contains(&a) {
        let d = (8 - a.log10().floor() as i64).clamp(1, 12) as usize;
        let s = format!("{v:.d$}");
        let s = s.trim_end_matches('0');
        if s.ends_with('.') {
            format!("{s}0")
        } else {
            s.to_string()
        }
    } else {
        format!("{v:.8e}")
    }
}

fn param_m(name: &str, lo: i64, hi: i64, unit: &str, lower: f64, upper: f64) -> String {
    format!(
        "  {{ name = \"{name}\", orders = [{lo}, {hi}], unit = \"{unit}\", lower = {}, upper = {}, default = 0.0 }},",
        num(lower),
        num(upper)
    )
}

/// A model file of one effect: an additive `term`, or `terms` by target.
fn effect_file(
    name: &str,
    belief: &str,
    term: Option<&str>,
    terms: &[String],
    params: &[String],
) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "# Proposed by pulsefit diagnose: {belief}.");
    let _ = writeln!(
        t,
        "# Start values from the residual's lines; edit freely, then `--add` this file."
    );
    let _ = writeln!(t, "[[effect]]\nname = \"{name}\"");
    if let Some(term) = term {
        let _ = writeln!(t, "term = \"{term}\"");
    } else {
        let _ = writeln!(t, "terms = [");
        for l in terms {
            let _ = writeln!(t, "{l}");
        }
        let _ = writeln!(t, "]");
    }
    let _ = writeln!(t, "params = [");
    for p in params {
        let _ = writeln!(t, "{p}");
    }
    let _ = writeln!(t, "]");
    t
}
