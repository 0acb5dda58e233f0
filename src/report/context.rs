//! What every section reads, computed once per report: the fitted model and its
//! evaluation, the residual, the rates, the noise floor, the error budget, the
//! once-per-turn index, a gear train's budget by shaft and mesh, and the ledger.

use std::path::Path;

use super::{error_budget, once_per_turn, read_ledger, ErrorBudget, LedgerEntry, OncePerTurn};
use super::{ReportError, ReportInput, TURN_BAND_HZ};
use crate::diagnose::{mesh_freq, residual, signature_freqs, x_from_fit};
use crate::model::spec::parse_spec;
use crate::model::Model;
use crate::spectrum::{amplitude_spectrum, noise_floor, Window};

pub(crate) struct Ctx<'a> {
    pub inp: &'a ReportInput<'a>,
    pub model: Model,
    /// Internal parameter vector of the fit.
    pub x: Vec<f64>,
    pub yhat: Vec<f64>,
    pub res: Vec<f64>,
    pub f_r: f64,
    pub f_mesh: f64,
    /// Highest frequency of the spectra, Hz.
    pub fmax: f64,
    pub budget: ErrorBudget,
    pub turn: OncePerTurn,
    /// With a gear train: the budget by shaft and by mesh.
    pub train_budget: Option<crate::fit::result::TrainBudget>,
    pub ledger: Vec<LedgerEntry>,
}

impl<'a> Ctx<'a> {
    pub fn new(dir: &Path, inp: &'a ReportInput<'a>) -> Result<Self, ReportError> {
        let model = parse_spec(inp.spec, inp.cfg)?;
        let x = x_from_fit(&model, inp.fit);
        let (y, fs) = (inp.y, inp.fs);
        let n = y.len();
        let t_rec = n as f64 / fs;
        let f_r = x[model.i_fr];
        let f_mesh = mesh_freq(&model, &x);
        let mut yhat = vec![0.0; n];
        model.eval_range(&x, fs, 0, &mut yhat);
        let res = residual(&model, &x, y, fs);
        let mean = y.iter().sum::<f64>() / n.max(1) as f64;
        let var_y: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
        let fmax = inp
            .fmax
            .unwrap_or(((model.config.m_total() as f64 + 1.0) * f_mesh).max(30.0 * f_r))
            .min(fs / 2.0);
        let sr = amplitude_spectrum(&res, fs, Window::Hann);
        let sigs: Vec<_> = model.signatures().into_iter().map(|s| s.1).collect();
        let floor = noise_floor(
            &sr,
            &signature_freqs(&sigs, f_r, f_mesh, fs / 2.0),
            (4.0 / t_rec).min(0.25 * f_r),
        );
        let budget = error_budget(
            &res,
            fs,
            f_r,
            f_mesh,
            model.config.teeth,
            model.config.m_total(),
            floor.variance,
            var_y,
        );
        let turn = once_per_turn(y, &res, fs, f_r, model.config.teeth, TURN_BAND_HZ);
        let train_budget = super::train_budget(&model, &x, y, fs);
        let ledger = read_ledger(dir)?;
        Ok(Ctx {
            inp,
            model,
            x,
            yhat,
            res,
            f_r,
            f_mesh,
            fmax,
            budget,
            turn,
            train_budget,
            ledger,
        })
    }

    /// A fitted public parameter by name.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.inp.fit.result.params.get(name).copied()
    }

    /// Unit of a public parameter of the model ("" when unknown).
    pub fn param_unit(&self, name: &str) -> &'static str {
        self.model
            .params
            .specs
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.unit)
            .unwrap_or("")
    }
}
