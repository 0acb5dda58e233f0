//! What every stage of the search shares: the record centred, the relaxed and tied bases,
//! the grid coordinates' reach (line orders, the carrier shift's range), the sampling of an
//! evaluation, and the profiled evaluation of candidates on the batch backend or the CPU.

use std::sync::Mutex;

use super::{Point, SearchOptions};
use crate::batch::profile::{profile_cpu_at, subset, Profiled};
use crate::model::basis::Basis;
use crate::model::Model;

/// The search's frame (its input: the model, the record, the start `x0`, the options).
pub(super) struct Frame<'a> {
    pub model: &'a Model,
    pub y: &'a [f64],
    pub fs: f64,
    pub x0: &'a [f64],
    pub opts: &'a SearchOptions,
    pub np: usize,
    /// The relaxed basis at the top of the speed range.
    pub basis: Basis,
    /// The basis with the sideband and pulse ties restored: the pulse stages and the
    /// read-back solve on it (relaxed, a broad pulse's first harmonics are free sideband
    /// pairs and its angle barely moves J: seed 100215 of the long run and 7 more: pulses
    /// 0.9–2.3 rad off, κ_b at 1).
    pub tied: Basis,
    pub fixed: Vec<bool>,
    /// Teeth z.
    pub z: f64,
    pub mean: f64,
    /// The record less its mean.
    pub yc: Vec<f64>,
    pub t_rec: f64,
    /// Highest line order the basis carries.
    pub h_rot: f64,
    pub m_max: f64,
    /// Sideband/rotational order reach (what f_r moves when f_mesh is held).
    pub n_side: f64,
    /// The free carrier shift √K_m (breakage_shift).
    pub shift: Option<usize>,
    /// Top of the shift's range.
    pub s_hi: f64,
    pub fr_free: bool,
    /// Samples per evaluation: enough for the basis many times over (the window sets the
    /// resolution, the sample count the noise of J).
    max_samples: usize,
    d_max: usize,
    /// Backend fallbacks.
    pub warnings: Mutex<Vec<String>>,
}

impl<'a> Frame<'a> {
    pub(super) fn new(
        model: &'a Model,
        y: &'a [f64],
        fs: f64,
        x0: &'a [f64],
        opts: &'a SearchOptions,
    ) -> Frame<'a> {
        let basis = Basis::new(model, fs, opts.f_r_hi);
        let fixed = model.params.fixed();
        let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
        let yc: Vec<f64> = y.iter().map(|v| v - mean).collect();
        let h_rot = basis.max_order();
        let m_max = basis.max_mesh_order().max(1) as f64;
        let n_side = basis
            .terms
            .iter()
            .filter_map(|t| match t {
                crate::model::basis::Term::Line { n, .. } => Some(n.unsigned_abs() as f64),
                crate::model::basis::Term::Order { c } => Some(c.abs()),
                _ => None,
            })
            .fold(1.0, f64::max);
        let shift = basis.i_s.filter(|&i| !fixed[i]);
        let s_hi = shift
            .map(|i| model.params.specs[i].upper)
            .unwrap_or(0.0)
            .min(0.5 * opts.f_r_lo);
        let max_samples = (48 * basis.n_cols).max(2048);
        let d_max = (fs / (2.2 * basis.max_freq(opts.f_r_hi, s_hi)))
            .floor()
            .max(1.0) as usize;
        let phi_held = basis.i_phi.filter(|&i| fixed[i]).map(|i| x0[i]);
        let tied = basis.with_ties(phi_held);
        Frame {
            model,
            y,
            fs,
            x0,
            opts,
            np: model.n_params(),
            fr_free: !fixed[model.i_fr],
            z: model.config.teeth as f64,
            t_rec: y.len() as f64 / fs,
            basis,
            tied,
            fixed,
            mean,
            yc,
            h_rot,
            m_max,
            n_side,
            shift,
            s_hi,
            max_samples,
            d_max,
            warnings: Mutex::new(Vec::new()),
        }
    }

    /// The candidate at `p` on `base`.
    pub(super) fn make(&self, p: &Point, base: &[f64]) -> Vec<f64> {
        let mut x = base.to_vec();
        if self.fr_free {
            x[self.model.i_fr] = p.f_r;
        }
        if let Some(i) = self.shift {
            x[i] = p.s.max(0.0);
        }
        x
    }

    /// Profiled J of the candidates `pts` on the first `n` samples on `basis` (counted).
    pub(super) fn eval_in(
        &self,
        basis: &Basis,
        pts: &[Vec<f64>],
        n: usize,
        count: &mut usize,
    ) -> Vec<Profiled> {
        *count += pts.len();
        let flat: Vec<f64> = pts.concat();
        let ks = subset(n, self.max_samples, self.d_max);
        match &self.opts.backend {
            Some(b) => {
                let (v, w) = b.profile(basis, &flat, self.np, &self.yc, self.fs, &ks);
                if let Some(w) = w {
                    let mut ws = self.warnings.lock().unwrap();
                    if !ws.contains(&w) {
                        ws.push(w);
                    }
                }
                v
            }
            None => profile_cpu_at(basis, &flat, self.np, &self.yc, self.fs, &ks),
        }
    }

    /// The same on the relaxed basis.
    pub(super) fn eval(&self, pts: &[Vec<f64>], n: usize, count: &mut usize) -> Vec<Profiled> {
        self.eval_in(&self.basis, pts, n, count)
    }
}
