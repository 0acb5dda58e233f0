//! Gear trains: a model file's `[[mesh]]` tables (which gear, with how many teeth, sits on
//! which shaft) turned into the model they imply, written in the formula language on the
//! clocks of `expr` (nothing here evaluates anything).
//!
//! ```toml
//! [[mesh]]
//! gears = [["input", 32], ["idler", 96]]
//! [[mesh]]
//! gears = [["idler", 48], ["output", 80]]
//! ```
//!
//! The first shaft named is the reference: its speed is f_r (the nameplate's or the
//! tachometer's). A mesh of gears with z_a and z_b teeth on shafts a and b runs at
//! z_a f_a = z_b f_b, so every shaft's speed is an exact rational ratio ρ of f_r. The model:
//! - the reference shaft's harmonics (`rotation`) and the first mesh's carriers (`mesh`,
//!   z = the reference gear's teeth) from the catalog, with `mesh_am` (its modulation once per
//!   reference turn);
//! - every other shaft s: its harmonics n ρ_s f_r (`shaft_<s>`), and the first mesh's
//!   carriers amplitude-modulated once per turn of s when s carries one of its gears
//!   (`mod_<s>`, an envelope term);
//! - every further mesh j: its own carriers m q_j f_r (q_j = z ρ of its gears), each
//!   amplitude-modulated once per turn of both its shafts (`mesh<j>`), additive.
//!
//! A line whose frequency (an exact rational multiple of f_r) another part already holds is
//! left out (the spur train's second mesh at 16 f_r has its even orders on the first mesh's
//! carriers; the idler's third harmonic is f_r): two equal columns would make the Jacobian
//! singular.
//!
//! [`Train::term_groups`] says which amplitudes belong to which shaft and mesh (the error
//! budget by shaft and mesh, `report::train_budget`, reads it): the reference shaft's
//! `a_l{n}` and every `a_<s>{n}` are a shaft's harmonics; `a_h{m}` and `a_m<j>h{m}` a mesh's
//! carriers; `am{m}` (the reference shaft), `am_<s>{m}` and `am_m<j><s>{m}` a shaft's
//! modulation of a mesh (its sidebands there).

use std::collections::BTreeSet;

use super::defs::EffectDef;
use super::effects::{Contribution, Target};
use super::ParamSpec;

/// A shaft: its name and its speed as the exact ratio num/den of the reference shaft's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shaft {
    pub name: String,
    pub num: u64,
    pub den: u64,
}

impl Shaft {
    pub fn ratio(&self) -> f64 {
        self.num as f64 / self.den as f64
    }
    /// The ratio as a formula the checker reduces exactly ("1", or "(32/96)").
    fn formula(&self) -> String {
        if self.den == 1 {
            format!("{}", self.num)
        } else {
            format!("({}/{})", self.num, self.den)
        }
    }
}

/// One mesh: two gears, (shaft index, teeth).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mesh {
    pub gears: [(usize, u32); 2],
}

/// A gear train: shafts (the reference first) and meshes, as the model file gives them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Train {
    pub shafts: Vec<Shaft>,
    pub meshes: Vec<Mesh>,
}

/// Most shafts and meshes a train may have (each adds a dozen parameters or more).
pub const MAX_MESHES: usize = 8;

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// A rational multiple of f_r, reduced (a line's frequency).
type Q = (u64, u64);

fn q(num: u64, den: u64) -> Q {
    let g = gcd(num, den).max(1);
    (num / g, den / g)
}

/// One `[shaft, teeth]` pair of a mesh: the shaft's index in `names` (added when new) and
/// the teeth; `at` names the mesh in a message.
fn parse_gear(
    gear: &toml::Value,
    at: &dyn Fn(&str) -> String,
    names: &mut Vec<String>,
) -> Result<(usize, u32), String> {
    let bad = || at("'gears' must be two [shaft, teeth] pairs, e.g. [\"input\", 32]");
    let gear = gear.as_array().filter(|a| a.len() == 2).ok_or_else(bad)?;
    let name = gear[0].as_str().ok_or_else(bad)?;
    let teeth = gear[1].as_integer().ok_or_else(bad)?;
    if !(1..=10_000).contains(&teeth) {
        return Err(at(&format!(
            "gear on '{name}': teeth {teeth} outside 1..10000"
        )));
    }
    let valid = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        && name.len() <= 32
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !valid {
        return Err(at(&format!(
            "shaft name '{name}' must be letters, digits and '_' (≤ 32), starting with a letter"
        )));
    }
    let s = match names.iter().position(|n| n == name) {
        Some(s) => s,
        None => {
            names.push(name.to_string());
            names.len() - 1
        }
    };
    Ok((s, teeth as u32))
}

impl Train {
    /// Parse the `mesh` array of a model file.
    pub fn parse(v: &toml::Value) -> Result<Train, String> {
        let arr = v
            .as_array()
            .ok_or("'mesh' must be an array of tables ([[mesh]])")?;
        if arr.is_empty() || arr.len() > MAX_MESHES {
            return Err(format!(
                "a train has 1 to {MAX_MESHES} [[mesh]] tables, got {}",
                arr.len()
            ));
        }
        let mut names: Vec<String> = Vec::new();
        let mut raw: Vec<[(usize, u32); 2]> = Vec::new();
        for (i, m) in arr.iter().enumerate() {
            let at = |what: &str| format!("mesh #{}: {what}", i + 1);
            let t = m.as_table().ok_or_else(|| at("not a table"))?;
            if let Some(k) = t.keys().find(|k| *k != "gears") {
                return Err(at(&format!("unknown key '{k}' (expected 'gears')")));
            }
            let g = t
                .get("gears")
                .and_then(|g| g.as_array())
                .filter(|g| g.len() == 2)
                .ok_or_else(|| at("'gears' must be two [shaft, teeth] pairs"))?;
            let mut pair = [(0usize, 0u32); 2];
            for (j, gear) in g.iter().enumerate() {
                pair[j] = parse_gear(gear, &at, &mut names)?;
            }
            if pair[0].0 == pair[1].0 {
                return Err(at("both gears on one shaft"));
            }
            raw.push(pair);
        }
        // ratios by propagation from the reference: z_a ρ_a = z_b ρ_b
        let mut ratio: Vec<Option<Q>> = vec![None; names.len()];
        ratio[0] = Some((1, 1));
        for _ in 0..names.len() {
            for p in &raw {
                let [(a, za), (b, zb)] = *p;
                for (x, zx, y, zy) in [(a, za, b, zb), (b, zb, a, za)] {
                    if let (Some((n, d)), None) = (ratio[x], ratio[y]) {
                        ratio[y] = Some(q(n * zx as u64, d * zy as u64));
                    }
                }
            }
        }
        for (i, p) in raw.iter().enumerate() {
            let [(a, za), (b, zb)] = *p;
            match (ratio[a], ratio[b]) {
                (Some((na, da)), Some((nb, db))) => {
                    if q(na * za as u64, da) != q(nb * zb as u64, db) {
                        return Err(format!(
                            "mesh #{}: the train is inconsistent (shaft '{}' would turn at two speeds)",
                            i + 1,
                            names[b]
                        ));
                    }
                }
                _ => {
                    return Err(format!(
                        "mesh #{}: not connected to the first shaft '{}' through meshes",
                        i + 1,
                        names[0]
                    ))
                }
            }
        }
        let shafts = names
            .into_iter()
            .zip(ratio)
            .map(|(name, r)| {
                let (num, den) = r.expect("every shaft reached (checked above)");
                Shaft { name, num, den }
            })
            .collect();
        Ok(Train {
            shafts,
            meshes: raw.into_iter().map(|gears| Mesh { gears }).collect(),
        })
    }

    /// Teeth of the reference shaft's gear in the first mesh: the catalog mesh's z.
    pub fn teeth(&self) -> u32 {
        let [(a, za), (_, zb)] = self.meshes[0].gears;
        if a == 0 {
            za
        } else {
            zb
        }
    }

    /// Order (multiple of f_r) of mesh j's fundamental, exact.
    pub fn mesh_order(&self, j: usize) -> Q {
        let (s, z) = self.meshes[j].gears[0];
        let sh = &self.shafts[s];
        q(sh.num * z as u64, sh.den)
    }

    /// The catalog effects and the generated user effects of this train, `nl` shaft
    /// harmonics and `m` mesh orders each (the model's NL and M).
    pub fn parts(&self, nl: usize, m: usize) -> (Vec<String>, Vec<EffectDef>) {
        let catalog = vec!["rotation".to_string(), "mesh".into(), "mesh_am".into()];
        let mut taken: BTreeSet<Q> = BTreeSet::new();
        // what the catalog holds: n f_r, m z f_r and m z f_r ± f_r
        let z = self.teeth() as u64;
        for n in 1..=nl as u64 {
            taken.insert((n, 1));
        }
        for k in 1..=m as u64 {
            taken.insert((k * z, 1));
            taken.insert((k * z + 1, 1));
            taken.insert((k * z - 1, 1));
        }
        let mut out = Vec::new();
        for s in self.shafts.iter().skip(1) {
            let orders: Vec<usize> = (1..=nl)
                .filter(|&n| taken.insert(q(n as u64 * s.num, s.den)))
                .collect();
            out.extend(shaft_lines(s, &orders));
        }
        // the first mesh's carriers modulated by its other shaft
        let [(a, _), (b, _)] = self.meshes[0].gears;
        let other = &self.shafts[if a == 0 { b } else { a }];
        out.push(carrier_modulation(other, m));
        for k in 1..=m as u64 {
            for sign in [1i64, -1] {
                let (n, d) = (k * z * other.den, other.den);
                let v = (n as i64 + sign * other.num as i64) as u64;
                taken.insert(q(v, d));
            }
        }
        for j in 1..self.meshes.len() {
            let (qn, qd) = self.mesh_order(j);
            let orders: Vec<usize> = (1..=m)
                .filter(|&k| taken.insert(q(k as u64 * qn, qd)))
                .collect();
            if orders.is_empty() {
                continue;
            }
            let sh: Vec<&Shaft> = self.meshes[j]
                .gears
                .iter()
                .map(|&(s, _)| &self.shafts[s])
                .collect();
            out.push(mesh_lines(j + 1, (qn, qd), &sh, &orders));
        }
        (catalog, out)
    }
}

/// What a group of the train's amplitudes makes: one shaft's harmonics, one mesh's
/// carriers, or one shaft's once-per-turn modulation of one mesh's carriers (its sidebands
/// there). Indices into [`Train::shafts`] and [`Train::meshes`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TermOwner {
    Harmonics { shaft: usize },
    Carriers { mesh: usize },
    Modulation { shaft: usize, mesh: usize },
}

/// A group of linear amplitudes (public names): the model's part that belongs to `owner`
/// is what goes when they are zero (each enters Eq. 12 linearly and additively).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TermGroup {
    pub owner: TermOwner,
    pub params: Vec<String>,
}

// The amplitude names of the generated effects, one place for the generators and the groups.
fn shaft_amp(s: &str, o: usize) -> String {
    format!("a_{s}{o}")
}
fn shaft_mod_amp(s: &str, o: usize) -> String {
    format!("am_{s}{o}")
}
fn carrier_amp(j: usize, o: usize) -> String {
    format!("a_m{j}h{o}")
}
fn carrier_mod_amp(j: usize, s: &str, o: usize) -> String {
    format!("am_m{j}{s}{o}")
}

impl Train {
    /// The amplitudes of the model [`Train::parts`]`(nl, m)` generates, grouped by shaft and
    /// mesh; the catalog's `a_l{n}` (n ≤ nl), `a_h{m}` and `am{m}` (m ≤ m_total: `mesh_high`
    /// extends the first mesh) are listed for every order, the caller keeps those its model has.
    pub fn term_groups(&self, nl: usize, m: usize, m_total: usize) -> Vec<TermGroup> {
        let mut g = vec![
            TermGroup {
                owner: TermOwner::Harmonics { shaft: 0 },
                params: (1..=nl).map(|n| format!("a_l{n}")).collect(),
            },
            TermGroup {
                owner: TermOwner::Carriers { mesh: 0 },
                params: (1..=m_total).map(|k| format!("a_h{k}")).collect(),
            },
            TermGroup {
                owner: TermOwner::Modulation { shaft: 0, mesh: 0 },
                params: (1..=m_total).map(|k| format!("am{k}")).collect(),
            },
        ];
        let shaft = |name: &str| self.shafts.iter().position(|s| s.name == name);
        let orders = |e: &EffectDef| -> Vec<usize> {
            e.terms
                .iter()
                .filter_map(|c| c.orders.map(|o| o.0))
                .collect()
        };
        let (_, defs) = self.parts(nl, m);
        for e in &defs {
            if let Some(s) = e.name.strip_prefix("shaft_").and_then(shaft) {
                let n = &self.shafts[s].name;
                g.push(TermGroup {
                    owner: TermOwner::Harmonics { shaft: s },
                    params: orders(e).into_iter().map(|o| shaft_amp(n, o)).collect(),
                });
            } else if let Some(s) = e.name.strip_prefix("mod_").and_then(shaft) {
                let n = &self.shafts[s].name;
                g.push(TermGroup {
                    owner: TermOwner::Modulation { shaft: s, mesh: 0 },
                    params: orders(e).into_iter().map(|o| shaft_mod_amp(n, o)).collect(),
                });
            } else if let Some(j) = e
                .name
                .strip_prefix("mesh")
                .and_then(|j| j.parse::<usize>().ok())
            {
                let os = orders(e);
                g.push(TermGroup {
                    owner: TermOwner::Carriers { mesh: j - 1 },
                    params: os.iter().map(|&o| carrier_amp(j, o)).collect(),
                });
                for (s, _) in self.meshes[j - 1].gears {
                    let n = &self.shafts[s].name;
                    g.push(TermGroup {
                        owner: TermOwner::Modulation {
                            shaft: s,
                            mesh: j - 1,
                        },
                        params: os.iter().map(|&o| carrier_mod_amp(j, n, o)).collect(),
                    });
                }
            }
        }
        g
    }
}

fn param(name: String, unit: &'static str, lo: f64, hi: f64) -> (ParamSpec, Option<bool>) {
    if unit == "rad" {
        return (ParamSpec::angle(&name), None);
    }
    (ParamSpec::new(&name, unit, lo, hi, 0.0), None)
}

fn terms(target: Target, orders: &[usize], formula: impl Fn(usize) -> String) -> Vec<Contribution> {
    orders
        .iter()
        .map(|&o| Contribution {
            target,
            orders: Some((o, o)),
            formula: formula(o),
        })
        .collect()
}

const AMP: f64 = 1e12;

/// Harmonics n ρ_s f_r of shaft s (the orders not already held).
fn shaft_lines(s: &Shaft, orders: &[usize]) -> Option<EffectDef> {
    if orders.is_empty() {
        return None;
    }
    let n = &s.name;
    let mut params = Vec::new();
    for &o in orders {
        params.push(param(shaft_amp(n, o), "Pa", -AMP, AMP));
        params.push(param(format!("psi_{n}{o}"), "rad", -1e3, 1e3));
    }
    Some(EffectDef {
        name: format!("shaft_{n}"),
        term: String::new(),
        terms: terms(Target::Additive, orders, |o| {
            format!(
                "{} * cos({o} * order({r}) + psi_{n}{o})",
                shaft_amp(n, o),
                r = s.formula()
            )
        }),
        params,
        file: String::new(),
    })
}

/// The first mesh's carriers' envelopes modulated once per turn of shaft s.
fn carrier_modulation(s: &Shaft, m: usize) -> EffectDef {
    let n = &s.name;
    let orders: Vec<usize> = (1..=m).collect();
    let mut params: Vec<_> = orders
        .iter()
        .map(|o| param(shaft_mod_amp(n, *o), "Pa", -AMP, AMP))
        .collect();
    params.push(param(format!("chi_{n}"), "rad", -1e3, 1e3));
    EffectDef {
        name: format!("mod_{n}"),
        term: String::new(),
        terms: terms(Target::Envelope, &orders, |o| {
            format!(
                "{} * cos(order({r}) + chi_{n})",
                shaft_mod_amp(n, o),
                r = s.formula()
            )
        }),
        params,
        file: String::new(),
    }
}

/// Mesh j's own carriers m q f_r, each amplitude-modulated once per turn of its shafts.
fn mesh_lines(j: usize, (qn, qd): Q, shafts: &[&Shaft], orders: &[usize]) -> EffectDef {
    let qf = if qd == 1 {
        format!("{qn}")
    } else {
        format!("({qn}/{qd})")
    };
    let mut params = Vec::new();
    for &o in orders {
        params.push(param(carrier_amp(j, o), "Pa", -AMP, AMP));
        params.push(param(format!("zeta_m{j}h{o}"), "rad", -1e3, 1e3));
        for s in shafts {
            params.push(param(carrier_mod_amp(j, &s.name, o), "Pa", -AMP, AMP));
        }
    }
    for s in shafts {
        params.push(param(format!("chi_m{j}{}", s.name), "rad", -1e3, 1e3));
    }
    EffectDef {
        name: format!("mesh{j}"),
        term: String::new(),
        terms: terms(Target::Additive, orders, |o| {
            let env: Vec<String> = shafts
                .iter()
                .map(|s| {
                    format!(
                        "{} * cos(order({r}) + chi_m{j}{n})",
                        carrier_mod_amp(j, &s.name, o),
                        n = s.name,
                        r = s.formula()
                    )
                })
                .collect();
            format!(
                "({} + {}) * cos({o} * order({qf}) + zeta_m{j}h{o})",
                carrier_amp(j, o),
                env.join(" + ")
            )
        }),
        params,
        file: String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn train(text: &str) -> Result<Train, String> {
        let v: toml::Value = toml::from_str(text).unwrap();
        Train::parse(v.get("mesh").unwrap())
    }

    #[test]
    fn spur_train_ratios_and_lines() {
        let t = train(
            r#"
[[mesh]]
gears = [["input", 32], ["idler", 96]]
[[mesh]]
gears = [["idler", 48], ["output", 80]]
"#,
        )
        .unwrap();
        let r: Vec<(u64, u64)> = t.shafts.iter().map(|s| (s.num, s.den)).collect();
        assert_eq!(r, vec![(1, 1), (1, 3), (1, 5)]);
        assert_eq!(t.teeth(), 32);
        assert_eq!(t.mesh_order(1), (16, 1));
        let (cat, user) = t.parts(6, 6);
        assert_eq!(cat, ["rotation", "mesh", "mesh_am"]);
        let names: Vec<&str> = user.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["shaft_idler", "shaft_output", "mod_idler", "mesh2"]);
        // the idler's 3rd and 6th harmonics are f_r and 2 f_r; the output's 5th is f_r
        let orders =
            |e: &EffectDef| -> Vec<usize> { e.terms.iter().map(|c| c.orders.unwrap().0).collect() };
        assert_eq!(orders(&user[0]), [1, 2, 4, 5]);
        assert_eq!(orders(&user[1]), [1, 2, 3, 4, 6]);
        // mesh 2's even orders are mesh 1's carriers
        assert_eq!(orders(&user[3]), [1, 3, 5]);
        // every generated amplitude is in exactly one group; no phase is
        let groups = t.term_groups(6, 6, 10);
        let mut grouped: Vec<&String> = groups.iter().flat_map(|g| &g.params).collect();
        grouped.sort();
        let n = grouped.len();
        grouped.dedup();
        assert_eq!(grouped.len(), n, "an amplitude in two groups");
        for e in &user {
            for (p, _) in &e.params {
                let amp = p.unit == "Pa";
                assert_eq!(grouped.contains(&&p.name), amp, "{}", p.name);
            }
        }
        let owner = |p: &str| {
            groups
                .iter()
                .find(|g| g.params.iter().any(|q| q == p))
                .unwrap()
                .owner
        };
        assert_eq!(owner("a_idler2"), TermOwner::Harmonics { shaft: 1 });
        assert_eq!(
            owner("am_idler3"),
            TermOwner::Modulation { shaft: 1, mesh: 0 }
        );
        assert_eq!(owner("a_m2h3"), TermOwner::Carriers { mesh: 1 });
        assert_eq!(
            owner("am_m2output5"),
            TermOwner::Modulation { shaft: 2, mesh: 1 }
        );
        assert_eq!(
            owner("am_m2idler1"),
            TermOwner::Modulation { shaft: 1, mesh: 1 }
        );
        assert_eq!(owner("am4"), TermOwner::Modulation { shaft: 0, mesh: 0 });
    }

    #[test]
    fn bad_trains_are_refused() {
        for (text, want) in [
            ("[[mesh]]\ngears = [[\"a\", 10], [\"a\", 20]]", "both gears on one shaft"),
            (
                "[[mesh]]\ngears = [[\"a\", 10], [\"b\", 20]]\n[[mesh]]\ngears = [[\"c\", 10], [\"d\", 20]]",
                "not connected",
            ),
            (
                "[[mesh]]\ngears = [[\"a\", 10], [\"b\", 20]]\n[[mesh]]\ngears = [[\"b\", 10], [\"c\", 20]]\n[[mesh]]\ngears = [[\"a\", 10], [\"c\", 30]]",
                "inconsistent",
            ),
            ("[[mesh]]\ngears = [[\"a\", 0], [\"b\", 20]]", "outside 1..10000"),
            ("[[mesh]]\ngears = [[\"a\", 10]]", "two [shaft, teeth] pairs"),
            ("[[mesh]]\ngears = [[\"a\", 10], [\"b\", 20]]\nratio = 3", "unknown key"),
        ] {
            let e = train(text).unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
    }
}
