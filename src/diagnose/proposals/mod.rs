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
use std::f64::consts::PI;
use std::fmt::Write as _;

use rustfft::num_complex::Complex64;

use crate::model::expr::eval::eval_uniform;
use crate::model::expr::S;
use crate::spectrum::{hann_amplitudes, hann_weighted};
use serde::{Deserialize, Serialize};

use super::peaks::Lines;
use super::{Base, ResidualLine};

mod clock;
mod fluctuation;
mod modulation;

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

/// The residual lines no model line, product of the model's modulations or (under a
/// sweep) order crossing accounts for: the ones another structure may hold.
fn free_lines(b: &Base, l: &Lines) -> Vec<usize> {
    // lines beside one of the model's own lines may be its misfit, not another structure's
    let model_sigs: Vec<_> = b.model.signatures().into_iter().map(|s| s.1).collect();
    let model_lines = super::signature_freqs(&model_sigs, b.f_r, b.f_mesh, b.fmax);
    // under a speed that sweeps (a run-up, a slow-down), a model line of order q sweeps
    // q·[f_lo, f_hi]: its misfit lies anywhere in that skirt, and a run-up's smeared lines
    // are no clock's harmonics (a fluctuation's lines stay discrete, at q f_r ± k f_v)
    let (lo, hi) = super::candidates::speed_span(b)
        .filter(|s| s.monotonic)
        .map_or((1.0, 1.0), |s| (s.lo / b.f_r, s.hi / b.f_r));
    let sweeps = lo < 1.0 || hi > 1.0;
    // a modulation the model has at s = ρ f_r times a missing catalog sideband at ± n f_r
    // (mesh_am, mesh_fm) puts lines at m f_mesh ± n f_r ± k s: they are that product, which
    // the catalog effect brings once added, not another structure (a belt's AM beside the
    // shaft's FM was proposed again at (1 ± ρ) f_r)
    let spacings: Vec<f64> = model_ratios(b).iter().map(|q| q * b.f_r).collect();
    let product = |f: f64| {
        let m = (f / b.f_mesh).round();
        b.has_mesh
            && m >= 1.0
            && spacings.iter().any(|&s| {
                (-PRODUCT_ORDERS..=PRODUCT_ORDERS)
                    .filter(|&n| n != 0)
                    .any(|n| {
                        (-PRODUCT_ORDERS..=PRODUCT_ORDERS)
                            .filter(|&k| k != 0)
                            .any(|k| {
                                let g = m * b.f_mesh + n as f64 * b.f_r + k as f64 * s;
                                (f - g).abs() <= l.tol
                            })
                    })
            })
    };
    // a steady model line's misfit peaks at that line, within a fraction of a bin: a line
    // RESOLVED_BINS or more from every model line and off its order's name is another
    // structure's (mains at 60.02 Hz, 2.5 bins from 2 f_r, was never proposed); under a
    // sweep a model line's misfit spreads over its skirt and two tolerances beyond
    let margin = if sweeps {
        2.0 * l.tol
    } else {
        RESOLVED_BINS / b.t_rec
    };
    let free: Vec<usize> = (0..l.rlines.len())
        .filter(|&i| {
            let r = &l.rlines[i];
            let named_off = misnamed(b, r);
            (!r.at_model_line || (!sweeps && named_off))
                && (r.kind == "fractional" || r.kind == "shifted_mesh" || named_off)
                && !model_lines.iter().any(|&f| {
                    r.freq_hz >= f * lo.min(1.0) - margin && r.freq_hz <= f * hi.max(1.0) + margin
                })
                && !product(r.freq_hz)
        })
        .collect();
    // under a sweep, an order no model line holds yet (a missing sideband's) sweeps too:
    // the spectrum shows its crossing of each frequency as a line that a clock's comb can
    // claim; a clock's lines are steady, a crossing's lie in one stretch of the record
    let free = if sweeps {
        let freqs: Vec<f64> = free.iter().map(|&i| l.rlines[i].freq_hz).collect();
        let passing = crossings(&b.res, b.fs, &freqs);
        free.into_iter()
            .zip(passing)
            .filter_map(|(i, c)| (!c).then_some(i))
            .collect()
    } else {
        free
    };
    free
}

/// Stage 2b: proposals from the residual lines (at most [`MAX_PROPOSALS`]).
pub(crate) fn proposals(b: &Base, l: &Lines) -> Vec<Proposal> {
    let free = free_lines(b, l);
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

/// Equal stretches of the record over which a line's steadiness is read ([`crossings`]).
const STRETCHES: usize = 6;
/// Share of a line's power in two adjacent stretches above which it is a passing chirp
/// (a steady line holds about 2 / [`STRETCHES`] there, noise or not).
const CROSSING_SHARE: f64 = 0.8;

/// Which of the residual's lines at `freqs` are a swept order's crossing rather than a
/// steady line: their power over [`STRETCHES`] equal stretches (Hann each) lies in two
/// adjacent ones ([`CROSSING_SHARE`]). An order of a run-up sweeps through each frequency
/// of its skirt in a fraction of the record; mains hum, a belt or a second machine
/// stay.
fn crossings(res: &[f64], fs: f64, freqs: &[f64]) -> Vec<bool> {
    let len = res.len() / STRETCHES;
    if freqs.is_empty() || len < 16 {
        return vec![false; freqs.len()];
    }
    let power: Vec<Vec<f64>> = (0..STRETCHES)
        .map(|k| {
            let w = hann_weighted(&res[k * len..(k + 1) * len]);
            hann_amplitudes(&w, fs, freqs)
                .into_iter()
                .map(|a| a.norm_sqr())
                .collect()
        })
        .collect();
    (0..freqs.len())
        .map(|j| {
            let total: f64 = power.iter().map(|p| p[j]).sum();
            let pair = power
                .windows(2)
                .map(|w| w[0][j] + w[1][j])
                .fold(0.0, f64::max);
            total > 0.0 && pair > CROSSING_SHARE * total
        })
        .collect()
}

/// A line named an order of f_r or a mesh sideband m f_z ± k f_r (within the naming
/// tolerance, two bins) that stands off that frequency by far more than its own frequency
/// uncertainty (4 σ, Cramér–Rao, at least a quarter bin): another structure's line beside
/// the name (mains' 4th harmonic at 239.72 Hz was named f_z + 2 f_r = 240.00 Hz, 0.8 bin
/// and some 300 σ away).
fn misnamed(b: &Base, r: &ResidualLine) -> bool {
    let f = r.freq_hz;
    let named = match r.kind.as_str() {
        "mesh" if b.f_mesh > 0.0 => {
            let m = (f / b.f_mesh).round();
            m * b.f_mesh + ((f - m * b.f_mesh) / b.f_r).round() * b.f_r
        }
        "rotational" => (f / b.f_r).round() * b.f_r,
        _ => return false,
    };
    (f - named).abs() > (4.0 * line_sigma_f(b.t_rec, r.snr)).max(0.25 / b.t_rec)
}

/// Bins (1/T) a residual line must stand from every model line to be another structure's
/// rather than that line's misfit (Hann's main lobe is ±2 bins wide; a steady line's misfit
/// peaks within a fraction of a bin of it).
pub(super) const RESOLVED_BINS: f64 = 1.5;

/// Largest |n| (the catalog's sidebands ± n f_r) and |k| (a modulation's ± k s) of the
/// product lines m f_mesh ± n f_r ± k s that are not free for proposals.
const PRODUCT_ORDERS: i64 = 2;

/// The ratios ρ of the model's `order(ρ)` terms that are no whole order (a belt, a coupling,
/// a modulation proposed and added before), at the fit's values.
fn model_ratios(b: &Base) -> Vec<f64> {
    let mut out = Vec::new();
    for exprs in b.model.formulas().into_iter().flatten() {
        for ex in &exprs {
            let local: Vec<f64> = ex
                .params
                .iter()
                .map(|n| b.model.params.index(n).map_or(f64::NAN, |i| b.x[i]))
                .collect();
            ratios_in(&ex.body, &local, &mut out);
        }
    }
    out.retain(|q| q.is_finite() && (q - q.round()).abs() > 1e-6);
    out.sort_by(f64::total_cmp);
    out.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    out
}

/// The values of every `order(q)` ratio in `s` (local parameters `x`).
fn ratios_in(s: &S, x: &[f64], out: &mut Vec<f64>) {
    s.visit(&mut |s| match s {
        S::Ratio(q) => {
            out.push(eval_uniform(q, x));
            false
        }
        _ => true,
    });
}

/// Uncertainty (1 σ) of a line's frequency on a record of t_rec s from its power ratio p
/// over the mean noise bin (Cramér–Rao for one sinusoid in white noise: 1 / (π T √(2p))).
fn line_sigma_f(t_rec: f64, p: f64) -> f64 {
    1.0 / (PI * t_rec * (2.0 * p.max(1.0)).sqrt())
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
        let noise = crate::diagnose::lines::hann_noise_amp2(l.floor.variance, b.n).max(1e-300);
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

    /// A comb k·s refined: `hits(s)` gives the lines near it as (line, k, d, tag), d the
    /// line's offset from the comb's origin (Hz); the spacing is re-estimated from them by
    /// least squares (weights k² p), then only the lines that agree with it within their own
    /// uncertainty and k times the spacing's (4 σ, at least a fifth of a bin) stay, twice.
    /// Each comes with its acceptance window (Hz); empty when no line carries weight.
    fn refine_comb<T: Copy>(
        &self,
        s0: f64,
        hits: impl Fn(f64) -> Vec<(usize, i64, f64, T)>,
    ) -> Vec<((usize, i64, f64, T), f64)> {
        let mut out: Vec<_> = hits(s0).into_iter().map(|h| (h, self.tol)).collect();
        let floor = 0.2 / self.b.t_rec;
        for _ in 0..2 {
            let (mut num, mut den) = (0.0, 0.0);
            for &((i, k, d, _), _) in &out {
                let w = self.lines[i].snr;
                num += w * k as f64 * d;
                den += w * (k * k) as f64;
            }
            if den <= 0.0 {
                return vec![];
            }
            let s = num / den;
            let sd_s = self.sigma_f(den);
            out = hits(s)
                .into_iter()
                .filter_map(|h| {
                    let (i, k, d, _) = h;
                    let sd_i = self.sigma_f(self.lines[i].snr);
                    let sd = (sd_i * sd_i + (k as f64 * sd_s).powi(2)).sqrt();
                    let w = (4.0 * sd).max(floor);
                    ((d - k as f64 * s).abs() <= w).then_some((h, w))
                })
                .collect();
        }
        out
    }

    /// [`line_sigma_f`] on this record.
    fn sigma_f(&self, p: f64) -> f64 {
        line_sigma_f(self.b.t_rec, p)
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
