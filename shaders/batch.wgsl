// Batch evaluator of Eq. 14: J_c = Σ_k (y_k − p(t_k; x_c))², one invocation per
// (tile of samples, candidate). Assembled at run time (src/gpu/shader.rs): the markers
// //@LOAD, //@WARP, //@SAMPLE and //@ORDERS are replaced by the effects' WGSL parts.
// Phases are u32 fixed point (2^-32 cycles) from 64-bit increments computed on the host.

struct Dispatch {
    k0: u32,      // global index of the segment's first sample
    n: u32,       // samples in the segment
    tile: u32,    // samples per invocation
    n_tiles: u32, // tiles in the segment
    stride: u32,  // u32 words per candidate
    cand0: u32,   // first candidate of this dispatch
    n_cand: u32,  // candidates in this dispatch
    pad: u32,
}

@group(0) @binding(0) var<storage, read> rec: array<f32>;
@group(0) @binding(1) var<storage, read> cand: array<u32>;
@group(0) @binding(2) var<storage, read_write> partial: array<f32>;
@group(0) @binding(3) var<uniform> dp: Dispatch;

// U2RAD, mulhi, phase64, quad96, u2rad: shaders/phase.wgsl (prepended by src/gpu/shader.rs).

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ti = gid.x;
    let c = gid.y;
    if (ti >= dp.n_tiles || c >= dp.n_cand) {
        return;
    }
    let cb = (dp.cand0 + c) * dp.stride;
//@LOAD
    let cphi = pf3;
    let sphi = pf4;
    let i0 = ti * dp.tile;
    let i1 = min(i0 + dp.tile, dp.n);
    var sum = 0.0;
    var comp = 0.0;
    for (var i = i0; i < i1; i = i + 1u) {
        let k = dp.k0 + i;
        var rot = phase64(pu1, pu2, k);
//@WARP
        let th = u2rad(rot);
        let c1 = cos(th);
        let s1 = sin(th);
        let cth = c1 * cphi - s1 * sphi;
        let sth = s1 * cphi + c1 * sphi;
        var add = pf0;
        var gain = 1.0;
//@SAMPLE
//@ORDERS
        let r = rec[i] - add;
        // Kahan summation of r² over the tile
        let yk = r * r - comp;
        let t = sum + yk;
        comp = (t - sum) - yk;
        sum = t;
    }
    partial[c * dp.n_tiles + ti] = sum;
}
