//! The checks every command makes before work: record length and orders against Nyquist,
//! tooth count and speed (read from the record when no nameplate gives them:
//! [`fill_nameplate`]), output paths against inputs, grid axes and profile sizes.
//!
//! Files: `record` (orders against Nyquist, record length, the model configuration for a
//! record), `nameplate` (tooth count and speed read from the record when not given),
//! `paths` (output paths against inputs, default outputs, loading), `ranges` (time range,
//! grid axes, profile sizes).

mod nameplate;
mod paths;
mod ranges;
mod record;

pub use nameplate::*;
pub use paths::*;
pub use ranges::*;
pub use record::*;
