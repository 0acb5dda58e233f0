//! Stage 3b of the diagnosis: every candidate refitted (model + effect, from the current
//! fit) on the ranking stretch, the winner on the whole record; each scored by ΔBIC and by
//! the residual lines its refit removes.

use rayon::prelude::*;

use crate::fit::driver::{fit_samples, FitOptions, FitOutcome, FitResult};
use crate::model::effects::{determines_phi, SpeedProfile};
use crate::model::spec::{add_effect, parse_spec};
use crate::model::{Model, ModelError};
use crate::spectrum::{amplitude_spectrum, Window};

use super::candidates::{
    dbg_log, fresh_line_param, shift_candidate, start_hints, Scored, ShiftEvidence,
};
use super::peaks::Lines;
use super::proposals::Proposal;
use super::*;

/// BIC difference below which two candidates are equally supported (Kass & Raftery: under 2
/// is "not worth more than a bare mention").
const BIC_TIE: f64 = 2.0;

/// A tried candidate: its suggestion, its refit, and per residual line whether it explains it.
pub(crate) type Tried = Vec<(Suggestion, FitResult, Vec<f64>)>;

/// A candidate's refit on the ranking stretch: its effect (or proposal file), its residual
/// line count, the fit, the model, the proposal it came from.
type Refit<'p> = (String, usize, FitOutcome, Model, Option<&'p Proposal>);

/// The ranking stretch: the first `rank_seconds` of the record (every BIC on the same
/// samples: the current model is refitted there too).
struct Stretch<'a> {
    /// Its samples.
    n_rank: usize,
    yr: &'a [f64],
    /// The current model's BIC there.
    base_rank_bic: f64,
    /// The effect the mesh-line shift names, if any.
    shift_cand: Option<&'a String>,
    shift: Option<ShiftEvidence>,
}

/// Stage 3b: rank the candidates by their refits.
pub(crate) fn rank(
    b: &Base,
    l: &Lines,
    scored: Scored,
    shift: Option<ShiftEvidence>,
    proposals: &[Proposal],
) -> Result<Tried, ModelError> {
    let (y, fs, n) = (b.y, b.fs, b.n);
    // 3b. rank the candidates on the first `rank_seconds` (every BIC on the same samples:
    // the current model is refitted there too), then refit the winner on the whole record.
    let n_rank = ((b.opts.rank_seconds * fs) as usize).clamp(1, n);
    let short = n_rank < n;
    let yr = &y[..n_rank];
    let base_rank_bic = if short {
        let mut m0 = parse_spec(b.spec, b.cfg)?;
        let o0 = FitOptions {
            from: Some(b.fit.result.params.clone()),
            obs: Default::default(),
            windows: vec![],
            ..b.opts.fit.clone()
        };
        fit_samples(&mut m0, yr, fs, &o0).result.bic
    } else {
        b.bic0
    };
    let st = Stretch {
        n_rank,
        yr,
        base_rank_bic,
        shift_cand: shift_candidate(l),
        shift,
    };
    let ranked = refit_all(b, &st, &scored, proposals)?;
    let noise = lines::hann_noise_amp2(l.floor.variance, n);
    let mut tried: Vec<(Suggestion, FitResult, Vec<f64>)> = Vec::new();
    let mut have_winner = false;
    for (e, cnt, out_r, mut m2, prop) in ranked {
        let dbic_rank = out_r.result.bic - base_rank_bic;
        let (out, full) = if !short {
            (out_r, true)
        } else if !have_winner && dbic_rank < 0.0 {
            (refit_whole(b, &mut m2, out_r), true)
        } else {
            (out_r, false)
        };
        // residual of this fit over the whole record (the short fits extrapolated)
        let r2 = residual(&m2, &out.x, y, fs);
        let j_full: f64 = r2.iter().map(|v| v * v).sum();
        let expl = explained(l, &r2, fs, noise);
        let n_expl = expl.iter().filter(|v| **v > 0.0).count();
        let dbic = if full {
            out.result.bic - b.bic0
        } else {
            dbic_rank
        };
        if full && dbic < 0.0 {
            have_winner = true;
        }
        let evidence = evidence(l, &st, &e, cnt, prop, n_expl);
        let s = Suggestion {
            effect: prop.map_or_else(|| e.clone(), |p| p.name.clone()),
            add: e.clone(),
            proposal: prop.cloned(),
            rel_error_after: if full {
                out.result.rel_error
            } else {
                j_full / b.var_y
            },
            delta_bic: dbic,
            evidence,
            spec: add_effect(b.spec, &e),
            lines_matched: cnt,
            lines_explained: n_expl,
            params_added: out.result.n_free_params.saturating_sub(b.k0),
            j_after: if full { out.result.j } else { j_full },
            seconds: out.result.seconds,
            iterations: out.result.iterations,
            delta_bic_rank: dbic_rank,
            rank_samples: n_rank,
            full_refit: full,
        };
        tried.push((s, out.result, expl));
    }
    order(&mut tried);
    Ok(tried)
}

/// Every candidate (the catalog's by name, then the proposals by their model files) refitted
/// on the ranking stretch, in parallel; sorted by BIC, the narrowest of a tie first.
fn refit_all<'p>(
    b: &Base,
    st: &Stretch,
    scored: &Scored,
    proposals: &'p [Proposal],
) -> Result<Vec<Refit<'p>>, ModelError> {
    let opts = b.opts;
    let refits_done = std::sync::atomic::AtomicU64::new(0);
    opts.obs
        .begin("diagnose: candidate refits", scored.len() as u64);
    // the catalog's candidates by name, then the proposals by their model files
    let all: Vec<(String, usize, Option<&Proposal>)> = scored
        .iter()
        .map(|(e, _, cnt)| (e.clone(), *cnt, None))
        .chain(
            proposals
                .iter()
                .map(|p| (p.file.clone(), p.lines_hz.len(), Some(p))),
        )
        .collect();
    let ranked: Vec<Result<Refit, ModelError>> = all
        .par_iter()
        .map(|(e, cnt, prop)| {
            let (out, m2) = refit_one(b, st, e, *prop)?;
            let done = refits_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            opts.obs.progress(done + 1);
            Ok((e.clone(), *cnt, out, m2, *prop))
        })
        .collect();
    opts.obs.end();
    let mut ranked = ranked.into_iter().collect::<Result<Vec<_>, _>>()?;
    ranked.sort_by(|a, b| a.2.result.bic.total_cmp(&b.2.result.bic));
    // Candidates within BIC_TIE of the best are equally supported (a one-segment profile is a
    // linear drift): the narrower one leads (fewer free, then fewer declared parameters).
    if let Some(best) = ranked.first().map(|r| r.2.result.bic) {
        let narrow = ranked
            .iter()
            .enumerate()
            .take_while(|(_, r)| r.2.result.bic - best <= BIC_TIE)
            .min_by_key(|(_, r)| (r.2.result.n_free_params, r.3.params.specs.len()))
            .map(|(i, _)| i);
        if let Some(i) = narrow {
            ranked[..=i].rotate_right(1);
        }
    }
    Ok(ranked)
}

/// One candidate (effect `e`, or the proposal `prop`) refitted on the ranking stretch from
/// the current fit, with its start hints.
fn refit_one(
    b: &Base,
    st: &Stretch,
    e: &str,
    prop: Option<&Proposal>,
) -> Result<(FitOutcome, Model), ModelError> {
    let (y, fs) = (b.y, b.fs);
    let model = &b.model;
    let spec2 = add_effect(b.spec, e);
    let mut m2 = parse_spec(&spec2, b.cfg)?;
    let mut from = b.fit.result.params.clone();
    let mut windows = vec![];
    if st.shift_cand.is_some_and(|c| c == e) {
        // f_r and √K_m correlate at −0.9998: restart the lines from the spectrum
        // at the speed of the rotational lines, K_m from the mesh-line offset (the
        // effect's trial start)
        if let Some(sh) = &st.shift {
            let mut xs = m2.defaults();
            let _ = crate::fit::start::start_values(&m2, y, fs, sh.f_r, true, &mut xs);
            for (k, v) in m2.params.to_public_map(&xs) {
                if fresh_line_param(&k) {
                    from.insert(k, v);
                }
            }
            from.insert("f_r".into(), sh.f_r);
            windows = vec![0.1, 0.4, 1.6];
        }
    }
    if let Some(p) = prop {
        from.extend(p.start.iter().map(|(k, v)| (k.clone(), *v)));
    } else {
        let sh = st
            .shift
            .as_ref()
            .filter(|_| st.shift_cand.is_some_and(|c| c == e));
        start_hints(e, model, &b.x, &b.res, y, fs, b.f_mesh, sh, &mut from);
    }
    let mut o2 = FitOptions {
        from: Some(from),
        obs: Default::default(),
        windows,
        ..b.opts.fit.clone()
    };
    if m2.params.index("phi").is_some()
        && model.params.index("phi").is_none()
        && !determines_phi(&m2.effects)
    {
        // φ only enters through θ − θ_b: exactly degenerate with θ_b, held at 0
        o2.hold.insert("phi".into(), 0.0);
    }
    let out = fit_samples(&mut m2, st.yr, fs, &o2);
    dbg_log(b, || {
        format!(
            "diagnose: {e} on {:.1} s: rel {:.4e}, ΔBIC {:.1}, {} it, {:.1} s",
            st.n_rank as f64 / fs,
            out.result.rel_error,
            out.result.bic - st.base_rank_bic,
            out.result.iterations,
            out.result.seconds
        )
    });
    Ok((out, m2))
}

/// The winner refitted on the whole record from its short-stretch fit `out_r` (its held
/// parameters held, a speed profile's knots placed again); seconds and iterations summed.
fn refit_whole(b: &Base, m2: &mut Model, out_r: FitOutcome) -> FitOutcome {
    let o2 = FitOptions {
        from: Some(out_r.result.params.clone()),
        obs: Default::default(),
        windows: vec![],
        hold: m2
            .params
            .specs
            .iter()
            .zip(&out_r.x)
            // a speed profile's knots are placed again on the whole record
            .filter(|(s, _)| s.fixed && !SpeedProfile::PLACED.contains(&s.name.as_str()))
            .map(|(s, &v)| (s.name.clone(), s.to_public(v)))
            .collect(),
        ..b.opts.fit.clone()
    };
    let mut o = fit_samples(m2, b.y, b.fs, &o2);
    o.result.seconds += out_r.result.seconds;
    o.result.iterations += out_r.result.iterations;
    o
}

/// Per residual line, 1 where the refit's whole-record residual `r2` removes it (below the
/// threshold, or a tenth of its power before), else 0; each line read in its own domain
/// (an angle line in `r2` at the base fit's uniform revolutions).
fn explained(l: &Lines, r2: &[f64], fs: f64, noise: f64) -> Vec<f64> {
    let sp2 = amplitude_spectrum(r2, fs, Window::Hann);
    let sp2a = l.angle.as_ref().map(|a| (a.view.spectrum(r2, fs), a.thr));
    let mut expl = Vec::with_capacity(l.rlines.len());
    for rl in l.rlines.iter() {
        let before = (rl.amplitude_pa * rl.amplitude_pa).max(rl.snr * noise);
        let (sp, thr) = match (rl.domain, &sp2a) {
            (LineDomain::Angle, Some((sp, thr))) => (sp, *thr),
            _ => (&sp2, l.thr),
        };
        let after = sp.amp_at(rl.freq_hz).powi(2);
        expl.push(if after < thr || after <= 0.1 * before {
            1.0
        } else {
            0.0
        });
    }
    expl
}

/// The suggestion's evidence line: what proposed it (or the lines' signature), the lines it
/// removes, the mesh-line offset for the shift candidate.
fn evidence(
    l: &Lines,
    st: &Stretch,
    e: &str,
    cnt: usize,
    prop: Option<&Proposal>,
    n_expl: usize,
) -> String {
    let mut evidence = match prop {
        Some(p) => format!(
            "proposed: {}; {cnt} residual lines; refit removes {n_expl}",
            p.belief
        ),
        None => {
            let phrase = sig_phrase(&l.cand_sigs[l.cands.iter().position(|c| c == e).unwrap()]);
            format!("{cnt} residual lines at {phrase}; refit removes {n_expl}")
        }
    };
    if st.shift_cand.is_some_and(|c| c == e) {
        if let Some(sh) = &st.shift {
            evidence += &format!(
                "; mesh line {:.4} Hz vs z·f_r {:.4} Hz (rotational lines): offset {:.4} Hz",
                sh.f_mesh,
                sh.f_mesh - sh.s0,
                sh.s0
            );
        }
    }
    evidence
}

/// The full-record refits first (their ΔBIC is on the whole record), then by ranking ΔBIC.
pub(crate) fn order(tried: &mut Tried) {
    tried.sort_by(|a, b| {
        b.0.full_refit
            .cmp(&a.0.full_refit)
            .then(a.0.delta_bic_rank.total_cmp(&b.0.delta_bic_rank))
    });
}
