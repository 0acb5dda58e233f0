//! The sample arrays of a plan's atoms over one block: those the block holds (cos θ,
//! sin θ, t) borrowed, the shaft harmonics by the angle-sum recurrence, the carrier phases
//! reduced exactly.

use std::f64::consts::TAU;

use super::Atom;
use crate::model::trig;

/// The sample quantities of one block a plan reads.
pub struct BlockIn<'a> {
    pub len: usize,
    pub t: &'a [f64],
    pub rot_int: &'a [f64],
    pub rot_cyc: &'a [f64],
    pub cos_th: &'a [f64],
    pub sin_th: &'a [f64],
}

/// The atoms' arrays of one block (those the block holds are borrowed).
pub struct AtomVals<'a> {
    inp: &'a BlockIn<'a>,
    own: Vec<Vec<f64>>,
    kinds: &'a [Atom],
}

/// mult·θ_rot in rad reduced to [0, 2π) from the reduced shaft cycles u: an integer
/// multiple of the whole revolutions is whole, so the cycles are those of mult·u (exact
/// as the tape's order_cycles).
#[inline(always)]
pub fn phase_of(mult: i64, u: f64) -> f64 {
    let c = trig::fract(mult as f64 * u);
    TAU * if c < 0.0 { c + 1.0 } else { c }
}

/// Largest harmonic the angle-sum recurrence of [`trig::powers_across`] gives (the
/// rounding grows ~n ε); above, each harmonic from its exactly reduced cycles.
const MAX_RECURRENCE: u32 = 32;

impl<'a> AtomVals<'a> {
    /// The arrays of the atoms marked in `need` (the block's own are borrowed).
    pub fn new(kinds: &'a [Atom], need: &[bool], inp: &'a BlockIn<'a>) -> Self {
        let len = inp.len;
        let rc = &inp.rot_cyc[..len];
        let mut own: Vec<Vec<f64>> = vec![Vec::new(); kinds.len()];
        let rec: u32 = kinds
            .iter()
            .zip(need)
            .filter_map(|(a, &nd)| match a {
                Atom::CosRot(n) | Atom::SinRot(n) if nd && *n <= MAX_RECURRENCE => Some(*n),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        if rec > 0 {
            // z^n = z^{n−1} z per sample (trig::powers_across), each power kept
            let (s1, c1): (Vec<f64>, Vec<f64>) = rc.iter().map(|&u| trig::sin_cos_turns(u)).unzip();
            let mut pw: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(rec as usize);
            pw.push((c1, s1));
            for n in 1..rec as usize {
                let ((re, im), (c1, s1)) = (&pw[n - 1], &pw[0]);
                let (re, im, c1, s1) = (&re[..len], &im[..len], &c1[..len], &s1[..len]);
                let next_re = (0..len).map(|i| re[i] * c1[i] - im[i] * s1[i]).collect();
                let next_im = (0..len).map(|i| im[i] * c1[i] + re[i] * s1[i]).collect();
                pw.push((next_re, next_im));
            }
            for (j, a) in kinds.iter().enumerate() {
                match *a {
                    Atom::CosRot(m) if m <= rec && need[j] => {
                        own[j] = std::mem::take(&mut pw[m as usize - 1].0)
                    }
                    Atom::SinRot(m) if m <= rec && need[j] => {
                        own[j] = std::mem::take(&mut pw[m as usize - 1].1)
                    }
                    _ => {}
                }
            }
        }
        for (j, a) in kinds.iter().enumerate() {
            if !need[j] {
                continue;
            }
            match *a {
                Atom::CosRot(n) | Atom::SinRot(n) if n > MAX_RECURRENCE => {
                    let cs = rc
                        .iter()
                        .map(|&u| trig::sin_cos_turns(trig::fract(n as f64 * u)));
                    own[j] = if matches!(a, Atom::CosRot(_)) {
                        cs.map(|p| p.1).collect()
                    } else {
                        cs.map(|p| p.0).collect()
                    };
                }
                Atom::Phase(m) => own[j] = rc.iter().map(|&u| phase_of(m, u)).collect(),
                _ => {}
            }
        }
        AtomVals { inp, own, kinds }
    }
    #[inline]
    pub fn get(&self, j: usize) -> &[f64] {
        let len = self.inp.len;
        match self.kinds[j] {
            Atom::CosTh => &self.inp.cos_th[..len],
            Atom::SinTh => &self.inp.sin_th[..len],
            Atom::T => &self.inp.t[..len],
            _ => &self.own[j][..len],
        }
    }
    pub fn by_kind(&self, a: Atom) -> &[f64] {
        let j = self.kinds.iter().position(|k| *k == a).expect("atom");
        self.get(j)
    }
    pub fn inp(&self) -> &BlockIn<'a> {
        self.inp
    }
}
