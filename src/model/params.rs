//! Parameters: names (MODEL.md spelling), units, bounds, defaults, and the internal
//! transform (k_m is fitted as s = √K_m because dJ/dK_m is infinite at K_m = 0).

use std::collections::BTreeMap;

/// How the internal (fitted) value maps to the public one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transform {
    Identity,
    /// public = internal² (k_m = s², MODEL.md §2 identifiability).
    Square,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub unit: &'static str,
    /// Bounds and default of the internal value.
    pub lower: f64,
    pub upper: f64,
    pub default: f64,
    pub transform: Transform,
    pub fixed: bool,
    /// Angles that are wrapped to (−π, π] in the canonical form.
    pub wrap: bool,
}

impl ParamSpec {
    pub fn new(name: &str, unit: &'static str, lower: f64, upper: f64, default: f64) -> Self {
        ParamSpec {
            name: name.to_string(),
            unit,
            lower,
            upper,
            default,
            transform: Transform::Identity,
            fixed: false,
            wrap: unit == "rad",
        }
    }
    pub fn angle(name: &str) -> Self {
        let mut p = ParamSpec::new(name, "rad", -1e3, 1e3, 0.0);
        p.wrap = true;
        p
    }
    pub fn squared(mut self) -> Self {
        self.transform = Transform::Square;
        self
    }
    pub fn to_public(&self, internal: f64) -> f64 {
        match self.transform {
            Transform::Identity => internal,
            Transform::Square => internal * internal,
        }
    }
    pub fn to_internal(&self, public: f64) -> f64 {
        match self.transform {
            Transform::Identity => public,
            Transform::Square => public.max(0.0).sqrt(),
        }
    }
    /// Standard error of the public value from that of the internal one (delta method).
    pub fn stderr_public(&self, internal: f64, se: f64) -> f64 {
        match self.transform {
            Transform::Identity => se,
            Transform::Square => 2.0 * internal.abs() * se,
        }
    }
}

/// The parameter table of a model; names are unique, shared parameters declared once.
#[derive(Debug, Clone, Default)]
pub struct ParamTable {
    pub specs: Vec<ParamSpec>,
    index: BTreeMap<String, usize>,
}

impl ParamTable {
    /// Declare a parameter; a name already present is shared (first declaration wins).
    pub fn declare(&mut self, p: ParamSpec) -> usize {
        if let Some(&i) = self.index.get(&p.name) {
            return i;
        }
        self.index.insert(p.name.clone(), self.specs.len());
        self.specs.push(p);
        self.specs.len() - 1
    }
    pub fn index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }
    /// Index of a parameter an effect declared itself (panics only on a programming error).
    pub fn idx(&self, name: &str) -> usize {
        self.index(name)
            .unwrap_or_else(|| panic!("parameter '{name}' not declared"))
    }
    pub fn len(&self) -> usize {
        self.specs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.specs.is_empty()
    }
    pub fn names(&self) -> Vec<String> {
        self.specs.iter().map(|p| p.name.clone()).collect()
    }
    /// Public values by name.
    pub fn to_public_map(&self, x: &[f64]) -> BTreeMap<String, f64> {
        self.specs
            .iter()
            .zip(x)
            .map(|(p, &v)| (p.name.clone(), p.to_public(v)))
            .collect()
    }
    /// Set internal values from public ones by name; unknown names are returned.
    pub fn set_from_public(&self, x: &mut [f64], values: &BTreeMap<String, f64>) -> Vec<String> {
        let mut unknown = Vec::new();
        for (k, v) in values {
            match self.index(k) {
                Some(i) => x[i] = self.specs[i].to_internal(*v),
                None => unknown.push(k.clone()),
            }
        }
        unknown
    }
    pub fn lower(&self) -> Vec<f64> {
        self.specs.iter().map(|p| p.lower).collect()
    }
    pub fn upper(&self) -> Vec<f64> {
        self.specs.iter().map(|p| p.upper).collect()
    }
    pub fn fixed(&self) -> Vec<bool> {
        self.specs.iter().map(|p| p.fixed).collect()
    }
    pub fn n_free(&self) -> usize {
        self.specs.iter().filter(|p| !p.fixed).count()
    }
}
