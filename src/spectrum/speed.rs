//! Shaft-speed estimation (`estimate_speed`): harmonic-sum search of the rotational comb
//! n·f_r on a padded FFT, then a joint least-squares refinement of f_r over the exact DTFT
//! with all rotational lines, the mesh lines m·f_mesh and their first sidebands
//! m·f_mesh ± f_r (the sideband spacing carries f_r independently of a breakage shift), and
//! a separate refinement of the first mesh line near z·f_r (±2 Hz).

use rustfft::num_complex::Complex64;

use super::brent::brent_max;
use super::dtft::{dtft_many, ls_fit_from};
use super::fft::padded_power;
use super::lines::refine_centred;
use super::{centred, SpeedEstimate};

/// Relative half-width of the search around the nominal speed.
const SEARCH_REL: f64 = 0.03;
/// Mesh-line search half-width around z·f_r, Hz (breakage shifts the line by √K_m).
const MESH_SEARCH_HZ: f64 = 2.0;
/// Mesh orders used in the joint refinement.
const MAX_MESH_ORDERS: usize = 6;

/// The joint line set: rotation n·f_r, mesh m·f_mesh, sidebands m·f_mesh + k·f_r.
struct Layout {
    rot: Vec<u32>,
    mesh: Vec<u32>,
    side: Vec<(u32, i32)>,
}

impl Layout {
    fn freqs(&self, f_r: f64, f_mesh: f64) -> Vec<f64> {
        let mut v: Vec<f64> = self.rot.iter().map(|&n| n as f64 * f_r).collect();
        v.extend(self.mesh.iter().map(|&m| m as f64 * f_mesh));
        v.extend(self.side.iter().map(|&(m, k)| m as f64 * f_mesh + k as f64 * f_r));
        v
    }
}

/// Build the line set at the starting point, dropping lines above Nyquist and lines within
/// one resolution cell of an earlier one (healthy sidebands coincide with rotational orders).
fn layout(f_r: f64, f_mesh: Option<f64>, nl: usize, fs: f64, t: f64) -> Layout {
    let nyq = 0.999 * fs / 2.0;
    let res = 1.0 / t;
    let mut taken: Vec<f64> = Vec::new();
    let ok = |f: f64, taken: &mut Vec<f64>| {
        if f <= res || f >= nyq || taken.iter().any(|&g| (g - f).abs() < res) {
            false
        } else {
            taken.push(f);
            true
        }
    };
    let rot: Vec<u32> = (1..=nl as u32).filter(|&n| ok(n as f64 * f_r, &mut taken)).collect();
    let mut mesh = Vec::new();
    let mut side = Vec::new();
    if let Some(fm) = f_mesh {
        for m in 1..=MAX_MESH_ORDERS as u32 {
            if ok(m as f64 * fm, &mut taken) {
                mesh.push(m);
            }
        }
        for m in 1..=MAX_MESH_ORDERS as u32 {
            for k in [-1i32, 1] {
                if ok(m as f64 * fm + k as f64 * f_r, &mut taken) {
                    side.push((m, k));
                }
            }
        }
    }
    Layout { rot, mesh, side }
}

/// Shaft speed from the data. `nominal_fr` is a hint (the search covers ±3 %), `teeth` the
/// tooth count z (enables the mesh line and sideband information), `nl` the number of
/// rotational harmonics used.
pub fn estimate_speed(x: &[f64], fs: f64, nominal_fr: f64, teeth: Option<u32>, nl: usize) -> SpeedEstimate {
    let n = x.len();
    let nl = nl.max(1);
    let fail = |m: &str| SpeedEstimate { f_r: nominal_fr, f_r_stderr: f64::INFINITY, f_mesh: None, method: m.into() };
    if n < 16 || !(nominal_fr > 0.0) || !(fs > 0.0) {
        return fail("none: record too short or bad hint");
    }
    let t = n as f64 / fs;
    let xc = centred(x);
    let nyq = 0.999 * fs / 2.0;
    let lo = nominal_fr * (1.0 - SEARCH_REL);
    let hi = nominal_fr * (1.0 + SEARCH_REL);
    let nh = (1..=nl).take_while(|&h| h as f64 * hi < nyq).count();
    if nh == 0 {
        return fail("none: hint above Nyquist");
    }

    // 1. Harmonic sum on the 2×-padded Hann power spectrum.
    let (pw, dfp) = padded_power(&xc, fs, 2);
    let interp = |f: f64| -> f64 {
        let u = f / dfp;
        let i = u.floor() as usize;
        if i + 1 >= pw.len() {
            return 0.0;
        }
        pw[i].max(pw[i + 1])
    };
    let step = dfp / (2.0 * nh as f64);
    let ngrid = ((hi - lo) / step).ceil() as usize + 1;
    let mut best = (lo, f64::NEG_INFINITY);
    for i in 0..ngrid {
        let f = lo + i as f64 * step;
        let s: f64 = (1..=nh).map(|h| interp(h as f64 * f)).sum();
        if s > best.1 {
            best = (f, s);
        }
    }
    let mut f_r = best.0;

    // 2. Mesh line: refined separately near z·f_r (±2 Hz).
    let mut f_mesh = teeth.filter(|&z| z > 0).and_then(|z| {
        let c = z as f64 * f_r;
        if c + MESH_SEARCH_HZ >= nyq {
            return None;
        }
        Some(refine_centred(&xc, fs, (c - MESH_SEARCH_HZ).max(0.0), c + MESH_SEARCH_HZ, Some((&pw, dfp)), t))
    });
    let lay = layout(f_r, f_mesh, nh, fs, t);
    let sum_xx: f64 = xc.iter().map(|v| v * v).sum();

    // Explained energy of the joint fit; `moving` lines are recomputed, the rest cached.
    let rot_n = lay.rot.len();
    let mesh_n = lay.mesh.len();
    let energy = |f_r: f64, f_mesh: f64, cache: &[Complex64], which: Which| -> f64 {
        let freqs = lay.freqs(f_r, f_mesh);
        let xf: Vec<Complex64> = match which {
            Which::All => dtft_many(&xc, fs, &freqs),
            Which::Rot => {
                // rotation and sidebands move, mesh lines cached
                let mut idx: Vec<usize> = (0..rot_n).collect();
                idx.extend(rot_n + mesh_n..freqs.len());
                merge(&xc, fs, &freqs, &idx, cache)
            }
            Which::Mesh => {
                let idx: Vec<usize> = (rot_n..freqs.len()).collect();
                merge(&xc, fs, &freqs, &idx, cache)
            }
        };
        ls_fit_from(n, fs, &freqs, &xf, 0.0).1
    };

    // 3. Joint refinement: f_r, then f_mesh, then f_r again.
    let fr_half = 1.5 * step.max(0.02 / (nh as f64 * t));
    let refine_fr = |f_r0: f64, f_mesh: f64, half: f64| -> f64 {
        let cache = dtft_many(&xc, fs, &lay.freqs(f_r0, f_mesh));
        brent_max(|f| energy(f, f_mesh, &cache, Which::Rot), f_r0 - half, f_r0 + half, 1e-7 / (nh as f64 * t)).0
    };
    let mut method = format!("harmonic-sum(n=1..{nh}) + joint-LS[{} rotation", rot_n);
    if let Some(fm0) = f_mesh {
        method += &format!(", {} mesh, {} sideband lines]", mesh_n, lay.side.len());
        f_r = refine_fr(f_r, fm0, fr_half);
        let cache = dtft_many(&xc, fs, &lay.freqs(f_r, fm0));
        let mh = 0.3 / t;
        let fm = brent_max(|f| energy(f_r, f, &cache, Which::Mesh), fm0 - mh, fm0 + mh, 1e-7 / t).0;
        f_mesh = Some(fm);
        f_r = refine_fr(f_r, fm, 0.1 / (nh as f64 * t));
    } else {
        method += " lines]";
        f_r = refine_fr(f_r, 0.0, fr_half);
    }

    // 4. Standard error from the curvature of the residual J(f_r) = Σx² − E(f_r).
    let fm = f_mesh.unwrap_or(0.0);
    let h = 0.05 / (nh as f64 * t);
    let e0 = energy(f_r, fm, &[], Which::All);
    let ep = energy(f_r + h, fm, &[], Which::All);
    let em = energy(f_r - h, fm, &[], Which::All);
    let curv = -(ep - 2.0 * e0 + em) / (h * h);
    let ncols = 2 * lay.freqs(f_r, fm).len() + 1;
    let sigma2 = (sum_xx - e0).max(0.0) / (n.saturating_sub(ncols + 1).max(1)) as f64;
    let f_r_stderr = if curv > 0.0 { (2.0 * sigma2 / curv).sqrt() } else { f64::INFINITY };

    SpeedEstimate { f_r, f_r_stderr, f_mesh, method }
}

#[derive(Clone, Copy)]
enum Which {
    All,
    Rot,
    Mesh,
}

/// DTFT values: recompute the indices in `idx`, take the others from `cache`.
fn merge(xc: &[f64], fs: f64, freqs: &[f64], idx: &[usize], cache: &[Complex64]) -> Vec<Complex64> {
    let sub: Vec<f64> = idx.iter().map(|&i| freqs[i]).collect();
    let vals = dtft_many(xc, fs, &sub);
    let mut out = cache.to_vec();
    for (&i, v) in idx.iter().zip(vals) {
        out[i] = v;
    }
    out
}
