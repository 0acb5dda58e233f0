//! Relaxed terms derived from a formula: an additive contribution that is a sum of
//! sample-free coefficients times cos/sin of phases (mains hum `g1 * cos(clock(f_h))`, a
//! second pump's lines `c7 * cos(7 * clock(f_o) + u7)`, a belt's line `a * cos(order(r))`)
//! lies in the span of one (cos, sin) pair per phase, whatever its amplitudes and offsets;
//! such a formula modulating a carrier (its envelope or phase) gives, to first order, one
//! pair per sideband m z ± each line.
//! A phase whose frequency a parameter moves (a fitted ratio r in `order(r)`, a fitted
//! frequency f in `clock(f)`) becomes a [`Term::Clock`]; a constant non-integer order a
//! [`Term::Order`]. Integer orders of the shaft are left to the effects that own those
//! lines (a second column on the same line would make the Gram singular).

use std::f64::consts::TAU;

use super::layout::{ClockLine, Term};
use crate::model::expr::eval::eval_uniform;
use crate::model::expr::{split_phase, Expr, P, S};
use crate::model::ParamSpec;

/// The relaxed terms of the additive formula `e` (local parameters `specs`, model indices
/// `idx`, `usize::MAX` for one the model lacks); None where its shape is not a sum of
/// coefficients times cos/sin of phases whose frequencies are affine in at most one
/// parameter each (then it adds no terms).
pub fn additive_terms(e: &Expr, specs: &[ParamSpec], idx: &[usize]) -> Option<Vec<Term>> {
    let mut out: Vec<Term> = Vec::new();
    for l in lines_of(e, specs, idx)? {
        push_term(&mut out, l);
    }
    Some(out)
}

/// The relaxed terms of a modulation of carrier `m` (a formula added to its envelope E_m or
/// its phase Φ_m, a belt's `beta * sin(order(r) + chi)`): to first order in it the carrier
/// gains sidebands at m z ± each of the formula's lines, one pair each (the relaxation of
/// `mesh_am` and `mesh_fm`, for any modulating clock).
pub fn carrier_terms(
    e: &Expr,
    m: usize,
    teeth: f64,
    specs: &[ParamSpec],
    idx: &[usize],
) -> Option<Vec<Term>> {
    let carrier = m as f64 * teeth;
    let mut out: Vec<Term> = Vec::new();
    for l in lines_of(e, specs, idx)? {
        for sign in [1.0, -1.0] {
            let flip = |v: Option<(usize, f64)>| v.map(|(i, k)| (i, sign * k));
            push_term(
                &mut out,
                ClockLine {
                    order: carrier + sign * l.order,
                    ratio: flip(l.ratio),
                    hz: sign * l.hz,
                    rate: flip(l.rate),
                    reach: [carrier + l.reach[0], l.reach[1]],
                },
            );
        }
    }
    Some(out)
}

/// The line `l` as a term: a clock pair, a fractional order's pair, or nothing for an
/// integer order of the shaft (the catalog's line; a second column there would make the
/// Gram singular); each term once.
fn push_term(out: &mut Vec<Term>, l: ClockLine) {
    let term = if l.ratio.is_none() && l.rate.is_none() && l.hz == 0.0 {
        if l.order.fract() == 0.0 {
            return;
        }
        Term::Order { c: l.order.abs() }
    } else {
        Term::Clock(l)
    };
    if !out.contains(&term) {
        out.push(term);
    }
}

/// The lines of a formula that is a sum of coefficients times cos/sin of phases: per phase
/// its cycles as a [`ClockLine`] (model indices), None for another shape.
fn lines_of(e: &Expr, specs: &[ParamSpec], idx: &[usize]) -> Option<Vec<ClockLine>> {
    let mut phases = Vec::new();
    if !sum_of_lines(&e.body, &mut phases) {
        return None;
    }
    let n = e.params.len();
    let mut out = Vec::new();
    for p in phases {
        let split = split_phase(&p.off)?;
        if split.c2.is_some() || split.rest.as_ref().is_some_and(|r| r.depends_on_sample()) {
            return None;
        }
        let (q0, q1) = match &split.ratio {
            Some(r) => affine(r, n)?,
            None => (0.0, None),
        };
        let (w0, w1) = match &split.c1 {
            Some(c) => affine(c, n)?,
            None => (0.0, None),
        };
        let order = p.mult as f64 + q0;
        let hz = w0 / TAU;
        let w1 = w1.map(|(i, k)| (i, k / TAU));
        let global = |v: Option<(usize, f64)>| -> Option<Option<(usize, f64)>> {
            match v {
                Some((i, k)) => {
                    let g = *idx.get(i)?;
                    (g != usize::MAX).then_some(Some((g, k)))
                }
                None => Some(None),
            }
        };
        // over the parameter's range (local index i)
        let top = |v: Option<(usize, f64)>, base: f64| {
            base.abs() + v.map_or(0.0, |(i, k)| k.abs() * specs.get(i).map_or(0.0, reach_of))
        };
        out.push(ClockLine {
            order,
            ratio: global(q1)?,
            hz,
            rate: global(w1)?,
            reach: [top(q1, order), top(w1, hz)],
        });
    }
    Some(out)
}

/// Whether `s` is a sum of sample-free coefficients times cos/sin of phases (collected into
/// `out`), plus sample-free constants.
fn sum_of_lines(s: &S, out: &mut Vec<P>) -> bool {
    if !s.depends_on_sample() {
        return true; // a constant: the basis' own column
    }
    match s {
        S::Add(a, b) | S::Sub(a, b) => sum_of_lines(a, out) && sum_of_lines(b, out),
        S::Neg(a) => sum_of_lines(a, out),
        S::Mul(a, b) if !a.depends_on_sample() => sum_of_lines(b, out),
        S::Mul(a, b) if !b.depends_on_sample() => sum_of_lines(a, out),
        S::Div(a, b) if !b.depends_on_sample() => sum_of_lines(a, out),
        S::Cos(p) | S::Sin(p) => {
            out.push((**p).clone());
            true
        }
        _ => false,
    }
}

/// `s` (sample-free) as a + b·p for at most one local parameter p of `n`: (a, Some((p, b))),
/// or (a, None) for a constant; None otherwise.
fn affine(s: &S, n: usize) -> Option<(f64, Option<(usize, f64)>)> {
    if s.depends_on_sample() {
        return None;
    }
    let used: Vec<usize> = (0..n).filter(|&p| s.reads_param(p)).collect();
    let mut x = vec![0.0; n];
    match used[..] {
        [] => Some((eval_uniform(s, &x), None)),
        [p] => {
            let mut set = vec![false; n];
            set[p] = true;
            if s.degree(&set) != 1 {
                return None;
            }
            let a = eval_uniform(s, &x);
            x[p] = 1.0;
            let b = eval_uniform(s, &x) - a;
            (a.is_finite() && b.is_finite()).then_some((a, Some((p, b))))
        }
        _ => None,
    }
}

/// How far a clock parameter reaches: its bound's magnitude where that is within twice its
/// default, else a quarter past its default (the clock stage searches within ±25 % of its
/// start at most; a model file's unstated bounds are ±1e12).
fn reach_of(s: &ParamSpec) -> f64 {
    let (b, d) = (s.lower.abs().max(s.upper.abs()), s.default.abs());
    if d > 0.0 {
        if b <= 2.0 * d {
            b
        } else {
            1.25 * d
        }
    } else if b < 1e9 {
        b
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terms(src: &str, names: &[&str]) -> Option<Vec<Term>> {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let specs: Vec<ParamSpec> = names
            .iter()
            // a model file's unstated bounds
            .map(|n| ParamSpec::new(n, "", -1e12, 1e12, 50.0))
            .collect();
        let e = Expr::new(src, &names, 12).unwrap();
        let idx: Vec<usize> = (10..10 + e.params.len()).collect();
        additive_terms(&e, &specs, &idx)
    }

    /// Hum's two harmonics: two pairs at 1 and 2 times f_h (model index 10 + 0), none at the
    /// shaft; a fitted ratio's line; a constant fractional order; an integer order skipped;
    /// a product of two lines (not a sum of lines) refused.
    #[test]
    fn derives_the_lines_of_clocks_and_ratios() {
        let t = terms(
            "g1 * cos(clock(f_h)) + g2 * sin(2 * clock(f_h) + s2)",
            &["f_h", "g1", "g2", "s2"],
        )
        .unwrap();
        let rates: Vec<_> = t
            .iter()
            .map(|t| match t {
                Term::Clock(c) => (c.order, c.ratio, c.hz, c.rate),
                _ => panic!("{t:?}"),
            })
            .collect();
        assert_eq!(rates.len(), 2);
        assert_eq!(rates[0].0, 0.0);
        assert!(rates[0].1.is_none() && rates[0].2 == 0.0);
        let (i, k) = rates[0].3.unwrap();
        assert_eq!(i, 10);
        assert!((k - 1.0).abs() < 1e-12, "{k}");
        assert!((rates[1].3.unwrap().1 - 2.0).abs() < 1e-12);
        // its reach over the range: a quarter past the default, not the unstated bound
        // (which put every clock line above Nyquist, so the basis dropped it)
        match &t[1] {
            Term::Clock(c) => assert!((c.reach[1] - 2.0 * 62.5).abs() < 1e-9, "{:?}", c.reach),
            _ => unreachable!(),
        }
        // a belt's line at the mesh order minus a fitted ratio
        let t = terms("a * cos(mesh_phase(1) - order(r) + c)", &["a", "r", "c"]).unwrap();
        match &t[..] {
            [Term::Clock(c)] => {
                assert_eq!(c.order, 12.0);
                assert_eq!(c.ratio, Some((11, -1.0)));
                assert!(c.rate.is_none() && c.hz == 0.0);
            }
            _ => panic!("{t:?}"),
        }
        assert_eq!(
            terms("a * cos(order(2.5)) + b * cos(order(3))", &["a", "b"]).unwrap(),
            vec![Term::Order { c: 2.5 }]
        );
        assert!(terms("a * cos(order(r)) * cos(clock(f))", &["a", "r", "f"]).is_none());
    }

    /// A belt's phase modulation of carrier 2 (z = 12): sidebands at 24 ± r, one pair each,
    /// reaching 24 + 1.25 r_default (the stated bound 1 is past twice the default).
    #[test]
    fn a_modulation_gives_its_first_sidebands() {
        let names: Vec<String> = ["beta", "r", "chi"].iter().map(|s| s.to_string()).collect();
        let specs: Vec<ParamSpec> = names
            .iter()
            .map(|n| ParamSpec::new(n, "", 0.0, 1.0, 0.4))
            .collect();
        let e = Expr::new("beta * sin(order(r) + chi)", &names, 12).unwrap();
        let t = carrier_terms(&e, 2, 12.0, &specs, &[20, 21, 22]).unwrap();
        let got: Vec<_> = t
            .iter()
            .map(|t| match t {
                Term::Clock(c) => (c.order, c.ratio, c.reach[0]),
                _ => panic!("{t:?}"),
            })
            .collect();
        assert_eq!(
            got,
            vec![
                (24.0, Some((21, 1.0)), 24.5),
                (24.0, Some((21, -1.0)), 24.5)
            ]
        );
    }
}
