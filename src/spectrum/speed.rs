//! Shaft-speed estimation (`estimate_speed`): harmonic-sum search of the rotational comb
//! n·f_r on a padded FFT, then a joint least-squares refinement of f_r over the exact DTFT
//! with all rotational lines, the mesh lines m·f_mesh and their first sidebands
//! m·f_mesh ± f_r (the sideband spacing carries f_r independently of a breakage shift), and
//! a separate refinement of the first mesh line near z·f_r (±2 Hz).

use super::brent::brent_max;
use super::dtft::{hann_weighted, ls_fit_from, Weight, Zoom};
use super::fft::{padded_power, window_sums, window_value};
use super::lines::refine_centred;
use super::{centred, SpeedEstimate, Window};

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
        v.extend(
            self.side
                .iter()
                .map(|&(m, k)| m as f64 * f_mesh + k as f64 * f_r),
        );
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
    let rot: Vec<u32> = (1..=nl as u32)
        .filter(|&n| ok(n as f64 * f_r, &mut taken))
        .collect();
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

/// The Hann-weighted joint least squares over the exact DTFT of the line set (zoomed
/// around the starting frequencies): unmodelled lines leak ∝ 1/D³ instead of 1/D into the
/// fitted ones.
struct Joint<'a> {
    lay: Layout,
    zoom: Zoom<'a>,
    n: usize,
    fs: f64,
    sum_wx: f64,
}

impl Joint<'_> {
    /// The energy E_w the line set explains at (f_r, f_mesh).
    fn energy(&self, f_r: f64, f_mesh: f64) -> f64 {
        let freqs = self.lay.freqs(f_r, f_mesh);
        let xf = self.zoom.eval_many(&freqs);
        ls_fit_from(self.n, self.fs, &freqs, &xf, self.sum_wx, Weight::Hann).1
    }
}

/// Shaft speed from the data. `nominal_fr` is a hint (the search covers ±3 %), `teeth` the
/// tooth count z (enables the mesh line and sideband information), `nl` the number of
/// rotational harmonics used.
pub fn estimate_speed(
    x: &[f64],
    fs: f64,
    nominal_fr: f64,
    teeth: Option<u32>,
    nl: usize,
) -> SpeedEstimate {
    let n = x.len();
    let nl = nl.max(1);
    let fail = |m: &str| SpeedEstimate {
        f_r: nominal_fr,
        f_r_stderr: f64::INFINITY,
        f_mesh: None,
        method: m.into(),
    };
    if n < 16 || nominal_fr.is_nan() || nominal_fr <= 0.0 || fs.is_nan() || fs <= 0.0 {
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
    let (f_r, comb, floor) = comb_search(&pw, dfp, fs, (lo, hi), nh, teeth);

    // 2. Mesh line: refined separately near z·f_r (±2 Hz).
    let f_mesh = teeth.filter(|&z| z > 0).and_then(|z| {
        let c = z as f64 * f_r;
        if c + MESH_SEARCH_HZ >= nyq {
            return None;
        }
        Some(refine_centred(
            &xc,
            fs,
            (c - MESH_SEARCH_HZ).max(0.0),
            c + MESH_SEARCH_HZ,
            Some((&pw, dfp)),
            t,
        ))
    });
    let lay = layout(f_r, f_mesh, nh, fs, t);
    let fm0 = f_mesh.unwrap_or(0.0);

    // 3. Joint Hann-weighted least squares over the exact DTFT (zoomed around the starting
    // frequencies): unmodelled lines leak ∝ 1/D³ instead of 1/D into the fitted ones.
    let xw = hann_weighted(&xc);
    let sum_wx: f64 = xw.iter().sum();
    let zoom = Zoom::new(&xw, fs, &lay.freqs(f_r, fm0));
    let joint = Joint {
        lay,
        zoom,
        n,
        fs,
        sum_wx,
    };
    let mesh_only = comb.starts_with("mesh");
    let (f_r, f_mesh, method) = refine_joint(&joint, (f_r, f_mesh), comb, nh, t, teeth);

    // 4. Standard error: Hessian of the weighted residual J_w = Σwx² − E_w at the optimum
    // (2-D with f_mesh when present), white-noise σ² from the median noise floor, and the
    // weighted-LS sandwich factor κ = Σw²d²/Σwd² (d = k − N/2).
    let (_, s2) = window_sums(Window::Hann, n);
    let sigma2 = floor / std::f64::consts::LN_2 / s2;
    let kappa = {
        let (mut a, mut b) = (0.0, 0.0);
        for k in 0..n {
            let w = window_value(Window::Hann, k, n);
            let d = k as f64 - n as f64 / 2.0;
            a += w * w * d * d;
            b += w * d * d;
        }
        a / b
    };
    let mut f_r_stderr = joint_stderr(&joint, f_r, f_mesh, (sigma2, kappa), nh, t);
    if let (true, Some(fm), Some(z)) = (mesh_only, f_mesh, teeth) {
        // the mesh line's own curvature: f_r = f_mesh / z
        let hm = 0.05 / t;
        let e = |f: f64| -joint.energy(f_r, f);
        let hmm = (e(fm + hm) - 2.0 * e(fm) + e(fm - hm)) / (hm * hm);
        f_r_stderr = if hmm > 0.0 && sigma2.is_finite() {
            (sigma2 * kappa * 2.0 / hmm).sqrt() / z as f64
        } else {
            f64::INFINITY
        };
    }

    SpeedEstimate {
        f_r,
        f_r_stderr,
        f_mesh,
        method,
    }
}

/// The comb's speed in [lo, hi] on the padded power spectrum `pw` (bin `dfp`): the
/// rotational harmonic sum over `nh` orders, or, where no rotational line stands above
/// the noise and z is known, the mesh comb m·z·f. Also the comb's name and the median
/// noise power.
fn comb_search(
    pw: &[f64],
    dfp: f64,
    fs: f64,
    (lo, hi): (f64, f64),
    nh: usize,
    teeth: Option<u32>,
) -> (f64, &'static str, f64) {
    let nyq = 0.999 * fs / 2.0;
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
    // Records without rotational lines (a pump with perfect shafts, the simulator): the
    // rotational comb finds only noise. Then the mesh comb m·z·f locates the speed.
    // A rotational line is "present" when one of the comb's bins stands 30× above the
    // spectrum's median power (noise); otherwise the comb's maximum is noise.
    let floor = median_noise_power(pw, dfp, fs);
    let strongest = (1..=nh).map(|h| interp(h as f64 * f_r)).fold(0.0, f64::max);
    let mut comb = "harmonic-sum";
    if let Some(z) = teeth.filter(|&z| z > 0 && !(strongest > 30.0 * floor)) {
        let zf = z as f64;
        let nm = (1..=6).take_while(|&m| m as f64 * zf * hi < nyq).count();
        if nm > 0 {
            let mstep = dfp / (2.0 * nm as f64 * zf);
            let mgrid = ((hi - lo) / mstep).ceil() as usize + 1;
            let mut mbest = (f_r, f64::NEG_INFINITY);
            for i in 0..mgrid {
                let f = lo + i as f64 * mstep;
                let s: f64 = (1..=nm).map(|m| interp(m as f64 * zf * f)).sum();
                if s > mbest.1 {
                    mbest = (f, s);
                }
            }
            f_r = mbest.0;
            comb = "mesh-comb (rotational lines below the noise)";
        }
    }
    (f_r, comb, floor)
}

/// f_r (and f_mesh) maximizing the joint energy from the comb's (f_r, f_mesh): f_r =
/// f_mesh / z where only the mesh comb found the speed, else f_r and f_mesh alternated (f_r
/// alone without a mesh line). Also the method's description.
fn refine_joint(
    joint: &Joint,
    (mut f_r, mut f_mesh): (f64, Option<f64>),
    comb: &str,
    nh: usize,
    t: f64,
    teeth: Option<u32>,
) -> (f64, Option<f64>, String) {
    let rot_n = joint.lay.rot.len();
    let mesh_n = joint.lay.mesh.len();
    let fm0 = f_mesh.unwrap_or(0.0);
    let energy = |f_r: f64, f_mesh: f64| joint.energy(f_r, f_mesh);
    let tol_r = 1e-6 / (nh as f64 * t);
    let refine_fr = |f0: f64, f_mesh: f64, half: f64| -> f64 {
        let mut c = f0;
        for _ in 0..4 {
            let x = brent_max(|f| energy(f, f_mesh), c - half, c + half, tol_r).0;
            let at_edge = (x - c).abs() > 0.9 * half;
            c = x;
            if !at_edge {
                break;
            }
        }
        c
    };
    let fr_half = 0.5 / (nh as f64 * t);
    let mut method = format!("{comb}(n=1..{nh}) + Hann-weighted joint-LS[{rot_n} rotation");
    let mesh_only = comb.starts_with("mesh");
    if let (true, Some(fm), Some(z)) = (mesh_only, f_mesh, teeth) {
        // No rotational lines to separate f_r from a shift: f_r = f_mesh / z.
        let fm = brent_max(
            |f| energy(fm / z as f64, f),
            fm - 0.3 / t,
            fm + 0.3 / t,
            1e-6 / t,
        )
        .0;
        f_r = fm / z as f64;
        f_mesh = Some(fm);
        method = format!(
            "{comb}: f_r = f_mesh / z from the mesh line refined by exact-DTFT least squares"
        );
    } else if f_mesh.is_some() {
        method += &format!(
            ", {mesh_n} mesh, {} sideband lines; f_r and f_mesh alternated]",
            joint.lay.side.len()
        );
        let mut fm = fm0;
        let mh = 0.3 / t;
        let mut half = fr_half;
        for _ in 0..3 {
            f_r = refine_fr(f_r, fm, half);
            fm = brent_max(|f| energy(f_r, f), fm - mh, fm + mh, 1e-6 / t).0;
            half = 0.2 * fr_half;
        }
        f_r = refine_fr(f_r, fm, half);
        f_mesh = Some(fm);
    } else {
        method += " lines]";
        f_r = refine_fr(f_r, 0.0, fr_half);
    }
    (f_r, f_mesh, method)
}

/// f_r's standard error from the Hessian of J_w = Σwx² − E_w at (f_r, f_mesh) (2-D with
/// f_mesh when present), white-noise σ² and the sandwich factor κ.
fn joint_stderr(
    joint: &Joint,
    f_r: f64,
    f_mesh: Option<f64>,
    (sigma2, kappa): (f64, f64),
    nh: usize,
    t: f64,
) -> f64 {
    let hr = 0.05 / (nh as f64 * t);
    let jr = |a: f64, b: f64| -joint.energy(a, b);
    let j0 = jr(f_r, f_mesh.unwrap_or(0.0));
    let hrr = (jr(f_r + hr, f_mesh.unwrap_or(0.0)) - 2.0 * j0
        + jr(f_r - hr, f_mesh.unwrap_or(0.0)))
        / (hr * hr);
    let var_r = match f_mesh {
        None => 2.0 / hrr,
        Some(fm) => {
            let hm = 0.05 / (MAX_MESH_ORDERS as f64 * t);
            let hmm = (jr(f_r, fm + hm) - 2.0 * j0 + jr(f_r, fm - hm)) / (hm * hm);
            let hrm = (jr(f_r + hr, fm + hm) - jr(f_r + hr, fm - hm) - jr(f_r - hr, fm + hm)
                + jr(f_r - hr, fm - hm))
                / (4.0 * hr * hm);
            let det = hrr * hmm - hrm * hrm;
            if det > 0.0 {
                2.0 * hmm / det
            } else {
                2.0 / hrr
            }
        }
    };
    if var_r > 0.0 && sigma2.is_finite() {
        (sigma2 * kappa * var_r).sqrt()
    } else {
        f64::INFINITY
    }
}

/// Median of the padded Hann power spectrum above 1 Hz (lines occupy few bins).
fn median_noise_power(pw: &[f64], df: f64, fs: f64) -> f64 {
    let i0 = ((1.0 / df).ceil() as usize).min(pw.len());
    let i1 = (((0.98 * fs / 2.0) / df) as usize).min(pw.len());
    let mut v: Vec<f64> = pw[i0..i1.max(i0)].to_vec();
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
}
