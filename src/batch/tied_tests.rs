//! Tests of the tied solve ([`crate::batch::tied`]) against the relaxed one and the
//! brute-force minimum (a file of its own: the tests read both solves, the solves do not
//! read each other).

#[cfg(test)]
mod tests {
    use crate::batch::profile::gram;
    use crate::batch::psd::solve_psd;
    use crate::batch::tied::solve;
    use crate::model::basis::Basis;
    use std::f64::consts::PI;

    fn dot(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }
    use crate::model::{Model, ModelConfig};

    /// (re, im) times e^{ia}.
    fn rot(z: (f64, f64), a: f64) -> (f64, f64) {
        let (s, c) = a.sin_cos();
        (z.0 * c - z.1 * s, z.0 * s + z.1 * c)
    }

    /// A record of the full envelope model, its relaxed basis and its tied one.
    fn setup(noise: f64, phi: f64) -> (Basis, Basis, Vec<f64>, Vec<f64>, Vec<f64>) {
        let names = ["rotation", "mesh", "mesh_am", "mesh_fm", "breakage_pulse"];
        let cfg = ModelConfig {
            teeth: 13,
            ..Default::default()
        };
        let model = Model::new(&names, cfg).unwrap();
        let fs = 20_000.0;
        let relaxed = Basis::new(&model, fs, 40.0);
        let tied = relaxed.with_ties(None);
        let ties = tied.ties.as_ref().unwrap();
        assert!(ties
            .orders
            .iter()
            .all(|o| o.sidebands.len() == 2 && o.pulses.len() == 1));
        let mut x = model.defaults();
        x[model.i_fr] = 23.4567;
        x[model.params.idx("theta_b")] = 2.2;
        x[model.params.idx("kappa_b")] = 3.0;
        // coefficients in the tied space: carriers, sidebands w_{m,n} at ζ_m ± nφ, pulses
        // k e^{iζ_m}, the rest free (a fixed pseudo-random sequence)
        let p = relaxed.n_cols;
        let mut rnd = (1..=p * 8).map(|i| ((i as f64 * 12.9898).sin() * 43758.5453).fract());
        let mut c = vec![0.0; p];
        for v in c.iter_mut() {
            *v = rnd.next().unwrap();
        }
        let pair = |c: &mut [f64], o: usize, a: f64, w: (f64, f64)| {
            let z = rot(w, a);
            c[o] = z.0;
            c[o + 1] = -z.1;
        };
        for o in &ties.orders {
            let zeta = (-c[o.carrier + 1]).atan2(c[o.carrier]);
            for &(n, up, lo) in &o.sidebands {
                let w = (rnd.next().unwrap() * 0.3, rnd.next().unwrap() * 0.3);
                pair(&mut c, up, zeta + n as f64 * phi, w);
                pair(&mut c, lo, zeta - n as f64 * phi, w);
            }
            for &q in &o.pulses {
                pair(&mut c, q, zeta, (rnd.next().unwrap(), 0.0));
            }
        }
        let n = 6000;
        let mut cols = vec![0.0; n * p];
        relaxed.columns(&x, fs, 0, n, &mut cols);
        let y: Vec<f64> = (0..n)
            .map(|i| {
                let e = ((i as f64 * 78.233).sin() * 43758.5453).fract() - 0.5;
                (0..p).map(|j| cols[i * p + j] * c[j]).sum::<f64>() + noise * e
            })
            .collect();
        (relaxed, tied, x, y, c)
    }

    fn cost(basis: &Basis, x: &[f64], y: &[f64], c: &[f64]) -> f64 {
        let (g, b, yy) = gram(basis, x, y, 20_000.0, 0);
        let p = basis.n_cols;
        let gc: f64 = (0..p)
            .map(|i| c[i] * (0..p).map(|j| g[i * p + j] * c[j]).sum::<f64>())
            .sum();
        yy - 2.0 * dot(&b, c) + gc
    }

    /// Noise-free data in the tied space: the tied solve recovers its coefficients (φ
    /// included), with J ≈ 0.
    #[test]
    fn tied_solve_recovers_tied_coefficients() {
        for phi in [0.7, -1.3, 2.9] {
            let (_, tied, x, y, c_true) = setup(0.0, phi);
            let (g, b, yy) = gram(&tied, &x, &y, 20_000.0, 0);
            let c = solve(&tied, tied.ties.as_ref().unwrap(), &g, &b);
            let worst = c
                .iter()
                .zip(&c_true)
                .map(|(u, v)| (u - v).abs())
                .fold(0.0, f64::max);
            let j = cost(&tied, &x, &y, &c);
            assert!(worst < 1e-5, "phi {phi}: worst coefficient error {worst:e}");
            assert!(j < 1e-12 * yy, "phi {phi}: J {j:e} of {yy:e}");
        }
    }

    /// With noise, the tied J is the minimum over φ of dense tied solves (a 720-step φ
    /// grid, ζ_m from the relaxed solve), above the relaxed J, and the pulse pairs are
    /// real multiples of e^{iζ_m}.
    #[test]
    fn tied_solve_is_the_minimum_over_phi() {
        let (relaxed, tied, x, y, _) = setup(0.5, 0.4);
        let ties = tied.ties.as_ref().unwrap();
        let p = tied.n_cols;
        let (g, b, _) = gram(&tied, &x, &y, 20_000.0, 0);
        let c0 = solve_psd(&g, &b, p);
        let c = solve(&tied, ties, &g, &b);
        let j_tied = cost(&tied, &x, &y, &c);
        let j_relaxed = cost(&relaxed, &x, &y, &c0);
        assert!(j_relaxed < j_tied, "relaxed {j_relaxed:e} tied {j_tied:e}");
        // dense: T(φ) column by column (p × q), solve TᵀGT u = Tᵀb
        let mut j_grid = f64::INFINITY;
        for k in 0..720 {
            let phi = PI * k as f64 / 720.0;
            let mut t: Vec<Vec<f64>> = Vec::new();
            let mut used = vec![false; p];
            for o in &ties.orders {
                let zeta = (-c0[o.carrier + 1]).atan2(c0[o.carrier]);
                for &(n, up, lo) in &o.sidebands {
                    for w in [(1.0, 0.0), (0.0, 1.0)] {
                        let mut col = vec![0.0; p];
                        for (off, a) in [(up, zeta + n as f64 * phi), (lo, zeta - n as f64 * phi)] {
                            let z = rot(w, a);
                            col[off] = z.0;
                            col[off + 1] = -z.1;
                        }
                        t.push(col);
                    }
                    for k in [up, up + 1, lo, lo + 1] {
                        used[k] = true;
                    }
                }
                for &q in &o.pulses {
                    let mut col = vec![0.0; p];
                    col[q] = zeta.cos();
                    col[q + 1] = -zeta.sin();
                    used[q] = true;
                    used[q + 1] = true;
                    t.push(col);
                }
            }
            for (k, _) in used.iter().enumerate().filter(|(_, &u)| !u) {
                let mut col = vec![0.0; p];
                col[k] = 1.0;
                t.push(col);
            }
            let q = t.len();
            let gt: Vec<f64> = (0..q * q)
                .map(|e| {
                    let (i, j) = (e / q, e % q);
                    (0..p)
                        .filter(|&a| t[i][a] != 0.0)
                        .map(|a| t[i][a] * (0..p).map(|bb| g[a * p + bb] * t[j][bb]).sum::<f64>())
                        .sum()
                })
                .collect();
            let bt: Vec<f64> = t.iter().map(|col| dot(col, &b)).collect();
            let u = solve_psd(&gt, &bt, q);
            let cf: Vec<f64> = (0..p)
                .map(|a| (0..q).map(|i| t[i][a] * u[i]).sum())
                .collect();
            j_grid = j_grid.min(cost(&tied, &x, &y, &cf));
        }
        assert!(
            j_tied <= j_grid * (1.0 + 1e-9),
            "tied {j_tied:e} above the grid's minimum {j_grid:e}"
        );
        for o in &ties.orders {
            let zeta = (-c0[o.carrier + 1]).atan2(c0[o.carrier]);
            for &q in &o.pulses {
                let cross = c[q] * (-zeta.sin()) - c[q + 1] * zeta.cos();
                assert!(
                    cross.abs() < 1e-12 * c[q].hypot(c[q + 1]),
                    "pulse pair off ζ"
                );
            }
        }
    }
}
