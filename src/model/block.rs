//! Blocks of consecutive samples: the shaft angle of each sample (exact phase reduction in
//! f64 cycles), the accumulators effects add into, and the block of the Jacobian.

use std::f64::consts::TAU;

use super::{trig, Model};

/// Samples per evaluation block (fits the accumulators in L2 for M = 6).
pub const BLOCK: usize = 1024;

/// Shaft angle and time of each sample of a block.
pub struct Block {
    pub k0: usize,
    pub len: usize,
    pub fs: f64,
    /// t_k = k / fs, s.
    pub t: Vec<f64>,
    /// Shaft revolutions since t = 0, reduced to [0, 1): frac(f_r t + drift terms).
    pub rot_cyc: Vec<f64>,
    /// Whole revolutions since t = 0 (rot_int + rot_cyc = f_r t + drift terms), for
    /// families whose frequency is a non-integer multiple of f_r.
    pub rot_int: Vec<f64>,
    /// θ(t) = 2π rot_cyc + φ (Eq. 12).
    pub theta: Vec<f64>,
    pub cos_th: Vec<f64>,
    pub sin_th: Vec<f64>,
    /// ∂(shaft revolutions)/∂f_r = t, and per extra warp parameter its derivative.
    pub warp_grads: Vec<(usize, Vec<f64>)>,
}

impl Block {
    pub fn new(model: &Model, x: &[f64], fs: f64, k0: usize, len: usize) -> Block {
        let f_r = x[model.i_fr];
        let phi = model.params.index("phi").map(|i| x[i]).unwrap_or(0.0);
        let mut t = Vec::with_capacity(len);
        let mut rot_cyc = Vec::with_capacity(len);
        let mut rot_int = Vec::with_capacity(len);
        for i in 0..len {
            let k = (k0 + i) as f64;
            t.push(k / fs);
            // Phase as cycles in f64: f_r·k/fs reduced exactly (ARCHITECTURE.md convention).
            let rev = f_r * k / fs;
            let whole = trig::floor(rev);
            rot_int.push(whole);
            rot_cyc.push(rev - whole);
        }
        let mut warp_grads = Vec::new();
        for e in &model.effects {
            if let Some(w) = e.warp(x, &t) {
                for ((c, n), w) in rot_cyc.iter_mut().zip(rot_int.iter_mut()).zip(&w.rev) {
                    let v = *c + w;
                    let whole = trig::floor(v);
                    *n += whole;
                    *c = v - whole;
                }
                warp_grads.extend(w.grads);
            }
        }
        let theta: Vec<f64> = rot_cyc.iter().map(|c| TAU * c + phi).collect();
        let (sin_th, cos_th): (Vec<f64>, Vec<f64>) =
            theta.iter().map(|&a| trig::sin_cos(a)).unzip();
        Block {
            k0,
            len,
            fs,
            t,
            rot_cyc,
            rot_int,
            theta,
            cos_th,
            sin_th,
            warp_grads,
        }
    }
}

/// Accumulators of one block: the additive sum and, per mesh order m (index m−1), the
/// envelope E_m and phase Φ_m (rad) of Eq. 12's carrier E_m cos Φ_m.
pub struct BlockState {
    pub y: Vec<f64>,
    pub env: Vec<Vec<f64>>,
    pub phase: Vec<Vec<f64>>,
    pub cos_ph: Vec<Vec<f64>>,
    pub sin_ph: Vec<Vec<f64>>,
    /// Orders that carry a mesh line in this model (set by `mesh`/`mesh_high`).
    pub active: Vec<bool>,
    /// Common gain of the mesh amplitudes A_mH (clearance_gain's g_d, Eq. 12), 1 without it.
    pub gain: f64,
}

impl BlockState {
    pub fn new(m_total: usize, len: usize) -> Self {
        let z = || vec![vec![0.0; len.max(1)]; m_total];
        BlockState {
            y: vec![0.0; len.max(1)],
            env: z(),
            phase: z(),
            cos_ph: z(),
            sin_ph: z(),
            active: vec![false; m_total],
            gain: 1.0,
        }
    }

    pub fn reset(&mut self, len: usize, c0: f64) {
        if self.y.len() < len {
            *self = BlockState::new(self.env.len(), len);
        }
        self.y[..len].iter_mut().for_each(|v| *v = c0);
        for m in 0..self.env.len() {
            self.env[m][..len].iter_mut().for_each(|v| *v = 0.0);
            self.phase[m][..len].iter_mut().for_each(|v| *v = 0.0);
        }
        self.active.iter_mut().for_each(|a| *a = false);
        self.gain = 1.0;
    }

    /// y += Σ_m E_m cos Φ_m over the active orders.
    pub fn finish_mesh(&mut self, len: usize) {
        for m in 0..self.env.len() {
            if !self.active[m] {
                continue;
            }
            trig::sin_cos_slice(
                &self.phase[m][..len],
                &mut self.sin_ph[m][..len],
                &mut self.cos_ph[m][..len],
            );
            for i in 0..len {
                self.y[i] += self.env[m][i] * self.cos_ph[m][i];
            }
        }
    }
}

/// The Jacobian of one block, column-major (one column per parameter), and two auxiliary
/// columns the model distributes by the chain rule: ∂p/∂θ (θ = shaft angle + φ) and
/// ∂p/∂θ_rot (terms that see the shaft angle without φ: rotational harmonics, carriers).
pub struct JacBlock {
    pub len: usize,
    pub cols: Vec<Vec<f64>>,
    pub dtheta: Vec<f64>,
    pub drot: Vec<f64>,
    /// ∂p/∂g (g the mesh gain of [`BlockState::gain`]), filled by the carriers once a
    /// described gain effect asked for it by pushing its `gain_grads`.
    pub dgain: Vec<f64>,
    /// (parameter, ∂g/∂parameter) of a described gain (constant over the block).
    pub gain_grads: Vec<(usize, f64)>,
}

impl JacBlock {
    pub fn new(p: usize, len: usize) -> Self {
        JacBlock {
            len,
            cols: vec![vec![0.0; len]; p],
            dtheta: vec![0.0; len],
            drot: vec![0.0; len],
            dgain: vec![0.0; len],
            gain_grads: Vec::new(),
        }
    }
    pub fn reset(&mut self, len: usize, p: usize) {
        if self.cols.len() != p || self.dtheta.len() < len {
            *self = JacBlock::new(p, len.max(self.dtheta.len()));
        }
        self.len = len;
        for c in self.cols.iter_mut() {
            c[..len].iter_mut().for_each(|v| *v = 0.0);
        }
        self.dtheta[..len].iter_mut().for_each(|v| *v = 0.0);
        self.drot[..len].iter_mut().for_each(|v| *v = 0.0);
        if !self.gain_grads.is_empty() {
            self.dgain[..len].iter_mut().for_each(|v| *v = 0.0);
            self.gain_grads.clear();
        }
    }
    /// Whether a described gain effect wants ∂p/∂g in `dgain` (the carriers then fill it).
    #[inline]
    pub fn wants_dgain(&self) -> bool {
        !self.gain_grads.is_empty()
    }
    pub fn col_mut(&mut self, i: usize) -> &mut [f64] {
        let len = self.len;
        &mut self.cols[i][..len]
    }
    /// Envelope partial of order m: column += w · cos Φ_m.
    #[inline]
    pub fn add_env(&mut self, col: usize, st: &BlockState, m: usize, i: usize, w: f64) {
        self.cols[col][i] += w * st.cos_ph[m][i];
    }
    /// Phase partial of order m: column += −E_m sin Φ_m · w.
    #[inline]
    pub fn add_phase(&mut self, col: usize, st: &BlockState, m: usize, i: usize, w: f64) {
        self.cols[col][i] -= st.env[m][i] * st.sin_ph[m][i] * w;
    }
    /// Distribute ∂p/∂θ and ∂p/∂θ_rot to f_r, φ and the warp parameters (chain rule).
    pub fn finish(&mut self, b: &Block, i_fr: usize, i_phi: Option<usize>) {
        let len = self.len;
        for i in 0..len {
            let d = self.dtheta[i] + self.drot[i];
            // ∂θ/∂f_r = 2π t
            self.cols[i_fr][i] += d * std::f64::consts::TAU * b.t[i];
        }
        if let Some(ip) = i_phi {
            for i in 0..len {
                self.cols[ip][i] += self.dtheta[i];
            }
        }
        // ∂p/∂param = ∂p/∂g · ∂g/∂param (a described gain, Eq. 12's g_d)
        for &(idx, dg) in &self.gain_grads {
            for i in 0..len {
                self.cols[idx][i] += dg * self.dgain[i];
            }
        }
        for (idx, g) in &b.warp_grads {
            for i in 0..len {
                self.cols[*idx][i] +=
                    (self.dtheta[i] + self.drot[i]) * std::f64::consts::TAU * g[i];
            }
        }
    }
}
