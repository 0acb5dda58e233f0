#![allow(clippy::needless_range_loop)] // SoA tile kernels index several arrays by sample
//! The batch part generated from an effect's description (`DescribedEffect`): each
//! contribution's record words, WGSL snippet and CPU tile program, from the same checked
//! formula the f64 value and derivatives come from.
//!
//! Precision (part.rs): the θ_rot multiple of a phase goes to the u32 carrier cycles `phu`
//! exactly (`rot·q`, wrapping); the part of a phase or a warp that grows with raw t must be
//! a polynomial c1·t + c2·t² with coefficients free of the sample, which is reduced in
//! 64-bit (`phase64`) and 96-bit (`quad96`) fixed point from host-side f64 coefficients
//! (Eq. 4's 2π m √K_m t, the drift warp drift·t²/2); the rest of a phase is an f32 offset
//! `phf` of a few rad. Any other use of t in a phase or warp is refused, naming the term:
//! in f32 it would lose the phase at the end of a 30-s record.
//!
//! Speed: an order term is factored into a record coefficient times a per-sample shape
//! (cos θ, cos φ − cos θ, a pulse) that the orders share: computed once per sample in the
//! sample stage (a WGSL `let`; on the CPU a per-thread buffer kept until the order stage),
//! as the hand kernels do; the CPU tile programs fuse lines and pulses
//! ([`super::formula::TileProg`]).
//!
//! Files: `units` (each contribution split into its f32 part, exact θ_rot multiple and
//! fixed-point t, t² coefficients; shared shapes; the record layout), `emit` (the batch
//! part: packing, WGSL snippets and CPU tile programs per stage), `tiles` (the CPU tile
//! kernels those programs call).

mod emit;
mod tiles;
mod units;

pub use units::{Generated, Site};
