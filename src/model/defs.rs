//! What a model file defines, as parsed: a user effect (`[[effect]]`) and a custom line
//! family (`[[family]]`). The parser ([`crate::model::spec`]) and the gear-train generator
//! ([`crate::model::train`]) both build them.

use super::effects::Contribution;
use super::ParamSpec;

/// A user effect as written in a model file (`[[effect]]`).
#[derive(Debug, Clone, PartialEq)]
pub struct EffectDef {
    pub name: String,
    /// The one additive formula (`term = "..."`); empty when `terms` is given.
    pub term: String,
    /// Contributions with their targets (`terms = [{ target, orders, formula }]`): the effect
    /// is then a [`DescribedEffect`] (envelopes and phases of the carriers, a gain, a warp).
    pub terms: Vec<Contribution>,
    /// Parameters in declaration order (a name with `{m}` expanded over its `orders`), with
    /// an optional `linear` override (the `term` form only).
    pub params: Vec<(ParamSpec, Option<bool>)>,
    /// The model file it came from (for messages; empty when built in code).
    pub file: String,
}

/// A custom line family as written in a model file.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyDef {
    pub name: String,
    pub freq: String,
    /// Index name → inclusive range.
    pub ranges: Vec<(String, i64, i64)>,
    /// The model file it came from (for messages; empty when built in code).
    pub file: String,
}
