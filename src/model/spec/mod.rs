//! Model specs (INTERFACE.md `--model SPEC`): a comma list of effect names
//! (`rotation,mesh,mesh_am`), a path to a model file (TOML) that lists effects and may define
//! custom line families, or a mix (`pump.toml,mesh_am`: the file's model plus effects, which
//! is what `--add` produces for a model file).
//!
//! Model file:
//! ```toml
//! effects = ["rotation", "mesh"]
//! [[family]]
//! name = "mesh2"
//! freq = "m*16*f_r + k*f_r/3"   # linear in f_r, f_z; integer indices with ranges below
//! m = [1, 3]
//! k = [-2, 2]
//! ```
//! ```toml
//! [[effect]]                    # a user effect: one additive term as a formula
//! name = "burst2"
//! term = "a_b * pulse(theta_rot - theta_0, kappa_b) * cos(mesh_phase(2) + psi_b)"
//! params = [
//!   { name = "a_b", unit = "Pa", lower = -1e9, upper = 1e9, default = 0.0 },
//!   { name = "theta_0", unit = "rad", default = 0.0 },
//!   { name = "kappa_b", unit = "1", lower = 1.0, upper = 400.0, default = 20.0 },
//!   { name = "psi_b", unit = "rad", default = 0.0, linear = false },
//! ]
//! ```
//! ```toml
//! [[effect]]                    # a user effect on the carriers: contributions with targets
//! name = "twice_mod"
//! terms = [
//!   { target = "envelope", orders = [1, 2], formula = "e{m} * cos(2*theta_rot + chi)" },
//!   { target = "phase", orders = [1, 2], formula = "b{m} * sin(2*theta_rot + chi)" },
//! ]
//! params = [
//!   { name = "e{m}", orders = [1, 2], unit = "Pa" },
//!   { name = "b{m}", orders = [1, 2], unit = "rad", lower = -1.0, upper = 1.0 },
//!   { name = "chi", unit = "rad" },
//! ]
//! ```
//! An `[[effect]]` with `term` is a [`FormulaEffect`] (formula language:
//! [`crate::model::expr`]); `linear` (optional) overrides the detection of linear
//! parameters, and may only remove. With `terms` it is a [`DescribedEffect`] (targets
//! additive, envelope, phase, gain, warp; envelope and phase need the carrier `orders`).
//! A parameter name with `{m}` is expanded over its own `orders`.
//! A family is the `line_family` effect: members at every combination of its index values
//! (inclusive ranges), frequency c·f_r with c from the formula (f_z = z f_r); members at
//! zero frequency are dropped, a negative frequency is the same line as its opposite, and
//! coinciding members are kept once.
//!
//! Files: `limits` (the caps of model files and the size, cost and finiteness checks of
//! a formula), `effect_def` (an `[[effect]]` table read into an [`EffectDef`]), `file`
//! (a spec or model file split into its [`SpecParts`]; `--add`), `build` (the model, its
//! families and user effects built from the parts).

mod build;
mod effect_def;
mod file;
mod limits;

pub use super::defs::{EffectDef, FamilyDef};
pub use super::family_formula::{parse_formula, Formula};
pub use build::{build_family, build_model, build_user_effect, parse_spec};
pub use file::{absolute_spec, add_effect, parse_model_file, spec_parts, SpecParts};
pub use limits::{
    measure, Size, MAX_ADDITIVE_TERMS, MAX_CONTRIBUTIONS, MAX_EFFECT_PARAMS, MAX_FORMULA_CHARS,
    MAX_FORMULA_NODES, MAX_MODEL_COST, MAX_MODEL_FILE_BYTES, MAX_NAME_CHARS, MAX_PHASE_ORDER,
    MAX_USER_EFFECTS, RESERVED, START_ANGLES,
};
