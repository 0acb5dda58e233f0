//! `pulsefit sensitivity`: J and the mesh harmonics against each fault parameter around a
//! fit, and the strongest correlations; every value with its unit.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::{ModelFlags, RecordFlags};
use super::open;
use super::out::{fmt_se, fmt_value, named, outln, unit_for};
use pulsefit::app::{self, bad_input};
use pulsefit::observe::Obs;
use pulsefit::sensitivity::Sensitivity;

/// How J and each mesh harmonic respond to each fault parameter around the fit; correlations
#[derive(clap::Args)]
pub struct Args {
    /// Record
    file: PathBuf,
    /// Comma list of parameters to profile (default: the fault parameters of the model)
    #[arg(long)]
    params: Option<String>,
    /// Half-width of each profile, relative to the value
    #[arg(long, default_value_t = 0.25)]
    span: f64,
    /// Points of each profile
    #[arg(long, default_value_t = 21)]
    points: usize,
    /// Output directory
    #[arg(long, default_value = "sensitivity")]
    out: PathBuf,
    /// Skip the profile likelihood (each fault parameter held on a walk out to its 95 %
    /// likelihood-ratio interval, every other parameter re-fitted by LM: one LM per point)
    #[arg(long)]
    no_likelihood: bool,
    #[command(flatten)]
    model: ModelFlags,
    #[command(flatten)]
    rec: RecordFlags,
}

pub fn run(a: Args, obs: &Obs) -> Result<()> {
    app::check_profile(a.span, a.points)?;
    let mut ins = app::record_inputs(&a.file);
    ins.extend(named("--from", &a.model.from));
    ins.extend(named("--reference", &a.model.reference));
    let mut names = vec![
        "sensitivity.json",
        "profiles.csv",
        "profiles.svg",
        "correlation.svg",
    ];
    if !a.no_likelihood {
        names.extend(["likelihood.csv", "likelihood.svg"]);
    }
    let outs: Vec<(String, PathBuf)> = names
        .iter()
        .map(|n| (format!("--out {}", a.out.display()), a.out.join(n)))
        .collect();
    app::check_outputs(&ins, &outs)?;
    let (r, _) = open(&a.file, &a.rec, &a.model)?;
    if a.model.from.is_none() && a.model.model.is_none() {
        return Err(bad_input("sensitivity: give --from FIT.json or --model SPEC").into());
    }
    // with --from and no --model, the fit's own model ("" spec)
    let req = a.model.request("sensitivity", "", obs)?;
    let params = a.params.map(|p| {
        p.split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect()
    });
    let s = app::sensitivity_record(
        &r,
        &req,
        params,
        a.span,
        a.points,
        a.model.backend,
        !a.no_likelihood,
        &a.out,
    )?;
    let unit = r.unit.label();
    print_profiles(&s, unit, a.span);
    print_likelihood(&s, unit);
    print_correlations(&s);
    outln!("written: {}/{{{}}}", a.out.display(), names.join(", "));
    Ok(())
}

/// The profiles' table: each parameter's value, standard error, and ΔJ/J and ΔA_1/A_1 at
/// the ends of its span.
fn print_profiles(s: &Sensitivity, unit: &str, span: f64) {
    outln!(
        "{:<10} {:>18} {:>16} {:>20} {:>22}",
        "param",
        "value",
        "std. error",
        "ΔJ/J at −/+span",
        "ΔA_1/A_1 at −/+span"
    );
    for p in &s.profiles {
        let mid = p.values.len() / 2;
        let last = p.values.len() - 1;
        let se = s
            .names
            .iter()
            .position(|n| n == &p.name)
            .map(|i| s.stderr[i])
            .unwrap_or(f64::NAN);
        let amp = |k: usize| {
            p.mesh_amp[k].first().copied().unwrap_or(0.0)
                / p.mesh_amp[mid].first().copied().unwrap_or(1.0).max(1e-300)
                - 1.0
        };
        let u = unit_for(&p.name, unit);
        outln!(
            "{:<10} {:>18} {:>16} {:>9.3e}/{:<10.3e} {:>+10.3e}/{:<+11.3e}",
            p.name,
            fmt_value(&u, p.values[mid]),
            fmt_se(&u, p.values[mid], se),
            p.rel_dj[0],
            p.rel_dj[last],
            amp(0),
            amp(last)
        );
    }
    outln!(
        "(ΔJ/J and ΔA_1/A_1 are relative changes, dimensionless; span ±{} of the value)",
        span
    );
}

/// The profile likelihood's intervals beside the Jacobian's ±1.96 SE (nothing without it).
fn print_likelihood(s: &Sensitivity, unit: &str) {
    if s.likelihood.is_empty() {
        return;
    }
    outln!("profile likelihood (every other parameter re-fitted; ΔJ = σ̂²·χ²₁ quantile) beside the Jacobian's ±SE:");
    outln!(
        "{:<10} {:>38} {:>38} {:>38}  {}",
        "param",
        "LR 68 %",
        "LR 95 %",
        "±1.96 SE",
        "agree?"
    );
    for p in &s.likelihood {
        let u = unit_for(&p.name, unit);
        let iv = |(a, b): (f64, f64), ends: (bool, bool)| {
            format!(
                "{}{} … {}{}",
                if ends.0 { "[bound] " } else { "" },
                fmt_value(&u, a),
                fmt_value(&u, b),
                if ends.1 { " [bound]" } else { "" }
            )
        };
        outln!(
            "{:<10} {:>38} {:>38} {:>38}  {}",
            p.name,
            iv(p.lr68, (false, false)),
            iv(p.lr95, p.at_bound),
            iv(p.se95, (false, false)),
            match &p.disagree {
                Some(w) => format!("DISAGREE ({w})"),
                None => "yes".into(),
            }
        );
    }
}

/// The five strongest correlations.
fn print_correlations(s: &Sensitivity) {
    let mut pairs = Vec::new();
    for i in 0..s.names.len() {
        for j in i + 1..s.names.len() {
            pairs.push((s.correlation[i][j].abs(), i, j));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
    outln!("strongest correlations (dimensionless, −1 to 1):");
    for (_, i, j) in pairs.iter().take(5) {
        outln!(
            "  {:<10} {:<10} {:+.4}",
            s.names[*i],
            s.names[*j],
            s.correlation[*i][*j]
        );
    }
}
