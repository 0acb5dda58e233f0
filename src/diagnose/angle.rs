//! The model's shaft angle of every sample and the carrier phase of each mesh order, shared
//! by the diagnosis and the report. The signal tools that use them (folding on an angle,
//! the full FFT, demodulation) live in [`crate::spectrum::signal`]; they are re-exported
//! here for the report's callers.

pub use crate::spectrum::signal::{demodulate, fft_real, fold};

use crate::model::{Block, BlockState, Model};

/// Shaft revolutions of each sample reduced to [0, 1) (with any speed drift), and the
/// carrier phase Φ_m (rad) of each mesh order the model carries (empty for absent orders).
pub struct ShaftAngle {
    pub rot_cyc: Vec<f64>,
    /// θ(t) = 2π rot_cyc + φ, rad (the angle of Eq. 12 and of θ_b).
    pub theta: Vec<f64>,
    pub carrier_phase: Vec<Vec<f64>>,
}

/// The model's shaft angle and carrier phases over samples 0..n.
pub fn shaft_angle(model: &Model, x: &[f64], fs: f64, n: usize) -> ShaftAngle {
    let mt = model.config.m_total();
    let mut rot_cyc = Vec::with_capacity(n);
    let mut theta = Vec::with_capacity(n);
    let mut carrier_phase: Vec<Vec<f64>> = vec![Vec::new(); mt];
    let mut st = BlockState::new(mt, crate::model::block::BLOCK);
    let mut k = 0;
    while k < n {
        let len = (n - k).min(crate::model::block::BLOCK);
        let b = Block::new(model, x, fs, k, len);
        model.eval_block(x, &b, &mut st);
        rot_cyc.extend_from_slice(&b.rot_cyc);
        theta.extend_from_slice(&b.theta);
        for o in 0..mt {
            if st.active[o] {
                if carrier_phase[o].is_empty() {
                    carrier_phase[o].reserve(n);
                }
                carrier_phase[o].extend_from_slice(&st.phase[o][..len]);
            }
        }
        k += len;
    }
    ShaftAngle {
        rot_cyc,
        theta,
        carrier_phase,
    }
}
