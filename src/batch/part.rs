//! The batch layout of a whole model: each effect's [`BatchPart`] at its offset in the
//! candidate record. The parts themselves (what an effect packs, its WGSL and CPU tile
//! kernels) and the fixed-point phase helpers are the effects' vocabulary in
//! [`crate::model::kernel::part`], re-exported here for the evaluators.

pub use crate::model::kernel::part::*;

use super::BatchError;
use crate::model::Model;

/// Words of the generator's own record, before the effects' parts.
pub const GLOBAL_WORDS: usize = 5;

/// The batch layout of one model: each effect's part at its offset in the candidate record.
pub struct Layout<'m> {
    pub model: &'m Model,
    pub parts: Vec<(usize, BatchPart<'m>)>,
    /// Words per candidate.
    pub stride: usize,
    /// Orders m that carry a mesh line, ascending.
    pub carriers: Vec<usize>,
}

impl<'m> Layout<'m> {
    pub fn new(model: &'m Model) -> Result<Layout<'m>, BatchError> {
        let mut parts = Vec::new();
        let mut off = GLOBAL_WORDS;
        let mut carriers = Vec::new();
        let profile = model.effects.iter().find(|e| e.is_speed_profile());
        for e in &model.effects {
            let p = e
                .batch_part(&model.config)
                .ok_or_else(|| BatchError::Unsupported(e.name().to_string()))?;
            if let (true, Some(sp)) = (p.reads_rev, profile) {
                // its clock's cycles are packed as q·(r0 + r1 t + r2 t²): that would drop
                // the profile's revolutions, a silently wrong phase
                return Err(BatchError::Unrepresentable(format!(
                    "'{}': a clock at a real ratio to the shaft on the profiled shaft of '{}' (the batch path packs a ratio's cycles from a quadratic revolution count; the CPU f64 fit follows the profile)",
                    e.name(),
                    sp.name()
                )));
            }
            if p.creates {
                if let Some((lo, hi)) = p.orders {
                    carriers.extend(lo..=hi);
                }
            }
            let w = p.words;
            parts.push((off, p));
            off += w;
        }
        carriers.sort_unstable();
        carriers.dedup();
        Ok(Layout {
            model,
            parts,
            stride: off,
            carriers,
        })
    }

    /// Pack C candidates (row-major C × n_params) into C × stride words; `y_mean` is the
    /// offset removed from the record (subtracted from c0 here).
    pub fn pack(&self, candidates: &[f64], fs: f64, y_mean: f64) -> Vec<u32> {
        let np = self.model.n_params();
        let c = candidates.len() / np;
        let mut out = vec![0u32; c * self.stride];
        let mut ctx = PackCtx {
            fs,
            cfg: &self.model.config,
            rev: [0.0; 3],
        };
        let phi_i = self.model.params.index("phi");
        for (x, w) in candidates
            .chunks_exact(np)
            .zip(out.chunks_exact_mut(self.stride))
        {
            let (hi, lo) = inc64(x[self.model.i_fr] / fs);
            let phi = phi_i.map(|i| x[i]).unwrap_or(0.0);
            w[0] = f32w(x[self.model.i_c0] - y_mean);
            w[1] = hi;
            w[2] = lo;
            w[3] = f32w(phi.cos());
            w[4] = f32w(phi.sin());
            ctx.rev = self.model.rev_poly(x);
            for (off, p) in &self.parts {
                (p.pack)(x, &ctx, &mut w[*off..*off + p.words]);
            }
        }
        out
    }
}
