//! The spectral lines a formula's term falls on: its orders of f_r (a centre line, or a comb
//! where an exponential of a periodic function spreads it), and the signature families
//! ((m, k) ranges) they make; shared by [`super::FormulaEffect`] and
//! [`super::Description::signature`].

use std::collections::BTreeSet;

use super::{ModelConfig, SignatureFamily};
use crate::model::expr::{P, S};

/// Half width (in f_r) of the comb a pulse-shaped envelope spreads around its centre line.
pub(super) const COMB_HALF_WIDTH: i32 = 12;

/// Orders (multiples of f_r) a term's lines fall on: (centre, comb) — comb: the centre
/// line spread into a comb (an exponential of a periodic function, e.g. a pulse).
pub(super) fn orders(s: &S) -> BTreeSet<(i64, bool)> {
    let zero = || BTreeSet::from([(0, false)]);
    let of_p = |p: &P| -> BTreeSet<(i64, bool)> {
        let mut o = BTreeSet::new();
        for (c, comb) in orders(&p.off) {
            o.insert((p.mult + c, comb));
            o.insert((-p.mult - c, comb));
        }
        o
    };
    let sumset = |a: &BTreeSet<(i64, bool)>, b: &BTreeSet<(i64, bool)>| {
        let mut o = BTreeSet::new();
        for &(x, cx) in a {
            for &(y, cy) in b {
                o.insert((x + y, cx || cy));
            }
        }
        o
    };
    match s {
        // a clock's lines are off the shaft's orders: callers check `has_clock` first
        S::Num(_) | S::Param(_) | S::T | S::PulseMean(_) | S::Ratio(_) => zero(),
        S::Neg(a) | S::Div(a, _) | S::Sqrt(a) => orders(a),
        S::Add(a, b) | S::Sub(a, b) => orders(a).union(&orders(b)).cloned().collect(),
        S::Mul(a, b) => sumset(&orders(a), &orders(b)),
        S::Powi(a, n) => {
            let base = orders(a);
            let mut o = zero();
            for _ in 0..n.unsigned_abs().min(4) {
                o = sumset(&o, &base);
            }
            o
        }
        S::Exp(a) => {
            let o = orders(a);
            if o.iter().all(|&(c, comb)| c == 0 && !comb) {
                zero()
            } else {
                BTreeSet::from([(0, true)])
            }
        }
        S::Cos(p) | S::Sin(p) => of_p(p),
    }
}

/// The signature families of a term: its orders as (m, k) lines of the shaft.
pub(super) fn signature_of(s: &S, cfg: &ModelConfig) -> Vec<SignatureFamily> {
    let z = cfg.teeth as i64;
    let mut out = Vec::new();
    if s.has_clock() {
        // lines at a clock's frequency are no (m, k) family of the shaft
        return out;
    }
    for (q, comb) in orders(s) {
        if q < 0 || (q == 0 && !comb) {
            continue; // a negative order is its opposite line; order 0 is the mean
        }
        let m = (q + z / 2) / z;
        let k = (q - m * z) as i32;
        let (lo, hi) = if comb {
            (k - COMB_HALF_WIDTH, k + COMB_HALF_WIDTH)
        } else {
            (k, k)
        };
        let note = if comb {
            format!("comb around {q} f_r (m = {m})")
        } else {
            format!("line at {q} f_r")
        };
        out.push(SignatureFamily::lines(
            (m as i32, m as i32),
            (lo, hi),
            &note,
        ));
    }
    out
}
