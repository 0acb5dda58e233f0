//! The report section of the gear train's error budget ([`super::train_budget`]):
//! `train_budget.svg` and two tables, by shaft and by mesh.

use std::path::Path;

use super::context::Ctx;
use super::html::esc;
use super::plot::{draw_bars, Bar};
use super::train_budget::SIDEBANDS;
use super::units::{sig, signal_scale};
use super::{Out, ReportError};
use crate::diagnose::pct;
use crate::fit::result::{EnergyPart, TrainBudget};

pub(crate) fn section(c: &Ctx, dir: &Path, out: &mut Out) -> Result<String, ReportError> {
    let Some(b) = &c.train_budget else {
        return Ok(String::new());
    };
    let unit = c.inp.unit;
    let rms_max = b
        .shafts
        .iter()
        .flat_map(|s| [s.harmonics.ms, s.modulation.ms])
        .chain(
            b.meshes
                .iter()
                .flat_map(|m| [m.carriers.ms, m.sidebands.ms]),
        )
        .fold(0.0, f64::max)
        .sqrt();
    let sc = signal_scale(unit, rms_max);
    let rms = |p: &EnergyPart| sig(sc.show(p.ms.max(0.0).sqrt()), 3);
    // a percentage to 3 digits; a projection within rounding of 0 (|share| < 1e-9) is 0
    let pc = |v: f64| sig(if v.abs() < 1e-9 { 0.0 } else { 100.0 * v }, 3);

    let bars = budget_bars(b);
    let f = dir.join("train_budget.svg");
    draw_bars(
        &f,
        &format!(
            "energy by shaft and mesh: model explains {}, residual {} of the record",
            pct(b.explained_share),
            pct(b.residual_share)
        ),
        "share of the record's energy [%] (log)",
        &bars,
        None,
    )?;
    out.files.push(f);

    let u = esc(&sc.unit);
    let mut h = format!(
        "<h2>Error budget by shaft and mesh</h2>\n<p class=note>Shares of the record's energy Σ (y − ȳ)² (rms {} {u}). Model: each part's projection on the model (the parts add up to the {} explained; {} belongs to no shaft or mesh); rms: the part's own. A shaft's modulation is the sidebands it puts on the carriers of its meshes, so it is also in the mesh table. Residual: periodogram bins within ±{:.3} Hz of the nearest train line (carriers, sidebands ± l f_s up to l = {SIDEBANDS}, each shaft's orders below the lowest mesh line); {} of the record lies elsewhere.</p>\n",
        sig(sc.show(b.record_ms.sqrt()), 3),
        pct(b.explained_share),
        pct(if b.other.share.abs() < 1e-9 { 0.0 } else { b.other.share }),
        b.line_half_width_hz,
        pct(b.residual_elsewhere.share)
    );
    h.push_str(&format!(
        "<table id=train-budget-shafts><tr><th class=l>shaft</th><th>speed [Hz]</th><th>harmonics [%]</th><th>harmonics rms [{u}]</th><th>modulation [%]</th><th>modulation rms [{u}]</th><th>explained [%]</th><th>residual at its orders [%]</th><th>residual at its sidebands [%]</th></tr>\n"
    ));
    for s in &b.shafts {
        h.push_str(&format!(
            "<tr class=train-shaft><td class=l>{}</td><td>{:.4}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(&s.name),
            s.f_hz,
            pc(s.harmonics.share),
            rms(&s.harmonics),
            pc(s.modulation.share),
            rms(&s.modulation),
            pc(s.explained_share),
            pc(s.residual_orders.share),
            pc(s.residual_sidebands.share)
        ));
    }
    h.push_str(&format!(
        "</table>\n<table id=train-budget-meshes><tr><th class=l>mesh</th><th class=l>gears</th><th>f_mesh [Hz]</th><th>carriers [%]</th><th>carriers rms [{u}]</th><th>sidebands [%]</th><th>sidebands rms [{u}]</th><th>explained [%]</th><th>residual at its carriers [%]</th><th>residual at its sidebands [%]</th></tr>\n"
    ));
    for m in &b.meshes {
        let gears: Vec<String> = m
            .gears
            .iter()
            .map(|(s, z)| format!("{} {z}T", esc(s)))
            .collect();
        h.push_str(&format!(
            "<tr class=train-mesh><td class=l>{}</td><td class=l>{}</td><td>{:.3}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(&m.name),
            gears.join(" / "),
            m.f_hz,
            pc(m.carriers.share),
            rms(&m.carriers),
            pc(m.sidebands.share),
            rms(&m.sidebands),
            pc(m.explained_share),
            pc(m.residual_carriers.share),
            pc(m.residual_sidebands.share)
        ));
    }
    h.push_str("</table>\n");
    h.push_str(&indicators(&c.inp.fit.result.shafts));
    h.push_str(&format!(
        "<img src=\"train_budget.svg\" alt=\"error budget by shaft and mesh\" data-bars=\"{}\">\n",
        bars.len()
    ));
    Ok(h)
}

/// The shafts' condition indicators: the once-per-turn index and each gear's kurtosis of
/// the shaft's synchronous average (a tooth that hits once per turn raises it above 3).
fn indicators(shafts: &[crate::fit::result::ShaftFit]) -> String {
    if shafts.is_empty() {
        return String::new();
    }
    let mut h = String::from(
        "<p class=note>Condition indicators by shaft. Synchronous average: the record averaged over whole turns of the shaft (the tachometer's angle where the record has one, else the fit's); for each gear the kurtosis of its mesh bands (± half its tooth count in orders around each mesh harmonic, the harmonics and a faster shaft's orders left out): about 3 for noise, higher where a tooth hits once per turn. Once-per-turn index: the mesh envelope's line at the shaft's speed over its spectrum's median.</p>\n<table id=train-indicators><tr><th class=l>shaft</th><th>speed [Hz]</th><th>turns averaged</th><th class=l>gear kurtosis</th><th>once-per-turn index</th></tr>\n",
    );
    for s in shafts {
        let gears: Vec<String> = s
            .gears
            .iter()
            .map(|g| format!("{}T {}", g.teeth, sig(g.kurtosis, 3)))
            .collect();
        h.push_str(&format!(
            "<tr class=train-indicator><td class=l>{}</td><td>{:.4}</td><td>{}</td><td class=l>{}</td><td>{}</td></tr>\n",
            esc(&s.name),
            s.f_hz,
            s.revolutions_averaged,
            gears.join(", "),
            sig(s.once_per_turn_index, 3)
        ));
    }
    h.push_str("</table>\n");
    h
}

/// The figure's bars: the model's parts by shaft and mesh, then the residual's; parts below
/// 0.001 % of the record left out (as the band budget's figure).
fn budget_bars(b: &TrainBudget) -> Vec<Bar> {
    let mut bars: Vec<Bar> = Vec::new();
    // as the band budget's figure: parts below 0.001 % of the record are left out
    let mut bar = |label: String, p: &EnergyPart, what: &str| {
        if p.share > 1e-5 {
            bars.push(Bar {
                label,
                value: 100.0 * p.share,
                note: format!("{} of the record{what}", pct(p.share)),
            });
        }
    };
    for s in &b.shafts {
        bar(format!("{}: harmonics", s.name), &s.harmonics, " (model)");
        bar(format!("{}: modulation", s.name), &s.modulation, " (model)");
    }
    for m in &b.meshes {
        bar(format!("{}: carriers", m.name), &m.carriers, " (model)");
    }
    for s in &b.shafts {
        bar(
            format!("{}: orders (residual)", s.name),
            &s.residual_orders,
            " (residual)",
        );
        bar(
            format!("{}: sidebands (residual)", s.name),
            &s.residual_sidebands,
            " (residual)",
        );
    }
    for m in &b.meshes {
        bar(
            format!("{}: carriers (residual)", m.name),
            &m.residual_carriers,
            " (residual)",
        );
    }
    bar(
        "elsewhere (residual)".into(),
        &b.residual_elsewhere,
        " (residual)",
    );
    bars
}
