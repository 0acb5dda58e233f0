//! A speed fluctuation: the shaft's revolutions wobble at f_v (every line, rotational ones
//! too, carries sidebands with an index ∝ its order), written as a warp, its refit started
//! from the model's lines read again on the warped shaft angle.

use std::collections::BTreeMap;
use std::f64::consts::TAU;

use rustfft::num_complex::Complex64;

use super::{effect_file, param, pm_hz, Ctx, Proposal};

/// A carrier that kept less than 1 / this of its amplitude under a fluctuation (near a zero
/// of J0) says nothing of its envelope: the start restarts that from 0.
const RESTART_GAIN: f64 = 5.0;

impl Ctx<'_> {
    /// A speed fluctuation at f_v = s: the shaft's revolutions wobble by w(t) =
    /// wc cos 2π f_v t + ws sin 2π f_v t (a warp), every line's index ∝ its order; `beta`
    /// the mesh carriers' index per mesh order.
    pub(super) fn fluctuation(
        &self,
        idx: usize,
        s: f64,
        beta: f64,
        chi: f64,
        claimed: &[usize],
    ) -> Proposal {
        let b = self.b;
        let sd = self.sigma_f(claimed.iter().map(|&i| self.lines[i].snr).sum());
        // a mesh order m is shaft order m z: its index 2π m z A_w
        let a_w = beta / (TAU * b.z.max(1) as f64);
        let eps = TAU * s * a_w / b.f_r;
        let name = format!("speed_{idx}");
        let fv = format!("f_v{idx}");
        let width = (6.0 * sd).max(1e-3 * s).max(0.5 / b.t_rec);
        let terms = vec![format!(
            "  {{ target = \"warp\", formula = \"wc_{idx} * cos(clock({fv})) + ws_{idx} * sin(clock({fv}))\" }},"
        )];
        let params = vec![
            param(&fv, "Hz", s - width, s + width, s),
            // w = A_w sin(2π f_v t + χ) = wc cos + ws sin: wc = A_w sin χ, ws = A_w cos χ
            param(&format!("wc_{idx}"), "rev", -1.0, 1.0, a_w * chi.sin()),
            param(&format!("ws_{idx}"), "rev", -1.0, 1.0, a_w * chi.cos()),
        ];
        let belief = format!(
            "the shaft speed fluctuates at {} by about ±{:.2} % of f_r (every line, rotational ones too, carries sidebands at ± k f_v with an index ∝ its order): a cyclic load or a drive's torque ripple",
            pm_hz(s, sd),
            100.0 * eps
        );
        let text = effect_file(&name, &belief, None, &terms, &params);
        Proposal {
            name,
            kind: "speed".into(),
            belief,
            text,
            file: String::new(),
            lines_hz: claimed.iter().map(|&i| self.lines[i].freq_hz).collect(),
            spacing_hz: s,
            start: self.carriers_under_wobble(s, a_w * chi.sin(), a_w * chi.cos()),
        }
    }

    /// The current model's lines read again under the wobble w(t) = wc cos 2π f_v t + ws
    /// sin 2π f_v t (revolutions): a line of shaft order q keeps only J0(2π q A_w) of its
    /// amplitude at its carrier (the rest is in its sidebands, a phase π off past J0's first
    /// zero), so the nominal fit's amplitudes are not the start. Each line's Hann-weighted
    /// demodulation on the warped shaft angle, c_w = Σ w y e^{−i2πq(f_r t + w(t))}, against
    /// the plain one c_p at q f_r gives its true amplitude and phase as the factor c_w / c_p
    /// on the fitted ones (computed order tracking; no phase convention needed). LM cannot
    /// make this move itself: in (amplitude, phase) it cannot pass through amplitude 0 to
    /// turn a carrier round (a ±0.5 % fluctuation at 2.3 Hz on an 11-tooth pump, mesh
    /// index up to 2.8 rad, ended at twice the floor from the nominal amplitudes).
    pub(super) fn carriers_under_wobble(
        &self,
        f_v: f64,
        wc: f64,
        ws: f64,
    ) -> BTreeMap<String, f64> {
        let b = self.b;
        let p = &b.fit.result.params;
        let f_r = p.get("f_r").copied().unwrap_or(b.f_r);
        let z = b.z.max(1) as f64;
        // (amplitude prefix, phase prefix, shaft orders per index)
        let mut lines: Vec<(String, String, f64)> = Vec::new();
        for (amp, phase, per) in [
            ("a_h", "zeta", z),
            ("am", "", z),
            ("beta", "", z),
            ("a_l", "psi", 1.0),
        ] {
            for k in p.keys() {
                if let Some(idx) = k
                    .strip_prefix(amp)
                    .filter(|r| !r.is_empty() && r.bytes().all(|c| c.is_ascii_digit()))
                {
                    let q = idx.parse::<f64>().unwrap_or(0.0) * per;
                    let ph = if phase.is_empty() {
                        String::new()
                    } else {
                        format!("{phase}{idx}")
                    };
                    lines.push((k.clone(), ph, q));
                }
            }
        }
        let mut orders: Vec<f64> = lines.iter().map(|l| l.2).collect();
        orders.sort_by(f64::total_cmp);
        orders.dedup();
        let n = b.y.len();
        // per sample, once for every order: the Hann-weighted value, the shaft's
        // revolutions and the wobble's
        let samples: Vec<(f64, f64, f64)> =
            b.y.iter()
                .enumerate()
                .map(|(k, &v)| {
                    let t = k as f64 / b.fs;
                    let hann = 0.5 - 0.5 * (TAU * k as f64 / n as f64).cos();
                    let (sv, cv) = (TAU * f_v * t).sin_cos();
                    (hann * v, f_r * t, wc * cv + ws * sv)
                })
                .collect();
        let factors: Vec<(Complex64, Complex64)> = orders
            .iter()
            .map(|&q| {
                let (mut cw, mut cp) = (Complex64::new(0.0, 0.0), Complex64::new(0.0, 0.0));
                for &(hv, rev, w) in &samples {
                    // the fractional revolutions keep the phase exact over long records
                    let a = TAU * (q * rev).rem_euclid(1.0);
                    let aw = TAU * (q * (rev + w)).rem_euclid(1.0);
                    cp += hv * Complex64::from_polar(1.0, -a);
                    cw += hv * Complex64::from_polar(1.0, -aw);
                }
                (cw, cp)
            })
            .collect();
        let hann_sum = 0.5 * n as f64;
        let mut out = BTreeMap::new();
        for (amp, phase, q) in lines {
            let i = orders.iter().position(|&o| o == q).unwrap_or(0);
            let (cw, cp) = factors[i];
            let r = if cp.norm() > 0.0 {
                cw / cp
            } else {
                Complex64::new(1.0, 0.0)
            };
            match p.get(&phase) {
                // a line: its amplitude read on the warped angle, its phase turned as its
                // demodulation turned
                Some(&ph) => {
                    out.insert(amp, 2.0 * cw.norm() / hann_sum);
                    out.insert(phase, ph + r.arg());
                }
                // an envelope on a carrier (AM in Pa, FM's index): fitted on a carrier
                // that had lost most of its amplitude it holds what the carrier lacked
                // (a 2-rad FM index on the 5th mesh order of that pump): restarted at 0;
                // otherwise AM takes the carrier's gain
                None if r.norm() > RESTART_GAIN => {
                    out.insert(amp, 0.0);
                }
                None if amp.starts_with("am") => {
                    out.insert(amp.clone(), p[&amp] * r.norm());
                }
                None => {}
            }
        }
        out
    }
}
