//! The report's head section: record, model, the error against the noise floor, the
//! once-per-turn index, and the diagnosis (candidates tried, unexplained lines) when given.

use std::path::Path;

use super::context::Ctx;
use super::html::esc;
use super::units::{sig, signal_scale};
use super::{Out, ReportError};
use crate::diagnose::pct;

pub(crate) fn section(c: &Ctx, _dir: &Path, _out: &mut Out) -> Result<String, ReportError> {
    let inp = c.inp;
    let (n, fs) = (inp.y.len(), inp.fs);
    let unit = inp.unit;
    let b = &c.budget;
    let opt = &c.turn;
    let mut h = String::new();
    h.push_str(&format!(
        "<p>model <b>{}</b> ({} free parameters); {} samples at {} Hz ({:.2} s); f_r = {:.5} Hz, mesh line {:.4} Hz (z = {}).</p>\n",
        esc(&c.model.effect_names().join(", ")),
        inp.fit.result.n_free_params,
        n,
        fs,
        n as f64 / fs,
        c.f_r,
        c.f_mesh,
        c.model.config.teeth
    ));
    h.push_str(&format!(
        "<p>relative error <b>{}</b>, noise floor {} — the residual is <b>{:.2} ×</b> the noise floor. J = {:.4e} {unit}², BIC = {:.1}.</p>\n",
        pct(b.rel_error),
        pct(b.noise_floor_rel),
        b.over_noise,
        b.j,
        inp.fit.result.bic
    ));
    h.push_str(&format!(
        "<p>once-per-turn modulation index of the input mesh <b>{:.1}</b> (envelope of the {:.0}–{:.0} Hz band, mesh orders {:.1}–{:.1} of z·f_r: its line at 1·f_r = {:.4e} {unit} over the median floor {:.4e} {unit}; on the residual {:.1}).</p>\n",
        opt.record.index,
        opt.band_lo_hz,
        opt.band_hi_hz,
        opt.mesh_order_lo,
        opt.mesh_order_hi,
        opt.record.line,
        opt.record.floor,
        opt.residual.index
    ));
    let Some(d) = inp.diagnosis else {
        return Ok(h);
    };
    h.push_str(&format!(
        "<h2>Diagnosis</h2>\n<p><b>{}</b></p>\n",
        esc(&d.summary)
    ));
    if !d.tried.is_empty() {
        h.push_str("<table><tr><th class=l>effect</th><th>rel error after [%]</th><th>ΔBIC [1]</th><th class=l>evidence</th></tr>\n");
        for s in &d.tried {
            h.push_str(&format!(
                "<tr><td class=l>{}</td><td>{}</td><td>{:.1}</td><td class=l>{}</td></tr>\n",
                esc(&s.effect),
                pct(s.rel_error_after),
                s.delta_bic,
                esc(&s.evidence)
            ));
        }
        h.push_str("</table>\n");
    }
    if !d.unexplained.is_empty() {
        let amax = d
            .unexplained
            .iter()
            .map(|u| u.amplitude_pa.abs())
            .fold(0.0, f64::max);
        let sc = signal_scale(unit, amax);
        h.push_str(&format!("<p>Unexplained residual lines (marked on the spectrum):</p><table><tr><th class=l>line</th><th>frequency [Hz]</th><th>order of f_r [1]</th><th>order of f_z [1]</th><th>amplitude [{}]</th></tr>\n", esc(&sc.unit)));
        for u in d.unexplained.iter().take(30) {
            h.push_str(&format!(
                "<tr><td class=l>{}</td><td>{:.3}</td><td>{:.4}</td><td>{:.4}</td><td>{}</td></tr>\n",
                esc(&u.name),
                u.freq_hz,
                u.order_fr,
                u.order_fz,
                sig(sc.show(u.amplitude_pa), 4)
            ));
        }
        h.push_str("</table>\n");
    }
    for s in &d.suggestions {
        let Some(p) = &s.proposal else { continue };
        h.push_str(&format!(
            "<p>proposed <b>{}</b> (not in the catalog; ΔBIC {:.1}, its lines marked on the spectrum): {}. Model file <code>{}</code> (pass it to <code>--add</code>):</p><pre>{}</pre>\n",
            esc(&s.effect),
            s.delta_bic,
            esc(&p.belief),
            esc(&p.file),
            esc(&p.text)
        ));
    }
    for hint in &d.family_hints {
        h.push_str(&format!(
            "<p>model-file family for unexplained lines:</p><pre>{}</pre>\n",
            esc(hint)
        ));
    }
    Ok(h)
}
