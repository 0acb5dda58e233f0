// Profiled evaluation (variable projection) of the relaxed linear basis, see
// src/gpu/profile.rs and src/model/basis.rs. Two entry points over the same columns:
//  - `gram`: one workgroup per (sample group, candidate) accumulates the upper triangle of
//    [Φ y]ᵀ[Φ y] over tiles of 32 samples (columns in workgroup memory), in 4 × 4 blocks per
//    thread, f32 partials per group;
//  - `reduce`: the groups' partials of each candidate summed (Kahan) on the GPU, so one
//    triangle per candidate is read back, not one per sample group;
//  - `resid`: with the host's f64 solution (as f32), Σ (y − Φ c)² per group, Kahan, so the
//    profiled J is not the cancellation-prone yᵀy − bᵀc in f32.
// Phases are u32 fixed-point cycles (exact reduction): shaft revolutions from a 64-bit
// increment plus the 96-bit drift term, carriers as integer multiples.

struct Params {
    n_samples: u32,
    per_group: u32,
    n_terms: u32,
    n_cols: u32,
    stride: u32,
    n_entries: u32,
    n_groups: u32,
    pulse_stride: u32,
};

// per selected sample: (k, y as f32 bits)
@group(0) @binding(0) var<storage, read> samples: array<vec2<u32>>;
// per term: (kind, order as i32 bits, carrier multiplier m, slot | col << 16)
@group(0) @binding(1) var<storage, read> terms: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> cand: array<u32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> prm: Params;
@group(0) @binding(5) var<storage, read> coef: array<f32>;
@group(0) @binding(6) var<storage, read_write> sums: array<f32>;

const TILE: u32 = 32u;
const MAXC: u32 = 127u;

var<workgroup> cols: array<vec4<f32>, 1024>; // TILE × (MAXC + 1) / 4

// mulhi, phase64, quad96, u2rad, U2RAD: shaders/phase.wgsl; pulse_at: generated from the
// formula language's pulse() (both prepended by src/gpu/profile.rs).

var<private> pv: array<f32, 128>;

// Fills `pv` with the columns of sample k of candidate c.
fn columns(c: u32, k: u32) {
    let b = c * prm.stride;
    let rot = phase64(cand[b], cand[b + 1u], k) + quad96(cand[b + 4u], cand[b + 5u], cand[b + 6u], k);
    let sh = phase64(cand[b + 2u], cand[b + 3u], k);
    for (var j = 0u; j < prm.n_terms; j = j + 1u) {
        let t = terms[j];
        let col = t.w >> 16u;
        let slot = t.w & 0xffffu;
        switch t.x {
            case 0u: {
                pv[col] = 1.0;
            }
            case 1u: {
                let ph = t.y * rot + t.z * sh;
                let a = u2rad(ph);
                pv[col] = cos(a);
                pv[col + 1u] = sin(a);
            }
            case 2u: {
                let o = b + slot;
                let ph = phase64(cand[o], cand[o + 1u], k) + quad96(cand[o + 2u], cand[o + 3u], cand[o + 4u], k);
                let a = u2rad(ph);
                pv[col] = cos(a);
                pv[col + 1u] = sin(a);
            }
            case 3u, 4u: {
                let o = b + 8u + prm.pulse_stride * slot;
                // the angle from θ_b subtracted exactly in u32 cycles
                let pulse = pulse_at(rot - cand[o], o);
                if (t.x == 4u) {
                    pv[col] = pulse;
                } else {
                    let ph = t.y * rot + t.z * sh;
                    let a = u2rad(ph);
                    pv[col] = pulse * cos(a);
                    pv[col + 1u] = pulse * sin(a);
                }
            }
            default: {}
        }
    }
}

// The column value j of the sample held in `pv` (y at j = n_cols, 0 in the padding).
fn col_or_pad(j: u32, y: f32) -> f32 {
    if (j < prm.n_cols) {
        return pv[j];
    }
    if (j == prm.n_cols) {
        return y;
    }
    return 0.0;
}

@compute @workgroup_size(64, 1, 1)
fn gram(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let g = wid.x;
    let c = wid.y;
    let p1 = prm.n_cols + 1u; // augmented with y
    // the Gram triangle in 4 × 4 blocks (bi ≤ bj) over p1 padded to nb · 4 columns: each
    // thread's blocks take two vec4 loads of workgroup memory per 16 multiply-adds
    let nb = (p1 + 3u) / 4u;
    let n_blocks = nb * (nb + 1u) / 2u;
    let s0 = g * prm.per_group;
    let s1 = min(s0 + prm.per_group, prm.n_samples);
    let obase = (c * prm.n_groups + g) * prm.n_entries;
    for (var e = lid.x; e < prm.n_entries; e = e + 64u) {
        out[obase + e] = 0.0;
    }
    // this thread's first block (bi0, bj0), block index lid.x, by rows of nb − bi
    var bi0 = 0u;
    var r0 = lid.x;
    loop {
        if (bi0 >= nb || r0 < nb - bi0) {
            break;
        }
        r0 = r0 - (nb - bi0);
        bi0 = bi0 + 1u;
    }
    var s = s0;
    loop {
        if (s >= s1) {
            break;
        }
        let nt = min(TILE, s1 - s);
        if (lid.x < nt) {
            let smp = samples[s + lid.x];
            columns(c, smp.x);
            let y = bitcast<f32>(smp.y);
            for (var jb = 0u; jb < nb; jb = jb + 1u) {
                let j = 4u * jb;
                cols[lid.x * nb + jb] = vec4<f32>(
                    col_or_pad(j, y),
                    col_or_pad(j + 1u, y),
                    col_or_pad(j + 2u, y),
                    col_or_pad(j + 3u, y),
                );
            }
        }
        workgroupBarrier();
        var bi = bi0;
        var rem = r0;
        for (var blk = lid.x; blk < n_blocks; blk = blk + 64u) {
            let bj = bi + rem;
            var a0 = vec4<f32>(0.0);
            var a1 = vec4<f32>(0.0);
            var a2 = vec4<f32>(0.0);
            var a3 = vec4<f32>(0.0);
            for (var q = 0u; q < nt; q = q + 1u) {
                let u = cols[q * nb + bi];
                let v = cols[q * nb + bj];
                a0 = a0 + u.x * v;
                a1 = a1 + u.y * v;
                a2 = a2 + u.z * v;
                a3 = a3 + u.w * v;
            }
            var acc = array<vec4<f32>, 4>(a0, a1, a2, a3);
            for (var r = 0u; r < 4u; r = r + 1u) {
                let i = 4u * bi + r;
                // row i of the triangle starts at entry i p1 − i (i − 1) / 2
                let row = (i * (2u * p1 + 1u - i)) / 2u;
                for (var k = 0u; k < 4u; k = k + 1u) {
                    let j = 4u * bj + k;
                    if (i <= j && j < p1) {
                        out[obase + row + j - i] = out[obase + row + j - i] + acc[r][k];
                    }
                }
            }
            rem = rem + 64u;
            loop {
                if (bi >= nb || rem < nb - bi) {
                    break;
                }
                rem = rem - (nb - bi);
                bi = bi + 1u;
            }
        }
        workgroupBarrier();
        s = s + TILE;
    }
}

// One thread per (Gram entry, candidate): Σ over the sample groups of the `gram` partials,
// compensated (Kahan), into `sums` (candidate-major, n_entries each).
@compute @workgroup_size(64, 1, 1)
fn reduce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x;
    let c = gid.y;
    if (e >= prm.n_entries) {
        return;
    }
    var sum = 0.0;
    var comp = 0.0;
    for (var g = 0u; g < prm.n_groups; g = g + 1u) {
        let yk = out[(c * prm.n_groups + g) * prm.n_entries + e] - comp;
        let tk = sum + yk;
        comp = (tk - sum) - yk;
        sum = tk;
    }
    sums[c * prm.n_entries + e] = sum;
}

var<workgroup> red: array<f32, 64>;

@compute @workgroup_size(64, 1, 1)
fn resid(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let g = wid.x;
    let c = wid.y;
    let s0 = g * prm.per_group;
    let s1 = min(s0 + prm.per_group, prm.n_samples);
    var sum = 0.0;
    var comp = 0.0;
    for (var s = s0 + lid.x; s < s1; s = s + 64u) {
        let smp = samples[s];
        columns(c, smp.x);
        var m = 0.0;
        for (var j = 0u; j < prm.n_cols; j = j + 1u) {
            m = m + coef[c * prm.n_cols + j] * pv[j];
        }
        let d = bitcast<f32>(smp.y) - m;
        // Kahan
        let yk = d * d - comp;
        let tk = sum + yk;
        comp = (tk - sum) - yk;
        sum = tk;
    }
    red[lid.x] = sum;
    workgroupBarrier();
    var w = 32u;
    loop {
        if (w == 0u) {
            break;
        }
        if (lid.x < w) {
            red[lid.x] = red[lid.x] + red[lid.x + w];
        }
        workgroupBarrier();
        w = w / 2u;
    }
    if (lid.x == 0u) {
        out[c * prm.n_groups + g] = red[0];
    }
}
