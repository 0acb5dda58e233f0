//! What an effect hands the batch evaluators, as a description they run: its per-candidate
//! record and WGSL snippets ([`part`]), its CPU tile kernels written in the tile vocabulary
//! ([`tile`]), the tile program of a formula effect ([`formula`]) and the kernels generated
//! from an effect's description ([`described`]). The evaluators
//! (`batch/`, `gpu/`) import this; nothing here imports them.

pub mod described;
pub mod formula;
pub mod part;
pub mod tile;
