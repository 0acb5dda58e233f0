//! The model's shaft angle of every sample and the carrier phase of each mesh order, shared
//! by the diagnosis and the report. The signal tools that use them (folding on an angle,
//! the full FFT, demodulation) live in [`crate::spectrum::signal`]; they are re-exported
//! here for the report's callers.

pub use crate::spectrum::signal::{demodulate, fft_real, fold};

use crate::model::{Block, BlockState, Model};
use crate::spectrum::{amplitude_spectrum, Spectrum, Window};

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

/// The residual at uniform shaft revolutions, for a model whose speed varies enough to
/// smear its lines in Hz: there each order q is one line at q·f_r (f_r the model's
/// reference speed, `x[i_fr]`), which the Hz spectrum spreads over q·[f_lo, f_hi].
pub struct AngleView {
    /// Revolutions at each sample from the first (the model's angle, drift and warps).
    pub rev: Vec<f64>,
    /// Revolutions per resampled sample: f_r / f_s (the virtual rate is the record's).
    pub d_rev: f64,
    /// Lowest and highest instantaneous shaft speed over the record, Hz.
    pub f_lo: f64,
    pub f_hi: f64,
}

impl AngleView {
    /// `v` (a residual over the record's samples) at uniform revolutions.
    pub fn resample(&self, v: &[f64]) -> Vec<f64> {
        crate::spectrum::signal::at_uniform_revolutions(v, &self.rev, self.d_rev)
    }

    /// The Hann amplitude spectrum of `v` at uniform revolutions (virtual rate `fs`),
    /// divided by the resampler's mean response: the cubic interpolation damps what lies
    /// near the record's Nyquist (white noise to 0.89 of its power at f_s/4), and a floor
    /// taken over the band would then sit below the noise where the lines are.
    pub fn spectrum(&self, v: &[f64], fs: f64) -> Spectrum {
        let mut sp = amplitude_spectrum(&self.resample(v), fs, Window::Hann);
        // a virtual Hz is f_mid / f_r real Hz (the speed through the record)
        let scale = 0.5 * (self.f_lo + self.f_hi) / (self.d_rev * fs);
        for (i, a) in sp.amp.iter_mut().enumerate() {
            let nu = (i as f64 * sp.df * scale / fs).min(0.5);
            *a /= catmull_rom_power(nu).sqrt();
        }
        sp
    }

    /// Whether a line at order `q` (of f_r) and one at `f` Hz can be one component read in
    /// the other domain: f inside q's sweep q·[f_lo, f_hi] (± `tol` Hz).
    pub fn overlaps(&self, q: f64, f: f64, tol: f64) -> bool {
        f >= q * self.f_lo - tol && f <= q * self.f_hi + tol
    }
}

/// The angle view of the fit `x` where the model's speed varies so much that its highest
/// line `q_top` (orders of f_r) sweeps over more than two bins of the record (length
/// `n / fs`); None for a steady speed, or revolutions that do not rise throughout.
pub fn angle_view(model: &Model, x: &[f64], fs: f64, n: usize, q_top: f64) -> Option<AngleView> {
    let f_r = x[model.i_fr];
    if f_r.is_nan() || f_r <= 0.0 || n < 16 {
        return None;
    }
    let t: Vec<f64> = (0..n).map(|k| k as f64 / fs).collect();
    let mut rev = model.revolutions(x, &t)?;
    if !rev.windows(2).all(|w| w[1] > w[0]) {
        return None;
    }
    let r0 = rev[0];
    rev.iter_mut().for_each(|r| *r -= r0);
    // the speed over stretches of ~1/200 of the record (the sweep, not the sample noise)
    let h = (n / 200).max(1);
    let rates = (0..n - h)
        .step_by(h)
        .map(|k| (rev[k + h] - rev[k]) * fs / h as f64);
    let (f_lo, f_hi) = rates.fold((f64::INFINITY, 0.0f64), |(lo, hi), f| {
        (lo.min(f), hi.max(f))
    });
    let t_rec = n as f64 / fs;
    if q_top * (f_hi - f_lo) * t_rec <= 2.0 {
        return None;
    }
    Some(AngleView {
        rev,
        d_rev: f_r / fs,
        f_lo,
        f_hi,
    })
}

/// Mean over the fractional offset u of |H_u(ν)|², the power response at ν cycles per
/// sample of the Catmull-Rom cubic ([`crate::spectrum::signal::at_uniform_revolutions`]).
fn catmull_rom_power(nu: f64) -> f64 {
    const U: usize = 32;
    let w = std::f64::consts::TAU * nu;
    let (mut acc, mut n) = (0.0, 0.0);
    for k in 0..U {
        let u = (k as f64 + 0.5) / U as f64;
        let (u2, u3) = (u * u, u * u * u);
        let taps = [
            (-1.0, 0.5 * (-u + 2.0 * u2 - u3)),
            (0.0, 1.0 - 2.5 * u2 + 1.5 * u3),
            (1.0, 0.5 * (u + 4.0 * u2 - 3.0 * u3)),
            (2.0, 0.5 * (u3 - u2)),
        ];
        let (re, im) = taps.iter().fold((0.0, 0.0), |(re, im), &(j, c)| {
            (re + c * (w * j).cos(), im - c * (w * j).sin())
        });
        acc += re * re + im * im;
        n += 1.0;
    }
    (acc / n).max(1e-6)
}

#[cfg(test)]
mod tests {
    use super::catmull_rom_power;

    /// The resampler's response: flat at low ν, 0.89 at a quarter of the rate (the figure
    /// the doc cites), 0.49 near Nyquist.
    #[test]
    fn catmull_rom_power_response() {
        assert!((catmull_rom_power(0.0) - 1.0).abs() < 1e-12);
        assert!((catmull_rom_power(0.25) - 0.886).abs() < 0.003);
        assert!((catmull_rom_power(0.49) - 0.489).abs() < 0.005);
    }
}
