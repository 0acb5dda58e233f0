//! How a record and a batch are cut for the device: the tile of samples per invocation
//! ([`tile_for`]) and the record's segments, each within one storage binding.

/// Samples per GPU invocation (smallest tile; larger batches use up to [`GPU_TILE_MAX`]
/// so that partials stay few while ≥ ~1M invocations keep a large GPU busy).
pub const GPU_TILE: u32 = 256;
pub const GPU_TILE_MAX: u32 = 2048;

/// Tile length for a sub-batch of `nc` candidates over `n` samples.
pub fn tile_for(nc: usize, n: usize) -> u32 {
    let mut t = GPU_TILE;
    while t < GPU_TILE_MAX && (nc as u64) * (n as u64 / (2 * t as u64)) >= (1 << 20) {
        t *= 2;
    }
    t
}

/// A segment of the record on the device: samples k0..k0 + n.
pub(super) struct Segment {
    pub(super) k0: usize,
    pub(super) n: usize,
    pub(super) buf: wgpu::Buffer,
}
