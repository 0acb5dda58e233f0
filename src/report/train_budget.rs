//! The error budget of a gear train by shaft and by mesh ([`train_budget`], the fit JSON's
//! and report.json's `train_budget`; its report section is `train_section.rs`).
//!
//! The model's side: each group of the train's amplitudes ([`Train::term_groups`]: a shaft's
//! harmonics, a mesh's carriers, a shaft's modulation of a mesh) is zeroed in turn; what goes
//! is that group's part p_g of the model (Eq. 12 is linear and additive in them). A part's
//! share is ⟨p_g, ŷ − c0⟩ / Σ (y − ȳ)², so that the shares add up exactly to the explained
//! energy ‖ŷ − c0‖² / Σ (y − ȳ)² (what no group owns is `other`); its `ms` is its own mean
//! square. The parts sit at distinct lines (train.rs leaves out a line another part holds),
//! so a share is also ≈ the part's own energy.
//!
//! The residual's side: each bin of the residual's unpadded periodogram (Parseval, as the
//! band budget) goes to the nearest of the train's lines within ±hw: every mesh's carriers
//! k f_mesh, their sidebands k f_mesh ± l f_s (l ≤ [`SIDEBANDS`], the mesh's two shafts), and
//! each shaft's orders n f_s below the lowest mesh line; a frequency two lines share goes to
//! the first of carriers, sidebands (l ascending), orders. The rest is `residual_elsewhere`.

use crate::fit::result::{EnergyPart, MeshBudget, ShaftBudget, TrainBudget};
use crate::model::train::{TermOwner, Train};
use crate::model::Model;
use crate::spectrum::fft_real;

/// Sidebands each side of a carrier, per shaft, that the residual's split counts.
pub const SIDEBANDS: usize = 3;

fn add(a: EnergyPart, b: EnergyPart) -> EnergyPart {
    EnergyPart {
        share: a.share + b.share,
        ms: a.ms + b.ms,
    }
}

#[derive(Clone, Copy)]
enum Line {
    Carrier(usize),
    Sideband(usize, usize),
    Order(usize),
}

/// The model's parts by owner: per shaft its harmonics and its modulations, per mesh its
/// carriers and the sidebands its shafts' modulations put there, and what no group owns.
struct ModelParts {
    harm: Vec<EnergyPart>,
    modu: Vec<EnergyPart>,
    carr: Vec<EnergyPart>,
    side: Vec<EnergyPart>,
    rest: Vec<f64>,
}

/// The residual's energy by line owner: per mesh its carriers and (per shaft) sidebands,
/// per shaft its orders, and the rest.
struct ResidualParts {
    r_carr: Vec<f64>,
    r_side: Vec<Vec<f64>>,
    r_ord: Vec<f64>,
    r_else: f64,
}

/// The budget of the model `model` at internal parameters `x` on the record `y` (rate
/// `fs`) by shaft and by mesh; None without a gear train.
pub fn train_budget(model: &Model, x: &[f64], y: &[f64], fs: f64) -> Option<TrainBudget> {
    let train = model.train.as_ref()?;
    let n = y.len();
    if n < 2 || !fs.is_finite() || fs <= 0.0 {
        return None;
    }
    let nf = n as f64;
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    let mut yhat = vec![0.0; n];
    model.eval_range(x, fs, 0, &mut yhat);
    let c0 = x[model.i_c0];
    let base: Vec<f64> = yhat.iter().map(|v| v - c0).collect();
    let mean = y.iter().sum::<f64>() / nf;
    let e_y = y
        .iter()
        .map(|v| (v - mean) * (v - mean))
        .sum::<f64>()
        .max(1e-300);
    let part = |p: &[f64]| EnergyPart {
        share: dot(p, &base) / e_y,
        ms: dot(p, p) / nf,
    };
    let nm = train.meshes.len();
    let ModelParts {
        harm,
        modu,
        carr,
        side,
        rest,
    } = model_parts(model, train, x, fs, &yhat, &base, &part);

    // the residual's bins
    let res: Vec<f64> = y.iter().zip(&yhat).map(|(a, b)| a - b).collect();
    let jtot = dot(&res, &res);
    let f_r = x[model.i_fr];
    let (f_s, f_m) = train_freqs(train, f_r);
    let slowest = f_s.iter().copied().fold(f64::INFINITY, f64::min);
    let hw = (3.0 * fs / nf).max(fs / nf).min(0.25 * slowest);
    let lines = if f_r > 0.0 && hw > 0.0 {
        train_lines(train, &f_s, &f_m, hw, 0.5 * fs)
    } else {
        Vec::new()
    };
    let ResidualParts {
        r_carr,
        r_side,
        r_ord,
        r_else,
    } = residual_parts(&res, fs, &lines, hw, (train.shafts.len(), nm));
    let rpart = |e: f64| EnergyPart {
        share: e / e_y,
        ms: e / nf,
    };

    let shafts = train
        .shafts
        .iter()
        .enumerate()
        .map(|(s, sh)| ShaftBudget {
            name: sh.name.clone(),
            f_hz: f_s[s],
            harmonics: harm[s],
            modulation: modu[s],
            explained_share: harm[s].share + modu[s].share,
            residual_orders: rpart(r_ord[s]),
            residual_sidebands: rpart(r_side.iter().map(|r| r[s]).sum()),
        })
        .collect();
    let meshes = train
        .meshes
        .iter()
        .enumerate()
        .map(|(j, m)| MeshBudget {
            name: format!("mesh {}", j + 1),
            gears: m
                .gears
                .iter()
                .map(|&(s, z)| (train.shafts[s].name.clone(), z))
                .collect(),
            f_hz: f_m[j],
            carriers: carr[j],
            sidebands: side[j],
            explained_share: carr[j].share + side[j].share,
            residual_carriers: rpart(r_carr[j]),
            residual_sidebands: rpart(r_side[j].iter().sum()),
        })
        .collect();
    Some(TrainBudget {
        record_ms: e_y / nf,
        explained_share: dot(&base, &base) / e_y,
        other: part(&rest),
        residual_share: jtot / e_y,
        residual_elsewhere: rpart(r_else),
        line_half_width_hz: hw,
        shafts,
        meshes,
    })
}

/// Each shaft's speed and each mesh's frequency at shaft speed f_r.
fn train_freqs(train: &Train, f_r: f64) -> (Vec<f64>, Vec<f64>) {
    let f_s: Vec<f64> = train.shafts.iter().map(|s| s.ratio() * f_r).collect();
    let f_m: Vec<f64> = (0..train.meshes.len())
        .map(|j| {
            let (a, b) = train.mesh_order(j);
            a as f64 / b as f64 * f_r
        })
        .collect();
    (f_s, f_m)
}

/// The model's parts: each of the train's term groups zeroed in turn, what goes is its part
/// (Eq. 12 is linear and additive in them), scored by `part`.
fn model_parts(
    model: &Model,
    train: &Train,
    x: &[f64],
    fs: f64,
    yhat: &[f64],
    base: &[f64],
    part: &dyn Fn(&[f64]) -> EnergyPart,
) -> ModelParts {
    let n = yhat.len();
    let eval = |x: &[f64]| {
        let mut v = vec![0.0; n];
        model.eval_range(x, fs, 0, &mut v);
        v
    };
    let (ns, nm) = (train.shafts.len(), train.meshes.len());
    let mut harm = vec![EnergyPart::default(); ns];
    let mut modu = vec![EnergyPart::default(); ns];
    let mut carr = vec![EnergyPart::default(); nm];
    let mut side = vec![EnergyPart::default(); nm];
    let mut rest = base.to_vec();
    let cfg = &model.config;
    for g in train.term_groups(cfg.nl, cfg.m, cfg.m_total()) {
        let idx: Vec<usize> = g
            .params
            .iter()
            .filter_map(|p| model.params.index(p))
            .collect();
        if idx.is_empty() {
            continue;
        }
        let mut x0 = x.to_vec();
        idx.iter().for_each(|&i| x0[i] = 0.0);
        let piece: Vec<f64> = yhat.iter().zip(eval(&x0)).map(|(a, b)| a - b).collect();
        rest.iter_mut().zip(&piece).for_each(|(r, p)| *r -= p);
        let e = part(&piece);
        match g.owner {
            TermOwner::Harmonics { shaft } => harm[shaft] = add(harm[shaft], e),
            TermOwner::Carriers { mesh } => carr[mesh] = add(carr[mesh], e),
            TermOwner::Modulation { shaft, mesh } => {
                modu[shaft] = add(modu[shaft], e);
                side[mesh] = add(side[mesh], e);
            }
        }
    }
    ModelParts {
        harm,
        modu,
        carr,
        side,
        rest,
    }
}

/// The train's lines below `nyq` in the order a shared bin goes to the first: every mesh's
/// carriers k f_mesh, their sidebands k f_mesh ± l f_s (l ascending), each shaft's orders
/// n f_s below the lowest mesh line (less `hw`).
fn train_lines(train: &Train, f_s: &[f64], f_m: &[f64], hw: f64, nyq: f64) -> Vec<(f64, Line)> {
    let mut lines: Vec<(f64, Line)> = Vec::new();
    for (j, &fm) in f_m.iter().enumerate() {
        let mut k = 1.0;
        while k * fm <= nyq {
            lines.push((k * fm, Line::Carrier(j)));
            k += 1.0;
        }
    }
    for l in 1..=SIDEBANDS {
        for (j, &fm) in f_m.iter().enumerate() {
            for (s, _) in train.meshes[j].gears {
                let d = l as f64 * f_s[s];
                let mut k = 1.0;
                while k * fm - d <= nyq {
                    for f in [k * fm - d, k * fm + d] {
                        if f > 0.0 && f <= nyq {
                            lines.push((f, Line::Sideband(j, s)));
                        }
                    }
                    k += 1.0;
                }
            }
        }
    }
    let f_low = f_m.iter().copied().fold(f64::INFINITY, f64::min).min(nyq);
    for (s, &f) in f_s.iter().enumerate() {
        let mut k = 1.0;
        while k * f < f_low - hw {
            lines.push((k * f, Line::Order(s)));
            k += 1.0;
        }
    }
    lines
}

/// Each bin of the residual's unpadded periodogram (Parseval) given to the nearest of
/// `lines` within ±hw (on a tie the line listed first), summed by owner; `(ns, nm)` the
/// train's shafts and meshes.
fn residual_parts(
    res: &[f64],
    fs: f64,
    lines: &[(f64, Line)],
    hw: f64,
    (ns, nm): (usize, usize),
) -> ResidualParts {
    let n = res.len();
    let nf = n as f64;
    let spec = fft_real(res);
    let df = fs / nf;
    let nb = n / 2 + 1;
    let mut best = vec![f64::INFINITY; nb];
    let mut owner: Vec<Option<Line>> = vec![None; nb];
    for &(f, line) in lines {
        let lo = (((f - hw) / df).ceil().max(1.0)) as usize;
        let hi = (((f + hw) / df).floor() as usize).min(nb - 1);
        for i in lo..=hi {
            let d = (i as f64 * df - f).abs();
            // strictly nearer: on a tie the line listed first keeps the bin
            if d <= hw * (1.0 + 1e-12) && d < best[i] {
                best[i] = d;
                owner[i] = Some(line);
            }
        }
    }
    let mut r_carr = vec![0.0; nm];
    let mut r_side = vec![vec![0.0; ns]; nm];
    let mut r_ord = vec![0.0; ns];
    let mut r_else = 0.0;
    for (i, c) in spec.iter().enumerate().take(nb) {
        let w = if i == 0 || (n.is_multiple_of(2) && i == n / 2) {
            1.0
        } else {
            2.0
        };
        let e = w * c.norm_sqr() / nf;
        match owner[i] {
            Some(Line::Carrier(j)) => r_carr[j] += e,
            Some(Line::Sideband(j, s)) => r_side[j][s] += e,
            Some(Line::Order(s)) => r_ord[s] += e,
            None => r_else += e,
        }
    }
    ResidualParts {
        r_carr,
        r_side,
        r_ord,
        r_else,
    }
}
