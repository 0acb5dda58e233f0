//! The least-squares problem of Eq. 14 for one record: residuals r_k = p(t_k; x) − y_k over
//! a window of samples, cost Σ r², and the Jacobian reduced chunk by chunk (TSQR) in
//! parallel with rayon.

use rayon::prelude::*;

use super::lm::{LeastSquaresProblem, Linearization};
use crate::model::{Block, BlockState, JacBlock, Model};

/// Samples per parallel chunk of the Jacobian (each reduced to its own R by QR).
const CHUNK: usize = 8192;

/// The solver options every fit of a record uses: the model's bounds and held parameters,
/// tight tolerances (1e-10: the fits are compared to the noise floor), `max_iter`.
pub fn lm_options(model: &Model, max_iter: usize) -> super::lm::LmOptions {
    super::lm::LmOptions {
        max_iter,
        ftol: 1e-10,
        xtol: 1e-10,
        lower: Some(model.params.lower()),
        upper: Some(model.params.upper()),
        fixed: Some(model.params.fixed()),
        ..Default::default()
    }
}

pub struct RecordProblem<'a> {
    pub model: &'a Model,
    pub y: &'a [f64],
    pub fs: f64,
    /// First sample of the window (t_k uses the record's own k, so phases stay absolute).
    pub k0: usize,
}

impl<'a> RecordProblem<'a> {
    pub fn new(model: &'a Model, y: &'a [f64], fs: f64) -> Self {
        RecordProblem {
            model,
            y,
            fs,
            k0: 0,
        }
    }

    fn chunks(&self) -> usize {
        self.y.len().div_ceil(CHUNK)
    }

    /// Residuals r = model − data over the window.
    pub fn residuals(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.y.len()];
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| {
            let s = c * CHUNK;
            self.model.eval_range(x, self.fs, self.k0 + s, o);
            for (v, yv) in o.iter_mut().zip(&self.y[s..]) {
                *v -= yv;
            }
        });
        out
    }
}

impl LeastSquaresProblem for RecordProblem<'_> {
    fn n_params(&self) -> usize {
        self.model.n_params()
    }

    fn cost(&self, x: &[f64]) -> f64 {
        (0..self.chunks())
            .into_par_iter()
            .map(|c| {
                let s = c * CHUNK;
                let e = (s + CHUNK).min(self.y.len());
                let mut o = vec![0.0; e - s];
                self.model.eval_range(x, self.fs, self.k0 + s, &mut o);
                o.iter()
                    .zip(&self.y[s..e])
                    .map(|(m, y)| (m - y) * (m - y))
                    .sum::<f64>()
            })
            .sum()
    }

    fn linearize(&self, x: &[f64]) -> Linearization {
        self.linearize_by(x, Linearization::from_rows)
    }
}

impl RecordProblem<'_> {
    /// [`LeastSquaresProblem::linearize`] with each chunk by Householder QR whatever its
    /// conditioning: the reference `linearize`'s Cholesky QR ([`Linearization::from_rows`]) is
    /// benched and tested against.
    pub fn linearize_householder(&self, x: &[f64]) -> Linearization {
        self.linearize_by(x, Linearization::from_rows_householder)
    }

    fn linearize_by(
        &self,
        x: &[f64],
        factor: fn(&[f64], &[f64], usize) -> Linearization,
    ) -> Linearization {
        let p = self.model.n_params();
        let m_total = self.model.config.m_total();
        Linearization::par_from_chunks(self.chunks(), |c| {
            let s = c * CHUNK;
            let e = (s + CHUNK).min(self.y.len());
            let n = e - s;
            let mut rows = vec![0.0; n * p];
            let mut resid = vec![0.0; n];
            let mut st = BlockState::new(m_total, crate::model::block::BLOCK);
            let mut jac = JacBlock::new(p, crate::model::block::BLOCK);
            let mut i0 = 0;
            while i0 < n {
                let len = (n - i0).min(crate::model::block::BLOCK);
                let b = Block::new(self.model, x, self.fs, self.k0 + s + i0, len);
                self.model.eval_block(x, &b, &mut st);
                self.model.jacobian_block(x, &b, &st, &mut jac);
                for i in 0..len {
                    resid[i0 + i] = st.y[i] - self.y[s + i0 + i];
                    let row = &mut rows[(i0 + i) * p..(i0 + i + 1) * p];
                    for (j, col) in jac.cols.iter().enumerate() {
                        row[j] = col[i];
                    }
                }
                i0 += len;
            }
            factor(&rows, &resid, p)
        })
    }
}
